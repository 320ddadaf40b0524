"""``failbench build``: the FailBench dataset from the sources' native releases.

Samples each subset with the paper's rule and a seed (or rebuilds a frozen manifest exactly),
replaces review exclusions within their stratum, checks the counts against the registry, and
writes parquet shards + dataset card + ``manifest.jsonl`` to ``--out``. Ends with a table of the
counts per subset against the registry.
"""

from __future__ import annotations

import argparse
import os
import shlex

HELP = "build the FailBench dataset (parquet + card + manifest) from source release trees"

# After a shortfall: the pools are smaller than the paper's sampling needs. The usual cause offline
# is a `--scale mini` fixture tree; on real releases, a partial download.
SHORT_POOL_HINT = (
    "failbench build: these pools are too small for the paper's sampling. A small tree (e.g."
    " `failbench fixtures --scale mini`) builds with --whole-pool (every candidate, no registry"
    " count check); `failbench fixtures --scale full` (its default) writes trees for the 2,197-row"
    " build; for real releases, what is missing: {check}"
)


def _check_command(root: str) -> str:
    return shlex.join(["failbench", "sources", "check", "--sources-root", root])


def _default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--sources-root",
        required=True,
        metavar="ROOT",
        help="folder holding one folder per source release (ROOT/<subset>/)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="dataset folder to write")
    parser.add_argument(
        "--subsets", default=None, metavar="A,B", help="comma-separated subsets (default: all 14)"
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--seed", type=int, default=None, help="sampling seed (default 0)")
    group.add_argument(
        "--manifest", default=None, metavar="FILE", help="rebuild exactly this frozen selection"
    )
    parser.add_argument(
        "--exclude",
        default=None,
        metavar="FILE",
        help="review rejections (one sample id per line, # comments), replaced in-stratum",
    )
    parser.add_argument(
        "--whole-pool",
        action="store_true",
        help="no sampling: every eligible candidate (small trees); skips the registry count check",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=_default_workers(),
        help="threads reading and decoding media (default: min(2, CPUs))",
    )
    parser.add_argument("--shard-rows", type=int, default=500, help="rows per parquet shard")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from ..builder.manifest import read_exclude_file
    from ..builder.pipeline import build, print_summary
    from ..subsets import parse_subset_list

    # An unknown name on the command line is a usage error (exit 2), said before any work.
    parse_subset_list(args.subsets)
    try:
        exclude = read_exclude_file(args.exclude) if args.exclude else []
        result = build(
            args.sources_root,
            args.out,
            subsets=args.subsets,
            seed=0 if args.seed is None else args.seed,
            manifest=args.manifest,
            exclude=exclude,
            whole_pool=args.whole_pool,
            workers=args.workers,
            progress=not args.no_progress,
            shard_rows=args.shard_rows,
        )
    except Exception as exc:
        hint = shortfall_hint(exc, args.sources_root)
        if hint:
            exc.add_note(hint)  # printed under the error by the command line's exit rule
        raise
    print_summary(result.plan)
    print(
        f"wrote {result.emitted.n} rows ({result.emitted.n_failure} failures, "
        f"{result.emitted.n_success} successes) to {result.out_dir}; manifest "
        f"{result.manifest_path.name} sha256 {result.manifest_sha256[:12]}"
    )
    return 0


def shortfall_hint(exc: BaseException, root: str) -> str | None:
    """What would help after a shortfall (the builder raises a BuildError from it), or None."""
    from ..builder.sampling import ExclusionShortfall, ShortfallError

    short = exc if isinstance(exc, ShortfallError) else exc.__cause__
    if not isinstance(short, ShortfallError):
        return None
    if not isinstance(short, ExclusionShortfall):
        return SHORT_POOL_HINT.format(check=_check_command(root))
    if short.drawn_whole:
        ids = [sid for group in short.drawn_whole.values() for sid in group]
        strata = ", ".join(short.drawn_whole)
        return (
            f"failbench build: the paper's rule takes stratum {strata} of {short.subset!r} whole"
            " (every candidate in the release is selected), so an exclusion there has no"
            " replacement and no larger draw can give one. To keep the registry's counts, take"
            f" {', '.join(ids)} out of the --exclude file; to build without them, leave --exclude"
            " as it is and use --whole-pool (every candidate, exclusions left out, no registry"
            " count check: not the paper's selection)"
        )
    return (
        f"failbench build: more exclusions in {short.subset!r} than its strata have unselected"
        " candidates to replace them: take some out of the --exclude file, or check the"
        f" release is complete: {_check_command(root)}"
    )

"""``failbench build``: the FailBench dataset from the sources' native releases.

Samples each subset with the paper's rule and a seed (or rebuilds a frozen manifest exactly),
replaces review exclusions within their stratum, checks the counts against the registry, and
writes parquet shards + dataset card + ``manifest.jsonl`` to ``--out``. Ends with a table of the
counts per subset against the registry.
"""

from __future__ import annotations

import argparse
import os
import sys

HELP = "build the FailBench dataset (parquet + card + manifest) from source release trees"

# After a shortfall: the pools are smaller than the paper's sampling needs. The usual cause offline
# is a `--scale mini` fixture tree; on real releases, a partial download.
SHORT_POOL_HINT = (
    "failbench build: these pools are too small for the paper's sampling. A small tree (e.g."
    " `failbench fixtures --scale mini`) builds with --whole-pool (every candidate, no registry"
    " count check); `failbench fixtures --scale full` (its default) writes trees for the 2,197-row"
    " build; for real releases, `failbench sources check --sources-root ROOT` says what is missing"
)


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
    from ..atomic import FolderRefused
    from ..builder.emit import EmitError
    from ..builder.manifest import ManifestError, read_exclude_file
    from ..builder.pipeline import BuildError, build, print_summary
    from ..builder.rows import MediaCheckError
    from ..builder.sampling import ShortfallError
    from ..schema import RowValidationError
    from ..sources.base import SourceFormatError
    from ..subsets import parse_subset_list

    # Checked here so that KeyError need not be an "expected" error below: a KeyError from deeper
    # down is a bug and keeps its traceback instead of printing as a bare key name.
    try:
        parse_subset_list(args.subsets)
    except KeyError as exc:
        # A name on the command line that is no subset is a usage error (exit 2), as argparse's.
        print(f"failbench build: error: {exc.args[0]}", file=sys.stderr)
        return 2
    expected = (
        BuildError,
        ManifestError,
        SourceFormatError,
        ShortfallError,
        MediaCheckError,
        RowValidationError,
        EmitError,
        FolderRefused,
    )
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
    except expected as exc:
        print(f"failbench build: error: {exc}", file=sys.stderr)
        # The builder reports a shortfall as a BuildError with the pool's size, raised from it.
        if isinstance(exc, ShortfallError) or isinstance(exc.__cause__, ShortfallError):
            print(SHORT_POOL_HINT, file=sys.stderr)
        return 1
    print_summary(result.plan)
    print(
        f"wrote {result.emitted.n} rows ({result.emitted.n_failure} failures, "
        f"{result.emitted.n_success} successes) to {result.out_dir}; manifest "
        f"{result.manifest_path.name} sha256 {result.manifest_sha256[:12]}"
    )
    return 0

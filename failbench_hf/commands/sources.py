"""``failbench sources check | fetch``: the source releases, before a build.

* ``check`` reads each release under ``--sources-root`` through its adapter, without reading or
  decoding any media, and prints what it found and whether the paper's counts can be drawn
  (:mod:`failbench_hf.builder.check`). Exit status 1 when any source cannot be built.
* ``fetch`` downloads the releases that are on the Hugging Face Hub into ``ROOT/<subset>/``,
  pinned to a commit and restricted to the files the adapter reads, and says where to get the
  others and how to lay them out (:mod:`failbench_hf.sources.fetch`).
"""

from __future__ import annotations

import argparse

HELP = "check downloaded source releases before a build, or fetch the ones on the HF Hub"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="sources_command", metavar="ACTION", required=True)
    check = sub.add_parser(
        "check",
        help="read each source without building; what was found, can the paper's counts be drawn",
        description="read each source without building; what was found, can the paper's "
        "counts be drawn (exit 1 if any source cannot be built)",
    )
    fetch = sub.add_parser(
        "fetch",
        help="download the Hub sources (pinned revisions, only the needed files); "
        "say how to get the others",
    )
    for p in (check, fetch):
        p.add_argument(
            "--sources-root", required=True, metavar="ROOT", help="one folder per source"
        )
        p.add_argument("subsets", nargs="*", metavar="SUBSET", help="default: all 14")
        p.add_argument("--no-progress", action="store_true", help="no progress bars")
    fetch.add_argument(
        "--dry-run", action="store_true", help="say what would be downloaded, download nothing"
    )
    check.set_defaults(_action=_check)
    fetch.set_defaults(_action=_fetch)


def _subsets(args: argparse.Namespace) -> list[str] | None:
    from ..subsets import parse_subset_list

    if not args.subsets:
        return None
    return parse_subset_list(",".join(args.subsets))


def _check(args: argparse.Namespace) -> int:
    from ..builder.check import check_sources, format_report, format_summary

    reports = check_sources(args.sources_root, _subsets(args), progress=not args.no_progress)
    for r in reports:
        print(format_report(r))
        print()
    print(format_summary(reports))
    return 0 if all(r.buildable for r in reports) else 1


def _fetch(args: argparse.Namespace) -> int:
    from ..sources.fetch import fetch_sources

    ok = fetch_sources(
        args.sources_root,
        _subsets(args),
        dry_run=args.dry_run,
        progress=not args.no_progress,
    )
    return 0 if ok else 1


def run(args: argparse.Namespace) -> int:
    return args._action(args)

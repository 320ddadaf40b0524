"""``failbench browse``: a static folder to look at samples, their frames and each run's answers."""

from __future__ import annotations

import argparse

from ._runs import add_dataset_argument

HELP = "write a browsable folder of samples (frames, labels) and what each run answered"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "runs",
        nargs="*",
        metavar="RUN",
        help="run folders or predictions files (none: the dataset alone)",
    )
    add_dataset_argument(parser, "the runs' own dataset, else mini")
    parser.add_argument(
        "--filter",
        action="append",
        default=[],
        metavar="F",
        dest="filters",
        help="all-wrong | any-wrong | disagree | subset=S | label=L | verdict=V (failure, success or"
        " invalid: what a run answered) | failure_type=T (the row's provenance failure type);"
        " repeat to combine: all must hold",
    )
    parser.add_argument(
        "--limit", type=int, default=None, metavar="N", help="first N selected samples"
    )
    parser.add_argument(
        "--frames", type=int, default=8, metavar="K", help="thumbnails per video view"
    )
    parser.add_argument(
        "--thumb-size", type=int, default=160, metavar="PX", help="longest side of a thumbnail"
    )
    parser.add_argument(
        "--out", required=True, metavar="DIR", help="folder to write (index.html inside)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from ..results.browse.folder import build_browser

    result = build_browser(
        args.runs,
        args.out,
        dataset=args.dataset,
        filters=args.filters,
        limit=args.limit,
        frames=args.frames,
        thumb_side=args.thumb_size,
        progress=not args.no_progress,
    )
    print(
        f"wrote {result.out / 'index.html'}: {result.n_samples} samples,"
        f" {result.n_thumbnails} thumbnails, {len(result.runs)} run(s)"
    )
    return 0

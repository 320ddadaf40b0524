"""``failbench report``: an HTML page (inline SVG plots) for one or more run directories,
scored against the dataset's labels (each run's own dataset, or ``--dataset``)."""

from __future__ import annotations

import argparse

from ._runs import add_bootstrap_arguments, add_dataset_argument

HELP = "write an HTML report with plots for one or more runs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run directories")
    parser.add_argument("--out", default="report.html", metavar="FILE", help="HTML file to write")
    parser.add_argument("--title", default=None, help="page title")
    add_dataset_argument(parser)
    add_bootstrap_arguments(parser, 1000, " drawn as error bars")


def run(args: argparse.Namespace) -> int:
    from ..results.report import write_report

    try:
        path = write_report(
            args.runs,
            args.out,
            args.title,
            dataset=args.dataset,
            bootstrap=args.bootstrap,
            seed=args.seed,
        )
    except OSError as exc:
        if exc.filename is None:  # a full disk at fsync: the OS does not say which file
            exc.add_note(f"(writing {args.out}; the old report, if any, is intact)")
        raise
    print(f"wrote {path}")
    return 0

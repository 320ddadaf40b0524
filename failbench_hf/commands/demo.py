"""``failbench demo``: the embedded default, end to end, offline.

Builds the mini FailBench from generated fixture trees (cached after the first time), evaluates
the three baselines (always-failure, always-success, seeded random) on ``failbench_mini`` through
the real runner (media decoding, prompt, parsing, predictions store, scoring), and prints the
paper-style table for each. It needs no model, no GPU and no network.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

HELP = "build the embedded mini dataset and score the three baselines on it (offline)"

BASELINES = ("always-failure", "always-success", "random")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="where the three runs go (DIR/<baseline>); default: a new temporary folder",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")


def run(args: argparse.Namespace) -> int:
    from ..builder.mini import ensure_mini_dataset
    from ..eval.runner import RunOptions, run_eval

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="failbench-demo-"))
    print("building (or reusing) the embedded mini dataset ...", file=sys.stderr)
    dataset = ensure_mini_dataset(progress=not args.no_progress)
    print(f"mini dataset: {dataset}", file=sys.stderr)
    status = 0
    for name in BASELINES:
        summary = run_eval(
            RunOptions(
                task="failbench_mini",
                detector=name,
                out=out / name,
                dataset=str(dataset),
                progress=not args.no_progress,
            )
        )
        print()
        status = max(status, summary.exit_code)
    print(f"runs written to {out} (try: failbench report {out}/* --out report.html)")
    return status

"""``failbench merge``: shard run directories of one evaluation into one run directory."""

from __future__ import annotations

import argparse
import sys

HELP = "merge shard runs of one evaluation (refuses mismatched or overlapping runs)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="shard run directories")
    parser.add_argument("--out", required=True, metavar="RUN", help="merged run directory (new)")


def run(args: argparse.Namespace) -> int:
    from ..eval.merge import merge_runs
    from ..eval.rundir import FAILURES_FILE

    summary = merge_runs(args.runs, args.out)
    # What results.txt says: an incomplete merge is headed so, as eval and ensemble head theirs.
    print(summary.table)
    if summary.missing_shards:
        print(
            f"note: shard(s) {summary.missing_shards} are not among the merged runs;"
            " the result covers part of the task",
            file=sys.stderr,
        )
    for run, n in summary.pending.items():
        print(
            f"note: {run} has {n} pending sample(s) (see its {FAILURES_FILE}); rerun that shard"
            " and merge again for the full result",
            file=sys.stderr,
        )
    return 0

"""``failbench validate DIR``: is this leaderboard submission complete and well-formed?

Every sample id of the dataset exactly once, predictions in {-1, 0, 1}, no labels, metadata
complete, the dataset fingerprint matching. Every problem is listed (with its line where it has
one); the exit status is 1 if there is any.
"""

from __future__ import annotations

import argparse
import sys

HELP = "check a leaderboard submission folder; list every problem with its line"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", metavar="DIR", help="a submission folder")
    parser.add_argument(
        "--dataset", default=None, metavar="D", help="the dataset (default: the metadata's id)"
    )


def run(args: argparse.Namespace) -> int:
    from ..results.leaderboard import validate_submission

    v = validate_submission(args.folder, args.dataset)
    if v.ok:
        n = v.joined.n_scored if v.joined else 0
        print(f"{args.folder}: valid submission ({n} predictions, every sample once)")
        return 0
    print(f"{args.folder}: {len(v.problems)} problem(s):", file=sys.stderr)
    for p in v.problems:
        print(f"  {p}", file=sys.stderr)
    return 1

"""``failbench validate DIR``: is this leaderboard submission complete and well-formed?

Every sample id of the dataset exactly once, predictions in {-1, 0, 1}, no labels, metadata
complete, the dataset fingerprint matching; both files regular (never a link, FIFO or device).
The dataset is ``--dataset``, else the metadata's ``dataset.id`` when it is ``mini`` or a Hub id
(a path written in a submission is never opened). Valid here is not ranked: ``failbench
leaderboard`` scores every submission against its one reference dataset. Every problem is listed (with its line where it has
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
    from ..results.leaderboard.reference import describe_dataset, reference_summary
    from ..results.leaderboard.submission import validate_submission

    v = validate_submission(args.folder, args.dataset)
    if v.ok:
        n = v.joined.n_scored if v.joined else 0
        print(
            f"{args.folder}: valid submission ({n} predictions, every sample once) against"
            f" dataset {describe_dataset(reference_summary(v.reference))}"
        )
        return 0
    print(f"{args.folder}: {len(v.problems)} problem(s):", file=sys.stderr)
    for p in v.problems.lines():
        print(f"  {p}", file=sys.stderr)
    return 1

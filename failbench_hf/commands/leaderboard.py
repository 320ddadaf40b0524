"""``failbench leaderboard ROOT --out OUT``: every submission under ROOT, scored and ranked.

Every submission is validated and scored against ONE reference dataset: ``--dataset`` given
once; without it, the one dataset every submission names when they agree on ``mini`` or a Hub
id (a board of one's own runs on mini works offline), else the benchmark
(``metric-ai-lab/failbench`` at ``--revision``, default ``main``, pinned to the commit it points
at, from the Hub). Which one, and why, is said on stderr. A submission made on any other dataset is rejected, saying what it
was made on; a hostile or broken one is rejected with its reason and the others are scored.
The paper's published panel is added as rows marked ``reported`` (ranked with the submissions
only on the benchmark itself). Writes ``leaderboard.json``, ``.csv``, ``.md`` and a
self-contained sortable ``leaderboard.html`` (every row names its dataset and n), plus the Hub
forms: ``eval.yaml`` (the benchmark repo's) and, when the reference is a Hub dataset at a pinned
commit, ``eval_results/<org__name>.yaml`` per submission naming that dataset and commit.
Exit 1 if a submission was rejected or the reference cannot be opened.
"""

from __future__ import annotations

import argparse
import shlex
import sys

from ._runs import add_bootstrap_arguments, add_dataset_argument

HELP = "score every submission under a folder into leaderboard.{json,csv,md,html}"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..results.leaderboard.board import DEFAULT_BOOTSTRAP
    from ..results.leaderboard.reference import BENCHMARK_DATASET

    parser.add_argument("root", metavar="ROOT", help="a folder of submission folders")
    parser.add_argument("--out", required=True, metavar="OUT")
    add_dataset_argument(
        parser,
        "the one dataset the submissions all name (mini or a Hub id), else the benchmark,"
        f" {BENCHMARK_DATASET}; one dataset for every submission",
    )
    parser.add_argument(
        "--revision",
        default=None,
        metavar="REV",
        help="the Hub dataset's revision (default main), pinned to its commit and recorded",
    )
    add_bootstrap_arguments(parser, DEFAULT_BOOTSTRAP)
    parser.add_argument("--no-reported", action="store_true", help="leave out the paper's rows")
    parser.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    from ..eval.join import JoinError
    from ..results.leaderboard.board import build_leaderboard, default_dataset
    from ..results.leaderboard.files import write_eval_results, write_leaderboard
    from ..results.leaderboard.reference import BENCHMARK_DATASET, describe_dataset

    dataset = args.dataset
    if dataset is None:
        dataset, why = default_dataset(args.root)
        print(f"failbench leaderboard: no --dataset: {why}", file=sys.stderr)
    try:
        board = build_leaderboard(
            args.root,
            dataset,
            revision=args.revision,
            bootstrap=args.bootstrap,
            seed=args.seed,
            include_reported=not args.no_reported,
            progress=not args.no_progress,
        )
    except JoinError as exc:
        if args.dataset is None and dataset == BENCHMARK_DATASET:
            exc.add_note(_offline_hint(args))
        raise
    written = write_leaderboard(board, args.out)
    hub_files, not_written = write_eval_results(board, args.out)
    written += hub_files
    n_sub = sum(1 for r in board.rows if r["kind"] == "submission")
    print(
        f"{n_sub} submission(s) scored on {describe_dataset(board.reference)},"
        f" {len(board.rows) - n_sub} reported row(s), {len(board.rejected)} rejected;"
        f" wrote {', '.join(str(p) for p in written[:4])}"
    )
    if not_written:
        print(f"note: {not_written}")
    for r in board.rejected:
        print(f"rejected {r['path']}: {r['problems'][0]}", file=sys.stderr)
        for p in r["problems"][1:]:
            print(f"  {p}", file=sys.stderr)
    return 1 if board.rejected else 0


def _offline_hint(args: argparse.Namespace) -> str:
    """After the benchmark could not be opened: how to score on a dataset that is here."""
    from ..results.leaderboard.board import find_submissions
    from ..results.leaderboard.submission import claimed_dataset

    hint = "failbench leaderboard: the benchmark is read from the Hub (offline here?)"
    if any(claimed_dataset(f) == "mini" for f in find_submissions(args.root)):
        words = ["failbench", "leaderboard", args.root, "--out", args.out, "--dataset", "mini"]
        hint += f"; to rank the submissions made on mini, run: {shlex.join(words)}"
    return hint + "; for those made on a local build, --dataset with the build's folder"

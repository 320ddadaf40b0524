"""``failbench leaderboard ROOT --out OUT``: every submission under ROOT, scored and ranked.

Each submission is validated and scored against the dataset's labels with bootstrap CIs; the
paper's published panel is added as rows marked ``reported``. Writes ``leaderboard.json``,
``.csv``, ``.md`` and a self-contained sortable ``leaderboard.html``, plus the Hub forms:
``eval.yaml`` (the benchmark repo's) and ``eval_results/<org__name>.yaml`` per submission (the
``.eval_results`` file for that model's repo). Exit 1 if a submission was rejected.
"""

from __future__ import annotations

import argparse
import sys

from ._runs import add_bootstrap_arguments, add_dataset_argument

HELP = "score every submission under a folder into leaderboard.{json,csv,md,html}"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..results.leaderboard import DEFAULT_BOOTSTRAP

    parser.add_argument("root", metavar="ROOT", help="a folder of submission folders")
    parser.add_argument("--out", required=True, metavar="OUT")
    add_dataset_argument(parser, "each submission's")
    parser.add_argument(
        "--hub-dataset",
        default=None,
        metavar="REPO",
        help="the benchmark's Hub dataset id for eval.yaml / eval_results (default: the"
        " submissions' dataset id when it is a Hub id, else metric-ai-lab/failbench, also for"
        " submissions scored on mini or a local build)",
    )
    add_bootstrap_arguments(parser, DEFAULT_BOOTSTRAP)
    parser.add_argument("--no-reported", action="store_true", help="leave out the paper's rows")
    parser.add_argument("--no-progress", action="store_true")


def is_hub_id(value: str | None) -> bool:
    from pathlib import Path

    from ..results.leaderboard import HUB_ID

    return bool(value) and bool(HUB_ID.fullmatch(value)) and not Path(value).exists()


def run(args: argparse.Namespace) -> int:
    from ..hub import DEFAULT_DATASET_REPO
    from ..labels import JoinError
    from ..results.leaderboard import (
        SubmissionError,
        build_leaderboard,
        write_eval_results,
        write_leaderboard,
    )

    try:
        board = build_leaderboard(
            args.root,
            args.dataset,
            bootstrap=args.bootstrap,
            seed=args.seed,
            include_reported=not args.no_reported,
            progress=not args.no_progress,
        )
        written = write_leaderboard(board, args.out)
        # Only a Hub id names the benchmark repo (not "mini" or a local folder).
        ids = {
            r.get("dataset_id")
            for r in board.rows
            if r.get("kind") == "submission" and is_hub_id(r.get("dataset_id"))
        }
        hub_id = args.hub_dataset or (ids.pop() if len(ids) == 1 else DEFAULT_DATASET_REPO)
        written += write_eval_results(board, args.out, hub_id)
    except (FileNotFoundError, JoinError, SubmissionError) as exc:
        print(f"failbench leaderboard: {exc}", file=sys.stderr)
        return 2
    n_sub = sum(1 for r in board.rows if r["kind"] == "submission")
    print(
        f"{n_sub} submission(s) scored, {len(board.rows) - n_sub} reported row(s),"
        f" {len(board.rejected)} rejected; wrote {', '.join(str(p) for p in written[:4])}"
    )
    for r in board.rejected:
        print(f"rejected {r['path']}:", file=sys.stderr)
        for p in r["problems"]:
            print(f"  {p}", file=sys.stderr)
    return 1 if board.rejected else 0

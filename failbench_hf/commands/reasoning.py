"""``failbench reasoning RUN...``: are right answers reasoned at another length than wrong ones?

Per run: the mean and median length in characters of the reasoning traces the runner kept
(``reasoning`` in predictions.jsonl) for right and for wrong answers; answers without a trace
are counted, not measured.
"""

from __future__ import annotations

import argparse

from ._runs import add_dataset_argument, dump, fmt, load_runs

HELP = "reasoning-trace length (characters) of right vs wrong answers, per run"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN")
    add_dataset_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    from ..results.analysis import reasoning_lengths
    from ..tables import render_table

    result = {n: reasoning_lengths(j) for n, j in load_runs(args.runs, args.dataset).items()}
    if args.json:
        dump(result)
        return 0
    header = ["run", "right n", "right mean", "right median", "wrong n", "wrong mean",
              "wrong median", "no trace"]  # fmt: skip
    rows = [
        [name, str(r["right"]["n"]), fmt(r["right"]["mean"], 1), fmt(r["right"]["median"], 1),
         str(r["wrong"]["n"]), fmt(r["wrong"]["mean"], 1), fmt(r["wrong"]["median"], 1),
         str(r["n_without_trace"])]
        for name, r in result.items()
    ]  # fmt: skip
    print(render_table(header, rows, right=set(range(1, 8))))
    print("lengths in characters of the kept reasoning trace; 'no trace': answers without one")
    return 0

"""``failbench agreement RUN...``: do the runs fail on the same samples? (the overlap table)

For every pair of runs, the intersection over union of their error sets (1: the same errors,
0: disjoint), the mean over pairs, and the samples every run gets wrong. Only samples every run
answered are compared; an invalid answer is an error.
"""

from __future__ import annotations

import argparse

from ._runs import add_dataset_argument, dump, fmt, load_runs

HELP = "error-set IoU of every pair of runs, the mean over pairs, samples all runs get wrong"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN")
    add_dataset_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument(
        "--show", type=int, default=20, metavar="N", help="list at most N all-wrong samples"
    )


def run(args: argparse.Namespace) -> int:
    from ..results.analysis import agreement
    from ..tables import render_table

    result = agreement(load_runs(args.runs, args.dataset))
    if args.json:
        dump(result)
        return 0
    names = result["runs"]
    index = {n: i + 1 for i, n in enumerate(names)}
    table = {(p["a"], p["b"]): p["iou"] for p in result["pairs"]}
    table.update({(b, a): v for (a, b), v in list(table.items())})
    header = ["run", *(str(i) for i in index.values())]
    rows = [
        [f"{index[n]} {n}", *("---" if n == m else fmt(table[(n, m)], 2) for m in names)]
        for n in names
    ]
    print(render_table(header, rows, right=set(range(1, len(header)))))
    print(
        f"mean IoU over {result['n_pairs']} pair(s): {fmt(result['mean_iou'], 3)}"
        f" (on the {result['n_common']} samples every run answered)"
    )
    wrong = result["all_wrong"]
    print(f"samples every run gets wrong: {len(wrong)}")
    for sid in wrong[: args.show]:
        print(f"  {sid}")
    if len(wrong) > args.show:
        print(f"  ... and {len(wrong) - args.show} more (--show N, or --json)")
    return 0

"""``failbench breakdown [RUN...] --by origin|failure_type``: the samples and scores by group.

``--by origin`` groups the subsets by the registry's failure origin, organic (failures that
occurred naturally) against induced (planned or synthesised; the abstract's "75% of failures
occur naturally"), and gives each run's macro and micro over each group. ``--by
failure_type`` groups each subset's failures by the row's ``provenance.failure_type`` and gives
each run's failure recall on each (the paper's results by failure type, L507). With no run it
prints the dataset's counts (``--dataset``, default mini).
"""

from __future__ import annotations

import argparse

from ._runs import add_dataset_argument, dump, fmt, load_runs

HELP = "samples and each run's scores by failure origin (organic vs induced) or failure type"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="*", metavar="RUN")
    parser.add_argument("--by", choices=("origin", "failure_type"), default="origin")
    add_dataset_argument(parser, "each run's own, or mini without a run")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    from ..eval.join import reference_for
    from ..results.analysis import breakdown
    from ..tables import render_table

    runs = load_runs(args.runs, args.dataset) if args.runs else {}
    if runs:
        ref = next(iter(runs.values())).reference
    else:
        ref = reference_for(args.dataset or "mini", "failbench")
    result = breakdown(ref, runs, args.by)
    if args.json:
        dump(result)
        return 0
    metric = ("macro_ba", "micro_ba") if args.by == "origin" else ("failure_recall",)
    header = ["group"] + (["failure type"] if args.by == "failure_type" else [])
    header += ["n", "failures", "% of failures", "% of samples"]
    header += [f"{name}: {m}" for name in runs for m in metric]
    rows = []
    for r in result["rows"]:
        row = [r["group"]] + ([r["failure_type"]] if args.by == "failure_type" else [])
        row += [str(r["n"]), str(r["failures"]), fmt(100 * r["share_of_failures"], 1),
                fmt(100 * r["share_of_samples"], 1)]  # fmt: skip
        for name in runs:
            got = r["runs"][name]
            row += [fmt(got.get(m)) if got else "—" for m in metric]
        rows.append(row)
    first = 2 if args.by == "failure_type" else 1
    print(render_table(header, rows, right=set(range(first, len(header)))))
    print(f"{result['n_samples']} samples, {result['n_failures']} failures")
    return 0

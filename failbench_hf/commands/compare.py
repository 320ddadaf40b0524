"""``failbench compare A B``: two runs on the samples both answered validly, with McNemar p.

Per subset and overall: A, B, delta (B - A), fixes (A wrong, B right), breaks (A right, B
wrong) and the exact two-sided McNemar p of fixes against breaks (the paper's crop table).
The macro rows count fixes and breaks over the subsets they average (the two-class ones); a
one-class subset's counts (reflect's) are printed beside. ``--crop-set`` pairs the crop
table's samples only: those with a view other than a wrist camera.
"""

from __future__ import annotations

import argparse

from ._runs import add_dataset_argument, dump, fmt, load_runs

HELP = "compare two runs sample by sample: per subset A, B, delta, fixes, breaks, McNemar p"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_a", metavar="RUN_A")
    parser.add_argument("run_b", metavar="RUN_B")
    add_dataset_argument(parser)
    parser.add_argument(
        "--crop-set",
        action="store_true",
        help="pair only the crop table's samples: leave out those whose only view is a wrist camera",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    from ..results.analysis import compare
    from ..tables import render_table

    runs = load_runs([args.run_a, args.run_b], args.dataset)
    (name_a, a), (name_b, b) = runs.items()
    result = compare(a, b, crop=args.crop_set)
    result = {"a": name_a, "b": name_b, **result}
    if args.json:
        dump(result)
        return 0
    print(f"A = {name_a}\nB = {name_b}")
    header = ["subset", "n", "A", "B", "delta", "fixes", "breaks", "p"]
    rows = [
        [r["subset"] + ("" if r["metric"] == "ba" else "†"), str(r["n"]), fmt(r["a"]),
         fmt(r["b"]), fmt(r["delta"], signed=True), str(r["fixes"]), str(r["breaks"]),
         fmt(r["p"], 4)]
        for r in result["subsets"]
    ]  # fmt: skip
    labels = {"macro_ba": "Macro overall", "micro_ba": "Micro overall",
              "macro_ba_real": "Macro Real", "macro_ba_sim": "Macro Sim"}  # fmt: skip
    for key, o in result["overall"].items():
        rows.append([labels[key], str(o["n"]), fmt(o["a"]), fmt(o["b"]),
                     fmt(o["delta"], signed=True), str(o["fixes"]), str(o["breaks"]),
                     fmt(o["p"], 4)])  # fmt: skip
    print(render_table(header, rows, right=set(range(1, 8))))
    if result["unscored"]:
        beside = ", ".join(
            f"{u['subset']} {u['fixes']} fixes / {u['breaks']} breaks" for u in result["unscored"]
        )
        print(f"macro rows: fixes and breaks of the two-class subsets only; beside them: {beside}")
    if args.crop_set:
        print(
            f"crop set: {result['n_left_out']} samples whose only view is a wrist camera left out"
        )
    print(
        f"paired: {result['n_paired']} samples both runs answered validly"
        f" ({result['n_unpaired']} left out: answered by one run only, or invalid in either);"
        " delta = B - A; fixes: A wrong, B right; breaks: A right, B wrong;"
        " † one class only: that class's recall; p: exact two-sided McNemar on fixes vs breaks"
    )
    return 0

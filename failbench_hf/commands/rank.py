"""``failbench rank RUN...``: do the real and the simulated subsets rank a panel alike?

Spearman's rho between the runs' real and sim macro averages (the paper: 0.95 over its panel).
``--reported`` adds the paper's published panel (the package's data file), so the paper's
number can be recomputed, or a new run placed among the paper's. Below the ranking, how the real
and the sim subsets' scores spread (variance over the subset x run cells and over the runs'
macros, L371) and the mean gap, macro sim - macro real.
"""

from __future__ import annotations

import argparse
import sys

from ._runs import add_dataset_argument, dump, fmt, load_runs

HELP = "Spearman rank correlation of the runs' real and sim macro averages"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="*", metavar="RUN")
    parser.add_argument(
        "--reported",
        action="store_true",
        help="include the paper's published panel (its macro real / sim columns)",
    )
    add_dataset_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _note_runs_off_the_benchmark(runs: dict) -> None:
    """The paper's rows were measured on the benchmark: a run on any other dataset (mini, a
    local or fixture build) sits beside them as a number, not as a place in their ranking."""
    from ..results.leaderboard.reference import BENCHMARK_DATASET

    for name, joined in runs.items():
        spec = joined.reference.spec
        if spec != BENCHMARK_DATASET:
            print(
                f"note: {name} was scored on {spec}, not the benchmark ({BENCHMARK_DATASET}) the"
                " paper's rows were measured on; its rank among them is not comparable",
                file=sys.stderr,
            )


def run(args: argparse.Namespace) -> int:
    from ..results.analysis import domain_spread, panel_macros, rank_correlation, subset_cells
    from ..results.leaderboard.board import reported_panel
    from ..subsets import PAPER_ORDER
    from ..tables import render_table

    joined = load_runs(args.runs, args.dataset) if args.runs else {}
    macros = panel_macros(joined)
    cells = {name: subset_cells(j) for name, j in joined.items()}
    if args.reported:
        _note_runs_off_the_benchmark(joined)
        for row in reported_panel():
            name = f"{row['model']} (reported)"
            macros[name] = {
                "macro_ba_real": row["macro_ba_real"],
                "macro_ba_sim": row["macro_ba_sim"],
            }
            cells[name] = {s: row[s] for s in PAPER_ORDER}
    result = rank_correlation(macros)
    result["spread"] = domain_spread(cells) if len(cells) > 1 else None
    if args.json:
        dump(result)
        return 0
    rows = [[r["run"], fmt(r["macro_ba_real"]), fmt(r["macro_ba_sim"])] for r in result["rows"]]
    print(render_table(["run", "Macro Real", "Macro Sim"], rows, right={1, 2}))
    print(f"Spearman rho (real vs sim macro) over {result['n_runs']} runs: {result['rho']:.3f}")
    sp = result["spread"]
    if sp:
        print(
            f"variance real / sim: over the subset x run cells {sp['var_cells_real']:.4f} /"
            f" {sp['var_cells_sim']:.4f}; over the runs' macros (sample) {sp['var_macros_real']:.4f}"
            f" / {sp['var_macros_sim']:.4f}\n"
            f"mean gap, macro sim - macro real (from the cells): {100 * sp['gap']:+.2f} points"
        )
    return 0

"""failbench_ba's rules: brute-force agreement, the paper's arithmetic, bad input, bootstrap."""

from __future__ import annotations

import numpy as np
import pytest

from failbench_hf.scoring import ScoringInputError, macro_averages, score
from failbench_hf.subsets import PAPER_ORDER, SUBSETS


def brute_force(preds, refs, subs, exclude_invalid=False):
    """The rules written out with plain loops, as a reference: an invalid answer is wrong in a
    subset's score, and the micro pools the answered samples (the paper's definitions)."""
    rows = [
        (p, r, s)
        for p, r, s in zip(preds, refs, subs, strict=True)
        if not (exclude_invalid and p == -1)
    ]

    def ba(items):
        recalls = []
        for cls in (0, 1):
            members = [p for p, r, _ in items if r == cls]
            if members:
                recalls.append(sum(1 for p in members if p == cls) / len(members))
        return sum(recalls) / len(recalls)

    out = {}
    two_class = []
    for name in PAPER_ORDER:
        items = [x for x in rows if x[2] == name]
        if not items:
            continue
        classes = {r for _, r, _ in items}
        if classes == {0, 1}:
            out[f"ba_{name}"] = ba(items)
            two_class.append(name)
        else:
            out[f"{'failure' if classes == {0} else 'success'}_recall_{name}"] = ba(items)
    out["macro_ba"] = sum(out[f"ba_{s}"] for s in two_class) / len(two_class)
    real = [s for s in two_class if SUBSETS[s].domain == "real"]
    sim = [s for s in two_class if SUBSETS[s].domain == "sim"]
    out["macro_ba_real"] = sum(out[f"ba_{s}"] for s in real) / len(real)
    out["macro_ba_sim"] = sum(out[f"ba_{s}"] for s in sim) / len(sim)
    out["micro_ba"] = ba([x for x in rows if x[0] != -1])
    return out


def random_benchmark(seed):
    rng = np.random.default_rng(seed)
    refs, subs = [], []
    for name, s in SUBSETS.items():
        refs += [0] * s.n_failure + [1] * s.n_success
        subs += [name] * s.n
    preds = rng.choice([-1, 0, 1], size=len(refs), p=[0.05, 0.5, 0.45]).tolist()
    return preds, refs, subs


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("invalid", ["wrong", "exclude"])
def test_agrees_with_brute_force_on_all_14_subsets(seed, invalid):
    preds, refs, subs = random_benchmark(seed)
    got = score(preds, refs, subs, invalid=invalid)
    want = brute_force(preds, refs, subs, exclude_invalid=invalid == "exclude")
    for key, value in want.items():
        assert got[key] == pytest.approx(value, abs=1e-12), key
    assert got["n_invalid"] == sum(p == -1 for p in preds)
    assert set(got) - set(want) <= {"n_samples", "n_invalid", "n_excluded"}
    if invalid == "exclude":
        assert got["n_excluded"] == got["n_invalid"]
        assert got["n_samples"] == len(preds) - got["n_invalid"]


def test_robofac_arithmetic_from_the_paper():
    # RoboFAC-7B: all 30 failures caught, 2 of 30 successes cleared -> 0.533.
    refs = [0] * 30 + [1] * 30
    preds = [0] * 30 + [1] * 2 + [0] * 28
    got = score(preds, refs, ["robofac"] * 60)
    assert got["ba_robofac"] == pytest.approx(0.5 * (30 / 30 + 2 / 30))
    assert round(got["ba_robofac"], 3) == 0.533


def test_reflect_is_failure_recall_out_of_macros_in_micro():
    refs = [0] * 4 + [0, 1, 0, 1]
    preds = [0, 0, 0, 1] + [0, 1, 1, 1]
    subs = ["reflect"] * 4 + ["robofac"] * 4
    got = score(preds, refs, subs)
    assert got["failure_recall_reflect"] == 0.75
    assert "ba_reflect" not in got
    assert got["macro_ba"] == got["ba_robofac"] == 0.75
    # micro pools reflect's failures: failure recall 4/6, success recall 2/2.
    assert got["micro_ba"] == pytest.approx((4 / 6 + 1) / 2)
    assert "macro_ba_sim" not in got  # an empty group is left out


def test_invalid_counts_as_wrong_in_cells_and_is_left_out_of_the_micro_by_default():
    # Paper: a cell is the subset's balanced accuracy; the micro "pools every sample the model
    # answered". An invalid answer is wrong in the cell and the macros, absent from the micro.
    preds, refs = [-1, 0, 1, 1, -1, 1], [0, 0, 1, 1, 0, 1]
    subs = ["phail"] * 4 + ["robofac"] * 2
    got = score(preds, refs, subs)
    assert got["ba_phail"] == 0.75 and got["ba_robofac"] == 0.5 and got["n_invalid"] == 2
    assert got["macro_ba"] == pytest.approx(0.625)
    assert got["micro_ba"] == 1.0  # the 4 answered samples are all right
    assert got["n_samples"] == 6 and "n_excluded" not in got
    got = score(preds, refs, subs, invalid="exclude")
    assert got["ba_phail"] == 1.0 and got["micro_ba"] == 1.0 and got["n_excluded"] == 2


def test_no_answered_sample_leaves_the_micro_out():
    got = score([-1, -1], [0, 1], ["phail"] * 2)
    assert got["ba_phail"] == 0.0 and "micro_ba" not in got and got["n_invalid"] == 2
    boot = score([-1, -1, 0, 1], [0, 1, 0, 1], ["phail"] * 4, bootstrap=200, seed=1)
    assert boot["micro_ba_ci_low"] <= boot["micro_ba"] <= boot["micro_ba_ci_high"]


# The paper's per-subset table (tab:results-subsets) and its summary (tab:results): macro,
# macro real, macro sim. Reflect's column is failure recall and must stay out of the macros.
PER_SUBSET = {
    "Gemini 3 Flash": [
        0.60,
        0.71,
        0.67,
        0.84,
        0.60,
        0.83,
        0.79,
        0.72,
        0.86,
        0.89,
        0.90,
        0.40,
        0.82,
        0.72,
    ],
    "Gemma-4-31B-it": [
        0.71,
        0.78,
        0.75,
        0.79,
        0.58,
        0.78,
        0.71,
        0.70,
        0.82,
        0.67,
        0.95,
        0.73,
        0.83,
        0.69,
    ],
    "Qwen3-VL-8B-Thinking": [
        0.62,
        0.68,
        0.61,
        0.62,
        0.49,
        0.73,
        0.63,
        0.71,
        0.72,
        0.77,
        0.90,
        0.57,
        0.71,
        0.79,
    ],
    "GPT-4o": [0.63, 0.69, 0.63, 0.76, 0.54, 0.75, 0.57, 0.73, 0.74, 0.67, 0.85, 0.53, 0.72, 0.63],
    "Qwen3-VL-4B-Thinking": [
        0.61,
        0.56,
        0.68,
        0.66,
        0.53,
        0.63,
        0.55,
        0.72,
        0.67,
        0.63,
        0.83,
        0.33,
        0.70,
        0.72,
    ],
    "Guardian (thinking)": [
        0.51,
        0.57,
        0.59,
        0.74,
        0.53,
        0.70,
        0.85,
        0.57,
        0.61,
        0.50,
        0.70,
        0.30,
        0.69,
        0.59,
    ],
    "RoboReward-8B": [
        0.63,
        0.66,
        0.56,
        0.51,
        0.50,
        0.53,
        0.52,
        0.69,
        0.71,
        0.70,
        0.82,
        0.00,
        0.48,
        0.73,
    ],
    "Hy-Embodied-VLM-1.0": [
        0.55,
        0.54,
        0.67,
        0.75,
        0.49,
        0.61,
        0.70,
        0.55,
        0.71,
        0.58,
        0.58,
        0.20,
        0.68,
        0.59,
    ],
    "ViFailback-8B": [
        0.58,
        0.62,
        0.56,
        0.55,
        0.50,
        0.53,
        0.50,
        0.53,
        0.67,
        0.69,
        0.83,
        0.67,
        0.50,
        0.57,
    ],
    "HY-Embodied-0.5": [
        0.50,
        0.50,
        0.54,
        0.70,
        0.50,
        0.59,
        0.52,
        0.51,
        0.56,
        0.43,
        0.57,
        0.07,
        0.53,
        0.55,
    ],
    "Qwen3-VL-2B-Thinking": [
        0.51,
        0.52,
        0.58,
        0.56,
        0.51,
        0.53,
        0.46,
        0.54,
        0.55,
        0.50,
        0.50,
        0.23,
        0.53,
        0.58,
    ],
    "RoboFAC-7B": [
        0.50,
        0.55,
        0.50,
        0.51,
        0.50,
        0.52,
        0.51,
        0.50,
        0.54,
        0.50,
        0.53,
        1.00,
        0.52,
        0.50,
    ],
    "FailSense-Calvin-3B": [
        0.44,
        0.46,
        0.57,
        0.50,
        0.49,
        0.47,
        0.64,
        0.54,
        0.48,
        0.46,
        0.43,
        0.73,
        0.54,
        0.52,
    ],
}
SUMMARY = {  # macro, macro real, macro sim
    "Gemini 3 Flash": (0.77, 0.76, 0.77),
    "Gemma-4-31B-it": (0.75, 0.75, 0.76),
    "Qwen3-VL-8B-Thinking": (0.69, 0.68, 0.75),
    "GPT-4o": (0.69, 0.69, 0.68),
    "Qwen3-VL-4B-Thinking": (0.65, 0.64, 0.71),
    "Guardian (thinking)": (0.63, 0.62, 0.64),
    "RoboReward-8B": (0.62, 0.62, 0.61),
    "Hy-Embodied-VLM-1.0": (0.61, 0.61, 0.64),
    "ViFailback-8B": (0.59, 0.60, 0.54),
    "HY-Embodied-0.5": (0.54, 0.54, 0.54),
    "Qwen3-VL-2B-Thinking": (0.53, 0.52, 0.55),
    "RoboFAC-7B": (0.51, 0.51, 0.51),
    "FailSense-Calvin-3B": (0.50, 0.50, 0.53),
}


@pytest.mark.parametrize("model", list(PER_SUBSET))
def test_macro_columns_of_the_paper_summary(model):
    per_subset = dict(zip(PAPER_ORDER, PER_SUBSET[model], strict=True))
    two_class = {k: v for k, v in per_subset.items() if SUBSETS[k].is_two_class}
    got = macro_averages(two_class)
    want = dict(zip(("macro_ba", "macro_ba_real", "macro_ba_sim"), SUMMARY[model], strict=True))
    for key, value in want.items():
        assert got[key] == pytest.approx(value, abs=0.01), key


def test_including_reflect_in_the_macro_would_not_match_the_paper():
    # Pins the rule: with reflect averaged in, at least one model's macro misses the paper's.
    misses = 0
    for model, values in PER_SUBSET.items():
        with_reflect = np.mean(values)
        misses += abs(with_reflect - SUMMARY[model][0]) > 0.01
    assert misses > 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"predictions": [0], "references": [0, 1], "subsets": ["phail"] * 2}, "length mismatch"),
        ({"predictions": [], "references": [], "subsets": []}, "empty input"),
        (
            {"predictions": [0, 1], "references": [0, 2], "subsets": ["phail"] * 2},
            r"references\[1\] = 2",
        ),
        (
            {"predictions": [0, 5], "references": [0, 1], "subsets": ["phail"] * 2},
            r"predictions\[1\] = 5",
        ),
        (
            {"predictions": [0, -2], "references": [0, 1], "subsets": ["phail"] * 2},
            r"predictions\[1\] = -2",
        ),
        (
            {"predictions": [0, 1], "references": [0, 1], "subsets": ["phail", "nope"]},
            "unknown subset",
        ),
        (
            {"predictions": [0, 0.5], "references": [0, 1], "subsets": ["phail"] * 2},
            "not an integer",
        ),
        (
            {"predictions": ["yes", "no"], "references": [0, 1], "subsets": ["phail"] * 2},
            "expected integers",
        ),
        (
            {
                "predictions": [-1, -1],
                "references": [0, 1],
                "subsets": ["phail"] * 2,
                "invalid": "exclude",
            },
            "every prediction is invalid",
        ),
        (
            {
                "predictions": [0, 1],
                "references": [0, 1],
                "subsets": ["phail"] * 2,
                "invalid": "drop",
            },
            "invalid='drop'",
        ),
    ],
)
def test_bad_input_errors(kwargs, match):
    with pytest.raises(ScoringInputError, match=match):
        score(**kwargs)


def test_bootstrap_intervals_are_seeded_and_bracket_the_estimate():
    preds, refs, subs = random_benchmark(3)
    a = score(preds, refs, subs, bootstrap=200, seed=7)
    b = score(preds, refs, subs, bootstrap=200, seed=7)
    c = score(preds, refs, subs, bootstrap=200, seed=8)
    assert a == b and a != c
    keys = [k for k in a if k.endswith("_ci_low")]
    assert {k[: -len("_ci_low")] for k in keys} >= {
        "macro_ba",
        "micro_ba",
        "macro_ba_real",
        "ba_phail",
        "failure_recall_reflect",
    }
    for k in keys:
        base = k[: -len("_ci_low")]
        assert a[k] <= a[base] + 1e-9 <= a[f"{base}_ci_high"] + 2e-9
    # reflect's failure recall interval only moves with reflect's own samples.
    assert a["failure_recall_reflect_ci_low"] < a["failure_recall_reflect_ci_high"]
    assert "ba_phail_ci_low" not in score(preds, refs, subs)  # off by default


def test_bootstrap_on_a_perfect_detector_is_a_point():
    refs = [0, 1] * 10
    got = score(refs, refs, ["robofac"] * 20, bootstrap=50)
    assert got["ba_robofac_ci_low"] == got["ba_robofac_ci_high"] == 1.0


def test_paper_inconsistencies_doc():
    """docs/paper_inconsistencies.md: every number it gives, recomputed from the paper's tables."""
    import csv
    from pathlib import Path

    from failbench_hf.results.analysis import mcnemar_exact

    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "paper_inconsistencies.md").read_text(encoding="utf-8")
    with (root / "failbench_hf" / "data" / "paper_panel.csv").open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 13
    two_class = [s for s in PAPER_ORDER if s != "reflect"]
    real = [s for s in two_class if SUBSETS[s].domain == "real"]
    sim = [s for s in two_class if SUBSETS[s].domain == "sim"]
    cell = {(r["model"], s): float(r[s]) for r in rows for s in PAPER_ORDER}
    models = [r["model"] for r in rows]
    # 1. the ur5fail slice mean; every other slice mean matches the printed row
    printed = dict(zip(PAPER_ORDER, [0.57, 0.60, 0.61, 0.66, 0.52, 0.63, 0.61, 0.62, 0.66,
                                     0.61, 0.72, 0.44, 0.63, 0.63], strict=True))  # fmt: skip
    means = {s: float(np.mean([cell[m, s] for m in models])) for s in PAPER_ORDER}
    assert [s for s in PAPER_ORDER if round(means[s], 2) != printed[s]] == ["ur5fail"]
    assert f"{means['ur5fail']:.3f}" == "0.653" and "**0.653**" in doc
    # 2. the crop table's fixes / breaks (rows in tab:crop order, reflect last)
    fixes = [29, 41, 25, 58, 13, 8, 12, 11, 5, 12, 4, 3, 2, 2]
    breaks = [23, 27, 31, 26, 9, 4, 9, 5, 9, 5, 2, 9, 1, 4]
    assert (sum(fixes[:-1]), sum(breaks[:-1]), sum(fixes), sum(breaks)) == (223, 160, 225, 164)
    assert f"{mcnemar_exact(225, 164):.4f}" == "0.0023" and "p = 0.0023" in doc
    # 3. sim minus real, from the summary columns and from the cells
    gap = np.mean([float(r["macro_ba_sim"]) - float(r["macro_ba_real"]) for r in rows]) * 100
    gap_cells = 100 * np.mean(
        [np.mean([cell[m, s] for s in sim]) - np.mean([cell[m, s] for s in real]) for m in models]
    )
    assert (f"{gap:.2f}", f"{gap_cells:.2f}") == ("1.46", "1.26")
    assert "1.46 points" in doc and "1.26 points" in doc
    # 4. dispersion at each level
    real_cells = [cell[m, s] for m in models for s in real]
    sim_cells = [cell[m, s] for m in models for s in sim]
    real_macros = [float(r["macro_ba_real"]) for r in rows]
    sim_macros = [float(r["macro_ba_sim"]) for r in rows]
    got = [
        np.var(real_cells), np.var(sim_cells), np.var(real_macros, ddof=1),
        np.var(sim_macros, ddof=1), np.var(real_cells, ddof=1),
    ]  # fmt: skip
    assert [f"{v:.4f}" for v in got] == ["0.0137", "0.0108", "0.0074", "0.0089", "0.0138"]
    assert "| cells (subset x model), population variance | 0.0137 | 0.0108 |" in doc
    assert "| per-model macros, sample variance | 0.0074 | 0.0089 |" in doc
    # 5. Guardian on ur5fail (70 failures, 69 successes): both printed values are reachable
    assert f"{(51 / 70 + 52 / 69) / 2:.5f}" == "0.74110"
    assert f"{(47 / 70 + 56 / 69) / 2:.5f}" == "0.74151"
    assert (SUBSETS["ur5fail"].n_failure, SUBSETS["ur5fail"].n_success) == (70, 69)
    # 1 (rounding). The fine-tuning table's three-decimal ur5fail cells for five models; the
    # other eight need about +0.0014 each over their two decimals for a mean of 0.655 (0.66).
    three = {"Guardian (thinking)": 0.742, "RoboReward-8B": 0.514, "ViFailback-8B": 0.551,
             "RoboFAC-7B": 0.515, "FailSense-Calvin-3B": 0.502}  # fmt: skip
    assert set(three) <= set(models)
    rest = [cell[m, "ur5fail"] for m in models if m not in three]
    per_cell = (0.655 * 13 - sum(three.values()) - sum(rest)) / len(rest)
    assert f"{per_cell:.4f}" == "0.0014" and per_cell < 0.005 and "+0.0014" in doc
    assert f"{gap_cells:.1f}" == "1.3"  # \SimMinusReal is the cell-level gap, rounded
    # 6. organic failures vs organic samples (the registry)
    organic = [s for s in SUBSETS.values() if s.failure_origin == "organic"]
    n_f, n_s = sum(s.n_failure for s in organic), sum(s.n for s in organic)
    assert (n_f, n_s) == (848, 1643)
    assert f"{100 * n_f / 1176:.1f}" == "72.1" and f"{100 * n_s / 2197:.1f}" == "74.8"
    assert "**72.1%**" in doc and "74.8%" in doc
    # 7. the ablation's Gemma-Gemma minus baseline Gemma (tab:crop-attribution-subsets)
    assert f"{0.775 - 0.768:.3f}" == "0.007" and "**0.007**" in doc
    # 8. roboreward in the crop table: 100 samples less the 31 wrist-only ones
    assert SUBSETS["roboreward"].n - 31 == 69
    # 9. the crop baseline's Gemini cells are not the main table's
    gemini = next(r for r in rows if r["model"] == "Gemini 3 Flash")
    assert (round(0.828, 2), round(0.655, 2)) != (float(gemini["ur5fail"]), float(gemini["rh20t"]))
    assert "0.828" in doc and "0.655" in doc

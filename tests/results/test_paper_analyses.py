"""The paper's analyses that are commands: by failure origin and type (L507, the abstract's
75%), the real / sim spread and gap (L371), scores on a subset list (L757), and the browser's
failure-type filter. Each on the mini fixture build, against counts computed here by hand from
the dataset's rows and the registry.
"""

from __future__ import annotations

import csv
import json
import statistics

import pytest
from minirun import constructed_run, make_run

from failbench_hf.cli import main
from failbench_hf.eval.join import JoinError, join_path, reference_for, score_joined
from failbench_hf.results.analysis import breakdown, domain_spread
from failbench_hf.results.browse.folder import build_browser
from failbench_hf.results.leaderboard.board import PANEL_FILE
from failbench_hf.subsets import PAPER_ORDER, SUBSETS


@pytest.fixture(scope="module")
def ref():
    return reference_for("mini", "failbench_mini")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("paper_analyses")
    fail = make_run(root / "fail", "always-failure")
    return {"root": root, "fail": fail}


def _organic(sub: str) -> bool:
    return SUBSETS[sub].failure_origin == "organic"


def test_breakdown_by_origin_counts_and_scores(ref, runs, capsys):
    # Right on organic subsets, always "failure" elsewhere: organic macro 1, the others 0.5.
    run = constructed_run(
        runs["root"] / "organic_right",
        runs["fail"],
        lambda s, sub, lab: lab if _organic(sub) else 0,
    )
    result = breakdown(ref, {"r": join_path(run)}, "origin")
    rows = {r["group"]: r for r in result["rows"]}
    organic = [s for s in ref.expected if _organic(ref.subset_of[s])]
    induced = [
        s
        for s in ref.expected
        if SUBSETS[ref.subset_of[s]].failure_origin in ("planned", "synthetic")
    ]
    n_fail = sum(ref.label_of[s] == 0 for s in ref.expected)
    for name, ids in (("organic", organic), ("induced", induced)):
        fails = sum(ref.label_of[s] == 0 for s in ids)
        got = rows[name]
        assert (got["n"], got["failures"]) == (len(ids), fails), name
        assert got["share_of_failures"] == pytest.approx(fails / n_fail)
    assert rows["organic"]["runs"]["r"]["macro_ba"] == 1.0
    assert rows["induced"]["runs"]["r"]["macro_ba"] == 0.5
    assert set(rows) == {"organic", "induced", "undocumented"}

    assert main(["breakdown", str(run), "--by", "origin", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["n"] for r in out["rows"]] == [r["n"] for r in result["rows"]]


def test_breakdown_by_failure_type_is_each_failures_recall(ref, runs, capsys):
    # Wrong on exactly the failures whose type is "slip" (ur5fail) and "stalled" (phail).
    missed = {"slip", "stalled"}
    run = constructed_run(
        runs["root"] / "ft",
        runs["fail"],
        lambda s, sub, lab: 1 if ref.failure_type_of.get(s) in missed else lab,
    )
    result = breakdown(ref, {"r": join_path(run)}, "failure_type")
    failures = [s for s in ref.expected if ref.label_of[s] == 0]
    assert sum(r["n"] for r in result["rows"]) == len(failures)
    for r in result["rows"]:
        ids = [
            s
            for s in failures
            if ref.subset_of[s] == r["group"]
            and (ref.failure_type_of.get(s) or "(none given)") == r["failure_type"]
        ]
        assert r["n"] == len(ids) and r["successes"] == 0
        want = 0.0 if r["failure_type"] in missed else 1.0
        assert r["runs"]["r"]["failure_recall"] == want, r
    assert main(["breakdown", "--by", "failure_type", "--dataset", "mini"]) == 0
    out = capsys.readouterr().out
    assert "slip" in out and "stalled" in out


def test_rank_prints_the_papers_spread_and_gap(capsys):
    with PANEL_FILE.open(encoding="utf-8") as f:
        panel = list(csv.DictReader(f))
    two = [s for s in PAPER_ORDER if SUBSETS[s].is_two_class]
    real = [s for s in two if SUBSETS[s].domain == "real"]
    sim = [s for s in two if SUBSETS[s].domain == "sim"]
    cells = {r["model"]: {s: float(r[s]) for s in PAPER_ORDER} for r in panel}
    # By hand: every real cell, every sim cell, each model's two macros.
    real_cells = [c[s] for c in cells.values() for s in real]
    sim_cells = [c[s] for c in cells.values() for s in sim]
    m_real = [sum(c[s] for s in real) / len(real) for c in cells.values()]
    m_sim = [sum(c[s] for s in sim) / len(sim) for c in cells.values()]
    got = domain_spread(cells)
    assert got["var_cells_real"] == pytest.approx(statistics.pvariance(real_cells))
    assert got["var_cells_sim"] == pytest.approx(statistics.pvariance(sim_cells))
    assert got["var_macros_real"] == pytest.approx(statistics.variance(m_real))
    assert got["var_macros_sim"] == pytest.approx(statistics.variance(m_sim))
    assert got["gap"] == pytest.approx(
        sum(b - a for a, b in zip(m_real, m_sim, strict=True)) / len(m_real)
    )
    # The paper's printed values: 0.0135 (cells) and 0.0089 (macros); 1.3 points from 1.26.
    assert f"{100 * got['gap']:.2f}" == "1.26"
    assert main(["rank", "--reported"]) == 0
    out = capsys.readouterr().out
    assert "over the subset x run cells 0.0137 / 0.0108" in out
    assert "(sample) 0.0074 / 0.0089" in out
    assert "+1.26 points" in out


def test_score_on_a_subset_list(ref, runs, capsys):
    # Right on rh20t and ur5fail only: on those two the macro is 1, with botfails 2/3 of that.
    right = {"rh20t", "ur5fail"}
    run = constructed_run(
        runs["root"] / "subsets", runs["fail"], lambda s, sub, lab: lab if sub in right else 0
    )
    assert main(["score", str(run), "--subsets", "rh20t,ur5fail", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["macro_ba"] == 1.0
    assert out["n_samples"] == sum(ref.subset_of[s] in right for s in ref.expected)
    joined = join_path(run, subsets=["rh20t", "ur5fail", "botfails"])
    assert score_joined(joined)["macro_ba"] == pytest.approx((1 + 1 + 0.5) / 3)
    assert joined.complete
    with pytest.raises(JoinError, match="nosuch"):
        join_path(run, subsets=["rh20t", "nosuch"])
    assert main(["score", str(run), "--subsets", "nosuch"]) == 2


def test_browse_filters_by_failure_type(ref, tmp_path):
    want = [s for s in ref.expected if ref.failure_type_of.get(s) == "slip"]
    assert len(want) == 1
    result = build_browser(
        [], tmp_path / "b", dataset="mini", filters=["failure_type=slip"], progress=False
    )
    assert result.n_samples == len(want)
    assert want[0] in (tmp_path / "b" / "index.html").read_text(encoding="utf-8")

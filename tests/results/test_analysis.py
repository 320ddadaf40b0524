"""The paper's analyses on runs whose answers are known, and the paper's three numbers.

Runs are real baseline runs on the mini dataset (always-failure, always-success) or runs made
from the dataset's own labels (perfect, or wrong on chosen samples), so every expected value is
worked out by hand in the test.
"""

from __future__ import annotations

import json

import pytest
from minirun import constructed_run, make_run

from failbench_hf.cli import main
from failbench_hf.eval.join import join_path, reference_for, score_joined
from failbench_hf.results.analysis import (
    agreement,
    compare,
    macros_from_subsets,
    majority_vote,
    mcnemar_exact,
    reweight,
    spearman,
)
from failbench_hf.results.leaderboard.board import reported_panel
from failbench_hf.subsets import PAPER_ORDER, SUBSETS


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("analysis")
    fail = make_run(root / "fail", "always-failure")
    return {
        "fail": fail,
        "succ": make_run(root / "succ", "always-success"),
        "perfect": constructed_run(root / "perfect", fail, lambda s, sub, lab: lab),
        "root": root,
    }


@pytest.fixture(scope="module")
def ref():
    return reference_for("mini", "failbench_mini")


# --- the paper's numbers -----------------------------------------------------------------------


def test_the_papers_three_numbers():
    assert round(mcnemar_exact(223, 160), 4) == 0.0015  # crop table: fixes vs breaks
    assert round(reweight(30 / 30, 2 / 30, 960, 244), 3) == 0.811  # RoboFAC under its prior
    panel = reported_panel()
    rho = spearman([r["macro_ba_real"] for r in panel], [r["macro_ba_sim"] for r in panel])
    assert round(rho, 2) == 0.95  # tab:results, real vs sim macro
    # The same from the per-subset table, recomputing each model's real and sim macro.
    macros = [macros_from_subsets({s: r[s] for s in PAPER_ORDER}) for r in panel]
    rho_subsets = spearman(
        [m["macro_ba_real"] for m in macros], [m["macro_ba_sim"] for m in macros]
    )
    assert round(rho_subsets, 2) == 0.95


def test_mcnemar_small_cases_by_hand():
    assert mcnemar_exact(1, 9) == pytest.approx(2 * (1 + 10) / 2**10)
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 32)
    assert mcnemar_exact(4, 4) == 1.0 and mcnemar_exact(0, 0) == 1.0
    with pytest.raises(ValueError, match="count"):
        mcnemar_exact(-1, 3)


def test_spearman_ties_and_errors():
    assert spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    # ranks (1, 2.5, 2.5, 4) vs (1, 2, 3, 4): r = 4.5 / sqrt(4.5 * 5)
    assert spearman([1, 2, 2, 3], [1, 2, 3, 4]) == pytest.approx(4.5 / (4.5 * 5) ** 0.5)
    with pytest.raises(ValueError, match="constant"):
        spearman([1, 1, 1], [1, 2, 3])


def test_reweight_is_the_prior_weighted_recall():
    assert reweight(1.0, 0.0, 3, 1) == 0.75
    with pytest.raises(ValueError):
        reweight(1.5, 0.0, 1, 1)


# --- compare -----------------------------------------------------------------------------------


def test_compare_always_failure_with_perfect(runs, ref, capsys):
    a, b = join_path(runs["fail"]), join_path(runs["perfect"])
    result = compare(a, b)
    n_succ = sum(1 for s in ref.expected if ref.label_of[s] == 1)
    # Always-failure is wrong exactly on the successes, and perfect right everywhere.
    assert (result["fixes"], result["breaks"], result["n_paired"]) == (n_succ, 0, 55)
    assert result["p"] == pytest.approx(mcnemar_exact(n_succ, 0))
    rh = next(r for r in result["subsets"] if r["subset"] == "rh20t")
    assert (rh["a"], rh["b"], rh["delta"], rh["fixes"], rh["breaks"]) == (0.5, 1.0, 0.5, 2, 0)
    macro = result["overall"]["macro_ba"]
    assert (macro["a"], macro["b"], macro["delta"]) == (0.5, 1.0, 0.5)
    # The macro averages the two-class subsets: reflect's 3 failures are not in its n.
    assert (macro["n"], macro["fixes"], macro["breaks"]) == (52, n_succ, 0)
    # The Real / Sim rows count only their domain's scored samples (not all 55).
    for key, domain in (("macro_ba_real", "real"), ("macro_ba_sim", "sim")):
        ids = [
            s
            for s in ref.expected
            if SUBSETS[ref.subset_of[s]].domain == domain and ref.subset_of[s] != "reflect"
        ]
        succ = sum(1 for s in ids if ref.label_of[s] == 1)
        o = result["overall"][key]
        assert (o["n"], o["fixes"], o["breaks"]) == (len(ids), succ, 0), key
        assert o["p"] == pytest.approx(mcnemar_exact(succ, 0))
    assert main(["compare", str(runs["fail"]), str(runs["perfect"])]) == 0
    out = capsys.readouterr().out
    assert "paired: 55 samples both runs answered validly" in out
    sim_row = next(line for line in out.splitlines() if line.startswith("Macro Sim"))
    assert sim_row.split()[2:3] == ["8"], sim_row


def test_compare_pairs_only_valid_answers(runs, ref, capsys):
    invalid = set(ref.expected[:3])
    gappy = constructed_run(
        runs["root"] / "gappy",
        runs["fail"],
        lambda s, sub, lab: None if s == ref.expected[3] else (-1 if s in invalid else lab),
    )
    assert main(["compare", str(runs["fail"]), str(gappy), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_paired"] == 55 - 4 and out["n_unpaired"] == 4


def test_the_crop_set_and_the_macro_rows_counts_follow_the_paper(runs, ref, capsys):
    # B is right everywhere but on reflect, where it says success; A always says failure. So A
    # and B disagree on every success (fixes) and on reflect's failures (breaks, one-class).
    b = constructed_run(
        runs["root"] / "crop_b", runs["fail"], lambda s, sub, lab: 1 if sub == "reflect" else lab
    )
    wrist_only = {s for s in ref.expected if ref.roles_of[s] == ("wrist",)}
    assert {ref.subset_of[s] for s in wrist_only} == {"roboreward"} and len(wrist_only) == 2
    kept = [s for s in ref.expected if s not in wrist_only]
    scored = [s for s in kept if ref.subset_of[s] != "reflect"]
    succ = sum(ref.label_of[s] for s in scored)
    n_reflect = sum(ref.subset_of[s] == "reflect" for s in kept)

    result = compare(join_path(runs["fail"]), join_path(b), crop=True)
    assert (result["n_paired"], result["n_left_out"]) == (len(kept), 2) == (53, 2)
    rr = next(r for r in result["subsets"] if r["subset"] == "roboreward")
    assert rr["n"] == 2  # the paper's 69 of 100: wrist-only samples are not in the crop table
    macro, micro = result["overall"]["macro_ba"], result["overall"]["micro_ba"]
    assert (macro["n"], macro["fixes"], macro["breaks"]) == (len(scored), succ, 0)
    assert (micro["n"], micro["fixes"], micro["breaks"]) == (len(kept), succ, n_reflect)
    assert result["unscored"] == [{"subset": "reflect", "fixes": 0, "breaks": n_reflect}]
    # Without the crop set every answered sample pairs, the two wrist-only ones included.
    assert compare(join_path(runs["fail"]), join_path(b))["n_paired"] == 55

    assert main(["compare", str(runs["fail"]), str(b), "--crop-set"]) == 0
    out = capsys.readouterr().out
    assert "reflect 0 fixes / 3 breaks" in out
    assert "crop set: 2 samples whose only view is a wrist camera left out" in out


# --- agreement ---------------------------------------------------------------------------------


def test_agreement_of_runs_with_known_error_sets(runs, ref, capsys):
    # fail errs on every success, succ on every failure: disjoint; fail vs itself: identical.
    result = agreement(
        {
            "fail": join_path(runs["fail"]),
            "succ": join_path(runs["succ"]),
            "fail2": join_path(runs["fail"]),
        }  # fmt: skip
    )
    ious = {(p["a"], p["b"]): p["iou"] for p in result["pairs"]}
    assert ious == {("fail", "succ"): 0.0, ("fail", "fail2"): 1.0, ("succ", "fail2"): 0.0}
    assert result["mean_iou"] == pytest.approx(1 / 3) and result["all_wrong"] == []
    # Chosen error sets: x wrong on ids 0-3, y on ids 2-5: IoU 2/6, both wrong on ids 2 and 3.
    ids = ref.expected
    x = constructed_run(
        runs["root"] / "x", runs["fail"], lambda s, sub, lab: 1 - lab if s in ids[0:4] else lab
    )
    y = constructed_run(
        runs["root"] / "y", runs["fail"], lambda s, sub, lab: 1 - lab if s in ids[2:6] else lab
    )
    assert main(["agreement", str(x), str(y), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pairs"][0]["iou"] == pytest.approx(2 / 6) and out["all_wrong"] == ids[2:4]
    assert out["n_common"] == 55


# --- ensemble ----------------------------------------------------------------------------------


def test_majority_vote_rule():
    assert majority_vote([1, 1, 0]) == 1 and majority_vote([0, 0, 1]) == 0
    assert majority_vote([1, -1, 0]) == -1  # invalid abstains, then a tie
    assert majority_vote([1, -1, 1]) == 1
    assert majority_vote([-1, -1, -1]) == -1


def test_ensemble_writes_a_run_scored_like_any(runs, tmp_path, capsys):
    out = tmp_path / "vote"
    args = ["ensemble", str(runs["fail"]), str(runs["succ"]), str(runs["perfect"]),
            "--vote", "majority", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    # fail + perfect agree on failures, succ + perfect on successes: the vote is perfect.
    results = json.loads((out / "results.json").read_text())
    assert results["macro_ba"] == 1.0 and results["micro_ba"] == 1.0
    capsys.readouterr()
    assert main(["score", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["coverage"]["complete"]
    # Two runs that always disagree tie everywhere: every answer invalid, scored as wrong.
    tie = tmp_path / "tie"
    assert main(["ensemble", str(runs["fail"]), str(runs["succ"]), "--out", str(tie)]) == 0
    assert json.loads((tie / "results.json").read_text())["n_invalid"] == 55
    assert main(["ensemble", str(runs["fail"]), str(runs["succ"]), "--out", str(tie)]) == 1


def test_an_ensemble_of_partial_runs_states_its_coverage_as_eval_does(tmp_path, capsys):
    # Issue 15: the ensemble wrote its own results.json, without the coverage and the
    # INCOMPLETE heading that eval and merge write for a run short of its task's selection.
    # Two copies of a --limit 10 run vote exactly that run's answers, so the ensemble must
    # state what the run itself states.
    partial = tmp_path / "limit10"
    assert main(["eval", "--task", "failbench_mini", "--detector", "always-failure",
                 "--dataset", "mini", "--limit", "10", "--no-progress", "--out", str(partial)]) == 0  # fmt: skip
    twin = tmp_path / "twin"
    twin.mkdir()
    for name in ("config.json", "predictions.jsonl"):
        (twin / name).write_bytes((partial / name).read_bytes())
    capsys.readouterr()
    out = tmp_path / "vote"
    assert main(["ensemble", str(partial), str(twin), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    run_results = json.loads((partial / "results.json").read_text())
    vote_results = json.loads((out / "results.json").read_text())
    assert vote_results["coverage"]["complete"] is False
    assert vote_results["coverage"]["n_scored"] == 10
    # The same coverage, bar how each names the dataset ("mini" or the folder it resolved to).
    for results in (run_results, vote_results):
        results["coverage"].pop("dataset")
    assert vote_results["coverage"] == run_results["coverage"]
    # The same macros withheld, the same scores kept.
    assert vote_results.keys() == run_results.keys()
    assert vote_results["micro_ba"] == run_results["micro_ba"]
    table = (out / "results.txt").read_text()
    assert table.startswith("INCOMPLETE: majority vote of")
    assert "coverage: 10 of 55 expected samples scored" in table
    assert (partial / "results.txt").read_text().startswith("INCOMPLETE: ")
    assert printed.count("coverage: 10 of 55") == 1  # the table's paragraph, not twice


# --- reweight, rank, reasoning -----------------------------------------------------------------


def test_reweight_command_on_robofac(runs, ref, capsys):
    robofac_succ = [s for s in ref.expected if ref.subset_of[s] == "robofac" and ref.label_of[s]]
    half = constructed_run(
        runs["root"] / "half",
        runs["fail"],
        lambda s, sub, lab: 1 if s == robofac_succ[0] else (lab if sub != "robofac" else 0),
    )
    assert main(["reweight", str(half), "--subset", "robofac", "--prior", "960:244", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["failure_recall"], out["success_recall"]) == (1.0, 0.5)
    assert out["accuracy_under_prior"] == pytest.approx((960 + 0.5 * 244) / 1204)
    assert out["all_failure_under_prior"] == pytest.approx(960 / 1204)
    assert main(["reweight", str(half), "--subset", "robofac", "--prior", "x"]) == 2


def test_rank_of_a_constructed_panel(runs, capsys):
    # real/sim macros: fail (0.5, 0.5), perfect (1, 1), sim-only perfect (0.5, 1): rho = 0.5.
    from failbench_hf.subsets import SUBSETS

    sim_only = constructed_run(
        runs["root"] / "simonly",
        runs["fail"],
        lambda s, sub, lab: lab if SUBSETS[sub].domain == "sim" else 0,
    )
    assert main(["rank", str(runs["fail"]), str(runs["perfect"]), str(sim_only), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rho"] == pytest.approx(0.5)
    assert main(["rank", "--reported"]) == 0
    assert "over 13 runs: 0.948" in capsys.readouterr().out


def test_reasoning_lengths_of_right_and_wrong(runs, ref, capsys):
    first = ref.expected[0]
    traced = constructed_run(
        runs["root"] / "traced",
        runs["fail"],
        lambda s, sub, lab: 1 - lab if s == first else lab,
        reasoning=lambda s, sub, lab: "w" * 100 if s == first else ("r" * 10 if lab else None),
    )
    assert main(["reasoning", str(traced), "--json"]) == 0
    (out,) = json.loads(capsys.readouterr().out).values()
    n_right_traced = sum(1 for s in ref.expected[1:] if ref.label_of[s] == 1)
    assert out["wrong"] == {"n": 1, "mean": 100.0, "median": 100.0}
    assert out["right"] == {"n": n_right_traced, "mean": 10.0, "median": 10.0}
    assert out["n_without_trace"] == 55 - 1 - n_right_traced


def test_an_analysis_refuses_a_run_with_tampered_labels(runs, capsys):
    bad = constructed_run(runs["root"] / "bad", runs["fail"], lambda s, sub, lab: lab)
    text = (bad / "predictions.jsonl").read_text().replace('"label": 0', '"label": 1', 1)
    (bad / "predictions.jsonl").write_text(text)
    assert main(["agreement", str(runs["fail"]), str(bad)]) == 1
    assert "disagree with the dataset" in capsys.readouterr().err
    assert score_joined(join_path(runs["perfect"]))["macro_ba"] == 1.0


def test_analysis_commands_name_runs_as_the_report_and_browser_do(runs, capsys):
    # One name per run across commands: compare / agreement print what report and browse show.
    from failbench_hf.results.report import load_run

    assert main(["compare", str(runs["fail"]), str(runs["perfect"]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["a"] == load_run(runs["fail"]).label == "fail: always-failure / failbench_mini"
    assert out["b"] == load_run(runs["perfect"]).label


def test_the_reports_paired_table_is_failbench_compare(runs, ref, tmp_path):
    # A run answering 10 samples paired with a full one: the report's macro A / B / delta are
    # those of the paired samples, as `failbench compare` gives them, not each run's own.
    first = set(ref.expected[:10])
    part = constructed_run(
        tmp_path / "part", runs["fail"], lambda s, sub, lab: lab if s in first else None
    )
    result = compare(join_path(runs["fail"]), join_path(part))
    macro = result["overall"]["macro_ba"]
    out = tmp_path / "r.html"
    assert (
        main(["report", str(runs["fail"]), str(part), "--out", str(out), "--bootstrap", "0"]) == 0
    )
    row = out.read_text().split('class="compare"')[1].split("</table>")[0].split("</tr>")[1]
    cells = [c.split("</td>")[0] for c in row.split("<td>")[1:]]
    assert cells == [
        "10", str(result["fixes"]), str(result["breaks"]), f"{result['p']:.4g}",
        f"{macro['a']:.3f}", f"{macro['b']:.3f}", f"{macro['delta']:+.3f}",
    ]  # fmt: skip

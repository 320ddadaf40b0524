"""A calibration belongs to the detector: another protocol's run is refused naming both, a
judged run's labelled episodes calibrate, and tiny or chance-level calibrations warn and rank
nothing (issue 24)."""

from __future__ import annotations

import json
import shutil

import pytest

from failbench_hf.cli import main
from failbench_hf.judge import CalibrationError, judge
from failbench_hf.judge.correction import (
    MIN_PER_CLASS,
    calibration_from_verdicts,
    check_same_protocol,
    detector_protocol,
)
from failbench_hf.judge.estimates import estimate

from .conftest import judge_opts, write_table


def test_a_run_of_another_detector_is_refused_naming_both(judge_env, capsys):
    cal = judge_env / "cal"
    assert main(["eval", "--task", "failbench", "--detector", "always-success", "--dataset",
                 "mini", "--out", str(cal), "--no-progress"]) == 0  # fmt: skip
    table = write_table(judge_env / "data", 4)
    with pytest.raises(CalibrationError) as err:
        judge(judge_opts(table, judge_env / "run", calibrate_on=str(cal)))
    said = str(err.value)
    assert "always-success" in said and "random" in said and str(cal) in said
    assert "detector.backend_options.mode" in said or "detector.detector" in said
    assert not (judge_env / "run" / "predictions.jsonl").exists()  # refused before a request
    capsys.readouterr()
    code = main(["judge", str(table), "--detector", "random", "--out", str(judge_env / "r2"),
                 "--calibrate-on", str(cal), "--no-progress"])  # fmt: skip
    assert code == 1 and "another protocol" in capsys.readouterr().err


def test_protocol_differences_that_count_and_those_that_do_not():
    base = {
        "detector": {"name": "d", "config": {"detector": "d", "backend": "openai", "model": "m",
                     "backend_options": {"base_url": "http://a", "dtype": "bf16"}}},
        "task": {"name": "failbench", "config": {"frames_per_view": 32, "subsets": "all",
                 "dataset": {"path": "x"}, "prompt": {"template": "t"}}},
    }  # fmt: skip
    moved = json.loads(json.dumps(base))
    moved["detector"]["config"]["backend_options"]["base_url"] = "http://b"  # transport only
    moved["task"]["config"]["subsets"] = ["phail"]  # what a calibration may differ in
    moved["detector"]["config"]["description"] = "another text"
    check_same_protocol(base, moved, "CAL")
    for path, value in (
        (("detector", "config", "model"), "m2"),
        (("task", "config", "frames_per_view"), 8),
        (("task", "config", "prompt"), {"template": "other"}),
        (("detector", "config", "parser"), "verdict_strict"),
    ):
        other = json.loads(json.dumps(base))
        where = other
        for key in path[:-1]:
            where = where[key]
        where[path[-1]] = value
        assert detector_protocol(other) != detector_protocol(base)
        with pytest.raises(CalibrationError, match=path[-1]):
            check_same_protocol(base, other, "CAL")


def test_a_judged_run_with_labels_calibrates_and_one_without_is_refused(judge_env):
    labelled = judge(judge_opts(write_table(judge_env / "sim", 8), judge_env / "sim-run"))
    assert labelled.run.exit_code == 0
    table = write_table(judge_env / "data", 6)
    got = judge(judge_opts(table, judge_env / "run", calibrate_on=[str(judge_env / "sim-run")]))
    cal = got.summary["calibration"]
    assert cal["subsets"] == ["user"] and cal["n_success"] + cal["n_failure"] == 8
    assert cal["warnings"] and got.summary["ranking"] is None
    # Pooled with another labelled run of the same detector: counts add up, both are named;
    # one run given twice is refused (its samples would count twice).
    judge(judge_opts(write_table(judge_env / "sim2", 4), judge_env / "sim2-run"))
    both = [str(judge_env / "sim-run"), str(judge_env / "sim2-run")]
    pooled = judge(judge_opts(table, judge_env / "run2", calibrate_on=both)).summary
    assert pooled["calibration"]["n_success"] + pooled["calibration"]["n_failure"] == 12
    assert pooled["calibration"]["run"] == ", ".join(both)
    with pytest.raises(CalibrationError, match="every --calibrate-on run is a judged run"):
        judge(judge_opts(table, judge_env / "run6", calibrate_on=both, subsets=["phail"]))
    with pytest.raises(CalibrationError, match="given twice"):
        judge(judge_opts(table, judge_env / "run5", calibrate_on=[both[0], both[0]]))
    # Another seed of the random baseline is another detector.
    with pytest.raises(CalibrationError, match="seed"):
        judge(judge_opts(table, judge_env / "run3", calibrate_on=str(judge_env / "sim-run"),
                    model_args={"seed": 9}))  # fmt: skip
    rows = [json.loads(line) for line in table.read_text().splitlines()]
    bare = judge_env / "bare" / "episodes.jsonl"
    bare.parent.mkdir()
    # A copy, not a link: a video reached through a link out of the table's folder is refused.
    shutil.copytree(judge_env / "data" / "videos", judge_env / "bare" / "videos")
    bare.write_text("".join(json.dumps({k: v for k, v in r.items() if k != "label"}) + "\n"
                            for r in rows))  # fmt: skip
    judge(judge_opts(bare, judge_env / "bare-run"))
    with pytest.raises(CalibrationError, match="no labelled episode"):
        judge(judge_opts(table, judge_env / "run4", calibrate_on=str(judge_env / "bare-run")))


def _rows(policy: str, n: int, success_verdicts: int) -> list[dict]:
    return [
        {"policy": policy, "task": "t", "prediction": int(i < success_verdicts), "label": None}
        for i in range(n)
    ]


def test_tiny_calibration_warns_and_ranks_nothing():
    """The issue's case: 8 samples a class, a detector measured at 5/8 and 6/8, a policy
    whose verdicts are mostly success although its true rate is 0: the corrected rate is
    clipped to 1 and said so for that policy, the calibration is warned of, nothing ranked."""
    cal = calibration_from_verdicts([1] * 8 + [0] * 8, [1] * 5 + [0] * 3 + [0] * 6 + [1] * 2)
    rows = _rows("P0", 20, 14) + _rows("P1", 20, 4)
    s = estimate(rows, cal, bootstrap=200)
    assert s["ranking"] is None and f"below {MIN_PER_CLASS} a class" in s["ranking_note"]
    assert f"below {MIN_PER_CLASS} a class" in s["calibration"]["warnings"][0]
    corrected = s["by_policy"]["P0"]["corrected"]
    assert corrected["estimate"] == 1.0 and "clipped to 1" in corrected["note"]
    assert {"group": "policy P0", "column": "corrected", "note": corrected["note"]} in s["notes"]


def test_chance_level_calibration_ranks_nothing_and_a_good_one_ranks():
    n = MIN_PER_CLASS * 2
    chance = calibration_from_verdicts([1] * n + [0] * n, [1, 0] * n)
    rows = _rows("A", 100, 70) + _rows("B", 100, 30)
    s = estimate(rows, chance, bootstrap=100)
    assert s["ranking"] is None and "better than chance" in s["ranking_note"]
    good = calibration_from_verdicts([1] * n + [0] * n, [1] * 40 + [0] * 10 + [0] * 38 + [1] * 12)
    s = estimate(rows, good, bootstrap=100)
    order = s["ranking"]["order"]
    assert [r["policy"] for r in order] == ["A", "B"] and order[0]["better_than"] == ["B"]
    assert order[0]["corrected"] == s["by_policy"]["A"]["corrected"]["estimate"]
    # Without a calibration: none, and said why.
    assert estimate(rows, None, bootstrap=100)["ranking"] is None

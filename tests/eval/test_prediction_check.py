"""One prediction check for every reader: a prediction that does not follow from its raw_output
(by the parser the run's task and detector name) is named with its line by resume, merge,
score, validate and the leaderboard (the judge's merge in tests/judge, the Space in
tests/test_publish.py); problem lists are bounded; JSON nesting is bounded."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
from minirun import make_run, read_lines, write_lines

from failbench_hf.cli import main
from failbench_hf.eval.merge import merge_runs
from failbench_hf.eval.prediction_lines import SHOWN, Problems
from failbench_hf.eval.runner import RunError, RunOptions, run_eval

FLIPPED = 4  # the line (1-based) whose prediction is flipped


def _flip(folder: Path, line: int = FLIPPED) -> str:
    """Flip one prediction of ``folder``'s predictions.jsonl, its raw_output left as it was;
    returns the sample id."""
    records = read_lines(folder)
    rec = records[line - 1]
    rec["prediction"] = 1 if rec["prediction"] != 1 else 0
    write_lines(folder, records)
    return rec["sample_id"]


def _said(err: str, folder: Path, sid: str, line: int = FLIPPED) -> bool:
    return (
        f"predictions.jsonl:{line}: sample {sid!r} has prediction" in err
        and "by the task's parser" in err
        and str(folder) in err
    )


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("predcheck")
    run = make_run(root / "run", "random")
    shards = []
    for i in range(2):
        out = root / f"shard{i}"
        summary = run_eval(
            RunOptions(task="failbench_mini", detector="random", out=out, dataset="mini",
                       shard=(i, 2), progress=False, print_table=False)
        )  # fmt: skip
        assert summary.exit_code == 0
        shards.append(out)
    sub = root / "sub"
    assert main(["submit", str(run), "--out", str(sub), "--model", "baselines/random"]) == 0
    return {"run": run, "shard0": shards[0], "shard1": shards[1], "sub": sub}


def _copy(base: dict[str, Path], name: str, tmp_path: Path) -> Path:
    return Path(shutil.copytree(base[name], tmp_path / name))


def test_resume_refuses_a_flipped_prediction_naming_its_line(base, tmp_path):
    run = _copy(base, "run", tmp_path)
    sid = _flip(run)
    with pytest.raises(RunError) as err:
        make_run(run, "random")
    assert _said(str(err.value), run, sid)


def test_merge_refuses_a_flipped_prediction_naming_its_line(base, tmp_path, capsys):
    shard0 = _copy(base, "shard0", tmp_path)
    shard1 = _copy(base, "shard1", tmp_path)
    sid = _flip(shard1, 2)
    with pytest.raises(Exception) as err:
        merge_runs([shard0, shard1], tmp_path / "m")
    assert _said(str(err.value), shard1, sid, 2)
    assert main(["merge", str(shard0), str(shard1), "--out", str(tmp_path / "m2")]) != 0
    assert _said(capsys.readouterr().err, shard1, sid, 2)
    assert not (tmp_path / "m" / "predictions.jsonl").exists()


def test_score_refuses_a_flipped_prediction_naming_its_line(base, tmp_path, capsys):
    run = _copy(base, "run", tmp_path)
    assert main(["score", str(run)]) == 0
    capsys.readouterr()
    sid = _flip(run)
    assert main(["score", str(run)]) == 1
    assert _said(capsys.readouterr().err, run, sid)
    # An ensemble's predictions are votes, not parsed answers: still scored.
    assert main(["ensemble", str(base["run"]), str(base["run"]), "--out", str(tmp_path / "e")]) == 0
    assert main(["score", str(tmp_path / "e")]) == 0


def test_validate_and_the_leaderboard_refuse_a_flipped_prediction(base, tmp_path, capsys):
    sub = _copy(base, "sub", tmp_path / "subs")
    sid = _flip(sub)
    assert main(["validate", str(sub)]) == 1
    assert _said(capsys.readouterr().err, sub, sid)
    out = tmp_path / "board"
    code = main(["leaderboard", str(tmp_path / "subs"), "--out", str(out), "--dataset", "mini",
                 "--bootstrap", "0", "--no-progress"])  # fmt: skip
    assert code == 1
    board = json.loads((out / "leaderboard.json").read_text())
    (rejected,) = board["rejected"]
    assert any(_said(p, sub, sid) for p in rejected["problems"])
    assert _said(capsys.readouterr().err, sub, sid)


def test_a_submission_keeps_the_trace_a_thinking_parser_reads(base, tmp_path, capsys):
    """A parser that needs the reasoning trace (``require_reasoning``, the thinking detectors')
    can check a submission only if the trace is in it: submit keeps it, validate checks it."""
    run = _copy(base, "run", tmp_path)
    config = json.loads((run / "config.json").read_text())
    config["detector"]["config"]["parser"] = {"name": "verdict", "require_reasoning": True}
    (run / "config.json").write_text(json.dumps(config))
    records = read_lines(run)
    for r in records:
        r["reasoning"] = "the gripper holds the cup"
    write_lines(run, records)
    assert main(["score", str(run)]) == 0
    sub = tmp_path / "sub"
    assert main(["submit", str(run), "--out", str(sub), "--model", "baselines/random"]) == 0
    lines = read_lines(sub)
    assert all(x["reasoning"] == "the gripper holds the cup" for x in lines)
    assert main(["validate", str(sub)]) == 0
    del lines[FLIPPED - 1]["reasoning"]
    write_lines(sub, lines)
    capsys.readouterr()
    assert main(["validate", str(sub)]) == 1
    assert f"predictions.jsonl:{FLIPPED}: sample" in capsys.readouterr().err


def test_the_space_and_the_cli_refuse_the_same_prediction_values(tmp_path):
    from failbench_hf.eval.prediction_lines import line_problems

    for value in (1.0, 0.0, True, "1", None, 2):
        problems = line_problems({"sample_id": "s", "prediction": value}, "f:1")
        assert problems and "prediction must be 0 (failure), 1 (success) or -1" in problems[0]


# --- bounded problem lists ----------------------------------------------------------------------


JUNK_LINES = 300_000


def test_validate_on_a_junk_submission_prints_a_bounded_list(base, tmp_path):
    """Three hundred thousand junk lines: validate names the first problems and counts the rest;
    the leaderboard's rejected entry is as short. The output's size is checked, not its time."""
    import subprocess

    subs = tmp_path / "subs"
    sub = _copy(base, "sub", subs)
    with (sub / "predictions.jsonl").open("a") as fh:
        fh.write("junk\n" * JUNK_LINES)
    proc = subprocess.run(
        [sys.executable, "-m", "failbench_hf.cli", "validate", str(sub)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 1
    err = proc.stderr.splitlines()
    shown = [ln for ln in err if "not valid JSON" in ln]
    assert len(shown) <= SHOWN and f"{JUNK_LINES} problem(s)" in proc.stderr
    assert any("more problem(s)" in ln for ln in err)
    assert len(proc.stderr) < 10_000
    out = tmp_path / "board"
    code = main(["leaderboard", str(subs), "--out", str(out), "--dataset", "mini",
                 "--bootstrap", "0", "--no-progress"])  # fmt: skip
    assert code == 1
    assert (out / "leaderboard.json").stat().st_size < 50_000
    (rejected,) = json.loads((out / "leaderboard.json").read_text())["rejected"]
    assert len(rejected["problems"]) == SHOWN + 1
    assert rejected["problems"][-1] == f"... and {JUNK_LINES - SHOWN} more problem(s)"


def test_problems_keep_the_first_and_count_the_rest():
    problems = Problems(f"p{i}" for i in range(25))
    assert len(problems) == 25 and list(problems) == [f"p{i}" for i in range(SHOWN)]
    assert problems.lines()[-1] == f"... and {25 - SHOWN} more problem(s)"
    merged = Problems(["a"])
    merged.extend(problems)
    assert len(merged) == 26 and merged.lines()[-1] == f"... and {26 - SHOWN} more problem(s)"


# --- bounded nesting ----------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["score", "validate"])
def test_a_deeply_nested_line_is_a_one_line_error(base, tmp_path, command):
    import subprocess

    sub = _copy(base, "sub", tmp_path)
    deep = '{"sample_id": "x", "prediction": 1, "extra": ' + "[" * 100_000 + "]" * 100_000 + "}"
    with (sub / "predictions.jsonl").open("a") as fh:
        fh.write(deep + "\n")
    n = len(read_lines(base["sub"])) + 1
    args = [str(sub), "--dataset", "mini"]
    proc = subprocess.run(
        [sys.executable, "-m", "failbench_hf.cli", command, *args],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    said = [ln for ln in proc.stderr.splitlines() if "nested more than" in ln]
    assert len(said) == 1 and f"predictions.jsonl:{n}: nested more than 64 levels" in said[0]


def test_a_deeply_nested_run_config_is_a_one_line_error(base, tmp_path, capsys):
    run = _copy(base, "run", tmp_path)
    (run / "config.json").write_text("[" * 100_000 + "]" * 100_000)
    assert main(["score", str(run)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "config.json: not a run config (nested too deeply)" in err

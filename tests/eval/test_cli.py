"""The commands end to end: ``failbench demo`` on the embedded default, and ``eval``'s errors."""

from __future__ import annotations

import json

from failbench_hf.cli import main
from failbench_hf.subsets import SUBSETS


def test_demo_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    for name in ("always-failure", "always-success", "random"):
        assert f"{name} on failbench_mini" in printed
        results = json.loads((out / name / "results.json").read_text())
        scored = [s for s in SUBSETS if f"ba_{s}" in results or f"failure_recall_{s}" in results]
        assert scored == list(SUBSETS)  # all 14 subsets of the embedded default
    fail = json.loads((out / "always-failure" / "results.json").read_text())
    succ = json.loads((out / "always-success" / "results.json").read_text())
    assert fail["macro_ba"] == succ["macro_ba"] == 0.5
    assert (fail["failure_recall_reflect"], succ["failure_recall_reflect"]) == (1.0, 0.0)
    assert printed.count("Macro overall") == 3 and "reflect†" in printed
    # A second demo into the same folder resumes: nothing is requested again, so every
    # predictions file is byte for byte what the first demo wrote.
    before = {n: (out / n / "predictions.jsonl").read_bytes() for n in ("random", "always-failure")}
    assert main(["demo", "--out", str(out), "--no-progress"]) == 0
    assert before == {n: (out / n / "predictions.jsonl").read_bytes() for n in before}


def test_eval_reports_a_malformed_yaml_by_file_and_key(tiny_dataset, tmp_path, capsys):
    det = tmp_path / "det.yaml"
    det.write_text("detector: d\nbackend: baseline\nbackend_option: {mode: random}\n")
    code = main(
        ["eval", "--task", "failbench", "--detector", str(det), "--dataset", str(tiny_dataset),
         "--out", str(tmp_path / "run"), "--no-progress"]
    )  # fmt: skip
    assert code == 1
    err = capsys.readouterr().err
    assert f"{det}: key 'backend_option': unknown key" in err


def test_eval_exit_status_says_what_is_pending(tmp_path, capsys):
    from rowfactory import make_row, standard_rows, write_rows

    bad = make_row("simplerenv", "corrupt", 1)
    bad["videos"][0] = {"bytes": b"\x00" * 64, "path": "corrupt.mp4"}
    ds = write_rows(tmp_path / "ds", [*standard_rows(), bad])
    args = ["eval", "--task", "failbench", "--detector", "always-success", "--dataset", str(ds),
            "--out", str(tmp_path / "run"), "--no-progress"]  # fmt: skip
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "1 sample(s) pending" in err and "simplerenv/corrupt" in err


def test_a_one_subset_task_loads_only_its_config(tmp_path, capsys):
    from failbench_hf.builder.mini import ensure_mini_dataset

    mini = ensure_mini_dataset()
    out = tmp_path / "run"
    args = ["eval", "--task", "failbench_phail", "--detector", "always-failure",
            "--dataset", str(mini), "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(args) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["dataset"]["fingerprint"].endswith(":4")  # the phail config's rows only
    results = json.loads((out / "results.json").read_text())
    assert set(results) >= {"ba_phail", "micro_ba"} and "ba_rh20t" not in results


def test_eval_names_the_line_of_a_damaged_predictions_file(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["eval", "--task", "failbench", "--detector", "always-failure", "--dataset",
            str(tiny_dataset), "--out", str(out), "--no-progress", "--limit", "3"]  # fmt: skip
    assert main(args) == 0
    preds = out / "predictions.jsonl"
    lines = preds.read_text().splitlines(keepends=True)
    preds.write_text(lines[0] + "{not json\n" + "".join(lines[2:]))
    capsys.readouterr()
    assert main(args) == 1
    assert f"{preds}:2: not valid JSON" in capsys.readouterr().err

"""lmms-eval 0.7.3 runs tasks/lmms_eval/ itself and gives the numbers `failbench score` gives.

Two models registered by name (tests/harness/lmms_models.py) answer by one rule from what they
are given (tests/harness/common.py):
a chat model that gets video file paths through doc_to_messages (the `failbench` group), and a
simple image-only model that gets the 32 sampled frames through doc_to_visual (the
`failbench_frames` group). `failbench eval` runs the same rule as a backend; both harness runs
must equal `failbench score` on its predictions, per subset and for every macro.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from failbench_hf.subsets import PAPER_ORDER, SUBSETS

from .common import REPO, failbench_eval_and_score, include_dir, require_harness, score_json

require_harness("lmms_eval")


def _run(tasks_dir, task: str, *, force_simple: bool = False, tracker=None):
    """lmms-eval's own entry point, the model given by its registered name."""
    from lmms_eval.evaluator import simple_evaluate
    from lmms_eval.tasks import TaskManager

    from . import lmms_models

    lmms_models.register()
    tm = TaskManager(
        include_path=str(tasks_dir), include_defaults=False, model_name=lmms_models.MODEL_ID
    )
    return simple_evaluate(
        model=lmms_models.MODEL_ID,
        tasks=[task],
        task_manager=tm,
        log_samples=True,
        bootstrap_iters=0,
        force_simple=force_simple,
        evaluation_tracker=tracker,
    )


@pytest.fixture(scope="module")
def include_path(tmp_path_factory, mini_dataset, harness_cache):
    return include_dir("lmms-eval", tmp_path_factory.mktemp("t") / "lmms", mini_dataset)


def _check(results: dict, expected: dict, prefix: str) -> None:
    res = results["results"]
    for name in PAPER_ORDER:
        task = res[f"{prefix}_{name}"]
        if SUBSETS[name].n_success == 0:
            assert task["failure_recall,none"] == expected[f"failure_recall_{name}"]
        else:
            assert task["ba,none"] == expected[f"ba_{name}"], name
    assert res[prefix]["ba,none"] == expected["macro_ba"]
    assert res[f"{prefix}_real"]["ba,none"] == expected["macro_ba_real"]
    assert res[f"{prefix}_sim"]["ba,none"] == expected["macro_ba_sim"]
    assert res[prefix]["n_invalid,none"] == expected["n_invalid"] > 0


def test_lmms_eval_video_paths_match_failbench_score(include_path, mini_dataset, tmp_path, capsys):
    from lmms_eval.loggers import EvaluationTracker

    tracker = EvaluationTracker(output_path=str(tmp_path / "out"))
    got = _run(include_path, "failbench", tracker=tracker)
    assert got["config"]["model_backend"].endswith("(chat)")
    expected = score_json(failbench_eval_and_score(mini_dataset, tmp_path / "run", "clip"), capsys)
    _check(got, expected, "failbench")
    # --log_samples, as lmms-eval's CLI does it: the tracker writes the results and one samples
    # file per task. They carry the record (sample id, subset, label, parsed prediction), never
    # media bytes.
    samples = got.pop("samples")
    tracker.save_results_aggregated(results=got, samples=samples, datetime_str="t")
    for task_name in got["configs"]:
        tracker.save_results_samples(task_name=task_name, samples=samples[task_name])
    (written,) = (tmp_path / "out").rglob("*_samples_failbench_phail.jsonl")
    lines = [json.loads(line) for line in written.read_text().splitlines()]
    assert {line["ba"]["sample_id"].split("/")[0] for line in lines} == {"phail"}
    assert all(set(line["ba"]) >= {"label", "prediction", "subset"} for line in lines)
    keys = {"doc_id", "target", "input", "resps", "filtered_resps", "token_counts", "doc_hash"}
    assert all(set(line) <= keys | {"ba", "n_invalid"} for line in lines)
    text = written.read_text()
    assert "bytes" not in text and "video_files" not in text
    # Each line is the prompt plus the record (~1 kB); a mini video alone is ~4 kB.
    assert max(len(line) for line in text.splitlines()) < 3_000


def test_lmms_eval_frames_for_image_only_models(include_path, mini_dataset, tmp_path, capsys):
    got = _run(include_path, "failbench_frames", force_simple=True)
    assert got["config"]["model_backend"].endswith("(simple)")
    expected = score_json(
        failbench_eval_and_score(mini_dataset, tmp_path / "run", "frames"), capsys
    )
    _check(got, expected, "failbench_frames")


def test_lmms_eval_pooled_task_gives_micro_ba(include_path, mini_dataset, tmp_path, capsys):
    got = _run(include_path, "failbench_pooled")["results"]["failbench_pooled"]
    expected = score_json(failbench_eval_and_score(mini_dataset, tmp_path / "run", "clip"), capsys)
    for key in ("micro_ba", "macro_ba", "macro_ba_real", "macro_ba_sim", "n_invalid"):
        assert got[f"{key},none"] == expected[key], key
    assert not math.isnan(got["micro_ba,none"])


def _verdict_qwen(out: Path) -> Path:
    """The tiny random-weight Qwen2.5-VL checkpoint (tests/models/families.py) with an output
    layer that can only say " success" or " failure" (the sign of one random direction of the
    last hidden state picks which), so every answer is one the task's parser reads and the
    scores are real balanced accuracies, not the 0 of all-invalid answers."""
    from safetensors.torch import load_file, save_file
    from transformers import AutoTokenizer

    from tests.models.families import build_qwen2_5_vl

    model_dir = build_qwen2_5_vl(out).path
    tokenizer = AutoTokenizer.from_pretrained(model_dir)
    (yes,) = tokenizer.encode(" success", add_special_tokens=False)
    (no,) = tokenizer.encode(" failure", add_special_tokens=False)
    weights = load_file(model_dir / "model.safetensors")
    head = weights["lm_head.weight"]
    direction = head[yes].clone()
    head.zero_()
    head[yes], head[no] = direction, -direction  # one of the two logits is always > 0
    save_file(weights, model_dir / "model.safetensors", metadata={"format": "pt"})
    return model_dir


def test_lmms_eval_qwen2_5_vl_answers_every_subset_as_failbench_score_scores_it(
    include_path, mini_dataset, tmp_path, capsys
):
    """The README's lmms-eval command, run as a user runs it (the `lmms-eval` CLI), with
    lmms-eval's own qwen2_5_vl model on a tiny checkpoint in place of the 7B, over all 14
    subsets of mini. It reads clip paths with decord, which has no AV1 decoder (RoboFAC) and
    cannot return frames of some widths (48 px, the mini RoboReward clips'): both reach it as the
    harness's lossless copies. lmms-eval exits 0 even when a task fails ("Error during
    evaluation", no results file), so the results file and every subset's samples are checked;
    each score equals `failbench score` on the answers it logged."""
    import os
    import shutil
    import subprocess
    import sys

    from failbench_hf.cli import main
    from failbench_hf.eval.parsing import make_parser
    from failbench_hf.eval.tasks import load_task

    require_harness("decord")
    model_dir = _verdict_qwen(tmp_path / "qwen2_5_vl")
    out = tmp_path / "out"
    exe = shutil.which("lmms-eval") or str(Path(sys.executable).with_name("lmms-eval"))
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    proc = subprocess.run(
        [
            exe,
            "--model",
            "qwen2_5_vl",
            "--model_args",
            f"pretrained={model_dir},max_num_frames=4,device_map=cpu,max_pixels=3136,min_pixels=784",
            "--tasks",
            "failbench",
            "--include_path",
            str(include_path),
            "--batch_size",
            "1",
            "--gen_kwargs",
            "max_new_tokens=1",
            "--device",
            "cpu",
            "--log_samples",
            "--output_path",
            str(out),
        ],  # fmt: skip
        capture_output=True,
        text=True,
        env={**env, "OMP_NUM_THREADS": "1"},
        timeout=1200,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-3000:]
    assert "Error during evaluation" not in log, log[-3000:]
    (results_file,) = out.rglob("*_results.json")
    results = json.loads(results_file.read_text())
    parser = make_parser(load_task("failbench").parser)
    lines = []
    for name in PAPER_ORDER:
        (samples,) = out.rglob(f"*_samples_failbench_{name}.jsonl")
        for line in samples.read_text().splitlines():
            logged = json.loads(line)
            record, text = logged["n_invalid"], logged["filtered_resps"]
            assert record["prediction"] == parser(text).prediction
            lines.append({**{k: record[k] for k in ("sample_id", "subset", "label")},
                          "prediction": parser(text).prediction, "raw_output": text})  # fmt: skip
    assert len(lines) == 55 == len({r["sample_id"] for r in lines})
    assert {r["prediction"] for r in lines} <= {0, 1}  # every answer parsed
    predictions = tmp_path / "predictions.jsonl"
    predictions.write_text("".join(json.dumps(r) + "\n" for r in lines))
    capsys.readouterr()
    assert main(["score", str(predictions), "--dataset", str(mini_dataset), "--json"]) == 0
    expected = json.loads(capsys.readouterr().out)
    res = results["results"]
    for name in PAPER_ORDER:
        key = "failure_recall" if SUBSETS[name].n_success == 0 else "ba"
        assert res[f"failbench_{name}"][f"{key},none"] == expected[f"{key}_{name}"], name
    assert res["failbench"]["ba,none"] == expected["macro_ba"]
    assert res["failbench_real"]["ba,none"] == expected["macro_ba_real"]
    assert res["failbench_sim"]["ba,none"] == expected["macro_ba_sim"]
    assert res["failbench"]["n_invalid,none"] == expected["n_invalid"] == 0

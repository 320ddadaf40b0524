"""The evaluate module loads offline and gives exactly the package's numbers."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import evaluate
import pytest
from test_scoring import random_benchmark

from failbench_hf.resources import metric_path
from failbench_hf.scoring import score

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def metric(tmp_path_factory):
    cache = tmp_path_factory.mktemp("evaluate-cache")
    return evaluate.load(
        str(REPO / "metrics" / "failbench_ba"), keep_in_memory=True, cache_dir=str(cache)
    )


def test_loads_by_relative_path_from_the_repo_root(monkeypatch, tmp_path):
    monkeypatch.chdir(REPO)
    ba = evaluate.load("metrics/failbench_ba", keep_in_memory=True, cache_dir=str(tmp_path))
    assert ba.name == "failbench_ba"
    assert "balanced accuracy" in ba.description.lower()


def test_metric_path_points_at_the_module():
    assert (metric_path() / "failbench_ba.py").is_file()
    assert (metric_path() / "README.md").is_file()


@pytest.mark.parametrize("seed", [0, 1])
def test_identical_numbers_both_ways(metric, seed):
    preds, refs, subs = random_benchmark(seed)
    assert metric.compute(predictions=preds, references=refs, subsets=subs) == score(
        preds, refs, subs
    )
    kw = {"invalid": "exclude", "bootstrap": 50, "seed": 3}
    assert metric.compute(predictions=preds, references=refs, subsets=subs, **kw) == score(
        preds, refs, subs, **kw
    )


def test_add_batch_then_compute(metric):
    preds, refs, subs = random_benchmark(4)
    metric.add_batch(predictions=preds[:1000], references=refs[:1000], subsets=subs[:1000])
    metric.add_batch(predictions=preds[1000:], references=refs[1000:], subsets=subs[1000:])
    assert metric.compute() == score(preds, refs, subs)


def test_errors_reach_the_user(metric):
    with pytest.raises(ValueError, match="labels must be 0"):
        metric.compute(predictions=[0, 1], references=[0, 3], subsets=["phail", "phail"])


def test_module_runs_without_the_package(tmp_path):
    """A copy of the metric folder (links resolved, as on the Hub) needs only evaluate + numpy."""
    copy = tmp_path / "failbench_ba"
    shutil.copytree(REPO / "metrics" / "failbench_ba", copy, symlinks=False)
    assert not any(p.is_symlink() for p in copy.iterdir())
    code = (
        "import sys, evaluate\n"
        "sys.modules['failbench_hf'] = None  # importing the package would fail\n"
        f"m = evaluate.load({str(copy)!r}, keep_in_memory=True, cache_dir={str(tmp_path / 'c')!r})\n"
        "r = m.compute(predictions=[0, 0, 1, 1], references=[0, 1, 1, 1], subsets=['phail'] * 4)\n"
        "assert abs(r['ba_phail'] - (1 + 2 / 3) / 2) < 1e-12, r\n"
    )
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": ""}
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_words_are_accepted_and_anything_else_says_what_is_expected(metric):
    """compute(predictions=["success"], references=["failure"]) died with int()'s ValueError."""
    words = metric.compute(
        predictions=["success", "failure", "invalid", "Success"],
        references=["failure", "success", "success", "success"],
        subsets=["phail"] * 4,
    )
    assert words == score([1, 0, -1, 1], [0, 1, 1, 1], ["phail"] * 4)
    assert metric.compute(predictions=["success"], references=["failure"], subsets=["phail"]) == (
        score([1], [0], ["phail"])
    )
    with pytest.raises(ValueError, match=r"predictions\[1\] = 'maybe': expected 0 / 'failure'"):
        metric.compute(
            predictions=["failure", "maybe"], references=["0", "1"], subsets=["phail"] * 2
        )
    with pytest.raises(ValueError, match=r"references\[0\] = 'invalid': expected 0 / 'failure'"):
        metric.compute(predictions=["failure"], references=["invalid"], subsets=["phail"])
    # Words for one column and numbers for the other: evaluate names the two formats it takes.
    with pytest.raises(ValueError, match="Feature option 1: .*Value\\('string'\\)"):
        metric.compute(predictions=["failure"], references=[0], subsets=["phail"])

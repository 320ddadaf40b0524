"""The evaluate module loads offline and gives exactly the package's numbers."""

from __future__ import annotations

import importlib.util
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


@pytest.mark.parametrize("call", ["compute", "add_batch"])
def test_empty_lists_are_a_clear_error(metric, call):
    """evaluate's own IndexError (guessing the features from the first item) is not what the
    card promises: an empty input is the scorer's ValueError saying so."""
    with pytest.raises(ValueError, match="empty input: there is nothing to score"):
        getattr(metric, call)(predictions=[], references=[], subsets=[])
    with pytest.raises(ValueError, match="1 predictions, 0 references, 1 subsets"):
        getattr(metric, call)(predictions=[1], references=[], subsets=["phail"])


def test_the_card_has_evaluates_sections_and_the_papers_values():
    """Laid out as evaluate's own metric cards (metrics/accuracy/README.md in
    huggingface/evaluate): "Values from Popular Papers" under "Output Values", with the
    paper's summary scores exactly as the package's panel holds them."""
    import csv

    card = (REPO / "metrics" / "failbench_ba" / "README.md").read_text()
    headings = [ln for ln in card.splitlines() if ln.startswith("#")]
    order = ["## Metric Description", "## How to Use", "### Inputs", "### Output Values",
             "#### Values from Popular Papers", "### Examples", "## Limitations and Bias",
             "## Citation", "## Further References"]  # fmt: skip
    assert [h for h in headings if h in order] == order
    section = card.split("#### Values from Popular Papers", 1)[1].split("\n### ", 1)[0]
    rows = list(csv.DictReader((REPO / "failbench_hf" / "data" / "paper_panel.csv").open()))
    for r in rows:
        cells = (r["model"], r["type"], r["macro_ba"], r["micro_ba"], r["macro_ba_real"],
                 r["macro_ba_sim"])  # fmt: skip
        assert f"| {' | '.join(cells)} |" in section, r["model"]
    assert section.count("\n| ") == len(rows) + 1  # the header row, then one per detector


def test_the_space_says_what_it_needs():
    """Without gradio, app.py is one line naming what to install; the card says that
    ``--reference mini`` needs the package itself."""
    import subprocess
    import sys

    if importlib.util.find_spec("gradio") is not None:
        pytest.skip("gradio is installed here; the Space's own venv runs the app")
    proc = subprocess.run(
        [sys.executable, str(REPO / "metrics" / "failbench_ba" / "app.py")],
        capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ""},
    )  # fmt: skip
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr.count("\n") <= 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("app.py: gradio is not installed")
    assert "pip install gradio==6.33.1 -r" in proc.stderr
    card = (REPO / "metrics" / "failbench_ba" / "README.md").read_text()
    assert "`--reference mini`" in card and "needs the\nfailbench-hf package" in card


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

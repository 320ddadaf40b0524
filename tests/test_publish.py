"""The upload scripts check before they touch anything: repo ids, staging folders, dataset files.

Also the metric Space itself: its widget is built from the staged folder by the Space's own
gradio (the card's sdk_version) in the second venv `.ci/run` makes, and computes through it.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from rowfactory import small_benchmark

from failbench_hf.builder.emit import write_dataset
from failbench_hf.hub import STAGED_MARKER, PublishError, check_dataset_folder, stage_metric

REPO = Path(__file__).resolve().parents[1]


def _script(name: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / "upload_scripts" / name), *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("built") / "ds"
    write_dataset(small_benchmark(1), out)
    return out


def _copy(built: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(built, tmp_path / "ds", symlinks=True))


# --- push_metric ---------------------------------------------------------------------------------


def test_stage_only_replaces_only_a_folder_it_staged(tmp_path):
    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    proc = _script("push_metric.py", "--stage-only", str(mine))
    assert proc.returncode == 2 and "not staged by push_metric" in proc.stderr
    assert (mine / "thesis.tex").read_text() == "years of work"
    # A staged folder is recognised by its marker and replaced whole.
    staged = tmp_path / "space"
    assert _script("push_metric.py", "--stage-only", str(staged)).returncode == 0
    (staged / "leftover.txt").write_text("x")
    assert _script("push_metric.py", "--stage-only", str(staged), "--repo", "a/b").returncode == 0
    assert not (staged / "leftover.txt").exists() and (staged / STAGED_MARKER).is_file()
    assert 'evaluate.load("a/b")' in (staged / "app.py").read_text()
    # A plain file in the way is refused too.
    (tmp_path / "f").write_text("")
    with pytest.raises(PublishError, match="not a folder"):
        stage_metric(tmp_path / "f")


@pytest.mark.parametrize(
    "bad", ['x/y"); import os; os.system("id")  #', "no-slash", "a/b/c", "a/b\nc", "a/ b"]
)
def test_repo_is_validated_before_it_reaches_app_py(tmp_path, bad):
    proc = _script("push_metric.py", "--stage-only", str(tmp_path / "s"), "--repo", bad)
    assert proc.returncode == 2 and "--repo" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "s").exists()


def test_push_metric_dry_run_lists_the_space_without_network(tmp_path):
    proc = _script("push_metric.py", "--dry-run", "--repo", "someone/failbench_ba")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[-1] == "6 files would go to spaces/someone/failbench_ba"
    assert sorted(lines[:-1]) == sorted(
        ["README.md", "app.py", "failbench_ba.py", "requirements.txt", "scoring.py", "subsets.py"]
    )


# --- push_dataset --------------------------------------------------------------------------------


def test_help_names_the_current_login_command():
    for name in ("push_dataset.py", "push_metric.py"):
        out = _script(name, "--help").stdout
        assert "hf auth login" in out and "huggingface-cli" not in out


def test_card_without_front_matter_is_a_clear_error(built, tmp_path):
    ds = _copy(built, tmp_path)
    card = ds / "README.md"
    card.write_text("# FailBench\n\nno header here\n")
    proc = _script("push_dataset.py", str(ds), "--dry-run")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"{card}: no YAML front matter" in proc.stderr
    card.write_text("---\nconfigs: [\n---\nbody\n")
    with pytest.raises(PublishError, match="not valid YAML"):
        check_dataset_folder(ds)


def test_only_card_shards_and_manifest_are_uploaded(built, tmp_path):
    ds = _copy(built, tmp_path)
    (ds / "manifest.jsonl").write_text("{}\n")  # what `failbench build` writes beside the data
    (ds / "predictions.jsonl").write_text('{"secret": "answers"}\n')
    (ds / "data" / "notes.jsonl").write_text("{}\n")
    files = [f.relative_to(ds).as_posix() for f in check_dataset_folder(ds)]
    # The card, the benchmark registration the build writes beside it, the shards, the manifest.
    assert files[:2] == ["README.md", "eval.yaml"] and files[-1] == "manifest.jsonl"
    assert all(f.startswith("data/") and f.endswith(".parquet") for f in files[2:-1])
    assert "predictions.jsonl" not in files and len(files) == 17


def test_symlinked_or_fake_shards_are_refused(built, tmp_path):
    ds = _copy(built, tmp_path)
    shard = sorted((ds / "data" / "phail").glob("test-*.parquet"))[0]
    secret = tmp_path / "id_rsa"
    secret.write_text("PRIVATE KEY")
    shard.unlink()
    shard.symlink_to(secret)
    proc = _script("push_dataset.py", str(ds), "--dry-run")
    assert proc.returncode == 2 and "is a symlink" in proc.stderr
    shard.unlink()
    shard.write_text("not parquet at all")
    with pytest.raises(PublishError, match="is not a parquet file"):
        check_dataset_folder(ds)


# --- the Space's widget, in the Space's own environment -----------------------------------------


def _space_python() -> str | None:
    python = os.environ.get("FAILBENCH_SPACE_PYTHON")
    if not python:
        if os.environ.get("FAILBENCH_REQUIRE_HARNESSES") == "1":
            pytest.fail("FAILBENCH_SPACE_PYTHON is not set: .ci/run makes the Space venv")
        pytest.skip("FAILBENCH_SPACE_PYTHON (the Space's venv, made by .ci/run) is not set")
    return python


def test_space_widget_builds_and_computes_with_the_cards_gradio(tmp_path):
    python = _space_python()
    card = (REPO / "metrics" / "failbench_ba" / "README.md").read_text()
    sdk_version = re.search(r"^sdk_version: (\S+)$", card, re.M).group(1)
    staged = stage_metric(tmp_path / "failbench_ba", "someone/failbench_ba")
    proc = subprocess.run(
        [
            python,
            str(REPO / "tests" / "space" / "widget_check.py"),
            str(staged),
            str(tmp_path / "c"),
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": "", "GRADIO_ANALYTICS_ENABLED": "False"},
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["gradio"] == sdk_version
    assert got["title"] == "Metric: failbench_ba"
    # 3 robofac rows (one wrong) and a reflect row, typed into the widget's table.
    assert got["result"]["ba_robofac"] == 0.75
    assert got["result"]["failure_recall_reflect"] == 1.0
    assert got["result"]["n_samples"] == 4


@pytest.mark.parametrize(
    "script, args",
    [
        ("push_dataset.py", ["a" * 300, "--dry-run"]),
        ("push_metric.py", ["--stage-only", "a" * 300]),
        ("push_metric.py", ["--stage-only", "/proc/no-such-folder-here"]),
    ],
    ids=["dataset name too long", "stage name too long", "stage under /proc"],
)
def test_an_os_error_is_a_message_not_a_traceback(tmp_path, script, args):
    proc = subprocess.run(
        [sys.executable, str(REPO / "upload_scripts" / script), *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(script.removesuffix(".py") + ": ")
    assert "Traceback" not in proc.stderr

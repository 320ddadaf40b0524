"""Publishing: the staged metric Space works without the package; a dataset folder is checked."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from rowfactory import small_benchmark

from failbench_hf.builder.emit import write_dataset
from failbench_hf.hub import PublishError, check_dataset_folder, stage_metric

REPO = Path(__file__).resolve().parents[1]


def test_staged_metric_space_is_self_contained(tmp_path):
    staged = stage_metric(tmp_path / "failbench_ba", "someone/failbench_ba")
    names = sorted(p.name for p in staged.iterdir())
    assert names == [
        ".failbench-space",
        "README.md",
        "app.py",
        "backends",
        "failbench_ba.py",
        "parsing.py",
        "prediction_lines.py",
        "requirements.txt",
        "safe_yaml.py",
        "scoring.py",
        "subsets.py",
        "tables.py",
    ]
    assert not any(p.is_symlink() for p in staged.iterdir())
    assert '"repo": "someone/failbench_ba"' in (staged / ".failbench-space").read_text()
    code = (
        "import sys, evaluate\n"
        "sys.modules['failbench_hf'] = None\n"
        f"m = evaluate.load({str(staged)!r}, keep_in_memory=True, cache_dir={str(tmp_path / 'c')!r})\n"
        "print(m.compute(predictions=[0, 1], references=[0, 1], subsets=['robofac'] * 2)['ba_robofac'])\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": ""},
    )
    assert proc.returncode == 0, proc.stderr[-1500:]
    assert proc.stdout.strip() == "1.0"


def test_dataset_folder_check(tmp_path):
    with pytest.raises(PublishError, match="no README.md"):
        check_dataset_folder(tmp_path)
    write_dataset(small_benchmark(1), tmp_path / "ds")
    files = check_dataset_folder(tmp_path / "ds")
    assert files[0].name == "README.md" and len([f for f in files if f.suffix == ".parquet"]) == 14


def test_push_dataset_script_dry_run(tmp_path):
    write_dataset(small_benchmark(1), tmp_path / "ds")
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "upload_scripts" / "push_dataset.py"),
            str(tmp_path / "ds"),
            "--dry-run",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 0, proc.stderr
    # card, eval.yaml (the Hub's benchmark registration) and 14 shards
    assert "16 files would go to datasets/metric-ai-lab/failbench" in proc.stdout
    assert str(tmp_path / "ds" / "eval.yaml") in proc.stdout

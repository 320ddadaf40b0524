"""Episode tables with real (tiny) videos for the judge's tests."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from failbench_hf.eval.runner import RunOptions
from failbench_hf.judge import JudgeOptions
from failbench_hf.media import encode_video, index_pattern


def write_table(folder: Path, n: int, *, cameras=("front", "wrist"), frames: int = 6) -> Path:
    """``folder/episodes.jsonl``: n episodes, two policies, alternating labels, one mp4 per
    camera (the frames carry their index, failbench_hf.media.index_pattern)."""
    videos = folder / "videos"
    videos.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(n):
        row = {
            "episode_id": f"ep{i:03d}",
            "instruction": "put the cube in the bowl",
            "policy": "A" if i % 2 == 0 else "B",
            "label": "success" if i % 3 else "failure",
        }
        for cam in cameras:
            path = videos / f"{i}_{cam}.mp4"
            path.write_bytes(encode_video([index_pattern(k, 32, 32) for k in range(frames)]))
            row[f"video.{cam}"] = f"videos/{path.name}"
        rows.append(row)
    table = folder / "episodes.jsonl"
    table.write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
    return table


@pytest.fixture
def judge_env(tmp_path, monkeypatch):
    monkeypatch.setenv("FAILBENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf"))
    return tmp_path


def judge_opts(table: Path, out: Path, **kw) -> JudgeOptions:
    """The judge's options for a test: the random baseline, quiet, 100 bootstrap draws. The
    run's options (``RunOptions``' fields: detector, limit, model_args, ...) go to its ``run``."""
    run_fields = {f.name for f in dataclasses.fields(RunOptions)}
    run = {k: kw.pop(k) for k in list(kw) if k in run_fields}
    return JudgeOptions(
        inputs=[str(table)],
        run=RunOptions(
            **{"task": "failbench", "detector": "random", "progress": False, **run},
            out=out,
            print_table=False,
        ),
        bootstrap=100,
        **kw,
    )

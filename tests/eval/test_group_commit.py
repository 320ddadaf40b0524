"""``predictions.jsonl``'s group commit: one fsync per window, not per answer, and what a crash
inside the window keeps (a real process killed with SIGKILL) or takes back (a failed fsync)."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import failbench_hf.eval.predictions as predictions
from failbench_hf.eval.predictions import PredictionRecord, PredictionStore, read_predictions

REPO = Path(__file__).resolve().parents[2]

# Appends ``n`` records with a window far longer than the test, says so, then waits to be killed.
_WRITER = """
import sys, time
from failbench_hf.eval.predictions import PredictionRecord, PredictionStore
path, n = sys.argv[1], int(sys.argv[2])
store = PredictionStore(path, commit_window_s=3600)
for i in range(n):
    store.append(PredictionRecord(f"s/{i}", "s", i % 2, 1, raw_output="Answer: success " * 50))
print("written", flush=True)
time.sleep(3600)
"""


def _record(i: int) -> PredictionRecord:
    return PredictionRecord(f"s/{i}", "s", i % 2, 1, raw_output=f"answer {i}")


def test_sigkill_inside_the_commit_window_keeps_every_whole_line(tmp_path):
    # Killed before its first fsync: the lines are written (the kernel holds them), so the
    # process's death loses none and leaves no half line; the reopened store skips them all.
    path = tmp_path / "predictions.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(path), "40"],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "written"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    data = path.read_bytes()
    assert data.endswith(b"\n") and data.count(b"\n") == 40
    assert [r.sample_id for r in read_predictions(path)] == [f"s/{i}" for i in range(40)]
    with PredictionStore(path) as store:
        assert store.done == {f"s/{i}" for i in range(40)}


def test_one_fsync_covers_the_answers_of_a_window(tmp_path, monkeypatch):
    synced: list[int] = []
    real = os.fsync
    monkeypatch.setattr(
        predictions.os, "fsync", lambda fd: (synced.append(os.fstat(fd).st_size), real(fd))
    )
    path = tmp_path / "predictions.jsonl"
    store = PredictionStore(path, commit_window_s=3600)
    for i in range(50):
        store.append(_record(i))
    assert synced == []  # inside the window: written, not yet synced
    store.close()  # close commits what is left, in one fsync
    assert synced == [path.stat().st_size]

    synced.clear()
    store = PredictionStore(path, commit_window_s=0.05)
    store.append(_record(50))
    deadline = time.monotonic() + 30  # generous: the machine may be busy
    while not synced and time.monotonic() < deadline:
        time.sleep(0.01)
    assert synced == [path.stat().st_size]  # synced within the window, before any close
    store.close()


def test_a_failed_commit_takes_back_the_lines_it_did_not_cover(tmp_path, monkeypatch):
    path = tmp_path / "predictions.jsonl"
    store = PredictionStore(path, commit_window_s=3600)
    store.append(_record(0))
    store._commit()  # durable
    real = os.fsync

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(predictions.os, "fsync", full)
    store.append(_record(1))
    store.append(_record(2))
    store._commit()
    monkeypatch.setattr(predictions.os, "fsync", real)
    # Neither a wrong nor a half line: only the durable record is left, and it is said.
    assert [json.loads(x)["sample_id"] for x in path.read_text().splitlines()] == ["s/0"]
    assert store.done == {"s/0"}
    with pytest.raises(OSError, match="cannot append to .*No space left"):
        store.append(_record(3))
    with pytest.raises(OSError, match="No space left"):
        store.close()
    with PredictionStore(path) as again:
        assert again.done == {"s/0"}

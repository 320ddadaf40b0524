"""Real ``failbench eval`` processes: a second writer on one run folder, SIGKILL leaving no stale
lock, and Ctrl-C saying how far the run got and how to resume it."""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from failbench_hf.eval.predictions import read_predictions
from failbench_hf.eval.runlock import LOCK_FILE

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(240)


def _cmd(dataset: Path, out: Path, log: Path, delay: float = 0.25) -> list[str]:
    return [
        sys.executable, "-m", "failbench_hf.cli", "eval",
        "--task", "failbench", "--detector", "always-failure",
        "--model-args", f"delay_s={delay},log_requests={log}",
        "--dataset", str(dataset), "--out", str(out), "--no-progress",
    ]  # fmt: skip


def _env(tmp_path: Path) -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": str(REPO),
        "FAILBENCH_CACHE": str(tmp_path / "cache"),
        "HF_DATASETS_CACHE": str(tmp_path / "hf"),
    }


def _wait_for_lines(proc: subprocess.Popen, path: Path, n: int) -> None:
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_bytes().count(b"\n") >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {n} lines in {path}: {proc.poll()} {proc.communicate()}")


def test_a_second_writer_is_refused_and_sigkill_leaves_no_stale_lock(medium_dataset, tmp_path):
    out, log, env = tmp_path / "run", tmp_path / "asked.txt", _env(tmp_path)
    # A slow model (1 s a sample), so the first run is still busy while the second one starts.
    first = subprocess.Popen(
        _cmd(medium_dataset, out, log, delay=1.0), env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        _wait_for_lines(first, out / "predictions.jsonl", 1)
        second_log = tmp_path / "asked-by-second.txt"
        second = subprocess.run(
            _cmd(medium_dataset, out, second_log, delay=1.0), env=env, capture_output=True,
            text=True, timeout=180,
        )  # fmt: skip
        assert second.returncode == 1, second.stderr
        assert (
            f"being written by another failbench eval or merge (pid {first.pid} " in second.stderr
        )
        assert not second_log.exists()  # the second process asked nothing
        assert first.poll() is None  # the first run was not disturbed
        os.kill(first.pid, signal.SIGKILL)
    finally:
        first.wait(timeout=30)
    assert (out / LOCK_FILE).exists()  # SIGKILL left the file, but the kernel took the lock
    # The kill released the lock (the file may stay; the lock does not): a rerun proceeds.
    rerun = subprocess.run(
        [*_cmd(medium_dataset, out, log, delay=1.0), "--concurrency", "8"], env=env,
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr
    assert len(read_predictions(out)) == 16  # each sample written once


# A model that answers the first FAST requests at once and then takes up to ten minutes on each,
# unless Ctrl-C reaches the process: then the call in flight is cancelled (an error, as an API
# client's would be), so the interrupted run has exactly FAST answers saved whatever the machine's
# speed (no race with a fast run). It chains the SIGINT handler the run has when the model is
# built; an ignored SIGINT stays ignored (then nothing cancels and the test times out). A plugin
# backend ("module:Class"), the way a user adds their own.
_GATED = """
import signal
import threading

from failbench_hf.eval.backends.base import BackendError, ModelResponse
from failbench_hf.eval.backends.baseline import BaselineBackend


class AnswersThenHangs(BaselineBackend):
    def __init__(self, fast=2, **options):
        super().__init__(**options)
        self.fast, self.asked, self.lock = int(fast), 0, threading.Lock()
        self.interrupted = threading.Event()
        previous = signal.getsignal(signal.SIGINT)
        if callable(previous):

            def on_sigint(signum, frame):
                self.interrupted.set()
                previous(signum, frame)

            signal.signal(signal.SIGINT, on_sigint)

    def generate(self, requests):
        out = []
        for r in requests:
            with self.lock:
                self.asked += 1
                slow = self.asked > self.fast
            self._log([r.sample_id])
            if slow and self.interrupted.wait(600):
                raise BackendError("cancelled by Ctrl-C")
            out.append(ModelResponse(self._answer(r.sample_id), latency_s=0.0))
        return out
"""
FAST = 2


def _sigint(handler: signal.Handlers):
    """A ``preexec_fn`` giving the child ``handler`` for SIGINT, whatever this process has (a test
    run started under ``nohup`` or from a background CI shell passes SIG_IGN on)."""
    return lambda: signal.signal(signal.SIGINT, handler)


def _interrupt(
    dataset: Path, tmp_path: Path, handler: signal.Handlers
) -> tuple[list[str], str, int]:
    """Run on the gated model, SIGINT once FAST answers are saved and the next sample is being
    asked. Returns the command, its stderr and its exit status."""
    (tmp_path / "plugin").mkdir()
    (tmp_path / "plugin" / "gated_model.py").write_text(_GATED)
    detector = tmp_path / "gated.yaml"
    detector.write_text(
        "detector: gated\nfamily: baseline\nbackend: gated_model:AnswersThenHangs\n"
        f"backend_options:\n  mode: always_failure\n  fast: {FAST}\n"
    )
    out, log = tmp_path / "run", tmp_path / "asked.txt"
    env = _env(tmp_path)
    env["PYTHONPATH"] += os.pathsep + str(tmp_path / "plugin")
    cmd = [
        sys.executable, "-m", "failbench_hf.cli", "eval", "--task", "failbench",
        "--detector", str(detector), "--model-args", f"log_requests={log}",
        "--dataset", str(dataset), "--out", str(out), "--no-progress",
    ]  # fmt: skip
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=_sigint(handler),
    )  # fmt: skip
    try:
        _wait_for_lines(proc, out / "predictions.jsonl", FAST)
        _wait_for_lines(proc, log, FAST + 1)  # the next sample is being answered (10 minutes)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return cmd, err, proc.returncode


def _says_how_far_and_how_to_resume(cmd: list[str], err: str, code: int) -> None:
    assert code == 130, err
    assert "Traceback" not in err
    out = Path(cmd[cmd.index("--out") + 1])
    assert len(read_predictions(out)) == FAST
    assert f"interrupted; {FAST} of 16 samples done ({FAST} this run)" in err
    command = err.split("Resume with:\n", 1)[1].strip().splitlines()[0].strip()
    words = shlex.split(command)
    assert words[:2] == ["failbench", "eval"] and words[words.index("--out") + 1] == str(out)
    # It is this run's command: same task, detector, model args, dataset and folder.
    for flag in ("--task", "--detector", "--model-args", "--dataset"):
        assert words[words.index(flag) + 1] == cmd[cmd.index(flag) + 1]


def test_ctrl_c_says_how_far_it_got_and_how_to_resume(medium_dataset, tmp_path):
    # SIGINT restored in the child: the test holds however this pytest was started.
    _says_how_far_and_how_to_resume(*_interrupt(medium_dataset, tmp_path, signal.SIG_DFL))


def test_ctrl_c_stops_a_run_started_with_sigint_ignored(medium_dataset, tmp_path):
    """``nohup failbench eval ... &`` from a script: the process starts with SIGINT ignored
    (SIG_IGN is inherited); ``kill -INT`` still stops it with its resume message."""
    _says_how_far_and_how_to_resume(*_interrupt(medium_dataset, tmp_path, signal.SIG_IGN))

"""Samples prepared in worker processes (issue 27): the same bytes posted, the same records, and a
run that stops cleanly whatever happens to the runner or to a worker.

The server is the tests' scripted OpenAI-compatible endpoint on loopback (it keeps each body as
it came over the wire);
the runs are ``run_eval`` in this process (bodies and records compared with a threads run) and
real ``failbench eval`` processes (SIGKILL, Ctrl-C, a worker killed by the OS).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from backends.fake_servers import serving
from rowfactory import make_row, standard_rows, write_rows

from failbench_hf.eval.predictions import read_predictions
from failbench_hf.eval.prepare_pool import fork_available
from failbench_hf.eval.runner import RunOptions, run_eval
from failbench_hf.media import sample_video

REPO = Path(__file__).resolve().parents[2]
pytestmark = [
    pytest.mark.timeout(240),
    pytest.mark.skipif(not fork_available(), reason="worker processes are forked (Linux)"),
]


def _records(out: Path) -> list[dict]:
    recs = [json.loads(x) for x in (out / "predictions.jsonl").read_text().splitlines()]
    for r in recs:
        r.pop("latency_s")  # wall time: the one field any two runs differ in
    return sorted(recs, key=lambda r: r["sample_id"])


def _failures(out: Path) -> list[tuple[str, str, str]]:
    rows = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    return sorted((f["sample_id"], f["stage"], f["error"]) for f in rows)


@pytest.fixture
def rows_with_a_bad_clip() -> list[dict]:
    rows = standard_rows()
    bad = make_row("simplerenv", "corrupt", 1)
    bad["videos"][0] = {"bytes": bad["videos"][0]["bytes"][:200], "path": "corrupt.mp4"}
    return [*rows, bad]


#: Each wire backend through its own client library (openai; google-genai) against the tests'
#: server speaking its protocol: data URLs in JSON, or bytes the client base64s itself.
WIRES = {
    "openai": ("openai-generic", {}, b"data:image/jpeg;base64,"),
    # A JPEG's first bytes (FF D8 FF) in the URL-safe base64 google-genai writes.
    "gemini": ("gemini-3-flash", {"send_video_as": "frames"}, b'"inlineData":{"data":"_9j_'),
}


@pytest.mark.parametrize("protocol", sorted(WIRES))
def test_workers_post_the_bytes_threads_post_and_record_the_same(
    protocol, tmp_path, monkeypatch, rows_with_a_bad_clip
):
    detector, options, image_mark = WIRES[protocol]
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setenv("GEMINI_API_KEY", "test-key")
    monkeypatch.delenv("GOOGLE_API_KEY", raising=False)
    ds = write_rows(tmp_path / "ds", rows_with_a_bad_clip)
    # A frame converted on this thread first, as a notebook's earlier run would: PyAV keeps
    # its converter per thread, and a worker forked from here once waited on its dead threads.
    sample_video(rows_with_a_bad_clip[0]["videos"][0]["bytes"], 4)
    posted: dict[str, list[bytes]] = {}
    for mode, n in (("threads", 0), ("processes", 2)):
        with serving(protocol) as server:
            opts = RunOptions(
                task="failbench", detector=detector, out=tmp_path / mode,
                dataset=str(ds), progress=False, print_table=False, concurrency=3,
                prepare_processes=n,
                model_args={"model": "m", "base_url": server.base_url, "max_retries": 0,
                            **options},
            )  # fmt: skip
            summary = run_eval(opts)
        assert (summary.n_new, summary.n_failed) == (len(rows_with_a_bad_clip) - 1, 1), mode
        posted[mode] = sorted(a.raw for a in server.arrivals)
    # Byte for byte the same requests (JPEG bytes included), records and failure messages.
    assert posted["processes"] == posted["threads"]
    assert image_mark in posted["threads"][0].replace(b" ", b"")
    assert _records(tmp_path / "processes") == _records(tmp_path / "threads")
    assert _failures(tmp_path / "processes") == _failures(tmp_path / "threads")
    assert "simplerenv/corrupt" in _failures(tmp_path / "threads")[0][0]
    results = [json.loads((tmp_path / m / "results.json").read_text()) for m in posted]
    assert results[0] == results[1]


def test_a_backend_that_sends_no_images_keeps_threads(tmp_path, monkeypatch):
    """A baseline sends no images: no worker is forked, even when asked for."""
    import failbench_hf.eval.runner as runner

    forked = []
    real = runner.ProcessPreparer

    def counting(*a, **k):
        forked.append(1)
        return real(*a, **k)

    monkeypatch.setattr(runner, "ProcessPreparer", counting)
    ds = write_rows(tmp_path / "ds", standard_rows())
    run_eval(RunOptions(
        task="failbench", detector="always-failure", out=tmp_path / "baseline",
        dataset=str(ds), progress=False, print_table=False, prepare_processes=2,
    ))  # fmt: skip
    assert forked == []


def _cli(dataset: Path, out: Path, base_url: str, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "failbench_hf.cli", "eval", "--task", "failbench",
        "--detector", "openai-generic", "--model-args", f"model=m,base_url={base_url},max_retries=0",
        "--concurrency", "2", "--dataset", str(dataset), "--out", str(out), "--no-progress",
        "--prepare-processes", "2", *extra,
    ]  # fmt: skip


def _env(tmp_path: Path) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FAILBENCH_CACHE": str(tmp_path / "cache"),
           "HF_DATASETS_CACHE": str(tmp_path / "hf")}  # fmt: skip
    env.pop("OPENAI_API_KEY", None)
    return env


def _children(pid: int) -> set[int]:
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split() if (task / "children").exists() else []
        found.update(int(x) for x in text)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(predicate, what: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _started(dataset: Path, out: Path, server, env, answers: int, **popen) -> subprocess.Popen:
    """``failbench eval`` with two preparation workers, once ``answers`` answers are saved."""
    proc = subprocess.Popen(_cli(dataset, out, server.base_url), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **popen)  # fmt: skip
    _wait_for(lambda: _lines(out / "predictions.jsonl") >= answers or proc.poll() is not None,
              f"{answers} answers")  # fmt: skip
    return proc


def _rerun(dataset: Path, out: Path, server, env) -> None:
    """The same command again, to the end: all 16 samples answered."""
    rerun = subprocess.run(_cli(dataset, out, server.base_url), env=env,
                           capture_output=True, text=True)  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr
    assert len(read_predictions(out)) == 16


def test_sigkill_of_the_runner_ends_its_workers_and_the_rerun_finishes(medium_dataset, tmp_path):
    out, env = tmp_path / "run", _env(tmp_path)
    with serving("openai", delay_s=0.3) as server:
        proc = _started(medium_dataset, out, server, env, 3)
        workers = _children(proc.pid)
        assert len(workers) >= 2, (workers, proc.poll())
        proc.kill()
        proc.wait()
        # Orphaned, the workers die with their runner.
        _wait_for(lambda: not any(_alive(w) for w in workers), "the workers to exit", 30)
        done = {r.sample_id for r in read_predictions(out)}
        assert 3 <= len(done) < 16
        first = len(server.arrivals)
        _rerun(medium_dataset, out, server, env)
        # Exactly the unfinished samples were asked again (one request each, no retries here).
        assert len(server.arrivals) - first == 16 - len(done)


def test_ctrl_c_stops_the_workers_quietly_and_the_rerun_finishes(medium_dataset, tmp_path):
    out, env = tmp_path / "run", _env(tmp_path)
    with serving("openai", delay_s=0.3) as server:
        # Its own session, so the signal goes to its group, as a terminal's Ctrl-C does.
        proc = _started(medium_dataset, out, server, env, 2, start_new_session=True)
        workers = _children(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert "Traceback" not in err.decode()  # no worker reports the signal
        assert not any(_alive(w) for w in workers)
        _rerun(medium_dataset, out, server, env)


def test_a_worker_killed_by_the_os_stops_the_run_with_what_is_saved(medium_dataset, tmp_path):
    out, env = tmp_path / "run", _env(tmp_path)
    with serving("openai", delay_s=0.2) as server:
        proc = _started(medium_dataset, out, server, env, 2)
        os.kill(min(_children(proc.pid)), signal.SIGKILL)  # as the OOM killer would
        _, err = proc.communicate(timeout=120)
        assert proc.returncode not in (0, None)
        assert "a media preparation worker process died" in err.decode(), err.decode()
        assert "Traceback" not in err.decode()
        saved = {r.sample_id for r in read_predictions(out)}
        # Nothing about the samples themselves was recorded as a failure.
        fails = (out / "failures.jsonl").read_text() if (out / "failures.jsonl").exists() else ""
        assert "died" not in fails
        _rerun(medium_dataset, out, server, env)
        assert saved <= {r.sample_id for r in read_predictions(out)}

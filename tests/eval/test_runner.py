"""The runner in-process: resume, failures kept apart, config guard, secrets, shards and merge."""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from minirun import run
from rowfactory import make_row, standard_rows, write_rows

from failbench_hf.eval.backends.base import Backend, ModelRequest, ModelResponse, RequestFailure
from failbench_hf.eval.dataset import RunError, in_shard, parse_shard, shard_from_env
from failbench_hf.eval.merge import merge_runs
from failbench_hf.eval.predictions import read_predictions
from failbench_hf.eval.runner import RunOptions, run_eval
from failbench_hf.eval.secrets import drop_secrets

ALL_IDS = {r["sample_id"] for r in standard_rows()}


def ids(out) -> list[str]:
    return [r.sample_id for r in read_predictions(out)]


def test_a_run_writes_records_config_and_results(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    s = run(tiny_dataset, out)
    assert (s.n_selected, s.n_new, s.pending, s.exit_code) == (7, 7, 0, 0)
    recs = read_predictions(out)
    assert {r.sample_id for r in recs} == ALL_IDS
    assert all(r.prediction == 0 and r.raw_output == "failure" for r in recs)
    results = json.loads((out / "results.json").read_text())
    assert results["ba_rh20t"] == 0.5 and results["failure_recall_reflect"] == 1.0
    config = json.loads((out / "config.json").read_text())
    assert config["detector"]["name"] == "always-failure" and config["task"]["name"] == "failbench"
    assert config["dataset"]["fingerprint"].endswith(":7")
    assert config["failbench_version"]
    assert config["backend"]["backend"] == "baseline"  # what the backend says of itself
    table = (out / "results.txt").read_text()
    assert "reflect†" in table and "Macro overall" in table


def test_resume_never_requests_finished_samples(tiny_dataset, tmp_path):
    out, log = tmp_path / "run", tmp_path / "requested.txt"
    args = {"log_requests": str(log)}
    first = run(tiny_dataset, out, model_args=args, limit=3)
    assert (first.n_new, first.n_selected) == (3, 3)
    done_first = set(ids(out))
    log.write_text("")
    second = run(tiny_dataset, out, model_args=args)
    assert (second.n_done_before, second.n_new) == (3, 4)
    requested_again = set(log.read_text().split())
    assert requested_again == ALL_IDS - done_first
    assert sorted(ids(out)) == sorted(ALL_IDS)  # each sample exactly once
    log.write_text("")
    third = run(tiny_dataset, out, model_args=args)
    assert third.n_new == 0 and log.read_text() == ""


class FlakyBackend(Backend):
    """Fails the given samples (RequestFailure), answers the rest; records what it was asked."""

    def __init__(self, failing: set[str], batch_size: int = 2):
        self.failing = failing
        self.batch_size = batch_size
        self.asked: list[str] = []

    def generate(self, requests: Sequence[ModelRequest]):
        out = []
        for r in requests:
            self.asked.append(r.sample_id)
            if r.sample_id in self.failing:
                out.append(RequestFailure(error="HTTP 503 upstream overloaded", attempts=4))
            else:
                out.append(ModelResponse(text="Answer: success", latency_s=0.01, attempts=2))
        return out


def test_failures_are_never_answers_and_are_retried(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    failing = {"rh20t/ep1", "ur5fail/ep0"}
    flaky = FlakyBackend(failing)
    s = run(tiny_dataset, out, backend_factory=lambda det, conc: flaky)
    assert (s.n_new, s.n_failed, s.pending, s.exit_code) == (5, 2, 2, 1)
    assert set(ids(out)) == ALL_IDS - failing
    lines = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    assert {x["sample_id"] for x in lines} == failing
    assert all(
        x["attempts"] == 4 and "503" in x["error"] and x["stage"] == "request" for x in lines
    )
    assert all(r.attempts == 2 for r in read_predictions(out))
    # The next run asks only for the failed samples, and this time they succeed.
    healed = FlakyBackend(set())
    s2 = run(tiny_dataset, out, backend_factory=lambda det, conc: healed)
    assert sorted(healed.asked) == sorted(failing)
    assert (s2.n_new, s2.pending, s2.exit_code) == (2, 0, 0)
    assert sorted(ids(out)) == sorted(ALL_IDS)
    assert (out / "failures.jsonl").read_text() == ""


def test_a_different_config_into_the_same_run_is_refused(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    run(tiny_dataset, out, limit=2)
    with pytest.raises(RunError, match=r"(?s)different configuration.*detector\.detector"):
        run(tiny_dataset, out, detector="always-success")
    with pytest.raises(RunError, match=r"detector\.backend_options\.seed"):
        run(tiny_dataset, out, detector="always-failure", model_args={"seed": 3})
    # Run settings that do not change answers may differ between reruns.
    s = run(tiny_dataset, out, concurrency=3, prefetch_depth=2)
    assert s.pending == 0


def test_a_dataset_with_a_repeated_sample_id_is_refused_before_any_request(tmp_path):
    rows = [make_row("rh20t", "ep0", 0), make_row("rh20t", "ep0", 1)]
    ds = write_rows(tmp_path / "ds", rows, check=False)
    with pytest.raises(RunError, match=r"sample_id not unique: \['rh20t/ep0'\]"):
        run(ds, tmp_path / "run")
    assert not (tmp_path / "run" / "predictions.jsonl").exists()


def test_a_run_that_stopped_before_any_answer_takes_corrected_settings(tiny_dataset, tmp_path):
    from failbench_hf.eval.backends.base import BackendError

    def broken(det, conc):
        raise BackendError("cannot start")

    out = tmp_path / "runs" / "run"
    with pytest.raises(BackendError):
        run(tiny_dataset, out, backend_factory=broken)
    # A run that cannot start leaves nothing behind: no config, no empty files, no folders.
    assert not (tmp_path / "runs").exists()
    # A folder holding the user's files is not a run folder: refused before anything is read,
    # the files untouched.
    out.mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(RunError, match="holds notes.txt, which no run wrote"):
        run(tiny_dataset, out, backend_factory=broken)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    (out / "notes.txt").unlink()
    # An existing folder is left as it was found.
    with pytest.raises(BackendError):
        run(tiny_dataset, out, backend_factory=broken)
    assert list(out.iterdir()) == []
    with pytest.raises(RunError, match="no sample selected"):
        run(tiny_dataset, out, limit=0)
    assert list(out.iterdir()) == []
    # Nothing was answered, so a rerun with another setting is not "mixing" anything.
    s = run(tiny_dataset, out, detector="always-failure", model_args={"seed": 3})
    assert s.pending == 0 and len(ids(out)) == 7
    saved = json.loads((out / "config.json").read_text())
    assert saved["detector"]["config"]["backend_options"]["seed"] == 3


def test_a_backend_missing_a_required_option_is_a_clear_error(tiny_dataset, tmp_path):
    from failbench_hf.eval.backends.base import BackendError

    with pytest.raises(BackendError, match=r"'openai-generic'.*needs model.*--model-args model="):
        run(tiny_dataset, tmp_path / "run", detector="openai-generic")


def test_corrupt_media_is_a_pending_failure_naming_the_sample(tmp_path):
    rows = standard_rows()
    bad = make_row("simplerenv", "corrupt", 1)
    bad["videos"][0] = {"bytes": bad["videos"][0]["bytes"][:200], "path": "corrupt.mp4"}
    ds = write_rows(tmp_path / "ds", [*rows, bad])
    out = tmp_path / "run"
    s = run(ds, out)
    assert (s.n_new, s.n_failed, s.exit_code) == (7, 1, 1)
    (entry,) = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    assert entry["sample_id"] == "simplerenv/corrupt" and entry["stage"] == "prepare"
    assert "sample 'simplerenv/corrupt', view 'third_person'" in entry["error"]
    assert "simplerenv/corrupt" not in ids(out)


# --- secrets ------------------------------------------------------------------------------------

MARKER = "sk-MARKER-7f3a9c1e5b2d4f60"


class _FakeOpenAI(BaseHTTPRequestHandler):
    calls = 0

    def do_POST(self):  # noqa: N802 - http.server API
        length = int(self.headers.get("Content-Length", 0))
        self.rfile.read(length)
        type(self).calls += 1
        key = self.headers.get("Authorization", "").removeprefix("Bearer ")
        if type(self).calls % 3 == 0:
            # Real servers echo (part of) a refused key in the error message.
            body = {
                "error": {
                    "message": f"Incorrect API key provided: {key}",
                    "code": "invalid_api_key",
                }
            }
            status = 401
        else:
            body = {
                "id": "c", "object": "chat.completion", "created": 0, "model": "m",
                "choices": [{"index": 0, "finish_reason": "stop",
                             "message": {"role": "assistant", "content": "Answer: failure"}}],
                "usage": {"prompt_tokens": 3, "completion_tokens": 2, "total_tokens": 5},
            }  # fmt: skip
            status = 200
        data = json.dumps(body).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, *args):
        pass


def test_api_key_never_reaches_the_run_directory(tiny_dataset, tmp_path, monkeypatch):
    pytest.importorskip("openai")
    monkeypatch.setenv("OPENAI_API_KEY", MARKER)
    server = ThreadingHTTPServer(("127.0.0.1", 0), _FakeOpenAI)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        out = tmp_path / "run"
        base = f"http://127.0.0.1:{server.server_address[1]}/v1"
        s = run(
            tiny_dataset,
            out,
            detector="openai-generic",
            model_args={"model": "fake-vlm", "base_url": base, "max_retries": 0},
            concurrency=2,
        )
    finally:
        server.shutdown()
    assert s.n_failed >= 1 and s.n_new >= 1  # both paths were exercised
    for path in out.rglob("*"):
        if path.is_file():
            assert MARKER.encode() not in path.read_bytes(), path
    assert any(r.raw_output == "Answer: failure" for r in read_predictions(out))


def test_drop_secrets_keeps_token_counts():
    cfg = {
        "api_key": "x",
        "hf_token": "y",
        "max_new_tokens": 5,
        "nested": {"client_secret": "z", "model": "m"},
    }
    assert drop_secrets(cfg) == {"max_new_tokens": 5, "nested": {"model": "m"}}
    url = {"base_url": "https://me:hunter2@proxy.example/v1", "api_key_env": "OPENAI_API_KEY"}
    assert drop_secrets(url) == {
        "base_url": "https://me:***@proxy.example/v1",
        "api_key_env": "OPENAI_API_KEY",  # the variable's name, not its value
    }
    query = {"base_url": "https://host/v1?key=AIzaSECRET&alt=json&access_token=tok123"}
    assert drop_secrets(query) == {"base_url": "https://host/v1?key=***&alt=json&access_token=***"}


def test_config_drops_secrets_from_the_task_too(tiny_dataset):
    import dataclasses

    from failbench_hf.eval.dataset import open_dataset
    from failbench_hf.eval.runconfig import run_config
    from failbench_hf.eval.tasks import load_detector, load_task

    task = load_task("failbench_localize_crop")
    raw = {**task.raw}
    raw["transforms"] = [{**raw["transforms"][0], "model_args": {"api_key": "sk-task-secret"}}]
    task = dataclasses.replace(task, raw=raw)
    data = open_dataset(str(tiny_dataset), task)
    config = run_config(task, load_detector("always-failure"), data, None)
    assert "sk-task-secret" not in json.dumps(config.to_json())
    assert config.task["config"]["transforms"][0]["localizer"] == "gemini-3-flash"


# --- shards and merge ---------------------------------------------------------------------------


def test_shards_partition_and_merge_to_the_full_run(tiny_dataset, tmp_path):
    full = run(tiny_dataset, tmp_path / "full", detector="random")
    parts = [run(tiny_dataset, tmp_path / f"s{i}", detector="random", shard=(i, 2)) for i in (0, 1)]
    s0, s1 = (set(ids(tmp_path / f"s{i}")) for i in (0, 1))
    assert s0 | s1 == ALL_IDS and not s0 & s1
    assert sum(p.n_selected for p in parts) == 7
    merged = merge_runs([tmp_path / "s0", tmp_path / "s1"], tmp_path / "merged")
    assert merged.n_records == 7 and merged.missing_shards == []
    assert merged.results == full.results  # random is per-sample deterministic
    # A merged run is a normal run: rerunning the unsharded eval into it has nothing to do.
    again = run(tiny_dataset, tmp_path / "merged", detector="random")
    assert again.n_new == 0 and again.pending == 0


def test_merge_reports_shards_with_pending_samples(tiny_dataset, tmp_path, capsys):
    from failbench_hf.cli import main

    failing = {sid for sid in ALL_IDS if in_shard(sid, (0, 2))}
    flaky = FlakyBackend(set(sorted(failing)[:1]))
    s0 = run(tiny_dataset, tmp_path / "s0", shard=(0, 2), backend_factory=lambda d, c: flaky)
    assert s0.pending == 1
    run(tiny_dataset, tmp_path / "s1", shard=(1, 2))
    merged = merge_runs([tmp_path / "s0", tmp_path / "s1"], tmp_path / "m")
    assert merged.pending == {str(tmp_path / "s0"): 1} and merged.n_records == 6
    cfg = json.loads((tmp_path / "m" / "config.json").read_text())
    assert [m["pending"] for m in cfg["merged_from"]] == [1, 0]
    assert (
        main(["merge", str(tmp_path / "s0"), str(tmp_path / "s1"), "--out", str(tmp_path / "m2")])
        == 0
    )
    assert "1 pending sample(s)" in capsys.readouterr().err


def test_merge_prints_the_table_it_writes(tiny_dataset, tmp_path, capsys):
    # A merge of one shard of two is incomplete: the command says so as results.txt does,
    # heading and coverage paragraph included (it used to print an unheaded table).
    from failbench_hf.cli import main

    run(tiny_dataset, tmp_path / "s0", shard=(0, 2))
    capsys.readouterr()
    assert main(["merge", str(tmp_path / "s0"), "--out", str(tmp_path / "m")]) == 0
    printed = capsys.readouterr().out
    written = (tmp_path / "m" / "results.txt").read_text()
    assert written.startswith("INCOMPLETE: merged: ") and "coverage: " in written
    assert printed.startswith(written)


def test_merge_refuses_overlap_and_mismatch(tiny_dataset, tmp_path):
    run(tiny_dataset, tmp_path / "a0", shard=(0, 2))
    run(tiny_dataset, tmp_path / "full")
    run(tiny_dataset, tmp_path / "b1", detector="always-success", shard=(1, 2))
    with pytest.raises(RunError, match="overlap"):
        merge_runs([tmp_path / "a0", tmp_path / "full"], tmp_path / "m1")
    with pytest.raises(RunError, match="different evaluation"):
        merge_runs([tmp_path / "a0", tmp_path / "b1"], tmp_path / "m2")
    with pytest.raises(RunError, match="both shard 0/2"):
        merge_runs([tmp_path / "a0", tmp_path / "a0"], tmp_path / "m3")
    with pytest.raises(RunError, match="not a run directory"):
        merge_runs([tmp_path / "nothing"], tmp_path / "m4")
    (tmp_path / "b1" / "config.json").write_text('{"task": {}}')
    with pytest.raises(RunError, match=r"b1/config\.json: not a run config"):
        merge_runs([tmp_path / "a0", tmp_path / "b1"], tmp_path / "m5")


def test_accelerate_ranks_become_shards(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    s = run(tiny_dataset, tmp_path / "run")
    assert s.out == tmp_path / "run" / "shard-1-of-2"
    assert set(ids(s.out)) == {i for i in ALL_IDS if in_shard(i, (1, 2))}
    assert shard_from_env({"WORLD_SIZE": "1"}) is None
    assert shard_from_env({"WORLD_SIZE": "4", "RANK": "3"}) == (3, 4)


def test_an_explicit_shard_under_ranks_is_refused(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "0")
    with pytest.raises(RunError, match="drop --shard"):
        run(tiny_dataset, tmp_path / "run", shard=(1, 2))


def test_parse_shard():
    assert parse_shard("1/4") == (1, 4)
    for bad in ("4/4", "1-4", "a/b", "0/0"):
        with pytest.raises(RunError):
            parse_shard(bad)


def test_an_error_still_records_the_answers_already_in_flight():
    import threading
    from types import SimpleNamespace

    from failbench_hf.eval.schedule import drive

    # "a" fails only once "b" is on a pool thread: a batch no thread had started is cancelled
    # unsent (nothing paid), so without this the test would race the pool's thread start.
    b_started = threading.Event()

    def generate(requests):
        if requests == ["a"]:
            assert b_started.wait(60), "batch b never started"
            raise RuntimeError("the backend broke")
        b_started.set()
        return [f"answer {r}" for r in requests]

    handled = []
    with pytest.raises(RuntimeError, match="backend broke"):
        drive(
            ["a", "b"], lambda x: SimpleNamespace(request=x), generate,
            lambda batch, results: handled.extend(results), lambda i, e: None,
            batch_size=1, concurrency=2, workers=1, depth=2,
        )  # fmt: skip
    assert handled == ["answer b"]  # batch "b" was in flight when "a" failed


def test_prefetch_keeps_order_and_a_bounded_window():
    import threading as th
    import time

    from failbench_hf.eval.schedule import prefetch

    lock = th.Lock()
    started: list[int] = []
    consumed: list[int] = []
    peak = 0

    def prepare(i):
        nonlocal peak
        with lock:
            started.append(i)
            peak = max(peak, len(started) - len(consumed))
        if i == 3:
            raise ValueError("bad media in 3")
        return i * 10

    out = []
    for i, value, err in prefetch(range(40), prepare, workers=3, depth=5):
        time.sleep(0.002)  # a slow consumer: decoding must wait for it
        with lock:
            consumed.append(i)
        out.append((i, value, type(err).__name__ if err else None))
    assert [o[0] for o in out] == list(range(40))
    assert out[3] == (3, None, "ValueError") and out[4] == (4, 40, None)
    assert peak <= 5


def test_a_view_filter_selects_only_rows_with_a_view_left(tiny_dataset, tmp_path):
    import dataclasses

    from failbench_hf.eval.tasks import load_task

    task = dataclasses.replace(load_task("failbench"), view_roles=["wrist"])
    s = run_eval(
        RunOptions(
            task=task, detector="always-failure", out=tmp_path / "run", dataset=str(tiny_dataset),
            progress=False, print_table=False,
        )
    )  # fmt: skip
    assert s.n_selected == 2 and set(ids(tmp_path / "run")) == {"rh20t/ep0", "rh20t/ep1"}
    rec = read_predictions(tmp_path / "run")[0]
    assert list(rec.extra["frame_indices"]) == ["wrist"]

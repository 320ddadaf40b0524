"""The runner's performance paths change nothing that is recorded (issue 19 items 2-5).

* A backend that reads no pixels gets requests without video frames, and its records, failures
  and results are those of a run that decoded them (cold and warm frame memo alike).
* config.json says how torch's CPU threads were sized, outside the resume key.
* Loading the model while the first samples are prepared changes neither errors nor records.
* The API backend building its next requests while a batch is in flight never records a failure
  as an answer and keeps resume exact.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import pytest
from minirun import run
from rowfactory import make_row, standard_rows, write_rows

from failbench_hf.eval.backends.base import ModelRequest, ModelResult
from failbench_hf.eval.backends.baseline import BaselineBackend
from failbench_hf.eval.runner import RunOptions, run_eval


class _Watching(BaselineBackend):
    """The random baseline, counting the video frames and images its requests carry."""

    def __init__(self, reads_pixels: bool) -> None:
        super().__init__(mode="random", seed=3)
        self.reads_pixels = reads_pixels
        self.frames = 0

    def generate(self, requests: Sequence[ModelRequest]) -> list[ModelResult]:
        for r in requests:
            for m in r.messages:
                for part in m["content"] if isinstance(m["content"], list) else []:
                    if part.get("type") == "video":
                        self.frames += len(part["frames"])
        return super().generate(requests)


def _run(ds: Path, out: Path, backend: _Watching, **kw) -> None:
    run(ds, out, "random", backend_factory=lambda det, c: backend, **kw)


def _recorded(out: Path) -> tuple[list[dict], list[dict], str]:
    recs = [json.loads(x) for x in (out / "predictions.jsonl").read_text().splitlines()]
    for r in recs:
        r.pop("latency_s")  # wall time, the one field that differs between any two runs
    fails = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    for f in fails:
        f.pop("time", None)
    return recs, fails, (out / "results.json").read_text()


def test_a_pixel_free_backend_decodes_no_frames_and_records_the_same(tmp_path, monkeypatch):
    rows = standard_rows()
    bad = make_row("simplerenv", "corrupt", 1)
    bad["videos"][0] = {"bytes": bad["videos"][0]["bytes"][:200], "path": "corrupt.mp4"}
    short = make_row("rh20t", "short", 0, n_frames=5)  # fewer frames than sampled: repeats
    ds = write_rows(tmp_path / "ds", [*rows, bad, short])

    decoding = _Watching(reads_pixels=True)
    _run(ds, tmp_path / "pixels", decoding)
    assert decoding.frames > 0
    reference = _recorded(tmp_path / "pixels")
    assert any(r["extra"].get("frame_indices") for r in reference[0])
    assert [f["sample_id"] for f in reference[1]] == ["simplerenv/corrupt"]

    import failbench_hf.media.codec as media  # where the decoder is defined and looked up

    decodes: list[int] = []
    real = media.sample_video
    monkeypatch.setattr(media, "sample_video", lambda *a, **k: decodes.append(1) or real(*a, **k))
    for attempt in ("cold", "warm"):
        decodes.clear()
        blind = _Watching(reads_pixels=False)
        _run(ds, tmp_path / attempt, blind)
        assert blind.frames == 0, attempt
        assert _recorded(tmp_path / attempt) == reference, attempt
        if attempt == "warm":
            assert decodes == []  # every clip's outcome came from the memo
        else:
            assert decodes
    config = json.loads((tmp_path / "warm" / "config.json").read_text())
    assert config == {
        **json.loads((tmp_path / "pixels" / "config.json").read_text()),
        "backend": config["backend"],
    }


def test_a_changed_clip_is_decoded_again(tmp_path, monkeypatch):
    """The memo is keyed by the clip's content: same name and size, other frames, a miss."""
    import failbench_hf.media.codec as media  # where the decoder is defined and looked up
    from failbench_hf.eval.frame_memo import sampled_indices
    from failbench_hf.fixtures._common import clip

    a, b = clip("v", n_frames=12), clip("v", n_frames=20)
    kw = {"max_side": None, "name": "v", "cache_dir": tmp_path}
    assert sampled_indices(a, 4, **kw).n_frames == 12
    calls: list[int] = []
    real = media.sample_video
    monkeypatch.setattr(media, "sample_video", lambda *x, **k: calls.append(1) or real(*x, **k))
    assert sampled_indices(a, 4, **kw).n_frames == 12 and calls == []
    assert sampled_indices(b, 4, **kw).n_frames == 20 and calls == [1]
    with pytest.raises(media.MediaError) as first:
        sampled_indices(a[:200], 4, **kw)
    with pytest.raises(media.MediaError) as again:
        sampled_indices(a[:200], 4, **kw)
    assert str(first.value) == str(again.value)


# --- item 4: torch's CPU threads, recorded in config.json ------------------------------------


class _FakeTorch:
    def __init__(self, n: int) -> None:
        self.n = n

    def get_num_threads(self) -> int:
        return self.n

    def set_num_threads(self, n: int) -> None:
        self.n = n


def test_cpu_threads_leave_the_decoders_their_cores_unless_the_user_chose(monkeypatch):
    from failbench_hf.eval.backends import transformers_backend as tb

    monkeypatch.setattr(tb, "_cores", lambda: 2)
    torch = _FakeTorch(2)
    got = tb.cpu_threads(torch, 2, environ={})
    assert torch.n == 1 and got["torch_intra_op"] == 1 and got["decode_threads"] == 2
    assert tb.cpu_threads(_FakeTorch(2), 1, environ={})["torch_intra_op"] == 1
    mine = _FakeTorch(2)
    got = tb.cpu_threads(mine, 2, environ={"OMP_NUM_THREADS": "2"})
    assert mine.n == 2 and got["set_by"] == "$OMP_NUM_THREADS"
    mine = _FakeTorch(3)  # torch.set_num_threads(3) before the run
    assert tb.cpu_threads(mine, 2, environ={})["set_by"] == "torch.set_num_threads"
    assert mine.n == 3


class _Threaded(BaselineBackend):
    def size_threads(self, decode_threads: int) -> dict:
        return {"torch_intra_op": 1, "decode_threads": decode_threads}


def test_config_records_the_thread_choice_and_old_runs_still_resume(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    opts = {"task": "failbench", "detector": "always-failure", "out": out,
            "dataset": str(tiny_dataset), "progress": False, "print_table": False}  # fmt: skip
    first = run_eval(RunOptions(**opts, limit=3))  # a run from before threads were recorded
    assert "threads" not in json.loads((out / "config.json").read_text())
    again = run_eval(
        RunOptions(**opts, backend_factory=lambda d, c: _Threaded(), prefetch_workers=3)
    )
    assert (first.n_new, again.n_done_before, again.n_new) == (3, 3, 4)
    fresh = tmp_path / "fresh"
    run_eval(RunOptions(**{**opts, "out": fresh}, backend_factory=lambda d, c: _Threaded()))
    config = json.loads((fresh / "config.json").read_text())
    assert config["threads"] == {"torch_intra_op": 1, "decode_threads": 2}


# --- item 3: the first samples are prepared while the backend loads ---------------------------


def test_preparing_while_the_backend_loads_changes_no_record_or_error(tmp_path):
    rows = standard_rows()
    bad = make_row("simplerenv", "corrupt", 1)
    bad["videos"][0] = {"bytes": bad["videos"][0]["bytes"][:200], "path": "corrupt.mp4"}
    ds = write_rows(tmp_path / "ds", [*rows, bad])
    base = {"task": "failbench", "detector": "random", "dataset": str(ds), "progress": False,
            "print_table": False}  # fmt: skip
    # Through the registry the prefetch starts before the backend; a factory waits for it.
    run_eval(RunOptions(**base, out=tmp_path / "early"))
    run_eval(
        RunOptions(
            **base, out=tmp_path / "late", backend_factory=lambda d, c: BaselineBackend("random")
        )
    )
    assert _recorded(tmp_path / "early") == _recorded(tmp_path / "late")
    # A rerun with other settings is still refused before any backend starts, nothing written.
    before = (tmp_path / "early" / "predictions.jsonl").read_bytes()
    from failbench_hf.eval.dataset import RunError

    with pytest.raises(RunError, match="different configuration"):
        run_eval(RunOptions(**base, out=tmp_path / "early", model_args={"seed": 9}))
    assert (tmp_path / "early" / "predictions.jsonl").read_bytes() == before
    # A backend that cannot start is reported as before, with the early prefetch stopped.
    with pytest.raises(Exception, match="p_success"):
        run_eval(RunOptions(**base, out=tmp_path / "bad", model_args={"p_success": 3}))
    assert not (tmp_path / "bad" / "predictions.jsonl").exists()


# --- item 5: the OpenAI body is posted as built ------------------------------------------------


def test_the_posted_body_is_what_the_clients_create_would_send(monkeypatch):
    """``chat.completions.create`` walks the body against its typed schema before sending; for
    the bodies we build (images, settings, extra fields) that walk is the identity."""
    pytest.importorskip("openai")
    import PIL.Image
    from openai._utils import maybe_transform
    from openai._utils._json import openapi_dumps
    from openai.types.chat import completion_create_params

    from failbench_hf.eval.backends.openai_backend import OpenAIBackend

    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    backend = OpenAIBackend(
        model="m", base_url="http://127.0.0.1:9/v1", image_detail="low",
        extra_body={"chat_template_kwargs": {"enable_thinking": False}},
    )  # fmt: skip
    try:
        image = PIL.Image.new("RGB", (8, 6), (10, 20, 30))
        request = ModelRequest(
            sample_id="s",
            messages=[
                {"role": "system", "content": "be brief"},
                {
                    "role": "user",
                    "content": [
                        {"type": "image", "image": image},
                        {"type": "video", "frames": [image, image], "fps": 2.0, "path": None},
                        {"type": "text", "text": "success or failure?"},
                    ],
                },
            ],  # fmt: skip
            generation={"max_new_tokens": 8, "do_sample": False, "top_k": 5, "seed": 1},
        )
        body = backend._body(request)
        params = completion_create_params.CompletionCreateParamsNonStreaming
        assert maybe_transform(body, params) == body
        # Serialised once, as the bytes the client would write for ``body=`` (issue 27).
        assert backend._prepare(request) == openapi_dumps(body)
        assert body["chat_template_kwargs"] == {"enable_thinking": False} and body["top_k"] == 5
        assert len(body["messages"][1]["content"]) == 4
    finally:
        backend.close()


def test_the_api_path_records_no_failure_as_an_answer_and_resumes_exactly(tmp_path, monkeypatch):
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    from rowfactory import standard_rows

    seen: list[str] = []
    refuse: set[int] = {2, 5}  # calls answered 400 on the first run

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self):  # noqa: N802 - http.server API
            body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
            text = json.dumps(body)
            seen.append(text)
            n = len(seen)
            if n in refuse:
                status, data = 400, {"error": {"message": "bad request", "code": "bad"}}
            else:
                status, data = 200, {
                    "id": "c", "object": "chat.completion", "created": 0, "model": "m",
                    "choices": [{"index": 0, "finish_reason": "stop",
                                 "message": {"role": "assistant", "content": "Answer: success"}}],
                    "usage": {"prompt_tokens": 3, "completion_tokens": 2, "total_tokens": 5},
                }  # fmt: skip
            raw = json.dumps(data).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(raw)))
            self.end_headers()
            self.wfile.write(raw)

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    ds = write_rows(tmp_path / "ds", standard_rows())
    base = f"http://127.0.0.1:{server.server_address[1]}/v1"
    opts = {"task": "failbench", "detector": "openai-generic", "out": tmp_path / "run",
            "dataset": str(ds), "progress": False, "print_table": False, "concurrency": 3,
            "model_args": {"model": "m", "base_url": base, "max_retries": 0}}  # fmt: skip
    try:
        first = run_eval(RunOptions(**opts))
        assert (first.n_new, first.n_failed, first.pending) == (5, 2, 2)
        recs = [json.loads(x) for x in (tmp_path / "run" / "predictions.jsonl").open()]
        assert all(r["raw_output"] == "Answer: success" for r in recs) and len(recs) == 5
        seen.clear()
        refuse.clear()
        second = run_eval(RunOptions(**opts))
        assert (second.n_done_before, second.n_new, second.pending) == (5, 2, 0)
        assert len(seen) == 2  # only the two that failed were asked again
        ids = [json.loads(x)["sample_id"] for x in (tmp_path / "run" / "predictions.jsonl").open()]
        assert len(ids) == len(set(ids)) == 7
    finally:
        server.shutdown()
        server.server_close()

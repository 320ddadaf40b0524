"""The openai backend through the real ``openai`` client against a scripted local server."""

from __future__ import annotations

import json
import logging
import time

import numpy as np
import pytest

from failbench_hf.eval.backends.base import BackendError, ModelResponse, RequestFailure
from failbench_hf.eval.backends.openai_backend import OpenAIBackend
from failbench_hf.eval.backends.registry import create_backend
from failbench_hf.media import encode_video, index_pattern

from .api_harness import RETRIED_FAULTS, api_backend, fake_key
from .fake_servers import serving
from .requests_factory import request

pytestmark = pytest.mark.timeout(60)

KEY_ENV = "FAILBENCH_TEST_OPENAI_KEY"


@pytest.fixture
def key(monkeypatch: pytest.MonkeyPatch) -> str:
    return fake_key(monkeypatch, KEY_ENV, "sk-test-")


def make(server, **overrides):
    """The backend on ``server``, closed when the ``with`` block ends."""
    return api_backend("openai", server, {"model": "tiny-vlm", "api_key_env": KEY_ENV}, **overrides)


def test_happy_path_one_answer_per_request_in_order(key: str) -> None:
    reqs = [
        request("a", images=2, generation={"max_new_tokens": 16, "do_sample": False}),
        request("b", images=0, video_frames=3, system="You judge robots."),
        request("c", images=1, generation={"temperature": 0.7, "top_k": 5, "seed": 3}),
    ]
    with serving("openai", expected_key=key) as server:
        with make(server) as backend:
            results = backend.generate(reqs)
    assert [type(r) for r in results] == [ModelResponse] * 3
    assert [r.text for r in results] == ["ANSWER a", "ANSWER b", "ANSWER c"]
    # The <think> block is kept as reasoning, not as part of the answer.
    assert results[0].reasoning == "looking at 2 images of a"
    assert results[1].reasoning == "looking at 3 images of b"  # the video went as 3 frames
    assert all(r.attempts == 1 and r.input_tokens == 11 and r.output_tokens == 7 for r in results)
    assert all(r.latency_s is not None and r.latency_s >= 0 for r in results)
    seen = {s: arr[0] for s, arr in server.by_sample().items()}
    assert seen["a"].images == [("image/jpeg", (40, 30))] * 2
    assert seen["a"].body["max_tokens"] == 16 and seen["a"].body["temperature"] == 0.0
    assert seen["b"].body["messages"][0] == {"role": "system", "content": "You judge robots."}
    assert seen["c"].body["top_k"] == 5 and seen["c"].body["seed"] == 3
    assert seen["c"].body["temperature"] == 0.7
    assert seen["a"].headers["authorization"] == f"Bearer {key}"


def test_reasoning_content_field_and_png(key: str) -> None:
    with serving("openai", reasoning_field=True) as server:
        with make(
            server,
            image_format="png",
            image_detail="low",
            max_tokens_param="max_completion_tokens",
            reasoning_effort="low",
        ) as backend:
            (result,) = backend.generate([request("r", images=1, generation={"max_tokens": 5})])
    assert result.text == "ANSWER r"
    assert result.reasoning == "looking at 1 images of r"
    arrival = server.by_sample()["r"][0]
    assert arrival.images == [("image/png", (40, 30))]
    assert arrival.body["messages"][0]["content"][0]["image_url"]["detail"] == "low"
    assert arrival.body["max_completion_tokens"] == 5 and "max_tokens" not in arrival.body
    assert arrival.body["reasoning_effort"] == "low"


def test_faults_are_retried_and_never_become_answers(key: str) -> None:
    # Over a third of the requests fail: the shared faults, plus a choice without a message.
    faults = {**RETRIED_FAULTS, "s1": ["nomessage"]}
    reqs = [request(f"s{i}", images=1) for i in range(12)]
    with serving("openai", faults=faults, retry_after="1", stall_s=2.0) as server:
        with make(server, timeout_s=0.8, concurrency=4) as backend:
            results = backend.generate(reqs)
    assert len(results) == len(reqs)
    assert all(isinstance(r, ModelResponse) for r in results)
    assert [r.text for r in results] == [f"ANSWER s{i}" for i in range(12)]
    expected_attempts = [2 if f"s{i}" in faults else 1 for i in range(12)]
    assert [r.attempts for r in results] == expected_attempts
    seen = server.by_sample()
    # The server saw exactly as many attempts as we counted: no hidden library retries.
    assert {s: [a.outcome for a in seen[s]] for s in faults} == {
        s: [script[0], "ok"] for s, script in faults.items()
    }
    # Retry-After: 1 was waited out although the back-off alone would be <= 0.05 s.
    first, second = seen["s0"]
    assert second.start - first.end >= 0.9


def test_the_body_is_serialised_once_and_every_attempt_posts_the_same_bytes(
    key: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 27: the body is built and serialised once, in the preparation; the client never
    serialises it again, neither on the first attempt nor on a retry."""
    import openai._base_client

    calls = []
    real = openai._base_client.openapi_dumps
    monkeypatch.setattr(
        openai._base_client, "openapi_dumps", lambda obj: calls.append(obj) or real(obj)
    )
    faults = {"s0": ["503"], "s1": ["drop"]}
    reqs = [request(f"s{i}", images=1, video_frames=2) for i in range(3)]
    with serving("openai", faults=faults) as server:
        with make(server, max_retries=2) as backend:
            results = backend.generate(reqs)
            built = [backend._prepare(r) for r in reqs]
    assert [r.attempts for r in results] == [2, 2, 1]
    assert calls == []
    seen = server.by_sample()
    for i, sent in enumerate(built):
        arrivals = seen[f"s{i}"]
        assert [a.raw for a in arrivals] == [sent] * len(arrivals)
        assert all(a.headers["content-type"] == "application/json" for a in arrivals)


def test_request_that_keeps_failing_becomes_request_failure(key: str) -> None:
    faults = {"bad": ["503"] * 10, "refused": ["400"]}
    reqs = [request("ok1"), request("bad"), request("refused"), request("ok2")]
    with serving("openai", faults=faults) as server:
        with make(server, max_retries=2) as backend:
            results = backend.generate(reqs)
    assert [type(r).__name__ for r in results] == [
        "ModelResponse",
        "RequestFailure",
        "RequestFailure",
        "ModelResponse",
    ]
    bad, refused = results[1], results[2]
    assert bad.attempts == 3 and bad.retryable and "503" in bad.error
    assert len(server.by_sample()["bad"]) == 3  # 1 + max_retries, no hidden client retries
    # A 400 is the request's own fault: no retry now, none on the next run either.
    assert refused.attempts == 1 and not refused.retryable and "400" in refused.error
    assert len(server.by_sample()["refused"]) == 1


def test_api_key_never_leaks(key: str, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    # The server echoes the key it received in its 401 body, as real APIs do.
    faults = {"echo": ["401"]}
    with serving("openai", faults=faults, expected_key=key) as server:
        with make(
            server, extra_body={"chat_template_kwargs": {"enable_thinking": True}}
        ) as backend:
            results = backend.generate([request("echo"), request("fine")])
            described = json.dumps(backend.describe())
    failure, fine = results
    assert isinstance(failure, RequestFailure) and isinstance(fine, ModelResponse)
    assert "401" in failure.error and "[REDACTED]" in failure.error
    assert failure.retryable  # a refused key may be fixed before the next run
    assert key not in failure.error
    assert key not in described and KEY_ENV in described
    assert key not in caplog.text
    assert key not in repr(failure) and key not in repr(backend)


def test_missing_key_without_base_url_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FAILBENCH_UNSET_KEY", raising=False)
    with pytest.raises(BackendError, match="FAILBENCH_UNSET_KEY"):
        create_backend("openai", {"model": "m", "api_key_env": "FAILBENCH_UNSET_KEY"})


def test_concurrency_limit_is_respected(key: str) -> None:
    reqs = [request(f"c{i}", images=0) for i in range(10)]
    with serving("openai", delay_s=0.15) as server:
        with make(server, concurrency="3") as backend:  # a string, as from --model-args
            assert backend.batch_size == 3
            results = backend.generate(reqs)
    assert [r.text for r in results] == [f"ANSWER c{i}" for i in range(10)]
    assert 2 <= server.max_inflight <= 3


def test_the_limit_holds_across_batches_in_flight(key: str) -> None:
    """The runner keeps two batches in flight; the backend-wide limit still caps the server."""
    from concurrent.futures import ThreadPoolExecutor

    batches = [[request(f"b{b}-{i}", images=0) for i in range(3)] for b in range(4)]
    with serving("openai", delay_s=0.15) as server:
        with make(server, concurrency=3) as backend:
            with ThreadPoolExecutor(2) as pool:
                results = list(pool.map(backend.generate, batches))
    assert [[r.text for r in rs] for rs in results] == [
        [f"ANSWER b{b}-{i}" for i in range(3)] for b in range(4)
    ]
    assert 2 <= server.max_inflight <= 3


def test_video_url_mode_sends_the_clip(key: str, tmp_path) -> None:
    clip = tmp_path / "clip.mp4"
    clip.write_bytes(encode_video([index_pattern(i) for i in range(6)], fps=6.0))
    frames_req = request("v", images=0, video_frames=4, video_path=clip)
    with serving("openai") as server:
        with make(server, send_video_as="video_url") as backend:
            (result,) = backend.generate([frames_req])
    assert result.text == "ANSWER v"
    arrival = server.by_sample()["v"][0]
    assert arrival.videos == ["data:video/mp4"] and arrival.images == []
    assert arrival.body["media_io_kwargs"] == {"video": {"num_frames": 4}}


def test_an_error_in_one_call_stops_the_others(key: str, monkeypatch) -> None:
    # An exception that is no API failure (here: reading a reply fails) propagates out of
    # generate, and the batch's other calls are cancelled, not left retrying in the background.
    real_read = OpenAIBackend._read

    def read(self, response):
        if response.choices[0].message.content.endswith("ANSWER boom"):
            raise RuntimeError("a bug while reading")
        return real_read(self, response)

    monkeypatch.setattr(OpenAIBackend, "_read", read)
    with serving("openai", faults={"slow": ["429"]}, retry_after="1") as server:
        with make(server) as backend:
            with pytest.raises(RuntimeError, match="a bug while reading"):
                backend.generate([request("boom"), request("slow")])
            time.sleep(1.5)  # past the Retry-After the slow call would have waited out
    assert [a.outcome for a in server.by_sample()["slow"]] == ["429"]


def test_malformed_request_names_the_sample(key: str) -> None:
    bad = request("broken")
    bad.messages[0]["content"][0] = {"type": "image", "image": np.zeros((2, 2))}
    with serving("openai") as server:
        with make(server) as backend:
            # The good request in the same batch is not sent either: nothing is half-done.
            with pytest.raises(ValueError, match="sample 'broken'.*PIL image"):
                backend.generate([request("good"), bad])
            with pytest.raises(ValueError, match="unknown generation setting 'temprature'"):
                backend.generate([request("typo", generation={"temprature": 0.1})])
    assert server.arrivals == []


def test_config_errors() -> None:
    # The keys every API backend takes (their one home: ApiBackend) are listed with its own.
    with pytest.raises(BackendError, match="does not accept colour.*model.*concurrency.*timeout_s"):
        create_backend("openai", {"model": "m", "colour": "red"})
    with pytest.raises(BackendError, match="concurrency must be at least 1"):
        create_backend("openai", {"model": "m", "base_url": "http://x/v1", "concurrency": "0"})
    with pytest.raises(BackendError, match="send_video_as must be one of"):
        create_backend("openai", {"model": "m", "base_url": "http://x/v1", "send_video_as": "gif"})


def test_init_parameters_read_a_forwarded_kwargs_through_to_the_base() -> None:
    from failbench_hf.eval.backends.base import Backend
    from failbench_hf.eval.backends.registry import init_parameters
    from failbench_hf.eval.backends.retry import ApiBackend

    keys = init_parameters(OpenAIBackend)
    assert {"model", "base_url", "extra_body"} <= set(keys)
    assert set(init_parameters(ApiBackend)) <= set(keys)  # the call keys, stated once
    assert keys["timeout_s"].default == 300.0 and "calls" not in keys

    class TakesAnything(Backend):  # a ``**kwargs`` that reaches object: any key
        def __init__(self, model: str, **options) -> None:
            self.options = options

    assert [p.kind.name for p in init_parameters(TakesAnything).values()] == [
        "POSITIONAL_OR_KEYWORD",
        "VAR_KEYWORD",
    ]


def test_the_spliced_body_is_the_body_serialised_with_its_data_urls() -> None:
    """encode_body splices the data URLs into the serialised body (issue 27): the bytes are the
    client's own serialisation of the body with the URLs in place, whatever the text holds."""
    from openai._utils._json import openapi_dumps

    from failbench_hf.eval.backends.common import data_url, data_url_bytes
    from failbench_hf.eval.backends.openai_backend import _slot, encode_body

    urls = [data_url(b"\x00\xff" * n, "image/jpeg") for n in (1, 7, 300)]
    text = 'a NUL \x00, a quote ", é, 中文 and a slot-like "\\u0000-1\\u0000"'
    body = {"messages": [{"role": "user", "content": [{"type": "text", "text": text}]}]}
    slotted = {"messages": [{"role": "user", "content": [
        {"type": "text", "text": text}, *({"image_url": {"url": _slot(k)}} for k in range(3))]}]}  # fmt: skip
    full = {"messages": [{"role": "user", "content": [
        {"type": "text", "text": text}, *({"image_url": {"url": u}} for u in urls)]}]}  # fmt: skip
    media = [data_url_bytes(b"\x00\xff" * n, "image/jpeg") for n in (1, 7, 300)]
    assert [m.decode() for m in media] == urls
    assert encode_body(slotted, media) == openapi_dumps(full)
    assert encode_body(body) == openapi_dumps(body)

"""Reasoning split, retry policy pieces, request checks and the backend registry."""

from __future__ import annotations

import asyncio
import random
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from failbench_hf.eval.backends import registry
from failbench_hf.eval.backends.base import BackendError, ModelResponse, RequestFailure
from failbench_hf.eval.backends.common import (
    encode_image,
    normalize_generation,
    run_by_generation,
)
from failbench_hf.eval.backends.reasoning import split_reasoning
from failbench_hf.eval.backends.retry import (
    ErrorInfo,
    RetryPolicy,
    Success,
    call_with_retries,
    parse_retry_after,
)

from .requests_factory import image, request


@pytest.mark.parametrize(
    ("text", "answer", "reasoning"),
    [
        ("Yes", "Yes", None),
        ("<think>hmm</think> <answer> True </answer>", "<answer> True </answer>", "hmm"),
        ("half a thought</think>\nANSWER: 5", "ANSWER: 5", "half a thought"),
        (
            "<think>cut off mid thought, it may be a fail",
            "",
            "cut off mid thought, it may be a fail",
        ),
        ("<Think>a</Think><Answer>Failed</Answer>", "<Answer>Failed</Answer>", "a"),
        ("<think>a</think>x<think>b</think>y", "xy", "a\n\nb"),
        ("<think></think>No", "No", None),
    ],
)
def test_split_reasoning(text: str, answer: str, reasoning: str | None) -> None:
    assert split_reasoning(text) == (answer, reasoning)


@given(st.text(alphabet="ab <>/thinkTHINK\n", max_size=40))
def test_split_reasoning_never_leaves_tags_in_the_answer(text: str) -> None:
    answer, _ = split_reasoning(text)
    assert "<think>" not in answer.lower() and "</think>" not in answer.lower()


def test_parse_retry_after_forms() -> None:
    assert parse_retry_after({"Retry-After": "3"}) == 3.0
    assert parse_retry_after({"retry-after-ms": "250", "retry-after": "9"}) == 0.25
    # An HTTP date 10 s after "now".
    assert parse_retry_after({"Retry-After": "Thu, 01 Jan 1970 00:00:20 GMT"}, now=10.0) == 10.0
    assert parse_retry_after({"Retry-After": "soon"}) is None
    assert parse_retry_after(None) is None


def test_backoff_is_jittered_exponential_with_retry_after_floor() -> None:
    policy = RetryPolicy(max_retries=5, backoff_base_s=1.0, backoff_max_s=4.0)
    rng = random.Random(0)
    for i in range(6):
        waits = [policy.delay_s(i, None, rng) for _ in range(200)]
        ceiling = min(4.0, 2.0**i)
        assert all(0 <= w <= ceiling for w in waits)
        assert max(waits) > 0.5 * ceiling  # jitter spans the range, not a constant
    assert policy.delay_s(0, 7.0, rng) == 7.0
    assert RetryPolicy(max_retry_after_s=2.0).delay_s(0, 3600.0, rng) <= 2.0
    # Configuration values (strings from --model-args) are checked, not taken on trust.
    assert RetryPolicy.from_config("2", "0.5", "8", "30") == RetryPolicy(2, 0.5, 8.0, 30.0)
    for bad in ({"max_retries": -1}, {"backoff_max_s": 0}, {"max_retry_after_s": "-5"}):
        with pytest.raises(BackendError, match=next(iter(bad))):
            RetryPolicy.from_config(**bad)


def test_call_with_retries_counts_attempts_and_gives_up() -> None:
    calls = []
    waits: list[float] = []

    async def sleep(s: float) -> None:
        waits.append(s)

    async def flaky() -> str:
        calls.append(1)
        if len(calls) < 3:
            raise ConnectionError("dropped")
        return "fine"

    def classify(exc: BaseException) -> ErrorInfo | None:
        return ErrorInfo(True, f"{exc} key=sk-SECRET", retry_after_s=0.5)

    policy = RetryPolicy(max_retries=5, backoff_base_s=0.0)
    out = asyncio.run(call_with_retries(flaky, classify, policy, sleep=sleep))
    assert isinstance(out, Success) and out.value == "fine" and out.attempts == 3
    assert waits == [0.5, 0.5]

    async def always() -> str:
        raise ConnectionError("down")

    out = asyncio.run(
        call_with_retries(
            always, classify, RetryPolicy(max_retries=2), secrets=["sk-SECRET"], sleep=sleep
        )
    )
    assert isinstance(out, RequestFailure) and out.attempts == 3
    assert "sk-SECRET" not in out.error and "[REDACTED]" in out.error

    async def bug() -> str:
        raise KeyError("our own bug")

    with pytest.raises(KeyError):
        asyncio.run(call_with_retries(bug, lambda e: None, RetryPolicy(), sleep=sleep))


def test_generation_settings_are_checked() -> None:
    gen = normalize_generation(request("g", generation={"max_tokens": "8", "do_sample": "false"}))
    assert gen == {"max_new_tokens": 8, "do_sample": False}
    with pytest.raises(ValueError, match="sample 'g'.*max_new_tokens must be an integer"):
        normalize_generation(request("g", generation={"max_new_tokens": "many"}))


def test_run_by_generation_groups_alike_settings_and_keeps_order() -> None:
    greedy = {"max_new_tokens": 4, "do_sample": False}
    reqs = [
        request("a", generation=greedy),
        request("b", generation={"temperature": 0.5}),
        request("c", generation={"max_tokens": "4", "do_sample": "false"}),  # greedy, spelled apart
        request("d", generation={}),
    ]
    calls: list[tuple[list[str], dict]] = []

    def run(group, generation):
        calls.append(([r.sample_id for r in group], generation))
        return [ModelResponse(text=f"{r.sample_id} {len(group)}") for r in group]

    results = run_by_generation(reqs, run)
    assert [r.text for r in results] == ["a 2", "b 1", "c 2", "d 1"]
    assert calls == [
        (["a", "c"], {"max_new_tokens": 4, "do_sample": False}),
        (["b"], {"temperature": 0.5}),
        (["d"], {}),
    ]
    # A bad setting anywhere fails the batch before anything runs.
    calls.clear()
    with pytest.raises(ValueError, match="sample 'bad'.*temprature"):
        run_by_generation([request("ok"), request("bad", generation={"temprature": 1})], run)
    assert calls == []
    # A runner that loses a result is caught, not silently misaligned.
    with pytest.raises(ValueError):
        run_by_generation(reqs, lambda group, generation: [ModelResponse(text="x")])


def test_encode_image_formats() -> None:
    rgba = image(1).convert("RGBA")
    assert encode_image(rgba, "jpeg")[1] == "image/jpeg"
    assert encode_image(rgba, "png")[0][:4] == b"\x89PNG"
    with pytest.raises(BackendError, match="image_format"):
        encode_image(rgba, "gif")


def test_an_rgb_frame_is_encoded_without_a_copy(monkeypatch: pytest.MonkeyPatch) -> None:
    # The bytes of a converted copy, and the frame itself saved with no convert (issue 27).
    import PIL.Image

    rgb = image(3)
    assert rgb.mode == "RGB"
    expected = encode_image(rgb.copy().convert("RGB"), "jpeg", 80)
    converts: list[str] = []
    real = PIL.Image.Image.convert
    monkeypatch.setattr(
        PIL.Image.Image,
        "convert",
        lambda im, *a, **k: converts.append(im.mode) or real(im, *a, **k),
    )
    assert encode_image(rgb, "jpeg", 80) == expected
    assert converts == []
    encode_image(rgb.convert("L"), "jpeg", 80)  # a mode JPEG-as-RGB must still convert
    assert converts == ["RGB", "L"]


def test_registry_names_and_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    assert {"openai", "gemini", "transformers", "vllm", "baseline"} <= set(
        registry.available_backends()
    )
    with pytest.raises(BackendError, match="unknown backend 'nope'"):
        registry.backend_class("nope")
    with pytest.raises(BackendError, match="has no Backend subclass named Nothing"):
        registry.backend_class("failbench_hf.eval.backends.common:Nothing")
    # A missing optional library breaks only its own backend, with the extra to install.
    monkeypatch.setitem(sys.modules, "openai", None)
    # Both ways a user has the package: from the registry, and from a checkout of the repo.
    with pytest.raises(
        BackendError,
        match=r"pip install failbench-hf\[openai\] \(from a checkout: pip install -e '\.\[openai\]'\)",
    ):
        registry.create_backend("openai", {"model": "m", "base_url": "http://127.0.0.1:9/v1"})
    assert registry.backend_class("openai").__name__ == "OpenAIBackend"  # module imports fine


def test_plugin_names_and_register() -> None:
    cls = registry.backend_class("failbench_hf.eval.backends.openai_backend:OpenAIBackend")
    assert cls.__name__ == "OpenAIBackend"
    registry.register_backend(
        "my-openai", "failbench_hf.eval.backends.openai_backend", "OpenAIBackend", "openai"
    )
    try:
        assert registry.backend_class("my-openai") is cls
    finally:
        registry._BACKENDS.pop("my-openai")

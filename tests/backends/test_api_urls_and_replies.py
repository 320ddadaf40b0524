"""Both API backends: credentials in ``base_url``, bad ports, and replies whose text is not text.

Run through the real client libraries against the scripted server, for ``openai`` and
``gemini`` alike.
"""

from __future__ import annotations

import logging

import pytest

from failbench_hf.eval.backends.base import BackendError, ModelResponse, RequestFailure
from failbench_hf.eval.backends.registry import create_backend

from .api_harness import api_backend, fake_key
from .fake_servers import serving
from .requests_factory import request

pytestmark = pytest.mark.timeout(60)

QUERY_SECRET = "QKEY-5e1f0c9a7b"
BACKENDS = {
    "openai": {"model": "tiny-vlm", "api_key_env": "FAILBENCH_TEST_OPENAI_KEY"},
    "gemini": {"model": "gemini-test"},
}


@pytest.fixture
def keys(monkeypatch: pytest.MonkeyPatch) -> None:
    fake_key(monkeypatch, "FAILBENCH_TEST_OPENAI_KEY", "sk-test-")
    fake_key(monkeypatch, "GEMINI_API_KEY", "AIza-test-", unset=("GOOGLE_API_KEY",))


@pytest.mark.parametrize("name", list(BACKENDS))
def test_a_query_key_in_base_url_never_reaches_messages_or_logs(name, keys, caplog):
    # Everything anyone logs, down to DEBUG: the HTTP libraries' own lines quote the URL they
    # send to (httpx logs every request at INFO), and a user may turn them on.
    caplog.set_level(logging.DEBUG)
    # The server's "not found" page quotes the path it was asked, query string included.
    with serving(name, faults={"a": ["404echo"]}) as server:
        url = f"{server.base_url}?key={QUERY_SECRET}"
        with api_backend(name, server, BACKENDS[name], base_url=url) as backend:
            (failure,) = backend.generate([request("a")])
            described = repr(backend.describe())
    assert isinstance(failure, RequestFailure) and "404" in failure.error
    assert QUERY_SECRET in repr(server.by_sample()["a"][0].path)  # it was really echoed
    assert QUERY_SECRET not in failure.error and "key=***" in failure.error
    assert QUERY_SECRET not in caplog.text and QUERY_SECRET not in described


@pytest.mark.parametrize("name", list(BACKENDS))
def test_a_password_in_base_url_is_refused_without_echoing_it(name, keys):
    with pytest.raises(BackendError) as err:
        create_backend(name, {**BACKENDS[name], "base_url": "http://me:hunter2@127.0.0.1:9/v1"})
    assert "carries credentials" in str(err.value) and "hunter2" not in str(err.value)


@pytest.mark.parametrize("name", list(BACKENDS))
@pytest.mark.parametrize(
    "url, why",
    [
        ("http://127.0.0.1:99999/v1", "Port out of range"),
        ("http://127.0.0.1:0/v1", "port 0"),
        ("http://127.0.0.1:http/v1", "Port could not be cast"),
        ("127.0.0.1:8000/v1", "must start with http"),
        ("http:///v1", "has no host"),
        ("http://[::1/v1", "Invalid IPv6 URL"),
        ("http://127.0.0.1\n:8000/v1", "control character"),
    ],
)
def test_a_bad_base_url_is_a_clear_error(name, keys, url, why):
    with pytest.raises(BackendError, match=f"{name} backend: base_url .*{why}"):
        create_backend(name, {**BACKENDS[name], "base_url": url})


@pytest.mark.parametrize("name", list(BACKENDS))
def test_a_reply_whose_text_is_not_a_string_fails_that_sample_only(name, keys):
    with serving(name, faults={"bad": ["badcontent"] * 9}) as server:
        with api_backend(name, server, BACKENDS[name], max_retries=1) as backend:
            bad, good = backend.generate([request("bad"), request("good")])
    assert isinstance(bad, RequestFailure) and bad.attempts == 2
    assert "malformed response" in bad.error
    assert isinstance(good, ModelResponse) and good.text == "ANSWER good"


# --- what a server says it used (issue 17 item 5) ---------------------------------------------

_HOSTILE_COUNTS = ["lots", 1e308, -3, True, 12.5, [1], {"n": 1}, "12", 10**15, None, 7, 12.0]
_USAGE_KEYS = {
    "openai": ("prompt_tokens", "completion_tokens"),
    "gemini": ("promptTokenCount", "candidatesTokenCount", "thoughtsTokenCount"),
}


def _cases(name: str, seed: int, n: int) -> list[dict]:
    import random

    rng = random.Random(seed)
    return [{k: rng.choice(_HOSTILE_COUNTS) for k in _USAGE_KEYS[name]} for _ in range(n)]


@pytest.mark.parametrize("name", list(BACKENDS))
def test_unusable_usage_is_dropped_said_once_and_never_written(name, keys, capsys, tmp_path):
    """Seeded fuzz over usage blocks: every answer is kept; every token count it carries is a
    whole number the records' own validator accepts, or null; the drop is said once.

    google-genai validates the reply against its own schema before the backend sees it, so a
    usage block it refuses is a failed request there (named, retried on the next run, never
    written); what it lets through (``12.0``, ``-3``, ``10**15``) is checked like OpenAI's."""
    from failbench_hf.eval.predictions import PredictionRecord, PredictionStore

    cases = _cases(name, seed=17, n=24)
    cases[0] = {k: "lots" for k in _USAGE_KEYS[name]}  # the cases, always tried
    cases[1] = {k: 1e308 for k in _USAGE_KEYS[name]}
    faults = {f"u{i}": ["usage:" + __import__("json").dumps(c)] for i, c in enumerate(cases)}
    with serving(name, faults=faults) as server:
        with api_backend(name, server, BACKENDS[name], max_retries=0) as backend:
            results = backend.generate([request(s) for s in faults])
    held = 0
    with PredictionStore(tmp_path / "predictions.jsonl") as store:
        for sid, res in zip(faults, results, strict=True):
            if name == "gemini" and isinstance(res, RequestFailure):
                assert "usage_metadata" in res.error, res.error
                held += 1
                continue
            assert isinstance(res, ModelResponse), (sid, res)
            for count in (res.input_tokens, res.output_tokens):
                assert count is None or (type(count) is int and 0 <= count <= 10**12)
            store.append(
                PredictionRecord(sid, "s", 1, 1, raw_output=res.text,
                                 input_tokens=res.input_tokens, output_tokens=res.output_tokens)
            )  # fmt: skip
            held += 1
    assert held == len(cases) == 24
    err = capsys.readouterr().err
    assert err.count("is not a token count") == 1, err
    print(f"usage fuzz ({name}): {len(cases)} cases tried, {held} held")

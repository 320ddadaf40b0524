"""Gemini models through the ``google-genai`` client (the Gemini Developer API).

Calls go through ``genai.Client(...).aio.models.generate_content`` in the request loop all API
backends share (:class:`.retry.ApiBackend`: a background event loop, ``concurrency`` at a time,
the retry policy of :mod:`.retry`). The client's own
retries are switched off (``HttpRetryOptions(attempts=1)``; without retry options the library
silently re-sends a request after a dropped connection, which would hide attempts from our
count). Images travel as inline bytes parts; a video as its sampled frames, or, with
``send_video_as=inline_video``, as the ``.mp4`` itself (Gemini decodes video natively; inline
data is limited to about 20 MB per request).

Thinking: ``thinking_budget`` / ``thinking_level`` / ``include_thoughts`` go into the request's
``ThinkingConfig``. Parts the API marks ``thought=True`` become :attr:`ModelResponse.reasoning`,
never the answer. ``base_url`` exists so tests (and proxies) can point the real client at another
server.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

from .base import BackendError, ModelRequest
from .common import (
    as_bool,
    as_choice,
    as_int,
    check_base_url,
    encode_image,
    iter_messages,
    mask_url_credentials,
    normalize_generation,
    reject_beams,
    request_error,
    token_count,
)
from .openai_backend import public_url
from .retry import ApiBackend, ErrorInfo, MalformedResponse, Reply, parse_retry_after

log = logging.getLogger(__name__)

_KEY_ENVS = ("GEMINI_API_KEY", "GOOGLE_API_KEY")
#: The endpoint google-genai calls when ``base_url`` is unset.
GEMINI_URL = "https://generativelanguage.googleapis.com"
_VIDEO_MIME = {".mp4": "video/mp4", ".webm": "video/webm", ".mov": "video/mov"}
_DELAY = re.compile(r"^\s*([0-9]*\.?[0-9]+)s\s*$")


class _Unanswered(Exception):
    """A response with no candidate; ``retryable`` False when the prompt itself was blocked."""

    def __init__(self, message: str, retryable: bool) -> None:
        super().__init__(message)
        self.retryable = retryable


def to_gemini_contents(
    request: ModelRequest,
    types: Any,
    *,
    image_format: str = "jpeg",
    jpeg_quality: int = 90,
    send_video_as: str = "frames",
) -> tuple[list[Any], str | None]:
    """The request as Gemini ``Content`` objects plus the system instruction (if any).

    ``types`` is ``google.genai.types`` (passed in so this module imports without the library).
    """
    contents: list[Any] = []
    system: list[str] = []
    for role, parts in iter_messages(request):
        if role == "system":
            bad = [p.kind for p in parts if p.kind != "text"]
            if bad:
                raise request_error(request, f"a system message may hold only text, not {bad}")
            system.append("".join(p.text or "" for p in parts))
            continue
        out: list[Any] = []
        for part in parts:
            if part.kind == "text":
                out.append(types.Part.from_text(text=part.text))
            elif part.kind == "image":
                data, mime = encode_image(part.image, image_format, jpeg_quality)
                out.append(types.Part.from_bytes(data=data, mime_type=mime))
            elif send_video_as == "frames":
                if not part.frames:
                    raise request_error(
                        request,
                        "video part has no frames; set send_video_as=inline_video to send the file",
                    )
                for frame in part.frames:
                    data, mime = encode_image(frame, image_format, jpeg_quality)
                    out.append(types.Part.from_bytes(data=data, mime_type=mime))
            else:
                out.append(_video_part(request, part.path, types))
        contents.append(types.Content(role="model" if role == "assistant" else "user", parts=out))
    return contents, ("\n\n".join(system) if system else None)


def _video_part(request: ModelRequest, path: str | None, types: Any) -> Any:
    if not path:
        raise request_error(request, "send_video_as=inline_video but the video part has no path")
    file = Path(path)
    if not file.is_file():
        raise request_error(request, f"video file {path} does not exist")
    mime = _VIDEO_MIME.get(file.suffix.lower())
    if mime is None:
        raise request_error(request, f"video file {path} has an unknown container {file.suffix!r}")
    return types.Part.from_bytes(data=file.read_bytes(), mime_type=mime)


class GeminiBackend(ApiBackend):
    """Gemini via ``google.genai``.

    Configuration keys (a detector's ``model_args``; strings are accepted for numbers/bools):

    * ``model`` (required), e.g. ``gemini-2.5-flash``.
    * ``base_url`` (unset = Google's endpoint) and ``api_version`` (unset = the library's).
    * ``api_key_env``: the environment variable holding the key; default: ``GEMINI_API_KEY``,
      then ``GOOGLE_API_KEY``.
    * ``concurrency``, ``max_retries``, ``backoff_base_s``, ``backoff_max_s``,
      ``max_retry_after_s``, ``timeout_s``: the keys of every API backend
      (:class:`.retry.ApiBackend`); a 429's ``Retry-After`` header or its
      ``RetryInfo.retryDelay`` is honoured.
    * ``image_format`` (``jpeg``) / ``jpeg_quality`` (90).
    * ``send_video_as`` (``frames``): ``frames`` or ``inline_video``.
    * ``thinking_budget`` (unset; ``0`` off, ``-1`` dynamic), ``thinking_level`` (unset; e.g.
      ``low``/``high`` on models that take a level), ``include_thoughts`` (unset): the
      ``ThinkingConfig``; without any of them none is sent and the model's default applies.

    Decoding settings come per request (:data:`.common.GENERATION_KEYS`); ``do_sample: false``
    sends ``temperature: 0``; ``repetition_penalty`` and beams are refused (the API has neither).
    ``output_tokens`` counts answer plus thought tokens (both are generated and billed).
    """

    encodes_images = True

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        api_version: str | None = None,
        api_key_env: str | None = None,
        image_format: str = "jpeg",
        jpeg_quality: int | str = 90,
        send_video_as: str = "frames",
        thinking_budget: int | str | None = None,
        thinking_level: str | None = None,
        include_thoughts: bool | str | None = None,
        **calls: Any,
    ) -> None:
        from .registry import require

        genai = require("google.genai", backend="gemini", extra="gemini")
        self._types = require("google.genai.types", backend="gemini", extra="gemini")
        if not model:
            raise BackendError("the gemini backend needs `model`")
        self.model = str(model)
        self.base_url = check_base_url(base_url, "gemini")
        self.api_version = str(api_version) if api_version else None
        super().__init__(**calls)
        self.image_format = as_choice("image_format", image_format, ("jpeg", "png"))
        self.jpeg_quality = as_int("jpeg_quality", jpeg_quality)
        self.send_video_as = as_choice("send_video_as", send_video_as, ("frames", "inline_video"))
        if self.send_video_as == "frames":  # images as bytes (the client base64s them itself)
            self.wire_image = (self.image_format, self.jpeg_quality, False)
        self.thinking_budget = (
            as_int("thinking_budget", thinking_budget) if thinking_budget is not None else None
        )
        self.thinking_level = str(thinking_level) if thinking_level else None
        self.include_thoughts = (
            as_bool("include_thoughts", include_thoughts) if include_thoughts is not None else None
        )

        envs = (str(api_key_env),) if api_key_env else _KEY_ENVS
        self.api_key_env = next((e for e in envs if os.environ.get(e)), envs[0])
        key = os.environ.get(self.api_key_env)
        if not key:
            raise BackendError(
                f"the gemini backend reads its API key from ${' or $'.join(envs)}, "
                "none of which is set"
            )
        self._genai = genai
        self._transport_errors = _transport_errors()
        self._connect(key, thread_name="gemini-backend")

    async def _make_client(self) -> Any:
        types = self._types
        options = types.HttpOptions(
            base_url=self.base_url,
            api_version=self.api_version,
            timeout=int(self.timeout_s * 1000),  # the library takes milliseconds
            retry_options=types.HttpRetryOptions(attempts=1),
        )
        # vertexai=False: never let GOOGLE_GENAI_USE_VERTEXAI in the environment reroute calls.
        return self._genai.Client(api_key=self._api_key, vertexai=False, http_options=options)

    # -- requests ---------------------------------------------------------------------------

    def _config(self, request: ModelRequest, system: str | None) -> Any:
        types = self._types
        generation = normalize_generation(request)
        reject_beams(request, generation, "gemini")
        if "repetition_penalty" in generation:
            raise request_error(request, "repetition_penalty is not supported by the gemini API")
        fields: dict[str, Any] = {}
        if system:
            fields["system_instruction"] = system
        if generation.get("do_sample") is False:
            fields["temperature"] = 0.0
        elif "temperature" in generation:
            fields["temperature"] = generation["temperature"]
        names = {
            "top_p": "top_p",
            "top_k": "top_k",
            "max_new_tokens": "max_output_tokens",
            "seed": "seed",
            "stop": "stop_sequences",
        }
        for ours, theirs in names.items():
            if ours in generation:
                fields[theirs] = generation[ours]
        thinking = {
            k: v
            for k, v in (
                ("thinking_budget", self.thinking_budget),
                ("thinking_level", self.thinking_level),
                ("include_thoughts", self.include_thoughts),
            )
            if v is not None
        }
        if thinking:
            fields["thinking_config"] = types.ThinkingConfig(**thinking)
        return types.GenerateContentConfig(**fields)

    def _classify(self, exc: BaseException) -> ErrorInfo | None:
        errors = self._genai.errors
        if isinstance(exc, errors.APIError):
            code = int(exc.code or 0)
            message = f"HTTP {code}: {exc.message or exc.status or exc}"
            if code in (408, 429) or code >= 500:
                return ErrorInfo(True, message, retry_after_s=_gemini_retry_after(exc))
            return ErrorInfo(False, message, retry_next_run=code in (401, 403))
        if isinstance(exc, _Unanswered):
            return ErrorInfo(exc.retryable, str(exc), retry_next_run=exc.retryable)
        if isinstance(exc, TimeoutError):
            return ErrorInfo(True, f"timed out after {self.timeout_s:g}s")
        if isinstance(exc, self._transport_errors):
            return ErrorInfo(True, f"connection error: {type(exc).__name__}: {exc}")
        if type(exc).__module__.startswith("google.genai"):
            # Any other complaint of the client library: no answer, and not worth repeating now.
            return ErrorInfo(False, f"{type(exc).__name__}: {exc}")
        return None

    def _prepare(self, request: ModelRequest) -> tuple[list[Any], Any]:
        """The ``Content`` list and the ``GenerateContentConfig`` of one call."""
        contents, system = to_gemini_contents(
            request,
            self._types,
            image_format=self.image_format,
            jpeg_quality=self.jpeg_quality,
            send_video_as=self.send_video_as,
        )
        return contents, self._config(request, system)

    async def _send(self, prepared: tuple[list[Any], Any]) -> Any:
        contents, config = prepared
        import pydantic

        try:
            response = await self._client.aio.models.generate_content(
                model=self.model, contents=contents, config=config
            )
        except pydantic.ValidationError as exc:
            # The client validates the reply against its schema: a part whose text is not a
            # string is a broken reply for this sample (retried, then a failure), not a crash.
            first = exc.errors()[0] if exc.errors() else {}
            where = ".".join(str(x) for x in first.get("loc", ()))
            raise MalformedResponse(
                f"the response does not fit the API's schema ({where}: {first.get('msg', exc)})"
            ) from None
        if not response.candidates:
            feedback = getattr(response, "prompt_feedback", None)
            reason = getattr(feedback, "block_reason", None)
            if reason:
                raise _Unanswered(f"prompt blocked: {reason}", retryable=False)
            raise _Unanswered("the response has no candidates", retryable=True)
        return response

    def _read(self, response: Any) -> Reply:
        candidate = response.candidates[0]
        parts = (candidate.content.parts if candidate.content else None) or []
        usage = response.usage_metadata
        output: Any = None
        prompt: Any = None
        if usage is not None:
            prompt = usage.prompt_token_count
            answer, thoughts = usage.candidates_token_count, usage.thoughts_token_count
            # Added only when both are counts: a server's "lots" is passed on as it is, for
            # the shared check (retry.UsageCheck) to drop and say, never a TypeError here.
            output = answer
            if token_count(answer) is not None and thoughts is not None:
                output = answer + thoughts if token_count(thoughts) is not None else thoughts
        return Reply(
            text="".join(p.text for p in parts if not p.thought and p.text),
            reasoning="\n\n".join(p.text for p in parts if p.thought and p.text),
            input_tokens=prompt,
            output_tokens=output,
        )

    def describe(self) -> dict[str, Any]:
        """Settings for ``config.json``; the key's variable name, never the key."""
        return {
            "backend": "gemini",
            "client": f"google-genai {self._genai.__version__}",
            "model": self.model,
            "base_url": public_url(self.base_url),
            "api_version": self.api_version,
            "api_key_env": self.api_key_env,
            **self._call_settings(),
            "image_format": self.image_format,
            "jpeg_quality": self.jpeg_quality,
            "send_video_as": self.send_video_as,
            "thinking_budget": self.thinking_budget,
            "thinking_level": self.thinking_level,
            "include_thoughts": self.include_thoughts,
        }

    def _close_client(self, client: Any) -> Coroutine[Any, Any, Any]:
        return client.aio.aclose()

    def _endpoint(self) -> str:
        return self.base_url or GEMINI_URL

    def _check_command(self) -> str:
        url = mask_url_credentials(self._endpoint()).rstrip("/")
        version = self.api_version or "v1beta"
        return f'curl -H "x-goog-api-key: ${self.api_key_env}" {url}/{version}/models'


def _transport_errors() -> tuple[type[BaseException], ...]:
    """Exception types of dropped connections, for whichever HTTP stack the library uses."""
    found: list[type[BaseException]] = [ConnectionError]
    try:
        import aiohttp

        found.append(aiohttp.ClientError)
    except ImportError:
        pass
    for name in ("httpx2", "httpx"):
        try:
            module = __import__(name)
            found.append(module.TransportError)
        except (ImportError, AttributeError):
            pass
    return tuple(found)


def _gemini_retry_after(exc: Any) -> float | None:
    """``Retry-After`` from the headers, else ``RetryInfo.retryDelay`` ("12s") from the body."""
    response = getattr(exc, "response", None)
    seconds = parse_retry_after(getattr(response, "headers", None))
    if seconds is not None:
        return seconds
    details = exc.details if isinstance(getattr(exc, "details", None), dict) else {}
    error = details.get("error", details)
    for item in error.get("details", []) if isinstance(error, dict) else []:
        if isinstance(item, dict) and "retryDelay" in item:
            match = _DELAY.match(str(item["retryDelay"]))
            if match:
                return float(match.group(1))
    return None

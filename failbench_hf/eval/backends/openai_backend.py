"""Any OpenAI-compatible chat completions server: OpenAI itself, vLLM, SGLang, LiteLLM proxies.

Requests go through the real ``openai`` client (``AsyncOpenAI``) in the request loop all API
backends share (:class:`.retry.ApiBackend`: a background event loop, ``concurrency`` at a time,
the retry policy of :mod:`.retry`); the client's own retries are off, so every attempt is ours
and counted. This module holds only what is the client's: the body, the call, its errors and
its response. Images travel as base64 ``data:`` URLs.
A video part is sent as its sampled frames (one image part per frame, as lmms-eval's OpenAI
backend does), or, for servers that decode video themselves (vLLM), as one ``video_url``.

Reasoning: vLLM's reasoning parsers and DeepSeek return the trace in ``reasoning_content``
(newer vLLM: ``reasoning``); other thinking models leave ``<think>...</think>`` in the text. Both
end up in :attr:`ModelResponse.reasoning`, and ``text`` is the answer alone.

The API key is read from an environment variable at construction and is only handed to the
client; it is kept out of :meth:`describe`, log lines and error strings (which are redacted in
case a server echoes it).
"""

from __future__ import annotations

import json
import logging
import os
import re
import secrets
from collections.abc import Coroutine, Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from .base import BackendError, ModelRequest
from .common import (
    as_choice,
    as_int,
    check_base_url,
    data_url,
    image_data_url,
    iter_messages,
    mask_url_credentials,
    normalize_generation,
    redact,
    reject_beams,
    request_error,
)
from .retry import ApiBackend, ErrorInfo, MalformedResponse, Reply, parse_retry_after

log = logging.getLogger(__name__)

#: The endpoint the openai client calls when ``base_url`` is unset.
OPENAI_URL = "https://api.openai.com/v1"

_VIDEO_MIME = {
    ".mp4": "video/mp4",
    ".webm": "video/webm",
    ".mkv": "video/x-matroska",
    ".mov": "video/quicktime",
    ".avi": "video/x-msvideo",
}


def public_url(url: str | None) -> str | None:
    """``url`` without user info, query or fragment (which may carry credentials)."""
    if not url:
        return url
    parts = urlsplit(url)
    host = parts.hostname or ""
    if parts.port:
        host = f"{host}:{parts.port}"
    return urlunsplit((parts.scheme, host, parts.path, "", ""))


def parse_mapping(name: str, value: Any) -> dict[str, Any]:
    """A mapping from YAML, or a JSON object string from ``--model-args``."""
    if value is None:
        return {}
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, str):
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError as exc:
            raise BackendError(f"{name} must be a mapping or a JSON object: {exc}") from None
        if isinstance(parsed, dict):
            return parsed
    raise BackendError(f"{name} must be a mapping or a JSON object, got {value!r}")


def to_openai_messages(
    request: ModelRequest,
    *,
    image_format: str = "jpeg",
    jpeg_quality: int = 90,
    image_detail: str | None = None,
    send_video_as: str = "frames",
    video_url_scheme: str = "data",
    media: list[bytes] | None = None,
) -> list[dict[str, Any]]:
    """The request's messages as OpenAI chat-completions messages (a pure function).

    Images become ``image_url`` parts with base64 data URLs. A video becomes one ``image_url``
    part per frame (``send_video_as="frames"``), or one ``video_url`` part pointing at its
    ``.mp4`` (``"video_url"``), as a ``data:`` URL or a ``file://`` URL (``video_url_scheme``;
    ``file`` needs a server on the same machine started with ``--allowed-local-media-path``).
    With ``media``, each image's data URL is appended to it as bytes and the part holds a slot
    in its place, for :func:`encode_body` to splice in.
    """

    def image_part(image: Any) -> dict[str, Any]:
        encoded = image_data_url(image, image_format, jpeg_quality)
        if media is None:
            url: dict[str, Any] = {"url": encoded.decode("ascii")}
        else:
            media.append(encoded)
            url = {"url": _slot(len(media) - 1)}
        if image_detail:
            url["detail"] = image_detail
        return {"type": "image_url", "image_url": url}

    out: list[dict[str, Any]] = []
    for role, parts in iter_messages(request):
        content: list[dict[str, Any]] = []
        for part in parts:
            if part.kind == "text":
                content.append({"type": "text", "text": part.text})
            elif part.kind == "image":
                content.append(image_part(part.image))
            elif send_video_as == "frames":
                if not part.frames:
                    raise request_error(
                        request,
                        "video part has no frames; set send_video_as=video_url to send the file",
                    )
                content.extend(image_part(frame) for frame in part.frames)
            else:
                content.append(_video_url_part(request, part.path, video_url_scheme))
        if role != "user" and all(c["type"] == "text" for c in content):
            # System and assistant turns are plain strings in the OpenAI schema.
            out.append({"role": role, "content": "".join(c["text"] for c in content)})
        else:
            out.append({"role": role, "content": content})
    return out


def _video_url_part(request: ModelRequest, path: str | None, scheme: str) -> dict[str, Any]:
    if not path:
        raise request_error(request, "send_video_as=video_url but the video part has no path")
    file = Path(path)
    if not file.is_file():
        raise request_error(request, f"video file {path} does not exist")
    if scheme == "file":
        return {"type": "video_url", "video_url": {"url": file.resolve().as_uri()}}
    mime = _VIDEO_MIME.get(file.suffix.lower())
    if mime is None:
        raise request_error(request, f"video file {path} has an unknown container {file.suffix!r}")
    return {"type": "video_url", "video_url": {"url": data_url(file.read_bytes(), mime)}}


class OpenAIBackend(ApiBackend):
    """OpenAI-compatible chat completions via ``openai.AsyncOpenAI``.

    Configuration keys (a detector's ``model_args``; strings are accepted for numbers/bools):

    * ``model`` (required): the model name the server knows.
    * ``base_url``: the server, e.g. ``http://127.0.0.1:8000/v1``; default: the client's
      (``OPENAI_BASE_URL`` or api.openai.com).
    * ``api_key_env`` (``OPENAI_API_KEY``): the environment variable holding the key. If it is
      unset and ``base_url`` is given, the placeholder ``EMPTY`` is sent (what local vLLM or
      SGLang servers expect); without ``base_url`` a missing key is an error.
    * ``concurrency``, ``max_retries``, ``backoff_base_s``, ``backoff_max_s``,
      ``max_retry_after_s``, ``timeout_s``: the keys of every API backend
      (:class:`.retry.ApiBackend`).
    * ``image_format`` (``jpeg``) / ``jpeg_quality`` (90): how images are encoded.
    * ``image_detail`` (unset): OpenAI's ``detail`` (``low``/``high``/``auto``), e.g. ``low`` for
      RoboFAC's official evaluation.
    * ``send_video_as`` (``frames``): ``frames`` or ``video_url``; ``video_url_scheme``
      (``data``): ``data`` or ``file``; ``video_num_frames``: frames a video-decoding server
      should sample (``media_io_kwargs``); default: the number of frames the task sampled.
    * ``max_tokens_param`` (``max_tokens``): ``max_completion_tokens`` for OpenAI reasoning
      models, which refuse ``max_tokens``.
    * ``reasoning_effort`` (unset): passed through (OpenAI reasoning models).
    * ``extra_body`` (unset): extra request fields, e.g.
      ``{"chat_template_kwargs": {"enable_thinking": true}}`` for a vLLM-served Qwen3.

    Decoding settings come per request (:data:`.common.GENERATION_KEYS`); ``do_sample: false``
    sends ``temperature: 0``; ``top_k`` and ``repetition_penalty`` go in the body as extra fields
    (vLLM and SGLang read them). ``latency_s`` is the successful attempt's wall time.
    """

    encodes_images = True

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        api_key_env: str = "OPENAI_API_KEY",
        image_format: str = "jpeg",
        jpeg_quality: int | str = 90,
        image_detail: str | None = None,
        send_video_as: str = "frames",
        video_url_scheme: str = "data",
        video_num_frames: int | str | None = None,
        max_tokens_param: str = "max_tokens",
        reasoning_effort: str | None = None,
        extra_body: Mapping[str, Any] | str | None = None,
        **calls: Any,
    ) -> None:
        from .registry import require

        openai = require("openai", backend="openai", extra="openai")
        if not model:
            raise BackendError("the openai backend needs `model`")
        self.model = str(model)
        self.base_url = check_base_url(base_url, "openai")
        self.api_key_env = str(api_key_env)
        super().__init__(**calls)
        self.image_format = as_choice("image_format", image_format, ("jpeg", "png"))
        self.jpeg_quality = as_int("jpeg_quality", jpeg_quality)
        self.image_detail = (
            as_choice("image_detail", image_detail, ("low", "high", "auto"))
            if image_detail
            else None
        )
        self.send_video_as = as_choice("send_video_as", send_video_as, ("frames", "video_url"))
        self.video_url_scheme = as_choice("video_url_scheme", video_url_scheme, ("data", "file"))
        self.video_num_frames = (
            as_int("video_num_frames", video_num_frames) if video_num_frames is not None else None
        )
        self.max_tokens_param = as_choice(
            "max_tokens_param", max_tokens_param, ("max_tokens", "max_completion_tokens")
        )
        self.reasoning_effort = reasoning_effort
        self.extra_body = parse_mapping("extra_body", extra_body)
        # Frames travel as images in data: URLs; a video_url server gets the file instead,
        # and its frames, unsent, need no encoding ahead.
        if self.send_video_as == "frames":
            self.wire_image = (self.image_format, self.jpeg_quality, True)

        key = os.environ.get(self.api_key_env)
        if not key:
            if self.base_url is None:
                raise BackendError(
                    f"the openai backend reads its API key from ${self.api_key_env}, which is "
                    "not set (set it, or point base_url at a server that needs no key)"
                )
            log.info(
                "$%s is not set; sending the placeholder key to %s",
                self.api_key_env,
                public_url(self.base_url),
            )
            key = "EMPTY"
        self._openai = openai
        from openai.types.chat import ChatCompletion

        self._completion = ChatCompletion
        self._connect(key, thread_name="openai-backend")

    async def _make_client(self) -> Any:
        return self._openai.AsyncOpenAI(
            api_key=self._api_key,
            base_url=self.base_url,
            timeout=self.timeout_s,
            max_retries=0,
        )

    # -- requests ---------------------------------------------------------------------------

    def _prepare(self, request: ModelRequest) -> bytes:
        """The request body as the bytes every attempt posts (:func:`encode_body`)."""
        media: list[bytes] = []
        body = self._body(request, media)
        try:
            return encode_body(body, media)
        except (TypeError, ValueError) as exc:  # a NaN setting, a YAML date in extra_body
            raise request_error(request, f"the request body is not valid JSON: {exc}") from None

    def _body(self, request: ModelRequest, media: list[bytes] | None = None) -> dict[str, Any]:
        """The chat-completions body: messages, decoding settings and extra fields (images as
        slots of ``media`` when it is given, :func:`to_openai_messages`)."""
        generation = normalize_generation(request)
        reject_beams(request, generation, "openai")
        messages = to_openai_messages(
            request,
            image_format=self.image_format,
            jpeg_quality=self.jpeg_quality,
            image_detail=self.image_detail,
            send_video_as=self.send_video_as,
            video_url_scheme=self.video_url_scheme,
            media=media,
        )
        body: dict[str, Any] = {"model": self.model, "messages": messages}
        extra = dict(self.extra_body)
        if "max_new_tokens" in generation:
            body[self.max_tokens_param] = generation["max_new_tokens"]
        if generation.get("do_sample") is False:
            body["temperature"] = 0.0
        elif "temperature" in generation:
            body["temperature"] = generation["temperature"]
        for key in ("top_p", "seed", "stop"):
            if key in generation:
                body[key] = generation[key]
        for key in ("top_k", "repetition_penalty"):
            if key in generation:
                extra[key] = generation[key]
        if self.reasoning_effort:
            body["reasoning_effort"] = self.reasoning_effort
        if self.send_video_as == "video_url":
            frames = self.video_num_frames or _frame_count(request)
            if frames:
                media = extra.setdefault("media_io_kwargs", {})
                media.setdefault("video", {}).setdefault("num_frames", frames)
        # Sent as the client's ``extra_body`` would be: its keys at the top of the JSON body.
        return {**body, **extra}

    def _classify(self, exc: BaseException) -> ErrorInfo | None:
        openai = self._openai
        if isinstance(exc, openai.APITimeoutError):
            return ErrorInfo(True, f"timed out after {self.timeout_s:g}s")
        if isinstance(exc, openai.APIConnectionError):
            cause = exc.__cause__ or exc.__context__
            detail = f": {type(cause).__name__}: {cause}" if cause else ""
            return ErrorInfo(True, f"connection error{detail}")
        if isinstance(exc, openai.APIStatusError):
            status = exc.status_code
            message = f"HTTP {status}: {exc.message}"
            if status in (408, 409, 429) or status >= 500:
                return ErrorInfo(True, message, retry_after_s=_retry_after(exc))
            # A refused key or permission may be fixed before the next run; a 4xx about the
            # request itself (400, 404, 413, 422) will fail the same way again.
            return ErrorInfo(False, message, retry_next_run=status in (401, 403))
        if isinstance(exc, openai.APIResponseValidationError):
            return ErrorInfo(True, f"malformed response: {exc}")
        if isinstance(exc, openai.OpenAIError):
            # Any other complaint of the client library: no answer, and not worth repeating now.
            return ErrorInfo(False, f"{type(exc).__name__}: {exc}")
        return None

    async def _send(self, prepared: bytes) -> Any:
        # The body is final bytes (serialised once, in a worker thread, before its slot freed:
        # :meth:`_prepare`), so it is posted as it is. ``chat.completions.create`` would first
        # walk every part of it again against its typed schema, on the event loop, after the
        # slot freed (~30 ms a request with 32 frames, serial across the loop's calls; issue 19
        # measured each round starting ~70 ms late); ``post(body=...)`` would still serialise
        # it again on the loop at every attempt (issue 27). The client's default Content-Type
        # is JSON; the bytes are the ones it would write (tested).
        response = await self._client.post(
            "/chat/completions", cast_to=self._completion, content=prepared
        )
        if not getattr(response, "choices", None):
            raise MalformedResponse("the server returned no choices")
        # The client does not validate responses: a choice without a message arrives as None.
        message = getattr(response.choices[0], "message", None)
        if message is None:
            raise MalformedResponse("the server's first choice holds no message")
        # Nor does it check types: a list or number as ``content`` is a broken reply for this
        # sample (retried, then a failure), never a crash of the whole run.
        content = getattr(message, "content", None)
        if content is not None and not isinstance(content, str):
            raise MalformedResponse(
                f"the message content is {type(content).__name__}, not a string"
            )
        return response

    def _read(self, response: Any) -> Reply:
        message = response.choices[0].message
        field = None
        for name in ("reasoning_content", "reasoning"):
            value = getattr(message, name, None)
            if isinstance(value, str) and value.strip():
                field = value
                break
        usage = getattr(response, "usage", None)
        return Reply(
            text=message.content or "",
            reasoning=field,
            input_tokens=getattr(usage, "prompt_tokens", None),
            output_tokens=getattr(usage, "completion_tokens", None),
        )

    def describe(self) -> dict[str, Any]:
        """Settings for ``config.json``: no key, and the server URL without credentials."""
        return {
            "backend": "openai",
            "client": f"openai {self._openai.__version__}",
            "model": self.model,
            "base_url": public_url(self.base_url),
            "api_key_env": self.api_key_env,
            **self._call_settings(),
            "image_format": self.image_format,
            "jpeg_quality": self.jpeg_quality,
            "image_detail": self.image_detail,
            "send_video_as": self.send_video_as,
            "video_url_scheme": self.video_url_scheme,
            "video_num_frames": self.video_num_frames,
            "max_tokens_param": self.max_tokens_param,
            "reasoning_effort": self.reasoning_effort,
            "extra_body": redact_mapping(self.extra_body, self._secrets),
        }

    def _close_client(self, client: Any) -> Coroutine[Any, Any, Any]:
        return client.close()

    def _endpoint(self) -> str:
        return self.base_url or OPENAI_URL

    def _check_command(self) -> str:
        url = mask_url_credentials(self._endpoint()).rstrip("/")
        # The models list is the one route every OpenAI-compatible server (vLLM, SGLang) has.
        auth = f' -H "Authorization: Bearer ${self.api_key_env}"' if self.base_url is None else ""
        return f"curl{auth} {url}/models"


def encode_body(body: Mapping[str, Any], media: Sequence[bytes] = ()) -> bytes:
    """``body`` as JSON bytes, spelled as the openai client writes a JSON body (UTF-8, no
    ASCII escapes, no spaces, NaN refused), so posting these bytes sends what ``body=`` would.

    ``media``: the data URLs whose slots (:func:`_slot`) the body holds, spliced into the
    serialised body as they are. A data URL is ASCII that JSON writes unescaped, so the bytes
    are the same as serialising the body with the URLs in place, without the encoder scanning
    every base64 character and the copies of each URL as a str (issue 27: about a third of the
    JPEG encoding's own cost).
    """
    text = json.dumps(body, ensure_ascii=False, separators=(",", ":"), allow_nan=False).encode()
    if not media:
        return text
    return _SLOT.sub(lambda m: b'"' + media[int(m[1])] + b'"', text)


#: A slot's mark: a NUL (which JSON escapes, so no literal text can spell the escaped form by
#: accident) and a token drawn per process.
_TOKEN = secrets.token_hex(8)
_SLOT = re.compile(rb'"\\u0000' + _TOKEN.encode() + rb'-([0-9]+)\\u0000"')


def _slot(k: int) -> str:
    """The placeholder string of ``media[k]`` in a body (:func:`encode_body`)."""
    return f"\x00{_TOKEN}-{k}\x00"


def redact_mapping(value: Any, secrets: list[str | None]) -> Any:
    """A copy of a JSON-like value with secrets removed from every string in it."""
    if isinstance(value, Mapping):
        return {k: redact_mapping(v, secrets) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [redact_mapping(v, secrets) for v in value]
    if isinstance(value, str):
        return redact(value, secrets)
    return value


def _frame_count(request: ModelRequest) -> int | None:
    for _, parts in iter_messages(request):
        for part in parts:
            if part.kind == "video" and part.frames:
                return len(part.frames)
    return None


def _retry_after(exc: Any) -> float | None:
    response = getattr(exc, "response", None)
    return parse_retry_after(getattr(response, "headers", None))

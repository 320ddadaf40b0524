"""Pieces every backend shares: reading request content, encoding images, decoding settings and
configuration values.

A :class:`~failbench_hf.eval.backends.base.ModelRequest` holds OpenAI-style messages whose parts
are text, PIL images and videos (sampled frames plus an optional ``.mp4`` path). Each backend
turns those parts into its own wire format; the checks on them (is it a PIL image, does a video
have frames) and the image encoding are done here once, so a malformed request fails the same
way, with the sample named, whichever backend runs it.

Decoding settings come from the detector YAML as a ``generation`` mapping. The accepted keys are
:data:`GENERATION_KEYS`; an unknown key is an error rather than silently ignored, because a typo
such as ``temprature`` would otherwise change results without a trace.

Configuration values may arrive as strings (``--model-args concurrency=4``), so the coercion
helpers accept both the typed value and its string form.

Local engines (transformers, vLLM) take one set of decoding settings per call, so
:func:`run_by_generation` groups a batch by its normalized settings and puts the answers back in
request order.
"""

from __future__ import annotations

import base64
import functools
import io
import json
import logging
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from PIL import Image

from ..secrets import mask_url_credentials
from ..secrets import redact as _redact
from .base import BackendError, ModelRequest, ModelResult

#: Decoding settings a request's ``generation`` mapping may hold; None or absent = the default.
GENERATION_KEYS = {
    "max_new_tokens": "maximum generated tokens (alias: max_tokens)",
    "do_sample": "False = greedy decoding (temperature 0 for API backends)",
    "temperature": "sampling temperature",
    "top_p": "nucleus sampling mass",
    "top_k": "top-k sampling (sent as an extra field to OpenAI-compatible servers)",
    "seed": "sampling seed",
    "stop": "a stop string or list of stop strings",
    "repetition_penalty": "repetition penalty (transformers, vLLM, vLLM-served OpenAI API)",
    "num_beams": "beam count (transformers only; other backends accept only 1)",
}
_ALIASES = {"max_tokens": "max_new_tokens"}


def request_error(request: ModelRequest, what: str) -> ValueError:
    """A ValueError for a malformed request, naming the sample."""
    return ValueError(f"sample {request.sample_id!r}: {what}")


@dataclass(frozen=True)
class EncodedImage:
    """An image already in the form a backend sends it (:attr:`.base.Backend.wire_image`):
    the encoded file, its MIME type and how it was encoded. The runner encodes a wire backend's
    images ahead of it, in its worker processes (:mod:`failbench_hf.eval.prepare_pool`), with
    :func:`encode_image` itself, so the bytes are the ones the backend would have made;
    ``data_url`` is their ``data:`` URL when the backend sends one (:func:`image_data_url`)."""

    data: bytes
    mime: str
    format: str
    quality: int
    data_url: bytes | None = None

    @classmethod
    def of(
        cls, image: Image.Image, fmt: str, quality: int, *, with_url: bool = False
    ) -> EncodedImage:
        data, mime = encode_image(image, fmt, quality)
        url = data_url_bytes(data, mime) if with_url else None
        return cls(data, mime, fmt.lower(), int(quality), url)

    def encoded_as(self, fmt: str, quality: int) -> bool:
        """Whether these are the bytes :func:`encode_image` makes with ``fmt`` and ``quality``
        (PNG has no quality)."""
        fmt = fmt.lower()
        return self.format == fmt and (fmt == "png" or self.quality == int(quality))

    def image(self) -> Image.Image:
        """The decoded image (for a backend that asks for another encoding)."""
        image = Image.open(io.BytesIO(self.data))
        image.load()
        return image


#: What an image part may hold: a PIL image, or one encoded ahead for a wire backend.
AnyImage = Image.Image | EncodedImage


@dataclass(frozen=True)
class Part:
    """One checked content part of one message."""

    kind: str  # "text" | "image" | "video"
    text: str | None = None
    image: AnyImage | None = None
    frames: tuple[AnyImage, ...] = ()
    fps: float | None = None
    path: str | None = None
    # Where the sampled frames sit in the decoded clip (see base.py), for real timestamps.
    frame_indices: tuple[int, ...] | None = None
    source_fps: float | None = None
    source_frames: int | None = None

    def timestamps(self) -> list[float] | None:
        """Each frame's time in the clip, in seconds (index / stream rate); None if unknown."""
        if self.frame_indices is None or not self.source_fps:
            return None
        return [i / self.source_fps for i in self.frame_indices]


def iter_messages(request: ModelRequest) -> Iterator[tuple[str, list[Part]]]:
    """Yield ``(role, parts)`` for each message, checking every part.

    A plain string content counts as one text part. Raises ValueError naming the sample, the
    message and the part for anything the contract in ``base.py`` does not allow.
    """
    if not isinstance(request.messages, list) or not request.messages:
        raise request_error(request, "messages must be a non-empty list")
    for m_index, message in enumerate(request.messages):
        where = f"message {m_index}"
        if not isinstance(message, Mapping) or "role" not in message:
            raise request_error(request, f"{where} is not a mapping with a 'role'")
        role = message["role"]
        if role not in ("system", "user", "assistant"):
            raise request_error(request, f"{where} has unknown role {role!r}")
        content = message.get("content")
        if isinstance(content, str):
            yield role, [Part("text", text=content)]
            continue
        if not isinstance(content, list):
            raise request_error(request, f"{where} content must be a string or a list of parts")
        parts: list[Part] = []
        for p_index, raw in enumerate(content):
            parts.append(_check_part(request, f"{where} part {p_index}", raw))
        yield role, parts


def _check_part(request: ModelRequest, where: str, raw: Any) -> Part:
    if not isinstance(raw, Mapping):
        raise request_error(request, f"{where} is not a mapping")
    kind = raw.get("type")
    if kind == "text":
        if not isinstance(raw.get("text"), str):
            raise request_error(request, f"{where}: text part without a string 'text'")
        return Part("text", text=raw["text"])
    if kind == "image":
        image = raw.get("image")
        if not isinstance(image, AnyImage):
            raise request_error(
                request, f"{where}: image part needs a PIL image, got {type(image).__name__}"
            )
        return Part("image", image=image)
    if kind == "video":
        frames = raw.get("frames") or []
        bad = [i for i, f in enumerate(frames) if not isinstance(f, AnyImage)]
        if bad:
            raise request_error(request, f"{where}: video frames {bad[:5]} are not PIL images")
        path = raw.get("path")
        if not frames and not path:
            raise request_error(request, f"{where}: video part has neither frames nor a path")
        fps = raw.get("fps")
        indices = raw.get("frame_indices")
        if indices is not None and len(indices) != len(frames):
            raise request_error(
                request, f"{where}: {len(indices)} frame_indices for {len(frames)} frames"
            )
        source_fps = raw.get("source_fps")
        source_frames = raw.get("source_frames")
        return Part(
            "video",
            frames=tuple(frames),
            fps=float(fps) if fps is not None else None,
            path=str(path) if path else None,
            frame_indices=tuple(int(i) for i in indices) if indices is not None else None,
            source_fps=float(source_fps) if source_fps else None,
            source_frames=int(source_frames) if source_frames is not None else None,
        )
    raise request_error(request, f"{where} has unknown type {kind!r} (text, image or video)")


def encode_image(image: AnyImage, fmt: str = "jpeg", quality: int = 90) -> tuple[bytes, str]:
    """Encode a PIL image; returns ``(bytes, mime type)``. ``fmt`` is ``jpeg`` or ``png``.

    An :class:`EncodedImage` made with the same format and quality is returned as it is (the
    bytes this function made for it ahead); one made otherwise is decoded and encoded again."""
    fmt = fmt.lower()
    if isinstance(image, EncodedImage):
        if image.encoded_as(fmt, quality):
            return image.data, image.mime
        image = image.image()
    buffer = io.BytesIO()
    if fmt in ("jpeg", "jpg"):
        # JPEG has no alpha or palette; RGB is what every VLM was trained on anyway. A frame
        # that is RGB already (every decoded video frame) is saved as it is: ``convert("RGB")``
        # of an RGB image is a full copy (issue 27 profiled it at 20% of a C=64 run's samples),
        # and the encoder writes the same bytes from either.
        if image.mode != "RGB":
            image = image.convert("RGB")
        image.save(buffer, format="JPEG", quality=int(quality))
        return buffer.getvalue(), "image/jpeg"
    if fmt == "png":
        if image.mode not in ("RGB", "RGBA", "L", "LA"):
            image = image.convert("RGB")
        image.save(buffer, format="PNG")
        return buffer.getvalue(), "image/png"
    raise BackendError(f"image_format must be 'jpeg' or 'png', got {fmt!r}")


def data_url(payload: bytes, mime: str) -> str:
    """A ``data:`` URL holding ``payload`` base64-encoded."""
    return data_url_bytes(payload, mime).decode("ascii")


def data_url_bytes(payload: bytes, mime: str) -> bytes:
    """:func:`data_url` as ASCII bytes, for a body spliced together without a str copy."""
    return b"data:%s;base64,%s" % (mime.encode("ascii"), base64.b64encode(payload))


def image_data_url(image: AnyImage, fmt: str = "jpeg", quality: int = 90) -> bytes:
    """The ``data:`` URL of ``image`` encoded as ``fmt`` (:func:`encode_image`), as ASCII
    bytes: the one an :class:`EncodedImage` carries when it was made for this encoding."""
    if isinstance(image, EncodedImage) and image.data_url and image.encoded_as(fmt, quality):
        return image.data_url
    return data_url_bytes(*encode_image(image, fmt, quality))


def normalize_generation(request: ModelRequest) -> dict[str, Any]:
    """The request's decoding settings under canonical names, None values dropped.

    Raises ValueError naming the sample for an unknown key or a badly typed value.
    """
    out: dict[str, Any] = {}
    for key, value in dict(request.generation or {}).items():
        name = _ALIASES.get(key, key)
        if name not in GENERATION_KEYS:
            known = ", ".join(sorted([*GENERATION_KEYS, *_ALIASES]))
            raise request_error(request, f"unknown generation setting {key!r} (known: {known})")
        if value is None:
            continue
        try:
            if name in ("max_new_tokens", "top_k", "seed", "num_beams"):
                value = as_int(name, value)
            elif name in ("temperature", "top_p", "repetition_penalty"):
                value = as_float(name, value)
            elif name == "do_sample":
                value = as_bool(name, value)
            elif name == "stop":
                value = [value] if isinstance(value, str) else [str(s) for s in value]
        except BackendError as exc:
            raise request_error(request, str(exc)) from None
        out[name] = value
    return out


def run_by_generation(
    requests: Sequence[ModelRequest],
    run: Callable[[list[ModelRequest], dict[str, Any]], list[ModelResult]],
) -> list[ModelResult]:
    """One result per request, in order, calling ``run(group, generation)`` once per group of
    requests whose normalized decoding settings are equal (groups in order of first appearance).

    Every request's settings are checked before ``run`` is first called, so a bad setting fails
    the batch before any generation. ``run`` must return one result per request of its group.
    """
    settings = [normalize_generation(r) for r in requests]
    groups: dict[str, list[int]] = {}
    for index, generation in enumerate(settings):
        groups.setdefault(json.dumps(generation, sort_keys=True), []).append(index)
    results: list[ModelResult | None] = [None] * len(requests)
    for indices in groups.values():
        outputs = run([requests[i] for i in indices], settings[indices[0]])
        for i, result in zip(indices, outputs, strict=True):
            results[i] = result
    assert all(r is not None for r in results)
    return results  # type: ignore[return-value]


def reject_beams(request: ModelRequest, generation: Mapping[str, Any], backend: str) -> None:
    """API backends decode one sequence; refuse beam search instead of ignoring it."""
    if generation.get("num_beams", 1) != 1:
        raise request_error(request, f"num_beams > 1 is not supported by the {backend} backend")


def as_int(name: str, value: Any) -> int:
    """An int from an int or its string form; BackendError naming the key otherwise."""
    if isinstance(value, bool):
        raise BackendError(f"{name} must be an integer, got {value!r}")
    try:
        if isinstance(value, float) and not value.is_integer():
            raise ValueError
        return int(value)
    except (TypeError, ValueError):
        raise BackendError(f"{name} must be an integer, got {value!r}") from None


def as_float(name: str, value: Any) -> float:
    """A float from a number or its string form; BackendError naming the key otherwise."""
    if isinstance(value, bool):
        raise BackendError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise BackendError(f"{name} must be a number, got {value!r}") from None


def as_bool(name: str, value: Any) -> bool:
    """A bool from a bool or ``true/false/1/0/yes/no``; BackendError naming the key otherwise."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    if isinstance(value, str) and value.strip().lower() in ("true", "1", "yes", "on"):
        return True
    if isinstance(value, str) and value.strip().lower() in ("false", "0", "no", "off"):
        return False
    raise BackendError(f"{name} must be true or false, got {value!r}")


def as_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """One of ``choices`` (case-insensitive); BackendError naming the key otherwise."""
    text = str(value).strip().lower()
    if text not in choices:
        raise BackendError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return text


def as_positive(name: str, value: float) -> float:
    """``value`` if above zero; BackendError naming the key otherwise."""
    if not value > 0:
        raise BackendError(f"{name} must be above 0, got {value!r}")
    return value


# --- secrets -----------------------------------------------------------------------------------

# The one redaction is eval/secrets.py's; the backends mark a removed key "[REDACTED]" in their
# error strings (what their tests and users have seen), the run files "***".
redact = functools.partial(_redact, marker="[REDACTED]")
redact.__doc__ = """``text`` with every non-empty secret replaced by ``[REDACTED]`` and URL credentials
masked, for error strings that may echo a key (:func:`failbench_hf.eval.secrets.redact`)."""


class _MaskCredentials(logging.Filter):
    """Mask URL credentials in the records of the HTTP libraries the API backends drive.

    httpx logs every request URL at INFO (``HTTP Request: POST https://...?key=...``) and the
    client libraries log retries with the URL; a user who turns their logging on must not see a
    query key there either. The message is rendered, masked and frozen (``args`` cleared).
    """

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            text = record.getMessage()
        except Exception:  # a malformed record is the logging module's to report, not ours
            return True
        masked = mask_url_credentials(text)
        if masked != text:
            record.msg, record.args = masked, None
        return True


_MASK = _MaskCredentials()
# The loggers that may quote a request URL: the HTTP stack (httpx/httpcore, and the httpx2 /
# httpcore2 forks the current clients ship on) and the two client libraries. A logger's filter
# sees only records logged to that very logger, not its children's, so each is named.
_HTTP_LOGGERS = (
    *(f"{stack}{suffix}" for stack in ("httpx", "httpx2") for suffix in ("", "._client")),
    *(
        f"{core}.{part}"
        for core in ("httpcore", "httpcore2")
        for part in ("connection", "http11", "http2", "proxy", "socks")
    ),
    "openai",
    "openai._base_client",
    "google_genai._api_client",
    "google_genai.models",
)


def mask_http_logs() -> None:
    """Install the credential mask on the HTTP libraries' loggers (idempotent)."""
    for name in _HTTP_LOGGERS:
        logger = logging.getLogger(name)
        if _MASK not in logger.filters:
            logger.addFilter(_MASK)


def check_base_url(url: Any, backend: str) -> str | None:
    """``base_url`` checked: http(s), a host, a port in range, and no user name or password.

    Credentials in the URL are refused rather than stripped: the HTTP stack would send them as
    Basic auth (and echo them, base64, into error messages); an API key belongs in the variable
    named by ``api_key_env``. A query key (``?key=``) is kept, and masked in everything written.
    """
    mask_http_logs()
    if url is None or url == "":
        return None
    text = str(url)
    shown = mask_url_credentials(text)
    if "://" in text:
        scheme, _, rest = text.partition("://")
        authority = rest.split("/", 1)[0].split("?", 1)[0].split("#", 1)[0]
        if "@" in authority:
            # Not even the user name is quoted: a token is often given as one.
            raise BackendError(
                f"{backend} backend: base_url carries credentials (a user name or password"
                " before '@'); refused, since they would be sent as HTTP Basic auth and"
                " echoed into error messages. Give the URL without them and put the key in the"
                " environment variable named by api_key_env"
            )
    if any(ord(c) < 0x21 or ord(c) == 0x7F for c in text):
        # urlsplit silently drops tabs and newlines, so the URL checked would not be the one used.
        raise BackendError(
            f"{backend} backend: base_url {shown!r} holds a space or control character"
        )
    try:
        parts = urlsplit(text)
    except ValueError as exc:  # e.g. an unclosed IPv6 bracket
        raise BackendError(f"{backend} backend: base_url {shown!r}: {exc}") from None
    if parts.scheme not in ("http", "https"):
        raise BackendError(
            f"{backend} backend: base_url {shown!r} must start with http:// or https://"
        )
    if not parts.hostname:
        raise BackendError(f"{backend} backend: base_url {shown!r} has no host")
    try:
        port = parts.port
    except ValueError as exc:
        raise BackendError(f"{backend} backend: base_url {shown!r}: {exc}") from None
    if port == 0:
        raise BackendError(f"{backend} backend: base_url {shown!r}: port 0 is not a server port")
    return text


# --- what a server says it used ------------------------------------------------------------

#: The largest token count believed: far above any context window, far below where a float
#: stops holding whole numbers exactly.
MAX_TOKEN_COUNT = 10**12


def token_count(value: Any) -> int | None:
    """A server's token count as a whole number ``0 <= n <= MAX_TOKEN_COUNT``, or None when it
    is absent or cannot be used (``"lots"``, ``1e308``, ``-3``, ``true``, ``12.5``). A float
    that holds a whole number (``12.0``) is that number."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if isinstance(value, float):
        if not value.is_integer():  # NaN and the infinities are not integers either
            return None
        value = int(value)
    return value if 0 <= value <= MAX_TOKEN_COUNT else None


class UsageCheck:
    """Checks the token counts one backend's server returns, before they reach a record: a
    count that cannot be used is dropped (the record says null, the answer is kept) and said
    once per backend on stderr, not once per sample. The records' readers refuse anything but
    a whole number, so a written ``"lots"`` would make the run refuse its own file."""

    def __init__(self, backend: str) -> None:
        self.backend = backend
        self._said = False

    def __call__(self, field: str, value: Any) -> int | None:
        count = token_count(value)
        if count is None and value is not None and not self._said:
            self._said = True
            shown = repr(value)[:40]
            print(
                f"warning: {self.backend} backend: the server's {field} {shown} is not a token"
                f" count (a whole number from 0 to {MAX_TOKEN_COUNT}); unusable token counts are"
                " recorded as null (said once)",
                file=sys.stderr,
            )
        return count

"""The contract between the runner and a model backend.

The solver turns a sample into a :class:`ModelRequest`: chat messages whose content parts are
text, images and videos, plus decoding settings. A backend turns a batch of requests into one
:class:`ModelResult` per request, in order: either a :class:`ModelResponse` (the model's text,
with any reasoning trace kept apart) or a :class:`RequestFailure` (the call did not produce an
answer after its retries). A failure is never an answer: the runner records it apart, does not
write it to ``predictions.jsonl``, and asks again on the next run.

Content parts (dicts, as in OpenAI-style chat messages):

* ``{"type": "text", "text": str}``
* ``{"type": "image", "image": PIL.Image.Image}``
* ``{"type": "video", "frames": list[PIL.Image.Image], "fps": float | None, "path": str | None,
  "frame_indices": list[int] | None, "source_fps": float | None, "source_frames": int | None}``
  ``frames`` are the sampled frames (the paper's 32 evenly spaced); ``path`` is a real ``.mp4``
  on disk for video-native backends that want the clip itself (API servers). ``fps`` is the
  rate at which the sampled frames cover the clip; ``frame_indices`` are their positions in the
  decoded clip, ``source_fps`` its stream rate and ``source_frames`` its decoded frame count,
  so a local video processor can be told each frame's real timestamp (index / source_fps)
  instead of re-decoding the file or guessing a rate.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any


@dataclass
class ModelRequest:
    """One model call for one sample."""

    sample_id: str
    messages: list[dict[str, Any]]
    generation: Mapping[str, Any] = field(default_factory=dict)


@dataclass
class ModelResponse:
    """A model's answer. ``text`` is what the parser reads; ``reasoning`` a separate trace."""

    text: str
    reasoning: str | None = None
    latency_s: float | None = None
    input_tokens: int | None = None
    output_tokens: int | None = None
    attempts: int = 1


@dataclass
class RequestFailure:
    """A call that produced no answer after its retries; never scored, retried on the next run."""

    error: str
    attempts: int = 1
    retryable: bool = True


ModelResult = ModelResponse | RequestFailure


class BackendError(RuntimeError):
    """A backend that cannot run at all (missing library, bad configuration)."""


class Backend(ABC):
    """A model behind one interface: ``generate`` a batch, get one result per request."""

    #: How many requests the runner should hand over at once (a local batch, or API concurrency).
    batch_size: int = 1
    #: Whether the backend looks at the images and video frames of a request. One that does
    #: not (a baseline) gets requests without video frames, so the runner skips decoding them;
    #: everything recorded stays the same (:meth:`failbench_hf.eval.solver.Solver.prepare`).
    reads_pixels: bool = True
    #: Whether the backend's instances may send their images in one fixed encoding
    #: (:attr:`wire_image`): the runner then prepares its samples in worker processes, which
    #: encode the images too (:mod:`failbench_hf.eval.prepare_pool`). A class attribute, so the
    #: runner can start the workers before the backend is built.
    encodes_images: bool = False
    #: How this backend encodes every image it sends, as ``(format, quality, data_url)``
    #: (``("jpeg", 90, True)``: JPEG at quality 90 in ``data:`` URLs), or None when it sends
    #: images some other way (pixels to a local model, a video file). Images may then arrive
    #: already encoded so (:class:`.common.EncodedImage`); the bytes are the ones it would make.
    wire_image: tuple[str, int, bool] | None = None

    @abstractmethod
    def generate(self, requests: Sequence[ModelRequest]) -> list[ModelResult]:
        """One result per request, in the order given."""

    def size_threads(self, decode_threads: int) -> dict[str, Any] | None:
        """Share the CPU with the runner's ``decode_threads`` media decoders, if the backend
        computes on the CPU; returns what was chosen (recorded in ``config.json``) or None."""
        return None

    def describe(self) -> dict[str, Any]:
        """What to record in ``config.json`` about this backend; must hold no secret."""
        return {"backend": type(self).__name__}

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release clients, engines or pools."""

"""Input transforms with their own model call: the localize-then-crop pipeline (paper sec. 5.4).

``localize_crop``: before the detector sees a sample, a *localizer* (any detector YAML: its
backend, model and decoding settings) is shown ``localizer_frames`` frames spanning the episode
of each fixed camera view (4 evenly spaced frames; a start/end-frame view shows its two images)
and the task sentence, never the outcome, and returns one rectangle around the region that
settles whether the attempt worked. That view's frames are then rendered by ``render``:

* ``crop``: cut to the box at its own size (the paper's main configuration);
* ``mask``: keep the full frame, black out everything outside the box;
* ``upscale``: cut to the box and resize the cut back to the frame size.

Wrist and other moving cameras are sent whole (:func:`failbench_hf.eval.views.is_cropped_role`).

A recorded deviation: one box per fixed view, each from that view's own frames, where the paper
says the localizer "returns one rectangle" per sample (L466). On a one-fixed-view sample the two
are the same. They differ where a sample has several fixed cameras (ur5fail, armnetbench,
reassemble): a rectangle is in one image's pixel coordinates, and the same coordinates in
another camera's image frame some other part of the scene, so one rectangle would either crop
one view and leave the rest whole or cut the others at a place no one chose; the paper says
neither. A box per view crops every fixed camera to the region it shows of the decisive spot,
which is what "fixed cameras are cropped to that box" asks of each of them.
The detector then runs exactly as everywhere else: same prompt, frame budget and decoding; only
the field of view changes. A detector that takes the clip (``video_input: clip``) gets a clip
re-encoded from the rendered frames, never the uncropped original.

The localizer answers in JSON with named per-mille coordinates (0-1000, the scale Gemini and
Qwen-VL localizers use): ``{"x_min": .., "y_min": .., "x_max": .., "y_max": ..}``. Named keys
avoid the [ymin, xmin, ...] versus [xmin, ymin, ...] ambiguity of bare lists. An answer with no
usable box leaves that view whole, and says so in the record (``extra.localization``); a
localizer call that fails (a :class:`RequestFailure`) makes the sample pending, like any
failed request. Boxes are stored in ``RUN/localizations.jsonl`` as they are found, so a resumed
run never asks the localizer twice for the same view.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import PIL.Image

from .. import media
from ..media.reference import sample_source
from .backends.base import Backend, ModelRequest, ModelResponse, RequestFailure
from .backends.reasoning import split_reasoning
from .rundir import LocalizationStore
from .tasks import LOCALIZER_FIELDS, DetectorConfig, TransformConfig
from .views import ViewInput, is_cropped_role, transform_picture, transform_view

DEFAULT_LOCALIZER_PROMPT = (
    "The images are {num_frames} frames in chronological order, spanning one attempt by a robot"
    ' to carry out the task: "{instruction}". They come from the {view_name} camera.\n\n'
    "Find the one region of the image that decides whether the attempt worked: where the"
    " object, the contact or the final placement that the task is about can be seen. Return one"
    " rectangle around it, tight but containing all of it, in coordinates normalized to 0-1000"
    " of the image width (x) and height (y), with (0, 0) the top-left corner.\n"
    'Answer with JSON only: {{"x_min": <int>, "y_min": <int>, "x_max": <int>, "y_max": <int>}}'
)
__all__ = ["LOCALIZER_FIELDS", "LocalizeCrop", "parse_box"]
_KEYS = ("x_min", "y_min", "x_max", "y_max")
_NUMBER = r"(-?\d+(?:\.\d+)?)"
_BOX_RE = {k: re.compile(rf"[\"']?{k}[\"']?\s*[:=]\s*{_NUMBER}", re.IGNORECASE) for k in _KEYS}


class LocalizationFailed(RuntimeError):
    """The localizer's call produced no answer; the sample stays pending."""

    stage = "localize"

    def __init__(self, message: str, attempts: int):
        super().__init__(message)
        self.attempts = attempts


def parse_box(text: str) -> tuple[float, float, float, float] | None:
    """``(x_min, y_min, x_max, y_max)`` per mille from the localizer's answer, or None.

    Each key must appear exactly once with one number (after the reasoning trace is removed);
    a box with no area or outside 0-1000 is no box.
    """
    answer, _ = split_reasoning(text)
    values = []
    for key in _KEYS:
        found = {float(v) for v in _BOX_RE[key].findall(answer)}
        if len(found) != 1:
            return None
        values.append(found.pop())
    x0, y0, x1, y1 = values
    if not all(0 <= v <= 1000 for v in values) or x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


class LocalizeCrop:
    """One ``localize_crop`` transform bound to its localizer backend and the run's store."""

    def __init__(
        self,
        config: TransformConfig,
        localizer: DetectorConfig,
        backend: Backend,
        store: LocalizationStore,
        cache_dir: Path,
    ):
        self.config = config
        self.localizer = localizer
        self.backend = backend
        self.store = store
        self.cache_dir = cache_dir
        self.prompt = config.prompt or DEFAULT_LOCALIZER_PROMPT
        # Prefetch workers call the transform concurrently; local backends are not thread-safe.
        self._lock = threading.Lock()

    def _localizer_images(self, view: ViewInput) -> list[PIL.Image.Image]:
        if view.media == "frames":
            return [im for im in (view.start, view.end) if im is not None]
        if view.video is None:
            raise media.MediaError(f"view {view.name!r}: no video to show the localizer")
        sv = sample_source(view.video, self.config.localizer_frames, name=view.name)
        return [PIL.Image.fromarray(f) for f in sv.frames]

    def _ask(self, sample_id: str, instruction: str, view: ViewInput) -> dict[str, Any]:
        cached = self.store.get(sample_id, view.name)
        if cached is not None:
            return cached
        images = self._localizer_images(view)
        text = self.prompt.format(
            instruction=instruction.strip(), view_name=view.name, num_frames=len(images)
        )
        content: list[dict[str, Any]] = [{"type": "image", "image": im} for im in images]
        content.append({"type": "text", "text": text})
        request = ModelRequest(
            sample_id=sample_id,
            messages=[{"role": "user", "content": content}],
            generation=dict(self.localizer.generation),
        )
        with self._lock:
            (result,) = self.backend.generate([request])
        if isinstance(result, RequestFailure):
            raise LocalizationFailed(
                f"sample {sample_id!r}, view {view.name!r}: the localizer"
                f" {self.localizer.name!r} gave no answer ({result.error})",
                result.attempts,
            )
        if not isinstance(result, ModelResponse):
            raise TypeError(f"localizer backend returned {type(result).__name__}")
        box = parse_box(result.text)
        entry = {
            "sample_id": sample_id,
            "view": view.name,
            "box": list(box) if box else None,
            "units": "per_mille",
            "status": "localized" if box else "no usable box: view sent whole",
            "raw_output": result.text,
            "localizer": self.localizer.name,
        }
        self.store.put(entry)
        return entry

    def _clip_of(self, original: object, box, key: str) -> Path:
        """A clip re-encoded from every frame of the original, rendered like the frames.

        Frames are decoded, rendered and encoded one at a time, so memory does not grow with
        the clip's length.
        """
        source = media.video_source(original, name=key)
        fps = media.probe_video(source, name=key, decode=False).fps or 10.0
        frames = (
            transform_picture(f, box, self.config.render, "per_mille")
            for f in _iter_frames(source, key)
        )
        try:
            data = media.encode_video(frames, fps=fps)
        except ValueError as exc:
            if isinstance(exc, media.MediaError):
                raise
            raise media.MediaError(f"{key}: cannot re-encode the rendered clip ({exc})") from exc
        return media.materialize_video(data, self.cache_dir, f"{key}-{self.config.render}")

    def apply(
        self,
        sample_id: str,
        instruction: str,
        views: Sequence[ViewInput],
        clip_sources: Mapping[str, object] | None = None,
    ) -> tuple[list[ViewInput], dict[str, Path], dict[str, Any]]:
        """Render ``views``; returns (views, cropped clip paths by view, localization info)."""
        out: list[ViewInput] = []
        clips: dict[str, Path] = {}
        info: dict[str, Any] = {}
        for view in views:
            if not is_cropped_role(view.role):
                out.append(view)
                continue
            entry = self._ask(sample_id, instruction, view)
            box = entry["box"]
            info[view.name] = {"box": box, "status": entry["status"], "render": self.config.render}
            if box is None:
                out.append(view)
                continue
            rendered = transform_view(view, box, self.config.render, "per_mille")
            if clip_sources and view.name in clip_sources:
                clips[view.name] = self._clip_of(
                    clip_sources[view.name], box, f"sample {sample_id!r}, view {view.name!r}"
                )
            out.append(rendered)
        return out, clips, info


def _iter_frames(source: media.VideoSource, label: str):
    """Every frame of ``source`` as RGB uint8 (H, W, 3), decoded one at a time."""
    import io

    import av

    try:
        container = av.open(io.BytesIO(bytes(source)) if isinstance(source, bytes) else str(source))
    except (av.error.FFmpegError, OSError) as exc:
        raise media.MediaError(f"{label}: cannot open as video ({exc})") from exc
    with container:
        if not container.streams.video:
            raise media.MediaError(f"{label}: has no video stream")
        try:
            for frame in container.decode(container.streams.video[0]):
                yield frame.to_ndarray(format="rgb24")
        except av.error.FFmpegError as exc:
            raise media.MediaError(f"{label}: decoding failed ({exc})") from exc

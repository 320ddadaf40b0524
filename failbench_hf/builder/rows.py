"""Candidate -> dataset row: read each view's media, prove it decodes, and fill the schema.

A :class:`~failbench_hf.sources.base.Candidate` points at its media; a row (``schema.FEATURES``)
carries the bytes. This module is where the two meet, so it is also where broken media is caught:
every video is decoded to its last frame with :func:`failbench_hf.media.probe_video` and every
image is verified and fully loaded with PIL, before anything is written. A truncated mp4 thus
stops the build with an error naming the sample, the view and the file, instead of surfacing as
an unreadable row in a published dataset.

Media file names inside the dataset are derived from the sample id and the view name
(``rh20t--task_0001_user_0001_scene_0001__external.mp4``): stable across rebuilds, unique across
the whole dataset (so a consumer that writes videos out to a cache never collides), and free of
the builder machine's paths. A sample id that is not already a safe file name (roboreward's
``<clip>#<task>`` keys hold spaces and punctuation) is sanitised, cut to a bounded length and
given a short digest of the full id, since two ids can sanitise to the same text.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from typing import Any, TypeVar

from ..media import MediaError, open_image, probe_video
from ..schema import FRAME_POSITIONS
from ..sources.base import Candidate, MediaRef, SourceFormatError
from ..subsets import get

T = TypeVar("T")
R = TypeVar("R")


class MediaCheckError(ValueError):
    """Media of a selected sample that cannot be read or decoded.

    The message names the sample, the view (and frame position) and where the media came from.
    """

    def __init__(self, sample_id: str, where: str, media: str, reason: str):
        self.sample_id = sample_id
        self.where = where
        self.media = media
        self.reason = reason
        super().__init__(f"sample {sample_id!r}, {where} ({media}): {reason}")


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
# Longest sanitised sample id kept in a media file name (file systems cap names at 255 bytes).
_MAX_STEM = 120


def media_basename(sample_id: str, view: str, position: str | None = None) -> str:
    """The stable, dataset-unique file name stem for one view's media of ``sample_id``."""
    raw = sample_id.replace("/", "--", 1)
    stem = _UNSAFE.sub("_", raw)
    if stem != raw or len(stem) > _MAX_STEM:
        digest = hashlib.sha256(sample_id.encode("utf-8")).hexdigest()[:10]
        stem = f"{stem[:_MAX_STEM]}-{digest}"
    return f"{stem}__{view}" + (f"_{position}" if position else "")


def _read(ref: MediaRef, sample_id: str, where: str) -> bytes:
    try:
        data = ref.read_bytes()
    except (SourceFormatError, OSError, MediaError) as exc:
        raise MediaCheckError(
            sample_id, where, ref.describe(), f"cannot read media: {exc}"
        ) from exc
    except Exception as exc:  # a loader's own failure (a missing zip member is a KeyError...)
        raise MediaCheckError(
            sample_id, where, ref.describe(), f"cannot read media ({type(exc).__name__}: {exc})"
        ) from exc
    if not data:
        raise MediaCheckError(sample_id, where, ref.describe(), "the media is empty (0 bytes)")
    return bytes(data)


def _video_entry(ref: MediaRef, sample_id: str, view: str, check: bool) -> dict[str, Any]:
    where = f"view {view!r} video"
    data = _read(ref, sample_id, where)
    if check:
        try:
            probe_video(data, name=ref.describe())
        except MediaError as exc:
            raise MediaCheckError(sample_id, where, ref.describe(), str(exc)) from exc
    suffix = ref.suffix or ".mp4"
    return {"bytes": data, "path": media_basename(sample_id, view) + suffix}


def _image_suffix(data: bytes, ref: MediaRef, sample_id: str, where: str, check: bool) -> str:
    """The image's real format as a suffix; with ``check``, verify and decode it fully first."""
    try:
        with open_image(io.BytesIO(data), ref.describe()) as im:
            fmt = (im.format or "").lower()
            if check:
                im.verify()  # structure and checksums (PNG CRCs)
        if check:
            # verify() does not decode pixels; a truncated JPEG only fails on load().
            with open_image(io.BytesIO(data), ref.describe()) as im:
                im.load()
    except Exception as exc:  # PIL raises OSError, SyntaxError, ValueError... for bad files
        raise MediaCheckError(
            sample_id, where, ref.describe(), f"not a readable image ({type(exc).__name__}: {exc})"
        ) from exc
    return {"jpeg": ".jpg", "": ref.suffix or ".png"}.get(fmt, f".{fmt}")


def _frame_entry(
    ref: MediaRef, sample_id: str, view: str, position: str, check: bool
) -> dict[str, Any]:
    where = f"view {view!r} {position} frame"
    data = _read(ref, sample_id, where)
    suffix = _image_suffix(data, ref, sample_id, where, check)
    return {
        "view": view,
        "position": position,
        "image": {"bytes": data, "path": media_basename(sample_id, view, position) + suffix},
    }


def extra_json(candidate: Candidate) -> str:
    """``provenance.extra``: the candidate's attributes (and source camera names) as sorted JSON."""
    extra: dict[str, Any] = dict(candidate.attributes)
    cameras = {v.name: v.camera for v in candidate.views if v.camera}
    if cameras and "source_cameras" not in extra:
        extra["source_cameras"] = cameras
    try:
        return json.dumps(extra, sort_keys=True, ensure_ascii=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"sample {candidate.sample_id!r}: attributes are not JSON-serialisable ({exc})"
        ) from exc


def candidate_to_row(candidate: Candidate, *, check_media: bool = True) -> dict[str, Any]:
    """The schema row for ``candidate``, with every media's bytes read (and, by default, checked).

    Raises :class:`MediaCheckError` for media that is missing, empty or does not decode.
    """
    subset = get(candidate.subset)
    sid = candidate.sample_id
    videos: list[dict[str, Any]] = []
    frames: list[dict[str, Any]] = []
    for view in candidate.views:
        if view.media == "video":
            assert view.video is not None  # View.__post_init__ guarantees it
            videos.append(_video_entry(view.video, sid, view.name, check_media))
        else:
            refs = {"start": view.start_frame, "end": view.end_frame}
            for position in FRAME_POSITIONS:
                ref = refs[position]
                assert ref is not None
                frames.append(_frame_entry(ref, sid, view.name, position, check_media))
    return {
        "sample_id": sid,
        "subset": candidate.subset,
        "instruction": candidate.instruction,
        "label": int(candidate.label),
        "views": [{"name": v.name, "role": v.role, "media": v.media} for v in candidate.views],
        "videos": videos,
        "frames": frames,
        "provenance": {
            "source_dataset": subset.source,
            "source_split": candidate.split,
            "episode_id": candidate.episode_id,
            "raw_label": candidate.raw_label,
            "task": candidate.task,
            "robot": candidate.robot,
            "failure_type": candidate.failure_type,
            "failure_origin": subset.failure_origin,
            "rollout_generation": subset.rollout_generation,
            "domain": subset.domain,
            "extra": extra_json(candidate),
        },
    }


def ordered_map(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    workers: int = 1,
    window: int | None = None,
    executor: Executor | None = None,
) -> Iterator[R]:
    """``map(fn, items)`` on ``workers`` threads, in input order, with at most ``window`` in flight.

    The window bounds memory: rows carry their media bytes, and only ``window`` of them exist
    before the consumer (the parquet writer) takes them. ``workers <= 1`` runs inline. The first
    exception is raised in input order, as ``map`` would.
    """
    if workers <= 1 and executor is None:
        yield from map(fn, items)
        return
    window = window or max(2, 4 * workers)
    own = executor is None
    pool = executor or ThreadPoolExecutor(max_workers=workers, thread_name_prefix="failbench-row")
    pending: deque[Future] = deque()
    try:
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= window:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        for f in pending:
            f.cancel()
        if own:
            pool.shutdown(wait=True, cancel_futures=True)


def rows_for(
    candidates: Iterable[Candidate], *, workers: int = 1, check_media: bool = True
) -> Iterator[dict[str, Any]]:
    """Rows for ``candidates`` in order; media is read and checked on ``workers`` threads."""
    return ordered_map(
        lambda c: candidate_to_row(c, check_media=check_media), candidates, workers=workers
    )

"""Which frames a video view samples, remembered, so backends that read no pixels decode nothing.

A baseline (or any backend whose ``reads_pixels`` is False, :class:`.backends.base.Backend`)
answers without looking at the frames, yet its records carry the frames each view was shown
(``frame_indices``) and a clip that cannot be decoded is a failure, not an answer. Both come
from decoding: the indices are ``linspace`` over the *decoded* frame count, which container
metadata only estimates (:func:`failbench_hf.media.sample_video`). So the first pixel-free run
over a clip decodes it once, exactly as a model run would, and stores what it found: the
decoded count and rate, or the error. Later pixel-free runs read that instead of decoding
(the issue measured 7.7-8.6 s of a 12 s warm ``random`` run over the full build in decoding),
and their records are byte-identical to a decoding run's.

An entry is keyed by everything the outcome depends on: the clip's content (SHA-256 of its
bytes, so an edited file of the same size is a miss; for a reference to a user's file, the
digest of the packets its range reads, :func:`failbench_hf.media.reference.index_range`), the
frame count asked for, the longest-side limit, the decoded-size limit, and the view's label
(which error messages quote). Entries
are small JSON files under the media cache, written atomically; a damaged entry is a miss.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from .. import media
from ..atomic import write_json_atomic
from ..media.reference import VideoRange, index_range, sample_source

#: Bumped when what an entry means changes, so old entries are misses.
MEMO_SCHEME = 1


def _content_digest(source: media.VideoSource | VideoRange) -> str:
    if isinstance(source, VideoRange):  # a user's file read in place: its range's own digest
        digest = source.digest or index_range(source).digest
        return json.dumps([str(source.path), source.start_s, source.end_s, digest])
    if isinstance(source, str | Path):
        h = hashlib.sha256()
        with open(source, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    return hashlib.sha256(bytes(source)).hexdigest()


def _entry(
    cache_dir: Path, source: media.VideoSource | VideoRange, num_frames: int, max_side, label
) -> Path:
    parts = [MEMO_SCHEME, label, num_frames, max_side, media.max_decoded_bytes()]
    key = hashlib.sha256(json.dumps(parts).encode() + _content_digest(source).encode())
    digest = key.hexdigest()
    return cache_dir / "sampled" / digest[:2] / f"{digest}.json"


def sampled_indices(
    source: media.VideoSource | VideoRange,
    num_frames: int,
    *,
    max_side: int | None,
    name: str,
    cache_dir: Path,
) -> media.SampledVideo:
    """What :func:`failbench_hf.media.sample_video` gives for these arguments, with no frames
    (``frames`` is an empty (0, 0, 0, 3) array): from the memo, else by decoding once.

    Raises the same :class:`~failbench_hf.media.MediaError` a decode raised (remembered too).
    """
    try:
        path = _entry(cache_dir, source, num_frames, max_side, name)
    except OSError as exc:  # the path vanished: the decoding path reports it as it always did
        raise media.MediaError(f"{name}: cannot read the video ({exc})") from exc
    found = _read(path)
    if found is None:
        try:
            sv = sample_source(source, num_frames, max_side=max_side, name=name)
        except media.MediaError as exc:
            _write(path, {"error": str(exc)})
            raise
        found = {"n_frames": int(sv.n_frames), "fps": float(sv.fps)}
        _write(path, found)
    if "error" in found:
        raise media.MediaError(found["error"])
    n = int(found["n_frames"])
    return media.SampledVideo(
        frames=np.zeros((0, 0, 0, 3), dtype=np.uint8),
        indices=media.frame_indices(n, num_frames),
        n_frames=n,
        fps=float(found["fps"]),
    )


def _read(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if isinstance(data, dict) and (
        isinstance(data.get("error"), str)
        or (isinstance(data.get("n_frames"), int) and isinstance(data.get("fps"), int | float))
    ):
        return data
    return None


def _write(path: Path, data: dict) -> None:
    # A cache: a read-only or full cache costs the next run a decode, never this run's answer.
    try:
        write_json_atomic(path, data, durable=False)  # _read checks an entry
    except OSError:
        pass

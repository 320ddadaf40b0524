"""REASSEMBLE (reassemble2025): action segments of teleoperated NIST-board assembly recordings.

Release layout read here (the TU Wien record ``0ewrv-8cb44``: ``data.zip`` and ``splits.zip``
unpacked or kept as a zip in the source folder)::

    reassemble/
      data/2025-01-09-13-59-54.h5 ...       one HDF5 per recording
      splits.zip  (or splits/)              the official split
      poses/                                not read

Inside each recording (the authors' README and ``REASSEMBLE/io.py``):

* root datasets ``hama1``, ``hama2`` (fixed webcams) and ``hand`` (wrist D435i): each one
  encoded mp4 held as a byte blob (a numpy void scalar);
* ``timestamps/<camera>``: one timestamp per video frame, same clock as the segments;
* ``segments_info/<i>/``: ``start``, ``end``, ``success`` (bool), ``text`` (bytes) and
  ``low_level/<j>/`` (``Low_level`` in the README's drawing; both accepted) with the same keys.

One candidate per high-level segment whose ``text`` is not ``"No action."``. Each camera is cut
to the frames with ``start <= t <= end`` (frame *k* of a blob is ``timestamps/<cam>[k]``) by
:func:`failbench_hf.media.cut_clip` when the builder asks for the bytes. A segment for which a
camera has no frame in its interval (the README's "hand cam missing" recordings) cannot be shown
with all three views and is skipped with a warning.

Split [inferred: the record's ``splits.zip`` (1,094 bytes) was not opened by anyone we know of].
The most likely reading of a zip that small is one plain-text list per split: a member named
``test.txt`` (any folder inside the zip, or ``splits/test.txt`` when unpacked) holding one
recording name per line (``2025-01-09-13-59-54``, optionally with ``.h5``). Only recordings named
there are read. A splits file without ``test.txt``, or a test list naming no recording in
``data/``, is an error that says what was expected.

Label: the segment's ``success``. Failure type (``failure_type_of``): the ``text`` of the first
low-level skill, in temporal order, with ``success == False`` among the paper's eight types
(Align, Pull, Grasp, Twist, Approach, Lift, Release, Push). ``Nudge`` is a corrective touch the
paper's types leave out, so a failing Nudge is passed over and the next failing skill names the
type. A failed segment with no failing low-level skill among the eight gets ``unattributed``: it
stays in the pool but the per-type rule never draws it. A low-level skill name outside the nine
known ones is an error. The instruction is the high-level ``text`` (``"Pick round peg 1."``),
as the authors' own RLDS converter uses it; audio is never read (the operator narrates).

Evidence:

* ``segments_info`` with ``low_level``, ``start`` / ``end`` / ``success`` / ``text`` (text as
  bytes), the camera blobs and per-camera ``timestamps``: TUWIEN-ASL/REASSEMBLE@75e84bd
  ``REASSEMBLE/io.py`` ``load_segment_info`` [confirmed];
* the high- and low-level vocabularies (the eight failure types and ``Nudge``):
  ``scripts/labeling/check_high_level.py`` and ``check_low_level.py`` [confirmed];
* ``splits.zip`` exists (1,094 bytes, third-party find_string id 68312377996) [confirmed]; its
  contents, read here as a ``test.txt`` list of recordings: [GUESS].
"""

from __future__ import annotations

import io
import logging
import math
import os
import zipfile
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..media import cut_clip, probe_video
from .base import (
    LIBRARY_ERRORS,
    Candidate,
    LoadedMedia,
    SourceFormatError,
    View,
    library_errors,
    open_source_file,
    require_regular_file,
    unrecognised,
)

log = logging.getLogger(__name__)

SUBSET = "reassemble"
ROBOT = "Franka FR3"
IDLE_TEXT = "No action."
# The paper's failure types, and every low-level skill name the authors' labeling check accepts.
FAILURE_TYPES: tuple[str, ...] = (
    "Align", "Pull", "Grasp", "Twist", "Approach", "Lift", "Release", "Push",
)  # fmt: skip
PASSED_OVER: frozenset[str] = frozenset({"Nudge"})
UNATTRIBUTED = "unattributed"
# FailBench view -> (HDF5 blob, role).
CAMERAS: dict[str, tuple[str, str]] = {
    "external_1": ("hama1", "fixed"),
    "external_2": ("hama2", "fixed"),
    "wrist": ("hand", "wrist"),
}


def _text(value: Any, where: str = "") -> str:
    if isinstance(value, np.ndarray):
        value = value.item() if value.shape == () else value.tobytes()
    if isinstance(value, bytes | np.bytes_):
        try:
            return bytes(value).decode("utf-8").strip()
        except UnicodeDecodeError as exc:
            raise SourceFormatError(
                where, f"text {bytes(value)!r:.60} is not UTF-8 ({exc})"
            ) from exc
    return str(value).strip()


def _scalar(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.item() if value.shape == () else None
    return value.item() if isinstance(value, np.generic) else value


def _bool(value: Any, where: str) -> bool | None:
    """A ``success`` flag; any other value goes to :func:`~.base.unrecognised` (None: skip the
    segment, under ``sources check`` only)."""
    v = _scalar(value)
    if isinstance(v, bool) or (isinstance(v, int | float) and v in (0, 1)):
        return bool(v)
    unrecognised(where, "success", v, (False, True))
    return None


def _seconds(value: Any, name: str, where: str) -> float:
    """A segment's ``start`` / ``end``: a finite number of seconds, else an error."""
    v = _scalar(value)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise SourceFormatError(where, f"{name} {value!r:.40} is not a finite time in seconds")
    return float(v)


def _ordered(group: Any, where: str) -> list[str]:
    """A segment group's members in temporal order; they are named 0, 1, ... (HDF5 lists them
    alphabetically, which puts 10 before 2)."""
    names = list(group)
    bad = [n for n in names if not n.isdigit()]
    if bad:
        raise SourceFormatError(where, f"members {bad} are not segment indices 0, 1, ...")
    return sorted(names, key=int)


def _field(group: Any, name: str, where: str) -> Any:
    """The scalar ``name`` of a segment group, or an error naming the segment."""
    if name not in group:
        raise SourceFormatError(where, f"no {name!r} (a segment has start, end, success, text)")
    return group[name][()]


def skill_name(text: str, where: str) -> str | None:
    """A low-level skill's name as the labeling check spells it (``"Grasp"``).

    A name outside the nine known ones goes to :func:`~.base.unrecognised` (None: skip the
    segment, under ``sources check`` only).
    """
    name = text.strip().rstrip(".").strip().capitalize()
    if name not in FAILURE_TYPES and name not in PASSED_OVER:
        unrecognised(where, "low-level skill", text, FAILURE_TYPES + tuple(PASSED_OVER))
        return None
    return name


def failure_type_of(low_level: list[tuple[float, str, bool]]) -> str:
    """The failure type of a failed segment from its (start, skill, success) low-level list."""
    for _, name, ok in sorted(low_level, key=lambda x: x[0]):
        if not ok and name not in PASSED_OVER:
            return name
    return UNATTRIBUTED


# A split list is a few hundred names; a member claiming more is not the official split.
_MAX_SPLIT_BYTES = 1 << 20


def _split_text(data: bytes, where: str | Path) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SourceFormatError(where, f"the test split is not UTF-8 text ({exc})") from None


def _test_recordings(source_dir: Path) -> set[str]:
    zpath, folder = source_dir / "splits.zip", source_dir / "splits"
    if os.path.lexists(zpath):
        zf = open_source_file(zpath, zipfile.ZipFile, "splits zip")
        with zf, library_errors(zpath, "splits zip"):
            members = {Path(n).name: n for n in zf.namelist() if not n.endswith("/")}
            if "test.txt" not in members:
                raise SourceFormatError(
                    zpath,
                    f"expected a test.txt member listing recordings; has {sorted(members)}",
                )
            where = f"{zpath}:{members['test.txt']}"
            if zf.getinfo(members["test.txt"]).file_size > _MAX_SPLIT_BYTES:
                raise SourceFormatError(where, "is larger than a split list can be (1 MiB)")
            text = _split_text(zf.read(members["test.txt"]), where)
    elif os.path.lexists(folder / "test.txt"):
        path = folder / "test.txt"
        require_regular_file(path, "split list")
        with library_errors(path, "split list"):
            text, where = _split_text(path.read_bytes(), path), str(path)
    else:
        raise SourceFormatError(
            zpath, "missing: expected the official split as splits.zip (or splits/test.txt)"
        )
    names = {Path(line.strip()).name.removesuffix(".h5") for line in io.StringIO(text)}
    names.discard("")
    if not names:
        raise SourceFormatError(where, "the test split lists no recording")
    return names


def _open_h5(path: Path) -> h5py.File:
    """A recording opened for reading, after the regular-file check (a FIFO would block)."""
    require_regular_file(path, "HDF5 recording")
    try:
        return h5py.File(path, "r")
    except LIBRARY_ERRORS as exc:
        raise SourceFormatError(path, f"cannot open as HDF5 ({exc})") from exc


def _cut(h5_path: Path, blob: str, first: int, last: int, label: str) -> bytes:
    f = _open_h5(h5_path)
    with f, library_errors(h5_path, "HDF5 recording"):
        data = f[blob][()]
        raw = data.tobytes() if isinstance(data, np.void | np.ndarray) else bytes(data)
    fps = probe_video(raw, name=label, decode=False).fps
    if not fps:
        raise SourceFormatError(h5_path, f"{blob}: the video blob states no frame rate")
    # Frame k plays at k / fps inside the blob; cut by frame time, half a frame either side.
    return cut_clip(raw, (first - 0.5) / fps if first else 0.0, (last + 0.4) / fps, name=label)


def _read_recording(path: Path, stem: str, skipped: list[str]) -> Iterator[Candidate]:
    """The candidates of one recording; a damaged file is an error naming it."""
    f = _open_h5(path)
    # library_errors only wraps h5py's reading: a yield hands control to the caller, whose own
    # exceptions never come back in here.
    with f, library_errors(path, "HDF5 recording"):
        if "segments_info" not in f:
            raise SourceFormatError(path, "no segments_info group")
        stamps: dict[str, np.ndarray] = {}
        for _, (blob, _) in CAMERAS.items():
            if blob in f and f"timestamps/{blob}" in f:
                try:
                    stamps[blob] = np.asarray(f[f"timestamps/{blob}"][()], dtype=float)
                except (TypeError, ValueError) as exc:
                    raise SourceFormatError(
                        path, f"timestamps/{blob} is not an array of seconds ({exc})"
                    ) from exc
                if stamps[blob].ndim != 1:
                    raise SourceFormatError(path, f"timestamps/{blob} is not a 1-d array")
            else:
                stamps[blob] = np.empty(0)
        segs = f["segments_info"]
        for key in _ordered(segs, f"{path}: segments_info"):
            seg = segs[key]
            where = f"{path}: segments_info/{key}"
            text = _text(_field(seg, "text", where), where)
            if text == IDLE_TEXT:
                continue
            start = _seconds(_field(seg, "start", where), "start", where)
            end = _seconds(_field(seg, "end", where), "end", where)
            ok = _bool(_field(seg, "success", where), where)
            if ok is None:
                continue  # listed by `sources check`
            low_group = seg.get("low_level") or seg.get("Low_level")
            low: list[tuple[float, str, bool]] = []
            known = True  # every low-level skill name and flag recognised
            if low_group is not None:
                for j in _ordered(low_group, f"{where}/low_level"):
                    sub = low_group[j]
                    w = f"{where}/low_level/{j}"
                    skill = skill_name(_text(_field(sub, "text", w), w), w)
                    done = _bool(_field(sub, "success", w), w)
                    known = known and skill is not None and done is not None
                    low.append(
                        (_seconds(_field(sub, "start", w), "start", w), skill or "", bool(done))
                    )
            if not known:
                continue  # listed by `sources check`
            frames: dict[str, tuple[int, int]] = {}
            for blob, ts in stamps.items():
                idx = np.flatnonzero((ts >= start) & (ts <= end))
                if idx.size:
                    frames[blob] = (int(idx[0]), int(idx[-1]))
            if len(frames) < len(CAMERAS):
                skipped.append(f"{stem}/{key}")
                continue
            views = []
            for name, (blob, role) in CAMERAS.items():
                first, last = frames[blob]
                label = f"{path.name}:{blob}[{start:.3f},{end:.3f}]"
                media = LoadedMedia(partial(_cut, path, blob, first, last, label), label)
                views.append(View(name, role, "video", camera=blob, video=media))
            verb, _, obj = text.rstrip(".").partition(" ")
            yield Candidate(
                subset=SUBSET,
                source_key=f"{stem}/{key}",
                instruction=text,
                label=int(ok),
                raw_label=str(ok),
                task=text,
                robot=ROBOT,
                views=tuple(views),
                split="test",
                episode_id=stem,
                failure_type=None if ok else failure_type_of(low),
                attributes={
                    "recording": stem,
                    "segment": int(key),
                    "action": verb,
                    "object": obj,
                    "start": start,
                    "end": end,
                    "low_level": [[name, succ] for _, name, succ in low],
                },
            )


def read(source_dir: Path) -> Iterator[Candidate]:
    """Yield the action segments of the official test split's recordings."""
    source_dir = Path(source_dir)
    data_dir = source_dir / "data"
    if not data_dir.is_dir():
        raise SourceFormatError(data_dir, "missing: expected data/ with one .h5 per recording")
    files = {p.stem: p for p in sorted(data_dir.glob("*.h5"))}
    if not files:
        raise SourceFormatError(data_dir, "holds no .h5 recording")
    test = _test_recordings(source_dir)
    unknown = sorted(test - set(files))
    if len(unknown) == len(test):
        raise SourceFormatError(
            data_dir, f"none of the test split's recordings is here (e.g. {unknown[0]}.h5)"
        )
    if unknown:
        log.warning("reassemble: %d test recordings missing from data/: %s", len(unknown), unknown)
    skipped: list[str] = []
    for stem in sorted(test & set(files)):
        path = files[stem]
        yield from _read_recording(path, stem, skipped)
    if skipped:
        log.warning(
            "reassemble: %d segments skipped: a camera has no frame in the segment (first: %s)",
            len(skipped),
            skipped[0],
        )

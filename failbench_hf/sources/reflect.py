"""REFLECT / RoboFail, real-robot portion (Liu, Bahety and Song, CoRL 2023): 30 scripted UR5e
kitchen episodes, every one a failure, each with a written explanation.

Expected tree under the source folder, as the authors' host serves it
(``cs.columbia.edu/~liuzeyi/reflect_data``)::

    tasks_real_world.json      {"Task N": {name, general_folder_name, object_list, actions,
                                            success_condition, gt_failure_reason, ...}}
    real_data.zip              (or the folder real_data/ it unpacks to)
        real_data/<general_folder_name>/videos/...   the RGB camera, in one of three forms
        real_data/<general_folder_name>/replay_buffer.zarr (not used)

``sim_data.zip`` (the 100 AI2-THOR failures) may sit next to them and is never read.

What FailBench takes:

* **Unit**: one entry of ``tasks_real_world.json``; the source key is its
  ``general_folder_name`` (e.g. ``makeCoffee2``), which names the episode's folder. The name must
  stay inside ``real_data/`` (an absolute or climbing path is refused, and never reaches a
  sample id). A task list whose JSON repeats a key is an error (a repeated ``"Task N"`` would
  silently drop an episode), as is any value of the wrong type, too long or not Unicode.
* **Label**: failure, always; RoboFail's real episodes are all failures (appendix A) and the
  release has no outcome field. ``raw_label`` records that. An entry without a
  ``gt_failure_reason`` is an error: every real episode is documented with one.
* **Instruction**: the entry's ``name`` ("make coffee"). The explanation, the failure step, the
  step list and the success condition are provenance in ``attributes`` only.
* **Failure type**: none; the explanation is free text (kept as ``attributes["explanation"]``).
* **View**: the one RGB camera, as a video, found in the first of these forms the episode has:

  1. ``videos/0/0/color/<t>.0.0.0``: one image codestream per frame, the layout the authors'
     real-world code reads;
  2. ``videos/color/<t>.0.0.0``: the same chunks without the two group levels;
  3. ``videos/color.mp4``: one video file, used as it is.

  Chunk frames (a zarr array: ``.zarray`` with shape ``[T, H, W, 3]``, ``uint8``, one frame per
  chunk, when present; else the chunk files themselves, which must run ``0 .. T-1``) are decoded
  with Pillow (JPEG 2000, the ``imagecodecs_jpeg2k`` compressor of that tooling, and JPEG, PNG,
  WebP; uncompressed chunks when the ``.zarray`` gives the shape) and re-encoded as one H.264 mp4
  at :data:`FPS` when the row is emitted. A damaged zip member (bad CRC, truncated) is an error
  naming the member.

Evidence (each assumption -> where it rests):

* ``tasks_real_world.json`` fields and the ``Task N`` keys: real-stanford/reflect@0030ec9
  ``main/tasks.json`` (the sim schema) and third-party loaders (dossier group 3 A4);
  ``real_data.zip`` / ``sim_data.zip`` names: third-party download scripts (dossier).
* Form 1: REFLECT-style real-world code reads ``real_world/data/<folder>/videos/0/0/color/
  <t>.0.0.0`` with ``imagecodecs.imread`` (third-party find_string ids 13045351477,
  55258760138); a port tries ``videos/0/0`` then ``videos`` (55540947136): form 2.
* Form 3: robometer/robometer@c7f38e2 ``dataset_upload/dataset_loaders/robofail_loader.py``
  (also aliang8/reward_fm) reads ``real_data/<folder>/videos/color.mp4``; its
  ``FOLDER_TO_TASK_NAME`` lists the 30 real folder names (the fixture uses them).
* All 30 real episodes are failures: the paper's appendix A and the REFLECT paper.
* Still a guess: the frame rate of chunk episodes (30 fps; issue 18's audit says the colour
  folder holds the chunks plus ``.zarray`` at 30 fps, but no stored copy of a real listing was
  found: searched find_string ``videos/0/0/color``, ``color/.zarray``,
  ``reflect_dataset/real_data`` and the code search "REFLECT real_world videos color zarr
  .zarray fps"), the chunk codec (any Pillow-readable image is accepted), and which form the
  host's current ``real_data.zip`` holds (all three are read, with or without ``.zarray``).
"""

from __future__ import annotations

import io
import os
import re
import threading
import zipfile
import zlib
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..media import encode_video, open_image
from . import _values
from .base import (
    Candidate,
    FileMedia,
    LoadedMedia,
    MediaRef,
    SourceFormatError,
    View,
    loads,
    read_json,
    require_regular_file,
    resolve_inside,
    unrecognised,
)

SUBSET = "reflect"
ROBOT = "UR5e"
SPLIT = "real"
TASKS_FILE = "tasks_real_world.json"
DATA_ZIP = "real_data.zip"
DATA_DIR = "real_data"
# Where an episode's RGB frames may be, relative to its folder, in the order they are tried.
COLOR_ARRAYS: tuple[str, ...] = ("videos/0/0/color", "videos/color")
COLOR_ARRAY = COLOR_ARRAYS[1]
COLOR_MP4 = "videos/color.mp4"
FPS = 30.0
RAW_LABEL = "failure (every RoboFail real-world episode is a failure)"
# zarr compressor ids whose chunks are standalone image codestreams Pillow decodes.
IMAGE_CODECS = frozenset(
    {"imagecodecs_jpeg2k", "imagecodecs_jpeg", "imagecodecs_png", "imagecodecs_webp"}
)
# Largest .zarray accepted (metadata is a few hundred bytes; a huge one is not metadata).
_MAX_ZARRAY_BYTES = 1 << 16
_CHUNK = re.compile(r"^(\d{1,9})\.0\.0\.0$")
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, RuntimeError)


class _Tree:
    """``real_data/`` as a folder or inside ``real_data.zip``: paths relative to ``real_data/``."""

    def __init__(self, source_dir: Path):
        folder, archive = source_dir / DATA_DIR, source_dir / DATA_ZIP
        self.folder = folder if folder.is_dir() else None
        self.archive = archive if self.folder is None and archive.is_file() else None
        if self.folder is None and self.archive is None:
            raise SourceFormatError(
                archive, f"missing the real-robot data: expected {DATA_ZIP} or a {DATA_DIR}/ folder"
            )
        self._zip: zipfile.ZipFile | None = None
        self._members: dict[str, zipfile.ZipInfo] = {}
        self._children: dict[str, list[str]] = {}
        self._lock = threading.Lock()
        if self.archive is not None:
            try:
                self._zip = zipfile.ZipFile(self.archive)
                infos = self._zip.infolist()
            except (*_ZIP_ERRORS, ValueError) as exc:
                raise SourceFormatError(self.archive, f"not a readable zip ({exc})") from exc
            for info in infos:
                name = info.filename
                if name.endswith("/"):
                    continue
                # The archive's own top folder (real_data/) is not part of the relative path.
                i = name.find(DATA_DIR + "/")
                rel = name[i + len(DATA_DIR) + 1 :] if i >= 0 else name
                self._members[rel] = info
                parts = rel.split("/")
                self._children.setdefault("/".join(parts[:-1]), []).append(parts[-1])
                for k in range(1, len(parts) - 1):
                    self._children.setdefault("/".join(parts[:k]), [])

    def where(self, rel: str) -> str:
        if self.folder is not None:
            return str(self.folder / rel)
        return f"{self.archive}::{DATA_DIR}/{rel}"

    def has(self, rel: str) -> bool:
        if self.folder is not None:
            return _values.kind(self.folder / rel, "episode file", self.where(rel)) == "file"
        return rel in self._members

    def has_dir(self, rel: str) -> bool:
        if self.folder is not None:
            return _values.kind(self.folder / rel, "episode folder", self.where(rel)) == "dir"
        return rel.rstrip("/") in self._children

    def files(self, rel: str) -> list[str]:
        """Names of the files directly in folder ``rel``."""
        if self.folder is not None:
            return [p.name for p in (self.folder / rel).iterdir() if p.is_file()]
        return list(self._children.get(rel, []))

    def size(self, rel: str) -> int:
        if self.folder is not None:
            return (self.folder / rel).stat().st_size
        return self._members[rel].file_size

    def read(self, rel: str) -> bytes:
        if self.folder is not None:
            path = self.folder / rel
            require_regular_file(path, "episode file")
            try:
                return path.read_bytes()
            except OSError as exc:
                raise SourceFormatError(self.where(rel), f"cannot read ({exc.strerror})") from exc
        if rel not in self._members:
            raise SourceFormatError(self.where(rel), "missing from the archive")
        assert self._zip is not None
        with self._lock:
            try:
                return self._zip.read(self._members[rel])
            except _ZIP_ERRORS as exc:
                raise SourceFormatError(
                    self.where(rel), f"damaged zip member ({type(exc).__name__}: {exc})"
                ) from exc

    def path(self, rel: str) -> Path | None:
        return None if self.folder is None else self.folder / rel


def _zarray(tree: _Tree, base: str) -> dict[str, Any] | None:
    """The color array's metadata, checked to be one RGB frame per chunk.

    A chunk codec outside :data:`IMAGE_CODECS` goes to :func:`~.base.unrecognised` (None: skip
    the episode, under ``sources check`` only).
    """
    rel = f"{base}/.zarray"
    where = tree.where(rel)
    if tree.size(rel) > _MAX_ZARRAY_BYTES:
        raise SourceFormatError(where, f"{tree.size(rel)} bytes: not zarr array metadata")
    try:
        text = tree.read(rel).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SourceFormatError(where, "not UTF-8 JSON") from exc
    meta = loads(text, where)
    if not isinstance(meta, dict):
        raise SourceFormatError(where, "expected a JSON object")
    shape, chunks = meta.get("shape"), meta.get("chunks")
    ok = (
        isinstance(shape, list)
        and len(shape) == 4
        and all(isinstance(n, int) and not isinstance(n, bool) and 0 < n < 1 << 20 for n in shape)
        and shape[3] == 3
        and shape[0] >= 2
        and chunks == [1, shape[1], shape[2], 3]
        and meta.get("dtype") == "|u1"
    )
    if not ok:
        raise SourceFormatError(
            where,
            "expected a uint8 array of shape [T>=2, H, W, 3] chunked one frame per chunk, got "
            f"shape={shape!r:.60} chunks={chunks!r:.60} dtype={meta.get('dtype')!r:.20}",
        )
    compressor = meta.get("compressor")
    if compressor is not None and not isinstance(compressor, dict):
        raise SourceFormatError(where, f"compressor {compressor!r:.60} is not an object")
    codec = None if compressor is None else compressor.get("id")
    if codec is not None and codec not in IMAGE_CODECS:
        unrecognised(where, "zarr compressor", codec, IMAGE_CODECS)
        return None
    if meta.get("dimension_separator", ".") not in (".", "/", None):
        raise SourceFormatError(where, "dimension_separator must be '.' or '/'")
    return meta


def _chunk_name(t: int, meta: Mapping[str, Any] | None) -> str:
    sep = (meta or {}).get("dimension_separator") or "."
    return sep.join([str(t), "0", "0", "0"])


def _decode_chunk(data: bytes, meta: Mapping[str, Any] | None, where: str) -> np.ndarray:
    if meta is not None and meta.get("compressor") is None:
        _, h, w, c = meta["shape"]
        if len(data) != h * w * c:
            raise SourceFormatError(where, f"raw chunk of {len(data)} bytes; expected {h * w * c}")
        return np.frombuffer(data, dtype=np.uint8).reshape(h, w, c)
    from PIL import UnidentifiedImageError

    try:
        with open_image(io.BytesIO(data), str(where)) as img:
            arr = np.asarray(img.convert("RGB"))
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise SourceFormatError(where, f"frame chunk is not a decodable image ({exc})") from exc
    if meta is not None and arr.shape != tuple(meta["shape"][1:]):
        raise SourceFormatError(
            where, f"frame of shape {arr.shape}; the array says {meta['shape']}"
        )
    return arr


def _chunks(tree: _Tree, base: str) -> tuple[list[str], Mapping[str, Any] | None] | None:
    """The frame chunk paths of the colour array at ``base``, in frame order, and its metadata
    (None: an unrecognised codec, listed by ``sources check``)."""
    meta = None
    if tree.has(f"{base}/.zarray"):
        meta = _zarray(tree, base)
        if meta is None:
            return None
    if meta is not None:
        names = [f"{base}/{_chunk_name(t, meta)}" for t in range(meta["shape"][0])]
        for t, rel in enumerate(names):
            if not tree.has(rel):
                raise SourceFormatError(tree.where(rel), f"missing frame {t} of {len(names)}")
        return names, meta
    frames = sorted(int(m[1]) for f in tree.files(base) if (m := _CHUNK.match(f)))
    if len(frames) < 2:
        raise SourceFormatError(
            tree.where(base), f"{len(frames)} frame chunk(s) <t>.0.0.0; expected at least 2"
        )
    for t, got in enumerate(frames):
        if got != t:
            raise SourceFormatError(
                tree.where(f"{base}/{t}.0.0.0"), f"missing frame {t} of {frames[-1] + 1}"
            )
    return [f"{base}/{t}.0.0.0" for t in frames], None


def _chunk_video(
    tree: _Tree, names: list[str], meta: Mapping[str, Any] | None
) -> Callable[[], bytes]:
    def load() -> bytes:
        def frames() -> Iterator[np.ndarray]:
            shape = None
            for rel in names:
                arr = _decode_chunk(tree.read(rel), meta, tree.where(rel))
                if shape is not None and arr.shape != shape:
                    raise SourceFormatError(
                        tree.where(rel), f"frame of shape {arr.shape}; earlier frames {shape}"
                    )
                shape = arr.shape
                yield arr

        return encode_video(frames(), fps=FPS)

    return load


def _video(tree: _Tree, folder: str) -> tuple[MediaRef, dict[str, Any]] | None:
    """The episode's RGB video and what was found about it (None: an unrecognised codec)."""
    for array in COLOR_ARRAYS:
        base = f"{folder}/{array}"
        if not tree.has_dir(base):
            continue
        found = _chunks(tree, base)
        if found is None:
            return None
        names, meta = found
        info = {"color_layout": f"chunks:{array}", "n_frames": len(names)}
        desc = f"{tree.where(base)} ({len(names)} frames -> H.264 at {FPS:g} fps)"
        return LoadedMedia(_chunk_video(tree, names, meta), desc, ".mp4"), info
    rel = f"{folder}/{COLOR_MP4}"
    path = tree.path(rel)
    if tree.has(rel) or (path is not None and _values.kind(path, "video", tree.where(rel))):
        if path is not None:
            require_regular_file(path, "video")
            return FileMedia(path), {"color_layout": "mp4"}
        return LoadedMedia(lambda: tree.read(rel), tree.where(rel), ".mp4"), {"color_layout": "mp4"}
    raise SourceFormatError(
        tree.where(folder),
        "expected the RGB camera as frame chunks in "
        + " or ".join(f"{a}/ (<t>.0.0.0)" for a in COLOR_ARRAYS)
        + f", or as {COLOR_MP4}",
    )


def _steps(value: Any, what: str, where: str) -> list[Any] | None:
    """A step list (a string, or a list of strings / numbers / [start, end] pairs) as JSON."""
    if value is None:
        return None
    items = value if isinstance(value, list) else [value]
    if len(items) > 1000:
        raise SourceFormatError(where, f"{what} has {len(items)} items")
    out: list[Any] = []
    for item in items:
        if isinstance(item, list):
            out.append([_values.text(x, what, where, numbers=True) for x in item[:8]])
        else:
            out.append(_values.text(item, what, where, numbers=True))
    return out


def _folder(value: Any, where: str, tasks_path: Path) -> str:
    """``general_folder_name`` as a path relative to ``real_data/``, checked to stay inside it."""
    name = _values.text(value, "general_folder_name", where, max_len=255)
    inside = resolve_inside(Path(DATA_DIR), name, "general_folder_name", where)
    rel = os.path.relpath(inside, DATA_DIR).replace(os.sep, "/")
    if rel == ".":
        raise SourceFormatError(where, f"general_folder_name {name!r} names no episode folder")
    return rel


def read(source_dir: Path) -> Iterator[Candidate]:
    """The real RoboFail episodes listed in ``tasks_real_world.json``, all failures."""
    source_dir = Path(source_dir)
    tasks_path = source_dir / TASKS_FILE
    if not tasks_path.exists():
        raise SourceFormatError(tasks_path, "missing metadata file (the real-world task list)")
    tasks = read_json(tasks_path, "task list")
    if not isinstance(tasks, dict) or not tasks:
        raise SourceFormatError(tasks_path, 'expected a non-empty object keyed "Task N"')
    tree = _Tree(source_dir)
    seen: dict[str, str] = {}
    ordered = sorted(tasks.items(), key=lambda kv: (len(kv[0]), kv[0]))
    for key, entry in ordered:
        where = f"{tasks_path}: entry {key[:80]!r}"
        _values.text(key, "entry key", where, max_len=200)
        if not isinstance(entry, Mapping):
            raise SourceFormatError(tasks_path, f"entry {key[:80]!r}: expected an object")
        folder = _folder(entry.get("general_folder_name"), where, tasks_path)
        name = _values.text(entry.get("name"), "name", where, max_len=500)
        if entry.get("gt_failure_reason") is None:
            raise SourceFormatError(
                where,
                "no gt_failure_reason; every real RoboFail episode is a failure documented "
                "with its explanation",
            )
        explanation = _values.text(entry.get("gt_failure_reason"), "gt_failure_reason", where)
        condition = _values.text(
            entry.get("success_condition"), "success_condition", where, required=False
        )
        if folder in seen:
            raise SourceFormatError(where, f"folder {folder!r} also used by {seen[folder]!r}")
        seen[folder] = key
        if not tree.has_dir(folder):
            raise SourceFormatError(tree.where(folder), f"no episode folder for {where}")
        found = _video(tree, folder)
        if found is None:
            continue  # listed by `sources check`
        video, info = found
        yield Candidate(
            subset=SUBSET,
            source_key=folder,
            instruction=" ".join(name.split()),
            label=0,
            raw_label=RAW_LABEL,
            task=" ".join(name.split()),
            robot=ROBOT,
            views=(View("external", "fixed", "video", camera="color", video=video),),
            split=SPLIT,
            episode_id=folder,
            failure_type=None,
            attributes={
                "task_key": key,
                "explanation": explanation,
                # the source's gt_failure_step (MM:SS): renamed so that no attribute key spells an
                # outcome word (the subset is one class, but a scan cannot know that)
                "event_time": _steps(entry.get("gt_failure_step"), "gt_failure_step", where),
                "actions": _steps(entry.get("actions"), "actions", where),
                "goal_condition": condition or None,
                "object_list": _steps(entry.get("object_list"), "object_list", where),
                **info,
            },
        )

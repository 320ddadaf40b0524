"""FailBench inside lmms-eval and lm-eval: the functions their task YAMLs call by ``!function``.

``tasks/lmms_eval/`` (lmms-eval's own format) and ``tasks/lm_eval/`` (lm-eval's) hold only YAML;
every hook they name lives here and calls the package, so a harness run and ``failbench eval``
share one implementation of each rule:

* **Docs.** :func:`process_docs` writes each row's embedded videos and start/end images once
  into a cache folder named by the dataset's content fingerprint (``$FAILBENCH_CACHE/harness/
  <fingerprint>/``, every file written atomically under a name holding its content hash), with
  a record of what was written that later runs trust instead of reading the media again, and
  replaces the byte columns by file paths. Docs then carry no media bytes, so ``--log_samples``
  (lm-eval logs the whole doc) never writes video into the logs, and video-native models get
  real files decord reads (an AV1 clip, or one of a width decord cannot return, as a lossless
  H.264 copy). Only bytes the dataset holds become files: a path-only entry is an error.
* **Request.** The views, frame sampling (``failbench_hf.media``: 32 evenly spaced frames per
  video view), view headers and prompt come from :class:`failbench_hf.eval.solver.Solver` over
  the ``failbench`` task (``tasks/failbench.yaml``, or ``$FAILBENCH_HARNESS_TASK``), exactly
  what ``failbench eval`` sends. In lmms-eval, ``video_input: clip`` (the default) passes each
  video view as its file path (the model samples it, e.g. ``--model_args max_num_frames=32``);
  ``video_input: frames`` passes the 32 sampled frames as images, for image-only models. lm-eval
  has no video, so it always gets the frames, with one ``<image>`` placeholder per image.
* **Score.** :func:`process_results` parses the answer with the task's parser
  (``failbench_hf.eval.parsing``) and returns one record per doc (sample id, subset, label,
  prediction) under the keys :func:`slice_filter` found ``score`` gives over the docs asked;
  the aggregations call :func:`failbench_hf.scoring.score` on those records, so
  every number equals ``failbench score`` on the same answers.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import logging
import math
import os
import stat
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import PIL.Image

from . import media
from .atomic import write_bytes_atomic, write_json_atomic
from .scoring import INVALID, mean_over_subsets, score

log = logging.getLogger(__name__)

#: Our task whose prompt, parser, views and frame count the harness tasks use.
TASK = "failbench"
VIDEO_INPUTS = ("clip", "frames")
_CACHE_SUBDIR = "harness"


class HarnessError(ValueError):
    """A doc or a task option the harness hooks cannot use; the message names which."""


# --- docs: media bytes -> files, once ------------------------------------------------------------


#: The record of what :func:`process_docs` wrote into a media folder (see :class:`_MediaRecord`).
RECORD_FILE = "media.json"
_RECORD_SCHEME = 1


def media_cache_dir(fingerprint: str) -> Path:
    """Where :func:`process_docs` writes the media of the dataset with this content fingerprint
    (:func:`failbench_hf.eval.dataset.content_fingerprint`)."""
    from .resources import cache_root

    safe = "".join(c for c in fingerprint if c.isalnum() or c in "-_")
    if not safe:
        raise HarnessError(f"dataset fingerprint {fingerprint!r} cannot name a folder")
    return cache_root() / _CACHE_SUBDIR / safe


def _stat_key(st: os.stat_result) -> list[int]:
    # ctime cannot be set back by a user (utime sets only atime and mtime), so a file rewritten
    # in place to its old size and mtime still differs here.
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev]


def _plain_name(name: object) -> bool:
    """A file name of this folder's own (never a path, a dot file, or a way out of it)."""
    return (
        isinstance(name, str)
        and bool(name)
        and name[0] != "."
        and "/" not in name
        and os.sep not in name
        and "\0" not in name
    )


class _MediaRecord:
    """What :func:`process_docs` wrote into one media folder, kept in its ``media.json``.

    * ``files``: every file written, with the SHA-256 of what was written and the ``lstat``
      (size, mtime, ctime, inode, device) it had right after; a file is trusted only while it is
      a regular file (never a link) with that same ``lstat``; otherwise its content is hashed
      again and it is rewritten unless it still holds the recorded bytes.
    * ``sources``: per SHA-256 of a dataset cell's bytes (the digest
      :func:`failbench_hf.eval.dataset.content_fingerprint` folds in), the file written for it and
      the file handed to a model (the clip, or its decord-readable copy).
    * ``docs``: per sample id, the files its doc names.

    The folder is named by the dataset's content fingerprint, which covers every cell's digest,
    so on a warm cache the docs are read from the record and each file costs one ``lstat``: no
    media is read, hashed or probed.
    """

    def __init__(self, folder: Path, fingerprint: str) -> None:
        self.folder = folder
        self._prefix = str(folder) + os.sep
        self.fingerprint = fingerprint
        self.files: dict[str, dict[str, Any]] = {}
        self.sources: dict[str, dict[str, Any]] = {}
        self.docs: dict[str, dict[str, Any]] = {}
        self._checked: set[str] = set()
        self.dirty = False
        path = folder / RECORD_FILE
        try:
            if not stat.S_ISREG(path.lstat().st_mode):
                return
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return
        if not (
            isinstance(data, dict)
            and data.get("scheme") == _RECORD_SCHEME
            and data.get("fingerprint") == fingerprint
        ):
            return
        files = data.get("files")
        if isinstance(files, dict):
            self.files = {
                n: e
                for n, e in files.items()
                if _plain_name(n) and isinstance(e, dict) and isinstance(e.get("sha256"), str)
            }
        sources = data.get("sources")
        if isinstance(sources, dict):
            self.sources = {
                d: e
                for d, e in sources.items()
                if isinstance(e, dict)
                and e.get("file") in self.files
                and e.get("handover") in self.files
            }
        docs = data.get("docs")
        if isinstance(docs, dict):
            self.docs = {sid: d for sid, d in docs.items() if isinstance(d, dict)}

    def check(self, name: str) -> bool:
        """True when ``name`` is a recorded file that still holds what was written."""
        if name in self._checked:
            return True
        entry = self.files.get(name)
        if entry is None:
            return False
        path = self._prefix + name  # str, not Path: this runs for every file of a warm pass
        try:
            st = os.lstat(path)
        except OSError:
            return False
        if not stat.S_ISREG(st.st_mode):
            return False
        if _stat_key(st) != entry.get("stat"):
            # Touched since (copied, restored from a backup, or replaced): trust the bytes only.
            try:
                same = hashlib.sha256(Path(path).read_bytes()).hexdigest() == entry["sha256"]
            except OSError:
                return False
            if not same:
                return False
            entry["stat"] = _stat_key(os.lstat(path))
            self.dirty = True
        self._checked.add(name)
        return True

    def write(self, name: str, data: bytes) -> Path:
        """``data`` as ``name`` (atomically, replacing whatever is there, a link included)."""
        path = write_bytes_atomic(self.folder / name, data)
        self.files[name] = {
            "sha256": hashlib.sha256(data).hexdigest(),
            "stat": _stat_key(path.lstat()),
        }
        self._checked.add(name)
        self.dirty = True
        return path

    def doc_files(self, sample_ids: Sequence[str]) -> tuple[list, list] | None:
        """``(video_files, frame_files)`` of every doc from the record, or None when a doc is
        missing or one of its files fails :meth:`check`."""
        video_files, frame_files = [], []
        for sid in sample_ids:
            doc = self.docs.get(sid)
            if doc is None:
                return None
            videos, frames = doc.get("video_files"), doc.get("frame_files")
            if not isinstance(videos, list) or not isinstance(frames, list):
                return None
            names = list(videos) + [f.get("file") for f in frames if isinstance(f, dict)]
            if len(names) != len(videos) + len(frames) or not all(
                _plain_name(n) and self.check(n) for n in names
            ):
                return None
            video_files.append([self._prefix + n for n in videos])
            frame_files.append(
                [
                    {
                        "view": f["view"],
                        "position": f["position"],
                        "file": self._prefix + f["file"],
                    }
                    for f in frames
                ]
            )
        return video_files, frame_files

    def save(self) -> None:
        if not self.dirty:
            return
        used = {s["file"] for s in self.sources.values()} | {
            s["handover"] for s in self.sources.values()
        }
        write_json_atomic(
            self.folder / RECORD_FILE,
            {
                "scheme": _RECORD_SCHEME,
                "fingerprint": self.fingerprint,
                "files": {n: e for n, e in self.files.items() if n in used},
                "sources": self.sources,
                "docs": self.docs,
            },
        )
        self.dirty = False


def _cell_bytes(entry: Any, sid: str, what: str) -> bytes:
    """The bytes a media cell holds. A cell with only a path is refused: the harness hands a
    model only media the dataset holds, never a file the dataset merely names."""
    if isinstance(entry, Mapping):
        data, path = entry.get("bytes"), entry.get("path")
    else:
        data, path = (
            (entry, None) if isinstance(entry, bytes | bytearray | memoryview) else (None, entry)
        )
    if data:
        return bytes(data)
    if path:
        raise HarnessError(
            f"sample {sid!r}: its {what} names a file ({path}) and holds no bytes: the harness "
            "hands a model only media the dataset holds (failbench build embeds them)"
        )
    raise HarnessError(f"sample {sid!r}: its {what} holds neither bytes nor a path")


def _image_suffix(data: bytes, sid: str, what: str) -> str:
    try:
        with PIL.Image.open(io.BytesIO(data)) as im:
            return "." + (im.format or "png").lower().replace("jpeg", "jpg")
    except (OSError, PIL.UnidentifiedImageError) as exc:
        raise media.MediaError(
            f"sample {sid!r}: its {what} cannot be read as an image ({exc})"
        ) from exc


def _store(record: _MediaRecord, data: bytes, key: str, kind: str, sid: str, what: str) -> str:
    """The file handed to a model for one cell's bytes (written and, for a clip, copied once)."""
    digest = hashlib.sha256(data).hexdigest()
    known = record.sources.get(digest)
    if known and record.check(known["file"]) and record.check(known["handover"]):
        return known["handover"]
    try:
        suffix = (
            media.video_suffix(data, name=key)
            if kind == "video"
            else _image_suffix(data, sid, what)
        )
    except media.MediaError as exc:
        raise media.MediaError(f"sample {sid!r}: its {what}: {exc}") from exc
    name = f"{media._safe_key(key)}-{digest[:16]}{suffix}"
    if not record.check(name) or record.files[name]["sha256"] != digest:
        record.write(name, data)
    handover = name
    if kind == "video":
        copy = _readable_copy(record.folder / name, sid, what)
        if copy is not None:
            handover = f"{Path(name).stem}-{copy[0]}.mp4"
            if not record.check(handover):
                record.write(handover, copy[1]())
    record.sources[digest] = {"file": name, "handover": handover}
    record.dirty = True
    return handover


#: Codecs the harnesses' video readers cannot open: lmms-eval's models read clip paths with
#: decord, whose bundled FFmpeg has no AV1 decoder (RoboFAC ships AV1), and torchvision >= 0.22
#: no longer reads video at all, so qwen-vl-utils' fallback fails too.
_UNREADABLE_CODECS = frozenset({"av1"})

#: Frame widths decord 0.6.0 cannot return: its frame copy stops with ``from_size == to_size``
#: (for 48 px: 6144 vs. 4608 bytes a 32-row frame), whatever the codec. Measured with decord
#: itself (``VideoReader(path).get_batch(...)``): H.264 at every even width 2..2000 (height 32
#: or 8), widths 10..640 at heights 2..480, H.264 4:4:4 / RGB, MPEG-4, VP9 and FFV1 at 48 x 32,
#: VP9 at every odd width 1..399 and these widths at odd heights (1..101). The width alone
#: decides; it is not alignment or parity (5, 10, 40, 50, 56, 64 and 74+ read; 48, 72 do not).
_DECORD_UNREADABLE_WIDTHS = frozenset({1, 2, 3, 4, 6, 8, 12, 16, 24, 48, 72})


def decord_scale(width: int) -> int:
    """The smallest whole factor by which a clip ``width`` pixels wide is scaled up so that
    decord reads it (1 when it reads it as it is)."""
    k = 1
    while width * k in _DECORD_UNREADABLE_WIDTHS:
        k += 1
    return k


def _readable_copy(path: Path, sid: str, what: str):
    """None when lmms-eval's video readers take ``path`` as it is; else ``(tag, make)``, where
    ``make()`` gives the bytes of a lossless H.264 copy with the same frames and timestamps:

    * an AV1 clip (:data:`_UNREADABLE_CODECS`): x264 at qp 0 on the same yuv420p planes, so the
      model decodes exactly the frames ``failbench eval`` samples;
    * a clip of a width decord cannot return (:func:`decord_scale` > 1): every frame as decoded
      (RGB), scaled up k times by repeating each pixel k x k, in lossless RGB H.264
      (``libx264rgb``, qp 0): the frames ``failbench eval`` samples, each pixel a k x k block.
    """
    import av

    try:
        with av.open(str(path)) as probe:
            ctx = probe.streams.video[0].codec_context
            codec, width = ctx.codec.canonical_name, ctx.width
    except (av.FFmpegError, OSError, IndexError) as exc:
        raise media.MediaError(
            f"sample {sid!r}: its {what} cannot be read as video ({exc})"
        ) from exc
    k = decord_scale(width)
    if k > 1:
        return f"rgb-x{k}", functools.partial(_encode_copy, path, k, sid, what)
    if codec in _UNREADABLE_CODECS:
        return "h264", functools.partial(_encode_copy, path, 1, sid, what)
    return None


def _encode_copy(path: Path, k: int, sid: str, what: str) -> bytes:
    import av
    import numpy as np

    buf = io.BytesIO()
    with av.open(str(path)) as src, av.open(buf, mode="w", format="mp4") as out:
        stream = src.streams.video[0]
        ctx = stream.codec_context
        if k == 1:
            enc = out.add_stream("libx264", rate=stream.average_rate or stream.guessed_rate)
            enc.width, enc.height, enc.pix_fmt = ctx.width, ctx.height, "yuv420p"
            enc.codec_context.color_range, enc.codec_context.colorspace = (
                ctx.color_range,
                ctx.colorspace,
            )
        else:
            enc = out.add_stream("libx264rgb", rate=stream.average_rate or stream.guessed_rate)
            enc.width, enc.height, enc.pix_fmt = ctx.width * k, ctx.height * k, "rgb24"
        enc.time_base = stream.time_base
        # qp 0 is x264's lossless mode; mbtree off keeps the bytes deterministic (media.encode_video).
        enc.options = {"qp": "0", "preset": "veryfast", "x264-params": "mbtree=0"}
        for frame in src.decode(stream):
            if k == 1:
                if frame.format.name != "yuv420p":
                    raise media.MediaError(
                        f"sample {sid!r}: its {what} is {ctx.codec.canonical_name} in "
                        f"{frame.format.name}, not yuv420p: cannot copy it losslessly to H.264 "
                        "for the harness"
                    )
                frame.pict_type = av.video.frame.PictureType.NONE
                new = frame
            else:
                rgb = frame.to_ndarray(format="rgb24")
                new = av.VideoFrame.from_ndarray(
                    np.ascontiguousarray(rgb.repeat(k, axis=0).repeat(k, axis=1)), format="rgb24"
                )
                new.pts, new.time_base = frame.pts, frame.time_base
            for packet in enc.encode(new):
                out.mux(packet)
        for packet in enc.encode():
            out.mux(packet)
    return buf.getvalue()


def process_docs(dataset: Any) -> Any:
    """The docs without media bytes: ``videos`` / ``frames`` become ``video_files`` (one path
    per video view, in ``views`` order) and ``frame_files`` (``{view, position, file}``).

    Files go to :func:`media_cache_dir` of the dataset's content fingerprint, each written once
    and atomically, and what was written is recorded (:class:`_MediaRecord`): a second run (or
    a second task over the same split) reads the record and checks each file's ``lstat``
    instead of reading the media again. Within one process the result is also kept: lm-eval
    calls ``process_docs`` on every access to a task's docs.
    """
    from .resources import cache_root

    key = (dataset._fingerprint, str(cache_root()))
    if key not in _PROCESSED:
        _PROCESSED[key] = _process_docs(dataset)
    return _PROCESSED[key]


_PROCESSED: dict[tuple[str, str], Any] = {}


def _process_docs(dataset: Any) -> Any:
    import datasets

    from .eval.dataset import content_fingerprint

    missing = [
        c for c in ("sample_id", "views", "videos", "frames") if c not in dataset.column_names
    ]
    if missing:
        raise HarnessError(
            f"the dataset has no column(s) {missing}: is it FailBench? (columns: "
            f"{', '.join(dataset.column_names)})"
        )
    fingerprint = content_fingerprint(dataset)
    folder = media_cache_dir(fingerprint)
    record = _MediaRecord(folder, fingerprint)
    ids = dataset.select_columns(["sample_id"]).with_format("arrow")[:]["sample_id"]
    files = record.doc_files(ids.to_pylist())
    if files is None:
        files = _write_media(dataset, record)
    record.save()
    video_files, frame_files = files
    features = dataset.features.copy()
    del features["videos"], features["frames"]
    features["video_files"] = datasets.List(datasets.Value("string"))
    features["frame_files"] = datasets.List(
        {
            "view": datasets.Value("string"),
            "position": datasets.Value("string"),
            "file": datasets.Value("string"),
        }
    )
    # Arrow to Arrow: the kept columns as they are, the two new ones built once (going through
    # Python rows and from_dict re-encodes every cell, most of a warm pass).
    import pyarrow as pa

    schema = features.arrow_schema
    table = dataset.remove_columns(["videos", "frames"]).with_format("arrow")[:]
    for name, values in (("video_files", video_files), ("frame_files", frame_files)):
        table = table.append_column(name, pa.array(values, type=schema.field(name).type))
    # A fingerprint of its own from the input's and the folder's (datasets would otherwise hash
    # the whole table with dill, the slowest part of a warm pass).
    docs_fingerprint = hashlib.sha256(f"{dataset._fingerprint}\0{folder}".encode()).hexdigest()
    return datasets.Dataset(
        table, info=datasets.DatasetInfo(features=features), fingerprint=docs_fingerprint[:32]
    )


def _write_media(dataset: Any, record: _MediaRecord) -> tuple[list, list]:
    """Every row's media as files (cold cache, or a record that no longer holds)."""
    import datasets
    from tqdm.auto import tqdm

    raw = dataset.select_columns(["sample_id", "views", "videos", "frames"])
    # Frame images as {bytes, path}: written out as they are, never decoded and re-encoded.
    raw = raw.cast_column(
        "frames",
        datasets.List(
            {
                "view": datasets.Value("string"),
                "position": datasets.Value("string"),
                "image": datasets.Image(decode=False),
            }
        ),
    )
    record.folder.mkdir(parents=True, exist_ok=True)
    video_files: list[list[str]] = []
    frame_files: list[list[dict[str, str]]] = []
    for row in tqdm(raw, desc="FailBench media -> files", unit="doc", leave=False):
        sid = row["sample_id"]
        video_views = [v["name"] for v in row["views"] if v["media"] == "video"]
        if len(video_views) != len(row["videos"]):
            raise media.MediaError(
                f"sample {sid!r}: {len(row['videos'])} videos for the video views {video_views}"
            )
        videos = [
            _store(
                record,
                _cell_bytes(entry, sid, f"video of view {name!r}"),
                f"{sid}-{name}",
                "video",
                sid,
                f"video of view {name!r}",
            )
            for name, entry in zip(video_views, row["videos"], strict=True)
        ]
        frames = []
        for f in row["frames"] or []:
            what = f"{f['position']} frame of view {f['view']!r}"
            name = _store(
                record,
                _cell_bytes(f["image"], sid, what),
                f"{sid}-{f['view']}-{f['position']}",
                "image",
                sid,
                what,
            )
            frames.append({"view": f["view"], "position": f["position"], "file": name})
        record.docs[sid] = {"video_files": videos, "frame_files": frames}
        record.dirty = True
        video_files.append([str(record.folder / n) for n in videos])
        frame_files.append([{**f, "file": str(record.folder / f["file"])} for f in frames])
    return video_files, frame_files


# --- the request: the Solver of our own `failbench` task -----------------------------------------


def _options(kwargs: Mapping[str, Any] | None) -> tuple[str, int | None]:
    kwargs = kwargs or {}
    video_input = kwargs.get("video_input", "clip")
    if video_input not in VIDEO_INPUTS:
        raise HarnessError(
            f"lmms_eval_specific_kwargs video_input={video_input!r}; use one of {VIDEO_INPUTS}"
        )
    fpv = kwargs.get("frames_per_view")
    if fpv is not None and (not isinstance(fpv, int) or isinstance(fpv, bool) or fpv < 1):
        raise HarnessError(f"frames_per_view={fpv!r}: must be a positive integer")
    return video_input, fpv


#: Names the ``failbench eval`` task (a name under ``tasks/`` or a YAML path) whose prompt,
#: parser, views, frame count and metric (``invalid: wrong | exclude``) the hooks follow.
TASK_ENV = "FAILBENCH_HARNESS_TASK"


def harness_task() -> str:
    """The task the hooks follow: ``$FAILBENCH_HARNESS_TASK``, else :data:`TASK`."""
    return os.environ.get(TASK_ENV) or TASK


def solver(video_input: str = "clip", frames_per_view: int | None = None) -> Any:
    """The :class:`~failbench_hf.eval.solver.Solver` of :func:`harness_task` for a harness
    model that takes the clip (its file) or the sampled frames."""
    return _solver(harness_task(), video_input, frames_per_view)


@functools.lru_cache(maxsize=8)
def _solver(task: str, video_input: str, frames_per_view: int | None) -> Any:
    from .eval.solver import Solver
    from .eval.tasks import load_task, validate_detector
    from .resources import cache_root

    detector: dict[str, Any] = {
        "detector": f"harness-{video_input}",
        "backend": "baseline",
        "video_input": video_input,
    }
    if frames_per_view is not None:
        detector["frames_per_view"] = frames_per_view
    det = validate_detector(detector, Path(f"<harness {video_input}>"))
    return Solver(load_task(task), det, cache_dir=cache_root() / _CACHE_SUBDIR / "clips")


def _prompt_counts_frames() -> bool:
    prompt = solver().prompt
    return any("{frames_per_view}" in str(prompt.get(k) or "") for k in ("template", "system"))


def _row(doc: Mapping[str, Any]) -> dict[str, Any]:
    """A dataset row for the Solver from a doc of :func:`process_docs`."""
    if "video_files" not in doc:
        raise HarnessError(
            f"doc {doc.get('sample_id', '?')!r} has no video_files: the task must set "
            "process_docs: !function failbench_hf.harness.process_docs"
        )
    return {
        **doc,
        "videos": list(doc["video_files"]),
        "frames": [
            {"view": f["view"], "position": f["position"], "image": f["file"]}
            for f in doc.get("frame_files") or []
        ],
    }


# Small per-process memo: a model asks for a doc's visuals and its text separately.
_PREPARED: OrderedDict[tuple, Any] = OrderedDict()
_MEMO_SIZE = 8


def prepare(doc: Mapping[str, Any], video_input: str = "clip", frames_per_view: int | None = None):
    """The :class:`~failbench_hf.eval.solver.PreparedSample` ``failbench eval`` would build."""
    # The files' names hold their content hashes: a rebuilt dataset never hits a stale entry.
    files = tuple(doc.get("video_files") or ()) + tuple(
        f["file"] for f in doc.get("frame_files") or ()
    )
    key = (doc["sample_id"], files, harness_task(), video_input, frames_per_view)
    if key in _PREPARED:
        _PREPARED.move_to_end(key)
        return _PREPARED[key]
    prep = solver(video_input, frames_per_view).prepare(_row(doc))
    _PREPARED[key] = prep
    if len(_PREPARED) > _MEMO_SIZE:
        _PREPARED.popitem(last=False)
    return prep


def _parts(doc: Mapping[str, Any], kwargs: Mapping[str, Any] | None) -> list[tuple[str, list]]:
    """(role, [(kind, value)]) per message: kind text / image (PIL) / video (path)."""
    video_input, fpv = _options(kwargs)
    if video_input == "clip" and fpv is None and not _prompt_counts_frames():
        # The model gets the clip and samples it itself; the Solver's own frames of a clip view
        # are never sent, so decode one instead of 32 (the prompt does not name the count).
        fpv = 1
    prep = prepare(doc, video_input, fpv)
    out = []
    for message in prep.request.messages:
        content = message["content"]
        if isinstance(content, str):
            out.append((message["role"], [("text", content)]))
            continue
        items: list[tuple[str, Any]] = []
        for part in content:
            if part["type"] == "text":
                items.append(("text", part["text"]))
            elif part["type"] == "image":
                items.append(("image", part["image"]))
            elif part["type"] == "video" and video_input == "clip":
                items.append(("video", part["path"]))
            elif part["type"] == "video":
                items.extend(("image", im) for im in part["frames"])
        out.append((message["role"], items))
    return out


def doc_to_messages(doc: Mapping[str, Any], lmms_eval_specific_kwargs: Mapping | None = None):
    """lmms-eval chat models: our request as lmms-eval messages, media interleaved with the view
    headers as ``failbench eval`` sends them."""
    messages = []
    for role, items in _parts(doc, lmms_eval_specific_kwargs):
        content = [
            {"type": "text", "text": value} if kind == "text" else {"type": kind, "url": value}
            for kind, value in items
        ]
        messages.append({"role": role, "content": content})
    return messages


def doc_to_visual(doc: Mapping[str, Any], lmms_eval_specific_kwargs: Mapping | None = None) -> list:
    """lmms-eval simple models: video file paths (``clip``) or PIL frames, then frame pairs."""
    return [
        value
        for role, items in _parts(doc, lmms_eval_specific_kwargs)
        if role == "user"
        for kind, value in items
        if kind != "text"
    ]


def doc_to_text(doc: Mapping[str, Any], lmms_eval_specific_kwargs: Mapping | None = None) -> str:
    """lmms-eval simple models: the view headers, then the prompt (the media come first)."""
    texts = [
        value
        for role, items in _parts(doc, lmms_eval_specific_kwargs)
        for kind, value in items
        if kind == "text"
    ]
    return "\n".join(texts)


def doc_to_target(doc: Mapping[str, Any]) -> str:
    """The label's name (``failure`` / ``success``), stored as ``target`` in the sample logs."""
    from .subsets import LABEL_NAMES

    return LABEL_NAMES[int(doc["label"])]


def lm_doc_to_image(doc: Mapping[str, Any]) -> list[PIL.Image.Image]:
    """lm-eval (``doc_to_image``): every image the model is shown, in order: 32 sampled frames
    per video view, start and end frames for frame views."""
    return [
        value
        for _, items in _parts(doc, {"video_input": "frames"})
        for kind, value in items
        if kind == "image"
    ]


def lm_doc_to_text(doc: Mapping[str, Any]) -> str:
    """lm-eval: the whole request as text with one ``<image>`` where each image goes (the
    placeholder lm-eval's multimodal models replace with their own image token)."""
    chunks = []
    for _, items in _parts(doc, {"video_input": "frames"}):
        for kind, value in items:
            chunks.append(value + "\n" if kind == "text" else "<image>")
    return "".join(chunks).strip()


# --- scoring --------------------------------------------------------------------------------------


def _record(doc: Mapping[str, Any], results: Sequence[Any]) -> dict[str, Any]:
    text = _answer_text(results[0]) if results else ""
    parsed = solver().parser(text)
    return {
        "sample_id": doc["sample_id"],
        "subset": doc["subset"],
        "label": int(doc["label"]),
        "prediction": int(parsed.prediction),
        "parsed": parsed.prediction != INVALID,
    }


def subset_metric(subset: str) -> str:
    """The key a per-subset task reports: ``ba``, or for a subset whose samples are all of one
    class in the registry (reflect) ``failure_recall`` / ``success_recall``."""
    from .subsets import SUBSETS

    if subset not in SUBSETS:
        raise HarnessError(f"{subset!r} is not a FailBench subset ({', '.join(SUBSETS)})")
    s = SUBSETS[subset]
    if s.n_success == 0:
        return "failure_recall"
    if s.n_failure == 0:
        return "success_recall"
    return "ba"


class SliceAnswer(str):
    """A model's answer, carrying the keys :func:`failbench_hf.scoring.score` gives over every
    doc the harness asked in that task (see :func:`slice_filter`)."""

    scored_keys: frozenset[str] = frozenset()


def _answer_text(answer: Any) -> str:
    if isinstance(answer, list | tuple):  # a filter gets each doc's list of responses
        answer = answer[0] if answer else ""
    if not isinstance(answer, str):  # lmms-eval may hand over a GenerationResult
        answer = getattr(answer, "text", str(answer))
    return str(answer)


def slice_filter(resps: Sequence[Any], docs: Sequence[Mapping[str, Any]]) -> list[SliceAnswer]:
    """The task's filter (``filter_list``, ``function: custom``): each doc's first answer, tagged
    with the keys ``score`` gives over all the docs asked (the whole split, or a ``--limit`` /
    ``--samples`` slice).

    A harness filter is the one hook that sees every doc of a run at once, and which scores
    exist depends on them all: a slice whose docs of a subset are all failures has that subset's
    ``failure_recall`` and no ``ba`` (and stays out of ``macro_ba``), and a slice that lacks a
    subset gives no macro over that subset's group, as in ``failbench score``.
    :func:`process_results` then reports exactly those keys, so the task reports no NaN and the
    group's mean runs over the subsets that have a ``ba``.
    """
    from types import SimpleNamespace

    from .eval.rundir import macros_withheld

    texts = [_answer_text(r) for r in resps]
    records = [_record(doc, [text]) for doc, text in zip(docs, texts, strict=True)]
    keys = frozenset(_score(records)) if records else frozenset()
    # As `failbench score` on a partial run: no macro over a group one of whose subsets (of the
    # task's selection) has no doc asked.
    present = {r["subset"] for r in records}
    lacking = [s for s in solver().task.subsets if s not in present]
    keys -= frozenset(macros_withheld(SimpleNamespace(subsets_lacking=lacking)))  # type: ignore[arg-type]
    out = []
    for text in texts:
        answer = SliceAnswer(text)
        answer.scored_keys = keys
        out.append(answer)
    return out


def _scored_keys(results: Sequence[Any]) -> frozenset[str] | None:
    return getattr(results[0], "scored_keys", None) if results else None


def process_results(doc: Mapping[str, Any], results: Sequence[Any]) -> dict[str, dict]:
    """A per-subset task: parse the answer with the task's parser; the doc's record under its
    subset's score key and ``n_invalid``.

    After :func:`slice_filter` the score key is the one ``score`` gives over the docs asked
    (``ba``, or ``failure_recall`` / ``success_recall`` for a one-class slice, none when every
    answer of the slice was excluded); without it, the subset's key in the registry
    (:func:`subset_metric`). Only keys of the task's ``metric_list`` are returned (lmms-eval
    reports any other key as an empty metric). The record is also what ``--log_samples``
    writes per sample.
    """
    record = _record(doc, results)
    subset = record["subset"]
    keys = _scored_keys(results)
    if keys is None:
        return {subset_metric(subset): record, "n_invalid": record}
    out = {k: record for k in _SUBSET_KEYS if f"{k}_{subset}" in keys}
    out["n_invalid"] = record
    return out


_SUBSET_KEYS = ("ba", "failure_recall", "success_recall")
POOLED_KEYS = ("micro_ba", "macro_ba", "macro_ba_real", "macro_ba_sim", "n_invalid")


def process_results_pooled(doc: Mapping[str, Any], results: Sequence[Any]) -> dict[str, dict]:
    """The all-subsets task: the record under every pooled key (after :func:`slice_filter`,
    every pooled key ``score`` gives over the docs asked)."""
    record = _record(doc, results)
    keys = _scored_keys(results)
    return {key: record for key in POOLED_KEYS if keys is None or key in keys}


def _invalid_policy() -> str:
    """The task's ``metric.invalid``: an unparseable answer counts as wrong, or is left out."""
    return solver().task.metric.get("invalid", "wrong")


def _score(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    if not records:
        raise HarnessError("no scored samples to aggregate")
    return score(
        [r["prediction"] for r in records],
        [r["label"] for r in records],
        [r["subset"] for r in records],
        invalid=_invalid_policy(),  # type: ignore[arg-type]
    )


def _subset_key(records: Sequence[Mapping[str, Any]], prefix: str) -> float:
    subsets = sorted({r["subset"] for r in records})
    if len(subsets) != 1:
        raise HarnessError(f"a per-subset FailBench task got samples of {subsets}")
    result = _score(records)
    key = f"{prefix}_{subsets[0]}"
    if key not in result:
        have = [k for k in result if k.endswith(f"_{subsets[0]}")]
        log.warning("FailBench %s: no %s (the samples scored give %s)", subsets[0], key, have)
        return math.nan
    return float(result[key])


def agg_ba(records: Sequence[Mapping[str, Any]]) -> float:
    """One subset's balanced accuracy (``ba_<subset>`` of :func:`failbench_hf.scoring.score`)."""
    return _subset_key(records, "ba")


def agg_failure_recall(records: Sequence[Mapping[str, Any]]) -> float:
    """A one-class (failures only) subset's score: its failure recall (reflect)."""
    return _subset_key(records, "failure_recall")


def agg_success_recall(records: Sequence[Mapping[str, Any]]) -> float:
    """A one-class (successes only) subset's score: its success recall."""
    return _subset_key(records, "success_recall")


def _pooled(key: str):
    def agg(records: Sequence[Mapping[str, Any]]) -> float:
        result = _score(records)
        return float(result[key]) if key in result else math.nan

    agg.__name__ = f"agg_{key}"
    agg.__doc__ = f"``{key}`` of :func:`failbench_hf.scoring.score` over every sample."
    return agg


agg_micro_ba = _pooled("micro_ba")
agg_macro_ba = _pooled("macro_ba")
agg_macro_ba_real = _pooled("macro_ba_real")
agg_macro_ba_sim = _pooled("macro_ba_sim")


def agg_n_invalid(records: Sequence[Mapping[str, Any]]) -> int:
    """How many answers the parser could not read (by default wrong in subset scores and macros,
    left out of micro_ba)."""
    return int(_score(records)["n_invalid"])


def group_macro(metrics: Sequence[float], sizes: Sequence[int], weight_by_size: bool = False):
    """A group's score from its subset tasks' ``ba``: the unweighted mean (``macro_ba``) of
    :func:`failbench_hf.scoring.mean_over_subsets`; ``weight_by_size`` is refused (FailBench
    weighs every subset the same)."""
    if weight_by_size:
        raise HarnessError("FailBench's macro scores weigh every subset the same")
    values = [m for m in metrics if not (isinstance(m, float) and math.isnan(m))]
    return float(mean_over_subsets(values)) if values else math.nan


def group_sum(metrics: Sequence[float], sizes: Sequence[int], weight_by_size: bool = False) -> int:
    """A group's ``n_invalid``: the sum over its tasks."""
    return int(sum(metrics))

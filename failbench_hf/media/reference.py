"""Frames read where they lie: a view given as a reference to a user's video file (a whole file,
or the time range of one episode in a file that packs many, as LeRobot v3 does), sampled by
seeking, with nothing re-encoded and nothing copied.

``failbench judge`` hands the runner the user's clips as references, so its cost is that of the
frames the protocol samples, not of the hours of video they lie in; and the detector sees the
user's own frames, not frames that went through another lossy encode. FailBench's own rows
never hold references: a dataset's media are the bytes it holds
(:func:`failbench_hf.media.files.held_media_bytes`). A reference is read only under roots its
caller names explicitly (the judge: the inputs the user gave it), by :func:`resolve_reference`.

The protocol is the one of :func:`failbench_hf.media.codec.sample_video`, with the clip's frames
counted from the container instead of a full decode:

* the clip's frames are the video packets whose presentation timestamp ``t`` lies in
  ``[start_s, end_s]`` (within 1 µs, :func:`failbench_hf.media.codec.clip_bounds`: the frames
  :func:`failbench_hf.media.codec.cut_clip` keeps), in presentation order; a whole-file reference is
  every packet. Counted without a decoder (:func:`index_range`): from the container's packet
  table and the packets' bytes at its offsets where that table stands for the demuxer (MP4
  without B-frames, as lerobot's AV1 is), else by demuxing the range;
* the sampled frames are :func:`failbench_hf.media.codec.frame_indices` over that count, and each is
  decoded by seeking to the keyframe before it (or decoding on when no keyframe lies between),
  so it equals a plain decode of the file at that timestamp; a frame that does not come out of
  the decoder at its timestamp is a :class:`MediaError`.

What the run reads is fingerprinted: :func:`index_range` hashes the packets it reads (from the
keyframe before the range to its end: their timestamps, flags and bytes) with the stream's
codec, size and extradata, by XXH3-128: the digest tells an edited file from the one the rows
were made of, as ``datasets``' own fingerprints (xxhash) do; it is no defence against someone
who writes the user's videos, which nothing here could be. It reads every byte of the range,
so its speed is what the judge costs beyond the frames on long episodes: SHA-256 was several
times slower (``benchmarks/judge_frames.py``, the long shape). The judge stores that digest in the episode's row, so the dataset's
content fingerprint changes when a referenced video's frames do (a same-size edit included),
and :func:`read_range` refuses a file whose digest is no longer the row's. A range is read once
while the file's state (inode, size, times, ctime included) stays the same: remembered in the
process and in the cache (``reference-index/``), so a rerun or resume reads no byte again.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import stat
import struct
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
import xxhash

from ..atomic import write_bytes_atomic
from . import codec
from .codec import SampledVideo
from .files import MediaError, VideoSource, safe_key

#: Bumped when what a digest covers, or how, changes (old rows' digests then no longer match).
DIGEST_SCHEME = 2
_PACKET_HEAD = struct.Struct("<qq?")  # a packet's pts, dts and keyframe flag, in the digest


@dataclass(frozen=True)
class VideoRange:
    """A user's video file and the time range of it one view shows (the whole file when
    ``start_s`` is None), as :func:`resolve_reference` checked it; ``digest`` is what
    :func:`index_range` found when the reference was made (None: not checked on read)."""

    path: Path
    start_s: float | None = None
    end_s: float | None = None
    digest: str | None = None

    def describe(self) -> str:
        if self.start_s is None:
            return str(self.path)
        return f"{self.path} [{self.start_s:.3f}s, {self.end_s:.3f}s]"


@dataclass(frozen=True)
class RangeIndex:
    """What demuxing a :class:`VideoRange` found: its frames' presentation timestamps (stream
    time base, ascending), the keyframes' timestamps met on the way, the stream's rate and
    size, and the digest of the packets read."""

    pts: np.ndarray
    keyframes: np.ndarray
    time_base: float
    fps: float
    width: int
    height: int
    digest: str


def _regular_file(path: Path, label: str) -> None:
    try:
        st = os.stat(path)
    except OSError as exc:
        raise MediaError(f"{label}: video file {path} does not exist ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):  # a FIFO would hang the reader, a device never end
        raise MediaError(f"{label}: {path} is not a regular file")


def resolve_reference(
    entry: Mapping[str, object], roots: Sequence[Path], *, name: str
) -> VideoRange:
    """One ``references`` entry of a row as a :class:`VideoRange`, checked: its file exists, is a
    regular file and lies (links resolved) inside one of ``roots``, its times are a range.

    ``roots`` are the folders the caller allows (``failbench judge``: the inputs the user
    named); with none, every reference is refused, so a dataset handed to ``failbench eval``
    cannot make it read a file the dataset does not hold. Raises :class:`MediaError` naming
    ``name`` (the sample and view).
    """
    if not roots:
        raise MediaError(
            f"{name}: the row references a video file instead of holding its bytes; only bytes"
            " the dataset holds are media (references are read by failbench judge alone, inside"
            " the inputs it is given)"
        )
    if not isinstance(entry, Mapping) or not isinstance(entry.get("path"), str):
        raise MediaError(
            f"{name}: a reference is {{'path', 'start_s', 'end_s', ...}}, got {entry!r:.80}"
        )
    raw = Path(entry["path"])  # type: ignore[arg-type]
    if not raw.is_absolute():
        raise MediaError(f"{name}: reference path {str(raw)[:120]!r} is not absolute")
    try:
        real = raw.resolve(strict=True)
    except (OSError, RuntimeError) as exc:
        raise MediaError(f"{name}: video file {raw} does not exist ({exc})") from None
    inside = [r for r in roots if real.is_relative_to(Path(r).resolve())]
    if not inside:
        raise MediaError(
            f"{name}: video file {raw} lies outside the inputs ({', '.join(map(str, roots))})"
        )
    _regular_file(real, name)
    start, end = entry.get("start_s"), entry.get("end_s")
    if (start is None) != (end is None):
        raise MediaError(f"{name}: a reference's start_s and end_s are both given or neither")
    if start is not None:
        ok = all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in (start, end)
        )
        if not ok or not 0 <= start <= end:  # type: ignore[operator]
            raise MediaError(f"{name}: reference time range [{start!r}, {end!r}] is not a range")
    digest = entry.get("digest")
    return VideoRange(
        real,
        None if start is None else float(start),  # type: ignore[arg-type]
        None if end is None else float(end),  # type: ignore[arg-type]
        digest if isinstance(digest, str) and digest else None,
    )


def _index(container, stream, ref: VideoRange, label: str) -> RangeIndex:
    """Read ``ref``'s packets from the keyframe before its range to its end (no decoder runs):
    from the container's packet table and the file's bytes where the table stands for the
    demuxer (:func:`_table_packets`), else by demuxing. Both read the same packets in the same
    order, so both give the same digest."""
    tb = float(stream.time_base or 0)
    if not tb:
        raise MediaError(f"{label}: the video stream states no time base")
    ctx = stream.codec_context
    width, height = int(ctx.width or 0), int(ctx.height or 0)
    head = [DIGEST_SCHEME, str(ctx.name), width, height, str(stream.time_base)]
    lo, hi = (
        (-math.inf, math.inf) if ref.start_s is None else codec.clip_bounds(ref.start_s, ref.end_s)
    )
    found = None
    try:
        if _table_may_apply(stream):
            try:
                found = _read_packets(
                    head, ctx, _table_packets(container, stream, ref, tb, label), lo, hi, tb
                )
            except _NotTheDemuxer:
                pass
        if found is None:
            # Afresh: the table's check may have taken packets from ``container``.
            again, again_stream = _open(ref, label)
            with again:
                packets = _demuxed_packets(again, again_stream, ref, tb, label)
                found = _read_packets(head, again_stream.codec_context, packets, lo, hi, tb)
    except (av.error.FFmpegError, EOFError) as exc:
        raise MediaError(f"{label}: demuxing failed ({exc})") from exc
    except OSError as exc:
        raise MediaError(f"{label}: reading {ref.path} failed ({exc})") from exc
    digest, pts, keys = found
    ordered = np.array(sorted(pts), dtype=np.int64)
    if len(np.unique(ordered)) != len(ordered):
        raise MediaError(f"{label}: two frames share a timestamp; the clip cannot be sampled")
    return RangeIndex(
        pts=ordered,
        keyframes=np.array(sorted(keys), dtype=np.int64),
        time_base=tb,
        fps=float(stream.average_rate or stream.guessed_rate or 0),
        width=width,
        height=height,
        digest=digest,
    )


def _read_packets(head: list, ctx, packets, lo: float, hi: float, tb: float):
    """The digest of ``packets`` (``(pts, dts, keyframe, bytes)`` in decode order, from the
    keyframe before the range) up to the range's end, the presentation timestamps inside the
    range and the keyframes met."""
    h = xxhash.xxh3_128()
    h.update(json.dumps(head).encode("utf-8"))
    h.update(bytes(ctx.extradata or b""))
    pts: list[int] = []
    keys: list[int] = []
    for packet_pts, dts, is_key, data in packets:
        # Decode timestamps only grow and no frame shows before it is decoded: past the
        # range's end in decode order, no later packet can fall inside it.
        if dts * tb > hi:
            break
        h.update(_PACKET_HEAD.pack(packet_pts, dts, is_key))
        h.update(data)  # the packet's bytes, through the buffer protocol (no copy)
        if is_key:
            keys.append(packet_pts)
        if lo <= packet_pts * tb <= hi:
            pts.append(packet_pts)
    return f"xxh3:{h.hexdigest()}", pts, keys


def _demuxed_packets(container, stream, ref: VideoRange, tb: float, label: str):
    """``(pts, dts, keyframe, bytes)`` of each video packet from the keyframe before the
    range's start, in decode order, demuxed."""
    if ref.start_s:
        container.seek(int(math.floor(ref.start_s / tb)), stream=stream, backward=True)
    for packet in container.demux(stream):
        if packet.size == 0:  # the demuxer's end-of-stream marker
            continue
        if packet.pts is None:
            raise MediaError(
                f"{label}: a video packet has no timestamp, so its frames cannot be found"
                " by seeking"
            )
        dts = packet.pts if packet.dts is None else packet.dts
        yield packet.pts, dts, packet.is_keyframe, packet


class _NotTheDemuxer(Exception):
    """The packet table does not stand for what demuxing gives: demux instead."""


def _table_may_apply(stream) -> bool:
    """Whether the container's packet table (MP4's sample table, as libavformat read it when
    the file was opened) may list every packet as the demuxer gives it: it counts all the
    container's frames, and the codec shows frames in decode order (no B-frames), so a
    packet's presentation time is its decode time, the one time the table holds.

    Recent PyAV exposes the table (``VideoStream.index_entries``: 18.1 here); an older one (the
    package asks for ``av>=14``; 15.1, which lmms-eval pins, has none) demuxes every range,
    which gives the same packets and digest."""
    n = stream.frames
    entries = getattr(stream, "index_entries", None)
    return (
        n > 0
        and entries is not None
        and len(entries) == n
        and not stream.codec_context.has_b_frames
    )


def _table_packets(container, stream, ref: VideoRange, tb: float, label: str):
    """What :func:`_demuxed_packets` gives, from the packet table and the file's bytes at
    each entry's offset. Demuxing makes a Python object of each packet; this reads the table
    and the bytes, a small part of that cost (issue 24's long episodes).

    The start is the demuxer's seek (the last keyframe at or before the range's start); the
    first packets the demuxer gives there must be the table's entries, and every entry read
    must be a plain packet (not one an edit list discards) in growing decode order, else
    :class:`_NotTheDemuxer` (the caller then demuxes the range afresh)."""
    entries = stream.index_entries
    first = 0
    if ref.start_s:
        target = int(math.floor(ref.start_s / tb))
        container.seek(target, stream=stream, backward=True)
        first = max(0, entries.search_timestamp(target, backward=True))
    for i, packet in zip(range(first, first + 2), container.demux(stream), strict=False):
        e = entries[i]
        seen = (packet.pts, packet.dts, packet.pos, packet.size, packet.is_keyframe)
        if seen != (e.timestamp, e.timestamp, e.pos, e.size, e.is_keyframe):
            raise _NotTheDemuxer
    last = None
    at = -1  # where the file stands: packets usually follow each other, so no seek is needed
    with open(ref.path, "rb", buffering=1 << 20) as fh:
        for start in range(first, len(entries), 256):
            for e in entries[start : start + 256]:
                dts, pos, size = e.timestamp, e.pos, e.size
                if e.is_discard or pos < 0 or size <= 0 or (last is not None and dts <= last):
                    raise _NotTheDemuxer
                last = dts
                if at != pos:
                    fh.seek(pos)
                data = fh.read(size)
                at = pos + len(data)
                if len(data) != size:
                    raise MediaError(f"{label}: {ref.path} ends inside a video packet")
                yield dts, dts, e.is_keyframe, data


# The ranges read before, by file state: in this process (the judge indexes every episode to
# write its rows, then the runner reads the same ranges moments later), and on disk under the
# cache (a rerun, a resume, each shard of a sharded run index every episode again: without it,
# each read and hashed every byte of the input's videos). The state includes the ctime, which a
# write or a utime() always moves and nothing sets back, so an edit (even one that restores the
# size and mtime) is a miss: the range is read again and checked against the row's digest.
_INDEXES: dict[tuple, RangeIndex] = {}
_INDEXES_LOCK = threading.Lock()
_INDEXES_MAX = 4096


def _memo_key(ref: VideoRange) -> tuple | None:
    try:
        st = os.stat(ref.path)
    except OSError:
        return None
    state = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    return (str(ref.path), ref.start_s, ref.end_s, state)


def _memo_file(key: tuple) -> Path:
    from ..resources import cache_root

    name = hashlib.sha256(json.dumps([DIGEST_SCHEME, *key]).encode("utf-8")).hexdigest()[:32]
    return cache_root() / "reference-index" / name[:2] / f"{name}.json"


def _stored(key: tuple) -> RangeIndex | None:
    """The index the cache holds for ``key``; None for none, or an entry that is not whole
    (a cache entry is written without fsync: a crash may cut it short)."""
    try:
        data = json.loads(_memo_file(key).read_text(encoding="utf-8"))
        if data["key"] != json.loads(json.dumps([DIGEST_SCHEME, *key])):
            return None
        index = RangeIndex(
            pts=np.array(data["pts"], dtype=np.int64),
            keyframes=np.array(data["keyframes"], dtype=np.int64),
            time_base=float(data["time_base"]),
            fps=float(data["fps"]),
            width=int(data["width"]),
            height=int(data["height"]),
            digest=str(data["digest"]),
        )
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return index if index.digest.startswith("xxh3:") else None


def _store(key: tuple, index: RangeIndex) -> None:
    data = {
        "key": [DIGEST_SCHEME, *key],
        "pts": index.pts.tolist(),
        "keyframes": index.keyframes.tolist(),
        "time_base": index.time_base,
        "fps": index.fps,
        "width": index.width,
        "height": index.height,
        "digest": index.digest,
    }
    # Compact (json's C encoder; an indented dump of a long episode's timestamps ran the pure
    # Python one: a fifth of indexing it). A cache: one that cannot be written costs the next
    # run a read, nothing else.
    text = json.dumps(data, separators=(",", ":")).encode("utf-8")
    try:
        write_bytes_atomic(_memo_file(key), text, durable=False)
    except OSError:
        pass


def _indexed(container, stream, ref: VideoRange, label: str) -> RangeIndex:
    """:func:`_index`, or what it gave for the same range of the file in the same state."""
    key = _memo_key(ref)
    with _INDEXES_LOCK:
        found = _INDEXES.get(key) if key is not None else None
    if found is not None:
        return found
    index = _stored(key) if key is not None else None
    if index is None:
        index = _index(container, stream, ref, label)
        if key is not None:
            _store(key, index)
    if key is not None:
        with _INDEXES_LOCK:
            if len(_INDEXES) >= _INDEXES_MAX:
                _INDEXES.pop(next(iter(_INDEXES)))
            _INDEXES[key] = index
    return index


def _open(ref: VideoRange, label: str, thread_type: str | None = None):
    _regular_file(ref.path, label)
    return codec._open_video_stream(str(ref.path), label, thread_type)


def index_range(ref: VideoRange, *, name: str | None = None) -> RangeIndex:
    """The frames and digest of ``ref`` (see the module docstring), demuxed, not decoded."""
    label = name or ref.describe()
    container, stream = _open(ref, label)
    with container:
        return _indexed(container, stream, ref, label)


def read_range(
    ref: VideoRange,
    num_frames: int = 32,
    *,
    max_side: int | None = None,
    name: str | None = None,
    thread_type: str | None = None,
    max_bytes: int | None = None,
    decode: bool = True,
) -> SampledVideo:
    """``num_frames`` evenly spaced RGB frames of ``ref``, as :func:`codec.sample_video` returns
    them for a clip, read by seeking (the one reader of references; module docstring).

    With ``decode=False`` only the indices, count and rate are found (``frames`` is empty).
    Raises :class:`MediaError` naming ``name`` for a file that is gone, changed since the
    reference was made (its digest), holds no frame in the range, or does not decode.
    """
    label = name or ref.describe()
    codec.check_sampling(label, num_frames, max_side)
    container, stream = _open(ref, label, thread_type)
    if thread_type is None:
        # One decoder thread: every kept frame follows a seek, after which a threaded decoder
        # (frame threads; libdav1d's own) fills its pipeline again, decoding frames nobody
        # keeps. The prefetch reads several ranges at once instead. Issue 24's long episodes:
        # 0.25 s and 0.25 s of CPU against 0.33 s and 0.41 s with the default threads.
        stream.codec_context.thread_count = 1
    with container:
        index = _indexed(container, stream, ref, label)
        if ref.digest is not None and index.digest != ref.digest:
            raise MediaError(
                f"{label}: {ref.path} changed since its episodes were read (its frames'"
                f" digest was {ref.digest}, is {index.digest}); rerun failbench judge"
            )
        n = len(index.pts)
        if n == 0:
            raise MediaError(f"{label}: no frame lies in the clip's time range")
        indices = codec.frame_indices(n, num_frames)
        if not decode:
            empty = np.zeros((0, 0, 0, 3), dtype=np.uint8)
            return SampledVideo(empty, indices, n, index.fps)
        codec.check_decoded_size(
            label, index.width, index.height, len(indices), max_side=max_side, limit=max_bytes
        )
        frames = _decode_at_pts(container, stream, index, indices, max_side, label)
    return SampledVideo(frames, indices, n, index.fps)


def _decode_at_pts(container, stream, index: RangeIndex, indices, max_side, label) -> np.ndarray:
    """The frames at ``index.pts[indices]``: seek to the keyframe before each, unless the
    decoder already stands between that keyframe and the frame, then decode on to it."""
    rows = codec.SampledRows(indices, max_side)
    frames = None  # the decoder's output since the last seek
    at: int | None = None  # the pts of the last frame it gave
    keys = index.keyframes
    try:
        for k, i in enumerate(rows.wanted):
            target = int(index.pts[i])
            before = keys[keys <= target]
            key = int(before[-1]) if len(before) else None
            frame = None
            if frames is None or at is None or at >= target or (key is not None and key > at):
                frames, frame = _seek_to(container, stream, target, key, index, label)
            while frame is None or frame.pts is None or frame.pts < target:
                frame = next(frames, None)
                if frame is None:
                    raise MediaError(
                        f"{label}: the stream ended before the frame at"
                        f" {target * index.time_base:.3f}s"
                    )
            at = frame.pts
            if frame.pts != target:
                raise MediaError(
                    f"{label}: the frame at {target * index.time_base:.3f}s does not decode"
                    f" (the decoder gave {frame.pts * index.time_base:.3f}s)"
                )
            if frame.width * frame.height > codec.MAX_PIXELS:  # a mid-stream change of size
                codec.check_decoded_size(label, frame.width, frame.height, 1)
            rows.put(k, frame)
    except (av.error.FFmpegError, EOFError) as exc:
        raise MediaError(f"{label}: decoding failed ({exc})") from exc
    assert rows.out is not None
    return rows.out


def _seek_to(container, stream, target: int, key: int | None, index: RangeIndex, label: str):
    """Seek so the decoder's next frames lead up to ``target``; returns the decoder's frames
    and the first of them, shown at or before ``target``. A demuxer that seeks by decode time
    can land on a keyframe shown after ``target``: then it seeks once more, a keyframe earlier."""
    offsets = [target if key is None else key]
    earlier = index.keyframes[index.keyframes < offsets[0]]
    offsets.append(int(earlier[-1]) if len(earlier) else 0)
    for offset in offsets:
        container.seek(offset, stream=stream, backward=True)
        frames = container.decode(stream)
        for frame in frames:
            if frame.pts is None:
                continue
            if frame.pts <= target:
                return frames, frame
            break  # the first frame is past the target: this keyframe is too late
    raise MediaError(
        f"{label}: seeking does not reach the frame at {target * index.time_base:.3f}s"
    )


def sample_source(
    source: VideoSource | VideoRange, num_frames: int = 32, **kw: object
) -> SampledVideo:
    """:func:`read_range` for a reference, :func:`codec.sample_video` for bytes or a file."""
    if isinstance(source, VideoRange):
        return read_range(source, num_frames, **kw)  # type: ignore[arg-type]
    return codec.sample_video(source, num_frames, **kw)  # type: ignore[arg-type]


def reference_clip(ref: VideoRange, cache_dir: str | Path, key: str) -> Path:
    """A real file of ``ref`` for video-native backends (they take a clip, not frames): the
    user's own file for a whole-file reference; for a time range, the range cut once by
    :func:`codec.cut_clip` (an H.264 re-encode) into ``cache_dir``, named by its digest. Only
    backends with ``video_input: clip`` ask for it."""
    if ref.start_s is None:
        _regular_file(ref.path, key)
        return ref.path
    digest = ref.digest or index_range(ref, name=key).digest
    target = Path(cache_dir) / "clips" / f"{safe_key(key)}-{digest.split(':')[-1][:16]}.mp4"
    if target.is_file():
        return target
    data = codec.cut_clip(ref.path, ref.start_s, ref.end_s or ref.start_s, name=key)
    return write_bytes_atomic(target, data)

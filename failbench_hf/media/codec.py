"""Video and image handling with PyAV: encode, cut, probe, decode and sample frames.

Everything that touches codecs goes through this module, so codecs, pixel formats and error
messages are decided once. The builder uses the writing side (cutting a segment out of a longer
recording, checking that a video decodes); the runner uses the reading side.

Reading side:

* :func:`sample_frames` / :func:`sample_video`: the paper's evenly spaced frames (indices from
  :func:`frame_indices`), counted in decoded order, decoding once and converting to RGB only the
  frames kept, so time is that of plain decoding and memory is that of the kept frames;
* :func:`load_image`: an embedded or on-disk image as RGB;
* :func:`check_decoded_size`: every decode (a view's kept frames, an image) is sized from the
  stream or image header before any pixel is decoded, and refused over :data:`MAX_PIXELS` per
  picture or :func:`max_decoded_bytes` in all (``FAILBENCH_MAX_DECODED_MB``, 2048 MiB), with
  :func:`decode_budget` for one sample's views together. The bounds stay here, next to the
  decoders they bound: the decoders read ``MAX_PIXELS`` from this module's globals, where tests
  set it.

Its neighbours in :mod:`failbench_hf.media` hold what needs no codec:
:mod:`.files` (:class:`MediaError`, :data:`VideoSource`, the container-truncation sniffers
:func:`count_frames` runs first, and the real files video-native backends want) and
:mod:`.pattern` (the test pattern whose pixels spell the frame's own index). What the runner
makes of a row's views (per-view inputs, frame budgets, the localize-then-crop renderings) is
:mod:`failbench_hf.eval.views`.
"""

from __future__ import annotations

import contextlib
import io
import os
import threading
import warnings
from collections.abc import Iterable, Iterator, Mapping
from contextvars import ContextVar
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import PIL.Image

from .files import (
    MediaError,
    VideoSource,
    is_bytes,
    matroska_truncation,
    riff_truncation,
    source_name,
)


def _open(source: VideoSource):
    if isinstance(source, bytes | bytearray | memoryview):
        return av.open(io.BytesIO(bytes(source)), mode="r")
    return av.open(str(source), mode="r")


# --- writing ------------------------------------------------------------------------------------


def encode_video(
    frames: Iterable[np.ndarray],
    fps: float = 10.0,
    codec: str = "libx264",
    container: str = "mp4",
    crf: int | None = 18,
) -> bytes:
    """Encode RGB uint8 frames (H, W, 3) into a video file in memory and return its bytes.

    ``codec`` is a PyAV encoder name (``libx264``, ``libsvtav1``, ``mpeg4``...). Odd frame sizes
    are cropped to even ones, which 4:2:0 encoders require.
    """
    buf = io.BytesIO()
    out = av.open(buf, mode="w", format=container)
    stream = None
    count = 0
    try:
        for frame in frames:
            arr = np.ascontiguousarray(np.asarray(frame, dtype=np.uint8))
            if arr.ndim != 3 or arr.shape[2] != 3:
                raise ValueError(f"frame {count} has shape {arr.shape}; expected (H, W, 3)")
            arr = arr[: arr.shape[0] // 2 * 2, : arr.shape[1] // 2 * 2]
            if stream is None:
                rate = Fraction(fps).limit_denominator(1000)
                stream = out.add_stream(codec, rate=rate)
                stream.width, stream.height = arr.shape[1], arr.shape[0]
                stream.pix_fmt = "yuv420p"
                if crf is not None and codec in ("libx264", "libsvtav1"):
                    stream.options = {"crf": str(crf)}
                if codec == "libx264":
                    # x264's macroblock-tree rate control reads memory it has not written on
                    # small frames (seen at 32x32): the same frames then encode to different
                    # bytes from run to run, which breaks the builder's byte-for-byte
                    # determinism. Without it x264 is deterministic; the cost is a few % bitrate.
                    stream.options = {**stream.options, "x264-params": "mbtree=0"}
                if codec == "libsvtav1":
                    # SVT-AV1 prints a banner per stream unless told otherwise.
                    os.environ.setdefault("SVT_LOG", "1")
                    stream.options = {**stream.options, "preset": "12"}
            for packet in stream.encode(av.VideoFrame.from_ndarray(arr, format="rgb24")):
                out.mux(packet)
            count += 1
        if stream is None:
            raise ValueError("no frames to encode")
        for packet in stream.encode():
            out.mux(packet)
    finally:
        out.close()
    return buf.getvalue()


def clip_bounds(start_s: float, end_s: float) -> tuple[float, float]:
    """The timestamps a clip ``[start_s, end_s]`` of a longer recording keeps, within 1 µs
    (float seconds from the release's tables): the one rule of :func:`cut_clip` and of the
    references :mod:`failbench_hf.media.reference` reads in place."""
    return start_s - 1e-6, end_s + 1e-6


def cut_clip(
    source: VideoSource,
    start_s: float,
    end_s: float,
    *,
    name: str | None = None,
    codec: str = "libx264",
) -> bytes:
    """Re-encode the frames of ``source`` whose timestamps lie in [start_s, end_s] as H.264 mp4.

    Used where a source packs several attempts into one recording (REASSEMBLE's action segments,
    LeRobot v3 files holding many episodes). Seeks to the keyframe before ``start_s`` rather than
    decoding from the top. The output keeps the input's frame rate.
    """
    if end_s < start_s:
        raise MediaError(
            f"{source_name(source, name)}: clip end {end_s}s lies before its start {start_s}s"
        )
    lo, hi = clip_bounds(start_s, end_s)
    container, stream = _open_video_stream(source, source_name(source, name), None)
    with container:
        fps = float(stream.average_rate or stream.guessed_rate or 10)
        if start_s > 0 and stream.time_base is not None:
            container.seek(int(start_s / stream.time_base), stream=stream, backward=True)

        def frames():
            try:
                for frame in container.decode(stream):
                    t = frame.time
                    if t is None:
                        continue
                    if t > hi:
                        break
                    if t >= lo:
                        yield frame.to_ndarray(format="rgb24")
            except av.error.FFmpegError as exc:
                raise MediaError(f"{source_name(source, name)}: decoding failed ({exc})") from exc

        try:
            return encode_video(frames(), fps=fps, codec=codec)
        except ValueError as exc:
            if isinstance(exc, MediaError):
                raise
            raise MediaError(
                f"{source_name(source, name)}: no frames between {start_s:.3f}s and {end_s:.3f}s"
            ) from exc


# --- probing ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`probe_video` found: frame count, rate, size, codec, duration.

    With ``decode`` (the default) the count is the decoded frames and the duration runs to the
    end of the last one; without, both are the container's (0 frames when it records none).
    """

    n_frames: int
    fps: float
    width: int
    height: int
    codec: str
    duration_s: float


def probe_video(source: VideoSource, *, name: str | None = None, decode: bool = True) -> VideoInfo:
    """Open ``source`` and, with ``decode``, decode every frame to prove it is readable.

    Raises :class:`MediaError` naming ``name`` (or the path) for a file that is not a video, has no
    video stream, is truncated or holds no frames.
    """
    label = source_name(source, name)
    container, stream = _open_video_stream(source, label, None)
    with container:
        fps = float(stream.average_rate or stream.guessed_rate or 0)
        n = stream.frames
        if stream.duration is not None and stream.time_base is not None:
            duration = float(stream.duration * stream.time_base)
        else:
            duration = float(container.duration or 0) / av.time_base
        if decode:
            last_t = 0.0
            n = 0
            try:
                for frame in container.decode(stream):
                    n += 1
                    if frame.time is not None:
                        last_t = frame.time
            except av.error.FFmpegError as exc:
                raise MediaError(f"{label}: decoding failed after {n} frames ({exc})") from exc
            if n == 0:
                raise MediaError(f"{label}: the video stream holds no decodable frame")
            duration = last_t + (1.0 / fps if fps else 0.0)
        return VideoInfo(
            n_frames=int(n),
            fps=fps,
            width=int(stream.codec_context.width),
            height=int(stream.codec_context.height),
            codec=str(stream.codec_context.name),
            duration_s=float(duration),
        )


# --- reading: how much memory a decode may take ------------------------------------------------

# Pillow's decompression-bomb threshold (about 89.5 million pixels, a 9459x9459 image): above it
# Pillow only warns (and raises only at twice that), so a 450 KB PNG of 12000x12000 decoded to
# 430 MB of RGB, and to gigabytes once converted. Here it is a limit, for images and video frames.
MAX_PIXELS: int = int(PIL.Image.MAX_IMAGE_PIXELS or 89_478_485)
# What one decode (a view's kept frames, or an image) may hold, unless FAILBENCH_MAX_DECODED_MB
# says otherwise. 2 GiB is about 22x the paper's 32 frames of 1280x720 and refuses 32 frames of
# 8K (3.2 GB, which with the decoder's own buffers peaked at about 10 GB).
DEFAULT_MAX_DECODED_MB = 2048
MAX_DECODED_ENV = "FAILBENCH_MAX_DECODED_MB"


def max_decoded_bytes() -> int:
    """The decoded-size limit in bytes: ``$FAILBENCH_MAX_DECODED_MB`` MiB, else 2048 MiB."""
    raw = os.environ.get(MAX_DECODED_ENV, "").strip()
    if not raw:
        return DEFAULT_MAX_DECODED_MB << 20
    try:
        mb = float(raw)
    except ValueError:
        mb = float("nan")
    if not mb > 0 or mb == float("inf"):
        raise MediaError(f"{MAX_DECODED_ENV}={raw!r}: expected a positive number of MiB")
    return int(mb * 2**20)


def decoded_nbytes(
    width: int, height: int, frames: int = 1, *, max_side: int | None = None, channels: int = 3
) -> int:
    """The bytes ``frames`` decoded frames of ``width`` x ``height`` take as uint8 RGB, after
    the ``max_side`` downscale :func:`sample_video` applies."""
    w, h = output_size(width, height, max_side)
    return int(w) * int(h) * channels * int(frames)


@dataclass
class _Budget:
    limit: int
    used: int = 0
    label: str = ""


_BUDGET: ContextVar[_Budget | None] = ContextVar("failbench_decode_budget", default=None)


@contextlib.contextmanager
def decode_budget(label: str, limit: int | None = None) -> Iterator[None]:
    """Count every decode in this context (one sample's views) against one ``limit``.

    Without it each decode is bounded on its own by :func:`max_decoded_bytes`; inside it the
    decodes together are (the runner wraps one sample's :func:`row_inputs` in it). ``label``
    names the sample in the error. Per thread: the prefetch pool's workers each have their own.
    """
    token = _BUDGET.set(_Budget(max_decoded_bytes() if limit is None else int(limit), 0, label))
    try:
        yield
    finally:
        _BUDGET.reset(token)


def check_decoded_size(
    label: str,
    width: int,
    height: int,
    frames: int = 1,
    *,
    max_side: int | None = None,
    limit: int | None = None,
) -> int:
    """Refuse a decode before it starts when its output would not fit; returns its bytes.

    A picture (image or video frame) over :data:`MAX_PIXELS` is refused whatever ``max_side``
    says: the decoder holds it at full size before any scaling. Then the kept output, ``frames``
    x the ``max_side``-scaled size x 3, must fit ``limit`` (default :func:`max_decoded_bytes`)
    and what is left of an enclosing :func:`decode_budget`, to which it is then charged.
    Raises :class:`MediaError` naming ``label`` and the limit.
    """
    if width < 1 or height < 1:
        raise MediaError(f"{label}: the stream states no frame size ({width}x{height})")
    if width * height > MAX_PIXELS:
        raise MediaError(
            f"{label}: a {width}x{height} picture is {width * height:,} pixels, over the limit "
            f"of {MAX_PIXELS:,} (Pillow's decompression-bomb threshold); refused before decoding"
        )
    need = decoded_nbytes(width, height, frames, max_side=max_side)
    own = max_decoded_bytes() if limit is None else int(limit)
    budget = _BUDGET.get()
    if need > own:
        raise MediaError(_too_big(label, need, width, height, frames, max_side, own, "a decode"))
    if budget is not None:
        if budget.used + need > budget.limit:
            what = f"sample {budget.label!r}" if budget.label else "the sample"
            raise MediaError(
                _too_big(label, budget.used + need, width, height, frames, max_side,
                         budget.limit, what)
            )  # fmt: skip
        budget.used += need
    return need


def _too_big(
    label: str,
    need: int,
    width: int,
    height: int,
    frames: int,
    max_side: int | None,
    limit: int,
    what: str,
) -> str:
    scaled = f" scaled to a longest side of {max_side}" if max_side else ""
    hint = (
        "a smaller max_side in the task or detector"
        if max_side
        else "max_side in the task or detector to decode it scaled down"
    )
    return (
        f"{label}: {frames} frame(s) of {width}x{height}{scaled} decode to "
        f"{need / 2**20:,.0f} MiB, over the limit of {limit / 2**20:,.0f} MiB for {what} "
        f"({MAX_DECODED_ENV}); refused before decoding. Set {hint}, or raise the limit"
    )


# --- reading: evenly spaced frames --------------------------------------------------------------


def frame_indices(n_frames: int, num_frames: int) -> np.ndarray:
    """The frame indices FailBench samples: ``linspace(0, n_frames - 1, num_frames)``, rounded.

    Rounding is numpy's (to the nearest integer, halves to even), as DESIGN section 7 fixes it.
    When the clip holds fewer frames than ``num_frames`` the indices repeat, so the result always
    has ``num_frames`` entries; they never decrease.
    """
    if n_frames < 1:
        raise ValueError(f"cannot sample from {n_frames} frames")
    if num_frames < 1:
        raise ValueError(f"num_frames must be at least 1, got {num_frames}")
    return np.round(np.linspace(0, n_frames - 1, num_frames)).astype(np.int64)


@dataclass(frozen=True)
class SampledVideo:
    """What :func:`sample_video` returns.

    ``frames`` is uint8 (T, H, W, 3) RGB with T == ``len(indices)``; ``indices`` are positions in
    decoded order; ``n_frames`` is the decoded frame count they were computed from; ``fps`` is the
    stream's average rate (0.0 when the container gives none).
    """

    frames: np.ndarray
    indices: np.ndarray
    n_frames: int
    fps: float

    @property
    def sampled_fps(self) -> float | None:
        """The rate at which the sampled frames cover the clip (for models that take an fps).

        That is ``num_frames / duration`` with ``duration = n_frames / fps``; None without a rate.
        """
        if not self.fps:
            return None
        return len(self.indices) * self.fps / self.n_frames


def _open_video_stream(source: VideoSource, label: str, thread_type: str | None):
    try:
        container = _open(source)
    except (av.error.FFmpegError, OSError, EOFError) as exc:
        raise MediaError(f"{label}: cannot open as video ({exc})") from exc
    if not container.streams.video:
        container.close()
        raise MediaError(f"{label}: has no video stream")
    stream = container.streams.video[0]
    if thread_type:
        stream.thread_type = thread_type
    return container, stream


def count_frames(
    source: VideoSource, *, name: str | None = None, trust_metadata: bool = True
) -> int:
    """How many frames ``source``'s first video stream holds, without decoding any.

    Uses the container's count when it has one (mp4/mov record it; with ``trust_metadata`` off it
    is ignored), else demuxes the packets and counts the non-empty ones, which reads the file but
    runs no decoder. This is an estimate for codecs that pack several frames in a packet;
    :func:`sample_video` checks it against the frames it actually decodes.
    """
    label = source_name(source, name)
    _refuse_truncated(source, label)
    container, stream = _open_video_stream(source, label, None)
    with container:
        return _stream_frames(container, stream, label, trust_metadata)[0]


def _refuse_truncated(source: VideoSource, label: str) -> None:
    why = matroska_truncation(source) or riff_truncation(source)
    if why:
        raise MediaError(f"{label}: {why}")


def _stream_frames(container, stream, label: str, trust_metadata: bool = True) -> tuple[int, bool]:
    """:func:`count_frames` on an open container: ``(count, demuxed)``; ``demuxed`` says the
    packets were read to count them, so the container is spent for decoding."""
    if trust_metadata and stream.frames and stream.frames > 0:
        return int(stream.frames), False
    n = 0
    try:
        for packet in container.demux(stream):
            if packet.size:
                n += 1
    except (av.error.FFmpegError, EOFError) as exc:
        raise MediaError(f"{label}: demuxing failed after {n} packets ({exc})") from exc
    return n, True


def output_size(width: int, height: int, max_side: int | None) -> tuple[int, int]:
    if not max_side or max(width, height) <= max_side:
        return width, height
    scale = max_side / max(width, height)
    return max(1, round(width * scale)), max(1, round(height * scale))


def frame_rgb(frame: av.VideoFrame, size: tuple[int, int]) -> np.ndarray:
    """A decoded frame as uint8 RGB (H, W, 3) of ``size`` (width, height): one swscale call
    converts and scales; the size is passed every time so a mid-stream resolution change still
    fits the caller's output array."""
    shrink = size != (frame.width, frame.height)
    return frame.to_ndarray(
        format="rgb24",
        width=size[0],
        height=size[1],
        # Area averaging: a large downscale without it aliases fine detail.
        interpolation="AREA" if shrink else None,
    )


class SampledRows:
    """The output of a sampler, filled as the decoder reaches each wanted frame: ``wanted``
    are the unique indices in order; :meth:`put` converts the frame of ``wanted[k]`` to RGB
    once (at :func:`output_size`) into every row that shows it (repeats when the clip is
    shorter than the count asked for). The one rule for :func:`sample_video` and the reference
    reader (:mod:`failbench_hf.media.reference`), which differ only in how they reach a
    frame (decoding through, or seeking)."""

    def __init__(self, indices: np.ndarray, max_side: int | None) -> None:
        self.wanted, self._first, self._counts = np.unique(
            indices, return_index=True, return_counts=True
        )
        self._rows = len(indices)
        self._max_side = max_side
        self._size: tuple[int, int] | None = None
        self.out: np.ndarray | None = None

    def put(self, k: int, frame: av.VideoFrame) -> None:
        if self._size is None:
            self._size = output_size(frame.width, frame.height, self._max_side)
        arr = frame_rgb(frame, self._size)
        if self.out is None:
            self.out = np.empty((self._rows, *arr.shape), dtype=np.uint8)
        self.out[self._first[k] : self._first[k] + self._counts[k]] = arr


def _decode_at(
    opened: tuple[av.container.InputContainer, av.VideoStream],
    label: str,
    indices: np.ndarray,
    max_side: int | None,
    limit: int | None = None,
    check: bool = True,
) -> tuple[np.ndarray | None, int, float]:
    """Decode once, converting only the frames at ``indices``; returns (frames, decoded count, fps).

    ``opened`` is the ``(container, stream)`` of :func:`_open_video_stream`, not yet read from;
    it is closed here. ``frames`` is None when the stream ended before the last wanted index
    (the count was wrong). With ``check`` the output's size is checked first
    (:func:`check_decoded_size`, ``limit``); a second decode of the same clip for the same count
    passes ``check=False`` (it was checked and charged to the sample's budget once).
    """
    container, stream = opened
    fps = float(stream.average_rate or stream.guessed_rate or 0)
    width, height = int(stream.codec_context.width or 0), int(stream.codec_context.height or 0)
    try:
        if check:  # known from the stream header: an 8K clip is refused before any decoding
            check_decoded_size(label, width, height, len(indices), max_side=max_side, limit=limit)
    except MediaError:
        container.close()
        raise
    rows = SampledRows(indices, max_side)
    wanted = rows.wanted
    k = 0  # next position in ``wanted``
    n = 0  # frames decoded so far
    with container:
        try:
            for frame in container.decode(stream):
                if frame.width * frame.height > MAX_PIXELS:  # a mid-stream change of size
                    check_decoded_size(label, frame.width, frame.height, 1, limit=limit)
                if k < len(wanted) and n == wanted[k]:
                    rows.put(k, frame)
                    k += 1
                n += 1
                # No early break after the last wanted frame: it is the last frame of the clip
                # (linspace ends at n_frames - 1), so the rest of the loop is only the decoder's
                # flush, and running it is what proves the count was right.
        except (av.error.FFmpegError, EOFError) as exc:
            raise MediaError(f"{label}: decoding failed at frame {n} ({exc})") from exc
    return (rows.out if k == len(wanted) else None), n, fps


def check_sampling(label: str, num_frames: int, max_side: int | None) -> None:
    """The arguments of every sampler (:func:`sample_video`, :func:`.reference.read_range`)."""
    if num_frames < 1:
        raise ValueError(f"{label}: num_frames must be at least 1, got {num_frames}")
    if max_side is not None and max_side < 1:
        raise ValueError(f"{label}: max_side must be positive, got {max_side}")


def sample_video(
    video: VideoSource,
    num_frames: int = 32,
    *,
    max_side: int | None = None,
    name: str | None = None,
    thread_type: str | None = None,
    max_bytes: int | None = None,
) -> SampledVideo:
    """Sample ``num_frames`` evenly spaced RGB frames from ``video`` (a path or the file's bytes).

    Indices are :func:`frame_indices` over the real number of frames, counted in decoded order
    (never from timestamps, so variable-frame-rate clips sample the same way as constant-rate
    ones). The count comes from :func:`count_frames` (container metadata, else a packet count
    that decodes nothing); the video is then decoded once and only the kept frames are converted
    to RGB. If the decoded count disagrees with the estimate (wrong metadata, a codec packing
    several frames per packet), the indices are recomputed from the decoded count and the video
    is decoded a second time; this is the only case that decodes twice.

    A clip shorter than ``num_frames`` returns ``num_frames`` frames with repeats, exactly as the
    rounded linspace indices give, so every sample has the same T (see :func:`frame_indices`).

    ``max_side`` downscales kept frames (aspect kept) so their longer side is at most that many
    pixels, in the same conversion step. ``thread_type`` is PyAV's decoder threading (``"AUTO"``,
    ``"FRAME"``, ``"SLICE"``); the default leaves PyAV's, which suits a runner that decodes
    several videos in parallel (see benchmarks/media.py). ``name`` is used in error messages.

    Memory is bounded before decoding: the stream's frame size and the count of kept frames give
    the output's size, which must fit ``max_bytes`` (default :func:`max_decoded_bytes`) and any
    enclosing :func:`decode_budget` (see :func:`check_decoded_size`); with ``max_side`` it is
    the scaled size that counts, so a large clip is decoded scaled down when the task allows it.

    Raises :class:`MediaError` naming the source for data that is not a video, has no video
    stream, holds no frames, is truncated, fails to decode or would not fit in memory.
    """
    label = source_name(video, name)
    check_sampling(label, num_frames, max_side)
    _refuse_truncated(video, label)
    # One open serves the count and the decode when the container records the count (mp4/mov:
    # reading it reads no packet); a second open of every clip was 5.7% of a C=64 run's CPU
    # (issue 27). Counting by demuxing reads the packets, so the decode then opens it again.
    container, stream = _open_video_stream(video, label, thread_type)
    try:
        estimate, demuxed = _stream_frames(container, stream, label)
        if estimate < 1:
            raise MediaError(f"{label}: the video stream holds no frames")
    except BaseException:
        container.close()
        raise
    if demuxed:
        container.close()
        container, stream = _open_video_stream(video, label, thread_type)
    indices = frame_indices(estimate, num_frames)
    frames, decoded, fps = _decode_at((container, stream), label, indices, max_side, max_bytes)
    if decoded == 0:
        raise MediaError(f"{label}: the video stream holds no decodable frame")
    if decoded != estimate:
        indices = frame_indices(decoded, num_frames)
        frames, again, fps = _decode_at(
            _open_video_stream(video, label, thread_type), label, indices, max_side, max_bytes,
            check=False,
        )  # fmt: skip
        if again != decoded or frames is None:
            raise MediaError(
                f"{label}: decoding is not repeatable ({decoded} frames, then {again})"
            )
    assert frames is not None  # decoded == estimate, so every wanted index was reached
    return SampledVideo(frames=frames, indices=indices, n_frames=decoded, fps=fps)


def sample_frames(
    video: VideoSource,
    num_frames: int = 32,
    *,
    max_side: int | None = None,
    name: str | None = None,
    thread_type: str | None = None,
    max_bytes: int | None = None,
) -> np.ndarray:
    """``num_frames`` evenly spaced RGB frames of ``video`` as uint8 (T, H, W, 3).

    The public interface of DESIGN section 7; :func:`sample_video` documents the behaviour and
    also returns the indices, the decoded frame count and the rate.
    """
    return sample_video(
        video,
        num_frames,
        max_side=max_side,
        name=name,
        thread_type=thread_type,
        max_bytes=max_bytes,
    ).frames


# --- reading: images ----------------------------------------------------------------------------


_IMAGE_OPEN_LOCK = threading.Lock()


def open_image(fp: object, label: str) -> PIL.Image.Image:
    """``PIL.Image.open`` (the header only) with the decompression-bomb warning as an error: the
    one way the package opens an image, a source release's or a dataset's.

    ``warnings.catch_warnings`` changes the process's filters, so opens take a lock: concurrent
    prefetch workers never restore each other's filters. Decoding happens outside the lock.
    """
    with _IMAGE_OPEN_LOCK, warnings.catch_warnings():
        warnings.simplefilter("error", PIL.Image.DecompressionBombWarning)
        try:
            return PIL.Image.open(fp)  # type: ignore[arg-type]
        except (PIL.Image.DecompressionBombWarning, PIL.Image.DecompressionBombError) as exc:
            raise MediaError(
                f"{label}: refused before decoding, over the limit of {MAX_PIXELS:,} pixels "
                f"(Pillow's decompression-bomb threshold): {exc}"
            ) from None


def load_image(
    image: object, *, name: str | None = None, max_bytes: int | None = None
) -> PIL.Image.Image:
    """An RGB PIL image from a dataset ``Image()`` value: a PIL image, ``{"bytes", "path"}``
    (``Image(decode=False)``), raw bytes or a path. Raises :class:`MediaError` naming ``name``.

    The header's size is checked before the pixels are decoded (:func:`check_decoded_size`:
    :data:`MAX_PIXELS`, ``max_bytes``, an enclosing :func:`decode_budget`); Pillow's
    decompression-bomb warning is an error.
    """
    label = name or "image"
    if isinstance(image, PIL.Image.Image):
        check_decoded_size(label, image.width, image.height, limit=max_bytes)
        return image if image.mode == "RGB" else image.convert("RGB")
    data: bytes | None = None
    path: str | None = None
    if isinstance(image, Mapping):
        data = image.get("bytes")
        path = image.get("path")
    elif is_bytes(image):
        data = bytes(image)  # type: ignore[arg-type]
    elif isinstance(image, str | Path):
        path = str(image)
    else:
        raise MediaError(f"{label}: expected an image, bytes or a path, got {type(image).__name__}")
    if not data and not path:
        raise MediaError(f"{label}: the image entry holds neither bytes nor a path")
    where = f" ({path})" if path and not data else ""
    try:
        img = open_image(io.BytesIO(data) if data else path, f"{label}{where}")
        check_decoded_size(f"{label}{where}", img.width, img.height, limit=max_bytes)
        img.load()
    except (OSError, ValueError, PIL.UnidentifiedImageError) as exc:
        if isinstance(exc, MediaError):
            raise
        raise MediaError(f"{label}{where}: cannot read as an image ({exc})") from exc
    return img if img.mode == "RGB" else img.convert("RGB")

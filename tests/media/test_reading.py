"""The reading side of failbench_hf.media: frame sampling, images, cached files, crops.

Every clip is made here with PyAV from :func:`index_pattern` frames, so a returned frame says
which decoded frame it was; expected indices are computed from ``numpy.linspace`` directly.
"""

from __future__ import annotations

import io
import os
import threading
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import PIL.Image
import pytest

from failbench_hf.eval.views import (
    crop,
    frame_budget,
    is_cropped_role,
    mask_outside,
    pixel_box,
    row_inputs,
    start_end_images,
    transform_view,
    transform_views,
    upscale_crop,
)
from failbench_hf.media import (
    MediaError,
    codec,
    count_frames,
    cut_clip,
    encode_video,
    frame_indices,
    index_pattern,
    load_image,
    materialize_video,
    probe_video,
    read_index_pattern,
    sample_frames,
    sample_video,
    video_path,
    video_source,
    video_suffix,
)
from failbench_hf.subsets import SUBSETS

SIZE = 64


def expected(n_frames: int, num_frames: int) -> list[int]:
    return np.round(np.linspace(0, n_frames - 1, num_frames)).astype(int).tolist()


def pattern_clip(n: int, container: str = "mp4", codec: str = "libx264", fps: float = 10) -> bytes:
    return encode_video(
        (index_pattern(i, SIZE, SIZE) for i in range(n)), fps=fps, codec=codec, container=container
    )


def read_indices(frames: np.ndarray) -> list[int]:
    return [read_index_pattern(f) for f in frames]


def vfr_clip(path: Path, pts_ms: list[int], fmt: str) -> None:
    """Frames i = 0.. at the given millisecond timestamps, written through PyAV directly."""
    out = av.open(str(path), mode="w", format=fmt)
    stream = out.add_stream("libx264", rate=30)
    stream.width = stream.height = SIZE
    stream.pix_fmt = "yuv420p"
    stream.codec_context.time_base = Fraction(1, 1000)
    for i, t in enumerate(pts_ms):
        frame = av.VideoFrame.from_ndarray(index_pattern(i, SIZE, SIZE), format="rgb24")
        frame.pts = t
        frame.time_base = Fraction(1, 1000)
        for packet in stream.encode(frame):
            out.mux(packet)
    for packet in stream.encode():
        out.mux(packet)
    out.close()


# --- indices ------------------------------------------------------------------------------------


def test_frame_indices_are_rounded_linspace():
    assert frame_indices(10, 4).tolist() == [0, 3, 6, 9]
    assert frame_indices(300, 32).tolist() == expected(300, 32)
    assert frame_indices(1, 3).tolist() == [0, 0, 0]
    assert frame_indices(5, 1).tolist() == [0]
    with pytest.raises(ValueError):
        frame_indices(0, 4)
    with pytest.raises(ValueError):
        frame_indices(4, 0)


# --- sampling -----------------------------------------------------------------------------------


@pytest.mark.parametrize("as_path", [False, True])
def test_sample_frames_returns_the_linspace_frames(tmp_path, as_path):
    data = pattern_clip(75)
    source: bytes | Path = data
    if as_path:
        source = tmp_path / "clip.mp4"
        source.write_bytes(data)
    frames = sample_frames(source, 32)
    assert frames.dtype == np.uint8 and frames.shape == (32, SIZE, SIZE, 3)
    assert read_indices(frames) == expected(75, 32)


def test_sample_video_reports_indices_count_and_rate():
    sv = sample_video(pattern_clip(40, fps=20), 8)
    assert sv.indices.tolist() == expected(40, 8)
    assert sv.n_frames == 40 and sv.fps == pytest.approx(20)
    assert sv.sampled_fps == pytest.approx(8 * 20 / 40)
    assert read_indices(sv.frames) == expected(40, 8)


def test_short_clip_repeats_frames_as_linspace_gives():
    frames = sample_frames(pattern_clip(5), 32)
    assert frames.shape[0] == 32
    assert read_indices(frames) == expected(5, 32)
    assert sorted(set(read_indices(frames))) == [0, 1, 2, 3, 4]


def test_single_frame_clip():
    assert read_indices(sample_frames(pattern_clip(1), 4)) == [0, 0, 0, 0]


@pytest.mark.parametrize("fmt,suffix", [("mp4", ".mp4"), ("matroska", ".mkv")])
def test_variable_frame_rate_is_indexed_by_decoded_order(tmp_path, fmt, suffix):
    rng = np.random.default_rng(7)
    gaps = rng.choice([5, 20, 33, 90, 250], size=59)
    pts = [0, *np.cumsum(gaps).tolist()]
    path = tmp_path / f"vfr{suffix}"
    vfr_clip(path, pts, fmt)
    with av.open(str(path)) as c:
        times = [f.time for f in c.decode(video=0)]
    # The clip really is variable-rate, so timestamp-based sampling would pick other frames.
    assert len(times) == 60 and len(set(np.round(np.diff(times), 3))) >= 4
    by_time = [int(np.argmin(np.abs(np.array(times) - t))) for t in np.linspace(0, times[-1], 12)]
    assert by_time != expected(60, 12)
    assert read_indices(sample_frames(path, 12)) == expected(60, 12)


@pytest.mark.parametrize(
    "container,codec,suffix",
    [("matroska", "libx264", ".mkv"), ("webm", "libsvtav1", ".webm")],
)
def test_containers_without_a_frame_count(tmp_path, container, codec, suffix):
    data = pattern_clip(37, container=container, codec=codec)
    with av.open(io.BytesIO(data)) as c:
        assert not c.streams.video[0].frames  # the precondition this test is about
    path = tmp_path / f"clip{suffix}"
    path.write_bytes(data)
    assert count_frames(path) == 37
    assert read_indices(sample_frames(path, 10)) == expected(37, 10)
    assert read_indices(sample_frames(data, 10)) == expected(37, 10)


def test_av1_in_mp4():
    # LeRobot-style AV1 mp4 (libsvtav1, decoded by libdav1d).
    data = pattern_clip(21, codec="libsvtav1")
    assert read_indices(sample_frames(data, 6)) == expected(21, 6)


def test_count_frames_by_packets_matches_metadata():
    data = pattern_clip(23)
    assert count_frames(data) == 23
    assert count_frames(data, trust_metadata=False) == 23


@pytest.mark.parametrize("wrong", [30, 12, 1])
def test_wrong_frame_count_is_corrected_by_the_decoded_count(monkeypatch, wrong):
    # Metadata that lies (too many or too few frames): the decoded count wins.
    monkeypatch.setattr(codec, "_stream_frames", lambda *a, **k: (wrong, False))
    sv = sample_video(pattern_clip(20), 6)
    assert sv.n_frames == 20
    assert read_indices(sv.frames) == expected(20, 6)


@pytest.mark.parametrize("wrong", [50, 12])
def test_wrong_frame_count_in_the_file_itself(wrong):
    # The same through a real header: an AVI whose stream header (strh dwLength) misstates the
    # count, which FFmpeg reports as the stream's frame count.
    data = bytearray(pattern_clip(30, container="avi", codec="mpeg4"))
    at = data.find(b"strh") + 8 + 32  # dwLength: the 9th 32-bit field of the strh chunk
    assert int.from_bytes(data[at : at + 4], "little") == 30
    data[at : at + 4] = wrong.to_bytes(4, "little")
    with av.open(io.BytesIO(bytes(data))) as c:
        assert c.streams.video[0].frames == wrong  # the precondition this test is about
    sv = sample_video(bytes(data), 6)
    assert sv.n_frames == 30 and read_indices(sv.frames) == expected(30, 6)


def test_decodes_once_when_the_count_is_right(monkeypatch):
    calls = []
    real = codec._decode_at

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(codec, "_decode_at", spy)
    sample_frames(pattern_clip(20), 6)
    sample_frames(pattern_clip(20, container="matroska"), 6)
    assert len(calls) == 2


def test_one_open_per_clip_when_the_container_records_the_count(monkeypatch):
    # mp4 records its frame count: the count and the decode share one open (issue 27). A
    # container without one (matroska) is demuxed to count, then opened afresh to decode.
    opens = []
    real = codec._open

    def spy(source):
        opens.append(1)
        return real(source)

    monkeypatch.setattr(codec, "_open", spy)
    sv = sample_video(pattern_clip(20), 6)
    assert len(opens) == 1 and read_indices(sv.frames) == expected(20, 6)
    opens.clear()
    sv = sample_video(pattern_clip(20, container="matroska"), 6)
    assert len(opens) == 2 and read_indices(sv.frames) == expected(20, 6)


def test_only_kept_frames_are_converted(monkeypatch):
    converted = []
    real = av.VideoFrame.to_ndarray

    class Spy:
        def __init__(self, frame):
            self._frame = frame

        def __getattr__(self, name):
            return getattr(self._frame, name)

        def to_ndarray(self, **kwargs):
            converted.append(1)
            return real(self._frame, **kwargs)

    real_open = codec._open_video_stream

    def open_spy(*args, **kwargs):
        container, stream = real_open(*args, **kwargs)
        decode = container.decode

        class Wrapped:
            def __enter__(self):
                return self

            def __exit__(self, *exc):
                container.close()

            def decode(self, *a):
                return (Spy(f) for f in decode(*a))

        return Wrapped(), stream

    monkeypatch.setattr(codec, "_open_video_stream", open_spy)
    frames = sample_frames(pattern_clip(60), 7)
    assert read_indices(frames) == expected(60, 7)
    assert len(converted) == 7


def test_max_side_downscales_keeping_aspect():
    data = encode_video(index_pattern(i, 48, 64) for i in range(9))
    frames = sample_frames(data, 3, max_side=32)
    assert frames.shape == (3, 24, 32, 3)
    assert read_indices(frames) == expected(9, 3)  # the content survives the downscale
    assert sample_frames(data, 3, max_side=100).shape == (3, 48, 64, 3)


def test_thread_type_gives_the_same_frames():
    data = pattern_clip(50)
    assert read_indices(sample_frames(data, 9, thread_type="AUTO")) == expected(50, 9)


# --- bad media ----------------------------------------------------------------------------------


def test_garbage_bytes_name_the_source():
    with pytest.raises(MediaError, match="sample x/1 view front.*cannot open"):
        sample_frames(b"\x00not a video" * 50, 4, name="sample x/1 view front")
    with pytest.raises(MediaError, match="600 bytes of video"):
        sample_frames(b"\x00not a video" * 50, 4)


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(MediaError, match="nope.mp4"):
        sample_frames(tmp_path / "nope.mp4", 4)


def test_truncated_mp4_names_the_file(tmp_path):
    data = pattern_clip(40)
    path = tmp_path / "cut.mp4"
    path.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(MediaError, match="cut.mp4"):
        sample_frames(path, 8)


def test_truncated_faststart_mp4(tmp_path):
    # moov first: the file opens, and the missing samples surface while decoding.
    path = tmp_path / "fast.mp4"
    out = av.open(str(path), mode="w", options={"movflags": "faststart"})
    stream = out.add_stream("libx264", rate=10)
    stream.width = stream.height = SIZE
    stream.pix_fmt = "yuv420p"
    for i in range(40):
        for p in stream.encode(av.VideoFrame.from_ndarray(index_pattern(i, SIZE, SIZE))):
            out.mux(p)
    for p in stream.encode():
        out.mux(p)
    out.close()
    assert read_indices(sample_frames(path, 5)) == expected(40, 5)
    data = path.read_bytes()
    cut = tmp_path / "fast_cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    with pytest.raises(MediaError, match="fast_cut.mp4"):
        sample_frames(cut, 5)


@pytest.mark.parametrize("container,codec", [("matroska", "libx264"), ("webm", "libsvtav1")])
def test_truncated_matroska_is_an_error_not_a_shorter_clip(container, codec):
    data = pattern_clip(40, container=container, codec=codec)
    for frac in (0.5, 0.97):
        with pytest.raises(MediaError, match="truncated.*Matroska"):
            sample_frames(data[: int(len(data) * frac)], 8, name="clip.mkv")


def test_truncated_avi_is_an_error_not_a_shorter_clip(tmp_path):
    data = pattern_clip(30, container="avi", codec="mpeg4")
    assert read_indices(sample_frames(data, 5)) == expected(30, 5)
    path = tmp_path / "clip.avi"
    for frac in (0.9, 0.99):
        path.write_bytes(data[: int(len(data) * frac)])
        with pytest.raises(MediaError, match="clip.avi: truncated.*RIFF"):
            sample_frames(path, 5)


def test_corrupted_mp4(tmp_path):
    data = pattern_clip(40)
    start, end = data.find(b"mdat") + 4, data.find(b"moov") - 4
    assert 0 < start < end
    # mdat holds the coded frames as length-prefixed NAL units (ISO/IEC 14496-15): a first NAL
    # length past the end of the sample is refused by every H.264 decoder build, where flipping
    # coded bytes at fixed offsets lands wherever this build's x264 put them (and a decoder
    # may conceal it).
    payload = bytearray(data)
    payload[start : start + 4] = (0x7FFFFFFF).to_bytes(4, "big")
    path = tmp_path / "bad.mp4"
    path.write_bytes(bytes(payload))
    with pytest.raises(MediaError, match="bad.mp4: decoding failed at frame"):
        sample_frames(path, 8)
    index = bytearray(data)
    for k in range(end, len(data) - 8, 37):  # the moov index
        index[k] ^= 0x5A
    path.write_bytes(bytes(index))
    with pytest.raises(MediaError, match="bad.mp4"):
        sample_frames(path, 8)


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_frames"):
        sample_frames(pattern_clip(3), 0)
    with pytest.raises(ValueError, match="max_side"):
        sample_frames(pattern_clip(3), 2, max_side=0)


# --- writing side: probe and cut ---------------------------------------------------------------


def test_probe_video_counts_decoded_frames():
    info = probe_video(pattern_clip(17, fps=5))
    assert (info.n_frames, info.width, info.height, info.codec) == (17, SIZE, SIZE, "h264")
    assert info.fps == pytest.approx(5) and info.duration_s == pytest.approx(17 / 5)
    # Without decoding: the container's count and duration (mkv records no count).
    for container, n in (("mp4", 17), ("matroska", 0)):
        quick = probe_video(pattern_clip(17, container=container, fps=5), decode=False)
        assert quick.n_frames == n and quick.duration_s == pytest.approx(17 / 5)
    with pytest.raises(MediaError, match="sample q/1: cannot open as video"):
        probe_video(b"\x00not a video" * 50, name="sample q/1")


def test_cut_clip_keeps_the_frames_in_the_window(tmp_path):
    data = pattern_clip(40, fps=10)
    cut = cut_clip(data, 1.0, 2.0)
    # Frames at 1.0 s .. 2.0 s of a 10 fps clip are frames 10..20, both ends included.
    assert read_indices(sample_frames(cut, 11)) == list(range(10, 21))
    with pytest.raises(MediaError, match="no frames between"):
        cut_clip(data, 50.0, 60.0, name="rec.mp4")
    with pytest.raises(MediaError, match="lies before its start"):
        cut_clip(data, 2.0, 1.0)
    with pytest.raises(MediaError, match="nope.mp4: cannot open as video"):
        cut_clip(tmp_path / "nope.mp4", 0.0, 1.0)


# --- images -------------------------------------------------------------------------------------


def _png(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    PIL.Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def test_load_image_from_every_dataset_form(tmp_path):
    arr = index_pattern(77, SIZE, SIZE)
    data = _png(arr)
    path = tmp_path / "f.png"
    path.write_bytes(data)
    forms = [
        PIL.Image.fromarray(arr).convert("RGBA"),
        {"bytes": data, "path": "ignored.png"},
        {"bytes": None, "path": str(path)},
        data,
        path,
    ]
    for form in forms:
        img = load_image(form)
        assert img.mode == "RGB" and np.array_equal(np.asarray(img), arr)


def test_bad_images_name_where_they_came_from(tmp_path):
    with pytest.raises(MediaError, match="view v0, start.*cannot read"):
        load_image({"bytes": b"nope", "path": None}, name="view v0, start")
    with pytest.raises(MediaError, match="missing.png"):
        load_image(tmp_path / "missing.png", name="frame")
    with pytest.raises(MediaError, match="neither bytes nor a path"):
        load_image({"bytes": None, "path": None})


# --- cached video files -------------------------------------------------------------------------


def test_video_suffix_from_magic_bytes():
    assert video_suffix(pattern_clip(3)) == ".mp4"
    assert video_suffix(pattern_clip(3, container="matroska")) == ".mkv"
    assert video_suffix(pattern_clip(3, container="webm", codec="libsvtav1")) == ".webm"
    with pytest.raises(MediaError):
        video_suffix(b"\x00" * 100)


def test_materialize_video_is_idempotent(tmp_path):
    data = pattern_clip(6)
    first = materialize_video(data, tmp_path / "cache", "rh20t/t0001/external")
    assert first.suffix == ".mp4" and first.read_bytes() == data
    assert "/" not in first.name and first.name.startswith("rh20t_t0001_external-")
    stamp = first.stat().st_mtime_ns, first.stat().st_ino
    again = materialize_video(data, tmp_path / "cache", "rh20t/t0001/external")
    assert again == first and (again.stat().st_mtime_ns, again.stat().st_ino) == stamp
    other = materialize_video(pattern_clip(7), tmp_path / "cache", "rh20t/t0001/external")
    assert other != first  # new bytes under the same key never reuse the old file
    mkv = materialize_video(pattern_clip(6, container="matroska"), tmp_path / "cache", "k")
    assert mkv.suffix == ".mkv"
    assert read_indices(sample_frames(first, 3)) == expected(6, 3)
    assert not [p for p in (tmp_path / "cache").iterdir() if p.name.startswith(".")]


def test_materialize_video_replaces_a_partial_file(tmp_path):
    data = pattern_clip(6)
    target = materialize_video(data, tmp_path, "k")
    target.write_bytes(data[:10])  # a file left by something that did not write atomically
    assert materialize_video(data, tmp_path, "k").read_bytes() == data


def test_materialize_video_leaves_nothing_when_the_write_fails(tmp_path, monkeypatch):
    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        materialize_video(pattern_clip(6), tmp_path, "k")
    assert list(tmp_path.iterdir()) == []


def test_materialize_video_concurrent_writers(tmp_path):
    data = pattern_clip(30)
    paths, errors = [], []

    def work():
        try:
            paths.append(materialize_video(data, tmp_path, "same/key"))
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(set(paths)) == 1
    assert paths[0].read_bytes() == data
    assert [p.name for p in tmp_path.iterdir()] == [paths[0].name]


def test_video_source_and_path(tmp_path):
    data = pattern_clip(4)
    assert video_source({"bytes": data, "path": "x.mp4"}) is data
    with pytest.raises(MediaError, match="Video\\(decode=False\\)"):
        video_source(object(), name="s/1 view front")
    on_disk = tmp_path / "own.mp4"
    on_disk.write_bytes(data)
    assert video_path(on_disk, tmp_path / "c", "k") == on_disk  # the package's own file
    made = video_path({"bytes": data, "path": "gone.mp4"}, tmp_path / "c", "k")
    assert made.parent == tmp_path / "c" and made.read_bytes() == data
    with pytest.raises(MediaError, match="does not exist"):
        video_path(tmp_path / "gone.mp4", tmp_path / "c", "k")


@pytest.mark.timeout(30)
@pytest.mark.parametrize("target", ["fifo", "/etc/passwd", "clip"])
def test_a_path_only_entry_is_refused_naming_the_sample_and_never_opened(tmp_path, target):
    # Issue 17 item 7: only bytes the dataset holds are media. A FIFO used to hang the reader.
    from failbench_hf.media import held_media_bytes

    if target == "fifo":
        path = tmp_path / "fifo.mp4"
        os.mkfifo(path)
    elif target == "clip":
        path = tmp_path / "outside.mp4"
        path.write_bytes(pattern_clip(4))
    else:
        path = Path(target)
    entry = {"bytes": None, "path": str(path)}
    name = "sample 's/1', view 'front'"
    for call in (
        lambda: held_media_bytes(entry, name=name),
        lambda: video_source(entry, name=name),
        lambda: video_path(entry, tmp_path / "c", name),
        lambda: held_media_bytes(str(path), name=name),
    ):
        with pytest.raises(MediaError, match=r"sample 's/1', view 'front': the media entry"):
            call()


# --- views and budgets --------------------------------------------------------------------------


def _views(subset: str, layout: int = 0) -> list[dict]:
    return [
        {"name": v.name, "role": v.role, "media": v.media} for v in SUBSETS[subset].layouts[layout]
    ]


def test_frame_budget_forms():
    views = _views("armnetbench")  # overhead (fixed), front (fixed), wrist (wrist)
    assert frame_budget(views, 32) == {"overhead": 32, "front": 32, "wrist": 32}
    assert frame_budget(views, {"per_view": 8}) == {"overhead": 8, "front": 8, "wrist": 8}
    assert frame_budget(views, {"total": 32}) == {"overhead": 11, "front": 11, "wrist": 10}
    assert frame_budget(views, {"by_role": {"wrist": 0}, "per_view": 16}) == {
        "overhead": 16,
        "front": 16,
        "wrist": 0,
    }
    assert frame_budget(views, {"by_view": {"front": 4}, "by_role": {"fixed": 12}}) == {
        "overhead": 12,
        "front": 4,
        "wrist": 32,
    }
    specs = SUBSETS["ur5fail"].views
    assert frame_budget(specs, {"total": 5}) == {v.name: 2 for v in specs}


@pytest.mark.parametrize(
    "bad",
    [-1, True, 2.5, {"total": 2}, {"total": 8, "per_view": 2}, {"nframes": 3}, {"by_role": [1]}],
)
def test_frame_budget_rejects_malformed_specs(bad):
    with pytest.raises(ValueError):
        frame_budget(_views("armnetbench"), bad)


def _row(sample_id: str, views: list[dict], n_video_frames: list[int]) -> dict:
    videos = [
        {"bytes": pattern_clip(n), "path": f"{v['name']}.mp4"}
        for v, n in zip([v for v in views if v["media"] == "video"], n_video_frames, strict=True)
    ]
    frames = [
        {
            "view": v["name"],
            "position": pos,
            "image": {"bytes": _png(index_pattern(i)), "path": None},
        }
        for v in views
        if v["media"] == "frames"
        for pos, i in (("start", 3), ("end", 9))
    ]
    return {"sample_id": sample_id, "views": views, "videos": videos, "frames": frames}


def test_row_inputs_video_views():
    views = _views("rh20t")  # external (fixed), wrist (wrist)
    row = _row("rh20t/t1", views, [50, 20])
    got = row_inputs(row, {"by_role": {"wrist": 4}, "per_view": 8})
    assert [(g.name, g.role, g.media) for g in got] == [
        ("external", "fixed", "video"),
        ("wrist", "wrist", "video"),
    ]
    assert read_indices(got[0].frames) == expected(50, 8)
    assert read_indices(got[1].frames) == expected(20, 4)
    assert got[0].sampled.n_frames == 50 and got[0].video is row["videos"][0]["bytes"]
    assert len(got[1].images()) == 4 and got[1].images()[0].size == (SIZE, SIZE)
    only_fixed = row_inputs(row, {"by_role": {"wrist": 0}})
    assert [g.name for g in only_fixed] == ["external"]
    lazy = row_inputs(row, 8, decode=False)
    assert all(g.frames is None and g.video is not None for g in lazy)


def test_row_inputs_frame_views():
    views = _views("ur5fail")
    row = _row("ur5fail/e1", views, [])
    got = row_inputs(row, 32)
    assert [g.name for g in got] == [v["name"] for v in views]
    for g in got:
        assert [read_index_pattern(np.asarray(im)) for im in g.images()] == [3, 9]


def test_row_inputs_errors_name_sample_and_view():
    views = _views("rh20t")
    row = _row("rh20t/t2", views, [10, 10])
    row["videos"][1] = {"bytes": b"\x00garbage" * 20, "path": None}
    with pytest.raises(MediaError, match="sample 'rh20t/t2', view 'wrist'"):
        row_inputs(row, 4)
    row["videos"] = row["videos"][:1]
    with pytest.raises(MediaError, match="1 videos for 2 video views"):
        row_inputs(row, 4)
    frow = _row("ur5fail/e2", _views("ur5fail"), [])
    frow["frames"] = [f for f in frow["frames"] if f["position"] != "end"]
    with pytest.raises(MediaError, match="sample 'ur5fail/e2', view 'viewpoint_0'.*no end frame"):
        row_inputs(frow, 4)
    frow = _row("ur5fail/e3", _views("ur5fail"), [])
    frow["frames"].append(dict(frow["frames"][0]))
    with pytest.raises(MediaError, match="more than one start frame"):
        start_end_images(frow, "viewpoint_0")
    frow = _row("ur5fail/e4", _views("ur5fail"), [])
    frow["frames"][1]["image"] = {"bytes": b"not a png", "path": None}
    with pytest.raises(MediaError, match="sample 'ur5fail/e4', view 'viewpoint_0', end frame"):
        row_inputs(frow, 4)


def test_row_inputs_on_a_rowfactory_row():
    from rowfactory import make_row

    row = make_row("roboarena", "k1", 1, n_frames=9)
    got = row_inputs(row, 3)
    assert [g.name for g in got] == [v["name"] for v in row["views"]]
    for g in got:
        assert read_indices(g.frames) == expected(9, 3)


# --- crops --------------------------------------------------------------------------------------


def _grid_image(width: int = 20, height: int = 10) -> np.ndarray:
    """Pixel (y, x) holds (x, y, 7): every crop says where it came from."""
    yy, xx = np.mgrid[0:height, 0:width]
    return np.stack([xx, yy, np.full_like(xx, 7)], axis=-1).astype(np.uint8)


def test_pixel_box_units_clamping_and_order():
    assert pixel_box((0.1, 0.2, 0.5, 0.6), 20, 10) == (2, 2, 10, 6)
    assert pixel_box((100, 200, 500, 600), 20, 10, units="per_mille") == (2, 2, 10, 6)
    assert pixel_box((2, 2, 10, 6), 20, 10, units="pixels") == (2, 2, 10, 6)
    # outward to whole pixels, clamped to the image, corners in either order
    assert pixel_box((2.5, 1.2, 9.1, 5.5), 20, 10, units="pixels") == (2, 1, 10, 6)
    assert pixel_box((-0.5, -1, 1.7, 3), 20, 10) == (0, 0, 20, 10)
    assert pixel_box((0.5, 0.6, 0.1, 0.2), 20, 10) == (2, 2, 10, 6)
    assert pixel_box((5, 5, 5, 5), 20, 10, units="pixels") == (5, 5, 6, 6)  # at least 1x1
    for bad in [(1.2, 0, 1.5, 1), (0, 0, 1), (0, 0, float("nan"), 1)]:
        with pytest.raises(ValueError):
            pixel_box(bad, 20, 10)
    with pytest.raises(ValueError, match="units"):
        pixel_box((0, 0, 1, 1), 20, 10, units="percent")


def test_crop_arrays_stacks_and_pil():
    img = _grid_image()
    cut = crop(img, (2, 3, 12, 8), units="pixels")
    assert cut.shape == (5, 10, 3) and cut[0, 0].tolist() == [2, 3, 7]
    assert cut[-1, -1].tolist() == [11, 7, 7]
    stack = np.stack([img, img])
    assert crop(stack, (0.5, 0.5, 1, 1)).shape == (2, 5, 10, 3)
    pil = crop(PIL.Image.fromarray(img), (2, 3, 12, 8), units="pixels")
    assert pil.size == (10, 5) and np.array_equal(np.asarray(pil), cut)


def test_mask_outside_keeps_the_box_only():
    img = _grid_image() + 1
    out = mask_outside(img, (2, 3, 12, 8), units="pixels")
    assert out.shape == img.shape
    assert np.array_equal(out[3:8, 2:12], img[3:8, 2:12])
    inside = np.zeros(img.shape[:2], bool)
    inside[3:8, 2:12] = True
    assert (out[~inside] == 0).all()
    pil = mask_outside(PIL.Image.fromarray(img), (2, 3, 12, 8), units="pixels")
    assert np.array_equal(np.asarray(pil), out)


def test_upscale_crop_restores_the_frame_size():
    img = np.zeros((40, 60, 3), np.uint8)
    img[:, :30] = (200, 10, 10)  # left half red, right half blue
    img[:, 30:] = (10, 10, 200)
    out = upscale_crop(img, (0, 0, 0.5, 1))
    assert out.shape == img.shape
    assert np.abs(out.astype(int) - (200, 10, 10)).max() <= 1  # only red survives
    pil = upscale_crop(PIL.Image.fromarray(img), (0, 0, 0.5, 0.5))
    assert pil.size == (60, 40)
    kept = upscale_crop(img, (0, 0, 0.25, 1), keep_aspect=True)
    assert kept.shape[:2] == (40, 15)
    stack = upscale_crop(np.stack([img, img, img]), (0.5, 0, 1, 1))
    assert stack.shape == (3, 40, 60, 3) and np.abs(stack.astype(int) - (10, 10, 200)).max() <= 1


def test_transform_view_touches_fixed_views_only():
    views = _views("rh20t")
    row = _row("rh20t/t3", views, [10, 10])
    external, wrist = row_inputs(row, 4)
    assert is_cropped_role("fixed") and not is_cropped_role("wrist")
    assert not is_cropped_role("moving")
    cut = transform_view(external, (0, 0, 0.5, 0.5), "crop")
    assert cut.frames.shape == (4, SIZE // 2, SIZE // 2, 3) and cut.video is None
    assert transform_view(wrist, (0, 0, 0.5, 0.5), "crop") is wrist
    assert transform_view(external, None, "crop") is external
    assert transform_view(external, (0, 0, 0.5, 0.5), "none") is external
    masked = transform_view(external, (0, 0, 0.5, 0.5), "mask")
    assert masked.frames.shape == external.frames.shape and (masked.frames[:, 40:, 40:] == 0).all()
    up = transform_view(external, (0, 0, 0.5, 0.5), "upscale")
    assert up.frames.shape == external.frames.shape
    with pytest.raises(ValueError, match="crop mode"):
        transform_view(wrist, (0, 0, 1, 1), "zoom")
    frame_view = row_inputs(_row("ur5fail/e3", _views("ur5fail"), []), 4)[0]
    cropped = transform_view(frame_view, (0, 0, 500, 250), "crop", units="per_mille")
    assert cropped.start.size == (16, 8) and cropped.end.size == (16, 8)


def test_transform_views_one_box_or_one_per_view():
    views = _views("armnetbench")  # overhead, front (fixed), wrist
    inputs = row_inputs(_row("armnetbench/e1", views, [6, 6, 6]), 2)
    half = (0, 0, 0.5, 1)
    shared = transform_views(inputs, half, "crop")
    assert [v.frames.shape[2] for v in shared] == [SIZE // 2, SIZE // 2, SIZE]
    per_view = transform_views(inputs, {"front": half, "wrist": half}, "crop")
    assert [v.frames.shape[2] for v in per_view] == [SIZE, SIZE // 2, SIZE]

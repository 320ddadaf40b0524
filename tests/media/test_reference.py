"""References read where they lie (failbench_hf.media.reference): the frames equal a plain PyAV
decode of the user's file at the protocol's timestamps, for an episode's range of a LeRobot v3
shared file and for a whole file; references are read only inside explicit roots; an edited
file is seen."""

from __future__ import annotations

import os
from pathlib import Path

import av
import numpy as np
import pytest

from failbench_hf import media
from failbench_hf.media.reference import (
    VideoRange,
    index_range,
    read_range,
    reference_clip,
    resolve_reference,
)
from tests.judge.v3_shared import VIDEO_PATH, flip_a_byte_in_place, write_v3_dataset

CAM = "observation.images.front"
EPISODES, FRAMES, FPS = 3, 40, 30


def _plain_decode(path: Path) -> list[tuple[float, np.ndarray]]:
    """Every frame of ``path`` with its time, decoded front to back by PyAV, nothing else."""
    with av.open(str(path)) as container:
        return [(f.time, f.to_ndarray(format="rgb24")) for f in container.decode(video=0)]


def _expected(decoded, start: float | None, end: float | None, k: int) -> np.ndarray:
    clip = [a for t, a in decoded if start is None or start - 1e-6 <= t <= end + 1e-6]
    return np.stack([clip[i] for i in media.frame_indices(len(clip), k)])


@pytest.fixture(scope="module", params=[("av1", 2), ("h264", 2), ("h264", 250)])
def shared(request, tmp_path_factory):
    """A LeRobot v3 dataset, episodes packed in one file: AV1 and H.264 (B-frames) with
    lerobot's GOP of 2, and H.264 with x264's long GOP (seeking then decodes on)."""
    codec, gop = request.param
    root = tmp_path_factory.mktemp(f"v3-{codec}-{gop}")
    write_v3_dataset(
        root, episodes=EPISODES, frames=FRAMES, width=64, height=48, fps=FPS, codec=codec, gop=gop
    )
    path = root / VIDEO_PATH.format(video_key=CAM, chunk_index=0, file_index=0)
    return root, path, _plain_decode(path)


@pytest.mark.parametrize("k", [32, 7, 64])
def test_episode_ranges_equal_a_plain_decode(shared, k):
    _, path, decoded = shared
    assert len(decoded) == EPISODES * FRAMES
    for e in range(EPISODES):
        # The judge's reading of lerobot's columns: [from_timestamp, to_timestamp - half a frame].
        start, end = e * FRAMES / FPS, (e + 1) * FRAMES / FPS - 0.5 / FPS
        sv = read_range(VideoRange(path, start, end), k)
        assert sv.n_frames == FRAMES  # the episode's own frames, none of its neighbours'
        assert np.array_equal(sv.indices, media.frame_indices(FRAMES, k))
        assert np.array_equal(sv.frames, _expected(decoded, start, end, k))
        assert sv.fps == pytest.approx(FPS)
        # The frames' own pixels name them: episode e, frames at the protocol's indices.
        got = [media.read_index_pattern(f) for f in sv.frames]
        assert got == [e * 1000 + int(i) for i in sv.indices]


def test_whole_file_equals_a_plain_decode(shared):
    _, path, decoded = shared
    sv = read_range(VideoRange(path), 32)
    assert sv.n_frames == len(decoded)
    assert np.array_equal(sv.frames, _expected(decoded, None, None, 32))
    # And it agrees with the decode-everything sampler FailBench's own clips use.
    assert np.array_equal(sv.frames, media.sample_video(path, 32).frames)


def test_the_packet_table_reads_what_demuxing_reads(shared, monkeypatch):
    """Where the container's packet table stands for the demuxer (AV1: no B-frames), the range
    is read from it and the file's bytes; H.264 with B-frames is demuxed. Either way the index,
    digest included, is the one demuxing gives."""
    from failbench_hf.media import reference

    _, path, _ = shared
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        # PyAV 15 (lmms-eval's pin) has no packet table: it demuxes, for the same index.
        has_table = hasattr(stream, "index_entries")
        assert reference._table_may_apply(stream) == (
            has_table and stream.codec_context.name != "h264"
        )
    refs = [VideoRange(path)] + [
        VideoRange(path, e * FRAMES / FPS, (e + 1) * FRAMES / FPS - 0.5 / FPS)
        for e in range(EPISODES)
    ]
    monkeypatch.setattr(reference, "_INDEXES", {})  # this process's memo: read afresh
    fast = [index_range(r) for r in refs]
    monkeypatch.setattr(reference, "_INDEXES", {})
    monkeypatch.setattr(reference, "_table_may_apply", lambda stream: False)
    demuxed = [index_range(r) for r in refs]
    for a, b in zip(fast, demuxed, strict=True):
        assert a.digest == b.digest
        assert np.array_equal(a.pts, b.pts) and np.array_equal(a.keyframes, b.keyframes)
        assert (a.fps, a.width, a.height, a.time_base) == (b.fps, b.width, b.height, b.time_base)


def test_max_side_and_indices_without_decoding(shared):
    _, path, _ = shared
    ref = VideoRange(path, FRAMES / FPS, 2 * FRAMES / FPS - 0.5 / FPS)
    small = read_range(ref, 8, max_side=32)
    assert small.frames.shape == (8, 24, 32, 3)
    free = read_range(ref, 8, decode=False)
    assert free.frames.size == 0 and np.array_equal(free.indices, small.indices)


def test_references_are_read_only_inside_the_roots(tmp_path):
    inside = tmp_path / "input"
    inside.mkdir()
    clip = inside / "a.mp4"
    clip.write_bytes(media.encode_video([media.index_pattern(i) for i in range(4)]))
    outside = tmp_path / "elsewhere.mp4"
    outside.write_bytes(clip.read_bytes())
    entry = {"path": str(clip), "start_s": None, "end_s": None}
    assert resolve_reference(entry, [inside], name="s").path == clip.resolve()
    with pytest.raises(media.MediaError, match="only bytes the dataset holds"):
        resolve_reference(entry, [], name="s")  # failbench eval names no roots
    with pytest.raises(media.MediaError, match="lies outside the inputs"):
        resolve_reference({**entry, "path": str(outside)}, [inside], name="s")
    with pytest.raises(media.MediaError, match="lies outside the inputs"):
        resolve_reference(
            {**entry, "path": str(inside / ".." / "elsewhere.mp4")}, [inside], name="s"
        )
    link = inside / "link.mp4"
    link.symlink_to(outside)
    with pytest.raises(media.MediaError, match="lies outside the inputs"):
        resolve_reference({**entry, "path": str(link)}, [inside], name="s")
    fifo = inside / "fifo.mp4"
    os.mkfifo(fifo)
    with pytest.raises(media.MediaError, match="not a regular file"):
        resolve_reference({**entry, "path": str(fifo)}, [inside], name="s")
    with pytest.raises(media.MediaError, match="not absolute"):
        resolve_reference({**entry, "path": "a.mp4"}, [inside], name="s")
    with pytest.raises(media.MediaError, match="not a range"):
        resolve_reference({**entry, "start_s": 2.0, "end_s": 1.0}, [inside], name="s")


def test_a_same_size_edit_changes_the_digest_and_is_refused(shared, tmp_path):
    _, source, _ = shared
    path = tmp_path / "file-000.mp4"
    path.write_bytes(source.read_bytes())
    ref = VideoRange(path, FRAMES / FPS, 2 * FRAMES / FPS - 0.5 / FPS)
    made = index_range(ref)
    ok = read_range(VideoRange(ref.path, ref.start_s, ref.end_s, made.digest), 4)
    assert ok.n_frames == FRAMES
    # One byte of a packet inside episode 1, changed in place: same size, same mtime.
    flip_a_byte_in_place(path, 1.5 * FRAMES / FPS)
    assert index_range(ref).digest != made.digest
    with pytest.raises(media.MediaError, match="changed since its episodes were read"):
        read_range(VideoRange(ref.path, ref.start_s, ref.end_s, made.digest), 4)
    # Another episode's range of the same file does not read that byte: still the same.
    other = VideoRange(path, 0.0, FRAMES / FPS - 0.5 / FPS)
    assert index_range(other).digest == index_range(VideoRange(source, 0.0, other.end_s)).digest


def test_a_rerun_reads_the_index_from_the_cache_until_the_file_is_touched(
    shared, tmp_path, monkeypatch
):
    """A rerun or resume (a new process: this one's memo emptied) reads a range's index from
    the cache, not the file; a same-size, same-mtime edit moves the ctime, so it is read again
    and its new digest refuses the old reference."""
    from failbench_hf.media import reference

    monkeypatch.setenv("FAILBENCH_CACHE", str(tmp_path / "cache"))
    _, source, _ = shared
    path = tmp_path / "file-000.mp4"
    path.write_bytes(source.read_bytes())
    ref = VideoRange(path, FRAMES / FPS, 2 * FRAMES / FPS - 0.5 / FPS)
    made = index_range(ref)
    assert list((tmp_path / "cache" / "reference-index").glob("*/*.json"))
    reads = []
    real = reference._index
    monkeypatch.setattr(reference, "_index", lambda *a: (reads.append(a), real(*a))[1])
    monkeypatch.setattr(reference, "_INDEXES", {})
    again = index_range(ref)
    assert reads == [] and again.digest == made.digest
    assert np.array_equal(again.pts, made.pts) and again.fps == made.fps
    flip_a_byte_in_place(path, 1.5 * FRAMES / FPS)
    monkeypatch.setattr(reference, "_INDEXES", {})
    assert index_range(ref).digest != made.digest and len(reads) == 1
    with pytest.raises(media.MediaError, match="changed since its episodes were read"):
        read_range(VideoRange(ref.path, ref.start_s, ref.end_s, made.digest), 4)


def test_video_native_backends_get_a_file(shared, tmp_path):
    _, path, decoded = shared
    assert reference_clip(VideoRange(path), tmp_path, "s-front") == path  # the user's own file
    ref = VideoRange(path, FRAMES / FPS, 2 * FRAMES / FPS - 0.5 / FPS)
    ref = VideoRange(ref.path, ref.start_s, ref.end_s, index_range(ref).digest)
    cut = reference_clip(ref, tmp_path, "s-front")
    assert cut.parent == tmp_path / "clips" and cut.suffix == ".mp4"
    assert media.probe_video(cut).n_frames == FRAMES  # the episode's range, and only it
    assert reference_clip(ref, tmp_path, "s-front") == cut  # cut once

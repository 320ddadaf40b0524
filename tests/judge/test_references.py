"""``failbench judge`` reads the user's frames where they lie (issue 24): the detector is shown
exactly a plain decode of the user's file at the protocol's timestamps, the episode folder holds
rows only, an edited video (same size, same mtime) is never judged as the old one, and no
dataset can make ``failbench eval`` read a file it does not hold."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import av
import numpy as np
import pytest

from failbench_hf import media
from failbench_hf.cli import main
from failbench_hf.eval.dataset import RunError
from failbench_hf.eval.predictions import read_predictions
from failbench_hf.eval.runner import RunOptions
from failbench_hf.eval.tasks import load_detector
from failbench_hf.judge import JudgeInputError, JudgeOptions, judge
from failbench_hf.judge.episodes import MARKER

from .conftest import write_table
from .v3_shared import VIDEO_PATH, flip_a_byte_in_place, write_v3_dataset

CAM = "observation.images.front"


class _Recorder:
    """A backend that reads pixels and answers at once, keeping what each request showed."""

    batch_size = 1
    reads_pixels = True

    def __init__(self):
        self.shown: dict[str, list[dict]] = {}

    def generate(self, requests):
        from failbench_hf.eval.backends.base import ModelResponse

        for r in requests:
            parts = [p for m in r.messages if isinstance(m["content"], list) for p in m["content"]]
            self.shown[r.sample_id] = [p for p in parts if p["type"] == "video"]
        return [ModelResponse("success") for _ in requests]

    def describe(self):
        return {"backend": "recording test backend"}

    def close(self):
        pass


def _opts(inputs, out: Path, **kw) -> JudgeOptions:
    """The judge's options; the run's (``RunOptions``' fields) go to its ``run``."""
    run_fields = {f.name for f in dataclasses.fields(RunOptions)}
    run = {k: kw.pop(k) for k in list(kw) if k in run_fields}
    return JudgeOptions(
        inputs=[str(i) for i in inputs],
        run=RunOptions(
            **{"task": "failbench", "detector": "always-success", **run},
            out=out,
            progress=False,
            print_table=False,
        ),
        bootstrap=50,
        **kw,
    )


def test_v3_shared_file_frames_equal_a_plain_decode(judge_env):
    ds = write_v3_dataset(judge_env / "robot", episodes=3, frames=50, width=64, height=48)
    recorder = _Recorder()
    result = judge(_opts([ds], judge_env / "run", backend_factory=lambda d, c: recorder))
    assert result.run.exit_code == 0
    path = ds / VIDEO_PATH.format(video_key=CAM, chunk_index=0, file_index=0)
    with av.open(str(path)) as container:
        decoded = [(f.time, f.to_ndarray(format="rgb24")) for f in container.decode(video=0)]
    records = {r.sample_id: r for r in read_predictions(judge_env / "run")}
    for e in range(3):
        sid = f"robot/episode_{e:06d}"
        start, end = e * 50 / 30, (e + 1) * 50 / 30 - 0.5 / 30
        clip = [a for t, a in decoded if start - 1e-6 <= t <= end + 1e-6]
        assert len(clip) == 50
        want = media.frame_indices(len(clip), 32)
        (part,) = recorder.shown[sid]
        got = np.stack([np.asarray(im) for im in part["frames"]])
        assert np.array_equal(got, np.stack([clip[i] for i in want]))
        assert part["source_frames"] == 50 and part["path"] is None
        assert records[sid].extra["frame_indices"] == {"front": [int(i) for i in want]}
    # The folder holds the rows, not the video: nothing of it was copied into the cache.
    size = sum(f.stat().st_size for f in result.dataset.rglob("*") if f.is_file())
    assert size < path.stat().st_size
    cache = Path(os.environ["FAILBENCH_CACHE"])
    assert not [f for f in cache.rglob("*.mp4")]


def test_a_same_size_edit_is_never_judged_as_the_old_video(judge_env):
    table = write_table(judge_env / "data", 4, frames=12)
    out = judge_env / "run"
    first = judge(_opts([table], out))
    assert first.run.exit_code == 0
    flip_a_byte_in_place(judge_env / "data" / "videos" / "1_front.mp4", 0.5)
    with pytest.raises(RunError, match=r"(?s)different configuration.*dataset: 'sha256-content"):
        judge(_opts([table], out))  # the run's dataset changed: no resume into it
    again = judge(_opts([table], judge_env / "run2"))
    assert again.run.exit_code == 0 and again.run.n_new == 4
    assert again.dataset != first.dataset
    # The first folder was an older version of the same input: pruned.
    assert not first.dataset.exists() and (again.dataset / MARKER).is_file()


def test_eval_refuses_a_dataset_whose_rows_reference_files(judge_env, capsys):
    table = write_table(judge_env / "data", 2)
    result = judge(_opts([table], judge_env / "run"))
    code = main(["eval", "--task", "failbench", "--detector", "random", "--no-progress",
                 "--dataset", str(result.dataset), "--out", str(judge_env / "eval")])  # fmt: skip
    assert code == 1
    assert "reference video files instead of holding their bytes" in capsys.readouterr().err
    assert not (judge_env / "eval").exists()


def test_a_table_video_outside_the_input_is_refused(judge_env):
    table = write_table(judge_env / "data", 2)
    (judge_env / "outside.mp4").write_bytes(
        media.encode_video([media.index_pattern(i) for i in range(4)])
    )
    rows = [json.loads(line) for line in table.read_text().splitlines()]
    rows[1]["video.front"] = "../outside.mp4"
    table.write_text("".join(json.dumps(r) + "\n" for r in rows))
    # Refused when the table is read (judge/tables.py), before the references are checked.
    with pytest.raises(JudgeInputError, match=r"episode 'ep001'.*points outside"):
        judge(_opts([table], judge_env / "run"))
    assert not (judge_env / "run").exists()


def test_video_native_backends_get_a_file(judge_env):
    """A detector that takes the clip: the user's own file for a whole-file video; an episode's
    range of a shared file cut once into the cache (the only copy the judge ever makes)."""
    detector = dataclasses.replace(load_detector("always-success"), video_input="clip")
    ds = write_v3_dataset(judge_env / "robot", episodes=2, frames=20, width=64, height=48)
    recorder = _Recorder()
    judge(_opts([ds], judge_env / "run", detector=detector, backend_factory=lambda d, c: recorder))
    for e in range(2):
        (part,) = recorder.shown[f"robot/episode_{e:06d}"]
        clip = Path(part["path"])
        assert clip.is_file() and not clip.is_relative_to(ds)
        assert media.probe_video(clip).n_frames == 20
    table = write_table(judge_env / "data", 2)
    recorder = _Recorder()
    judge(_opts([table], judge_env / "run2", detector=detector,
                backend_factory=lambda d, c: recorder))  # fmt: skip
    paths = {Path(p["path"]) for parts in recorder.shown.values() for p in parts}
    assert paths == {judge_env / "data" / "videos" / f"{i}_{c}.mp4" for i in range(2)
                     for c in ("front", "wrist")}  # fmt: skip


def test_a_pixel_free_run_records_the_same_frames(judge_env):
    ds = write_v3_dataset(judge_env / "robot", episodes=2, frames=45, width=64, height=48)
    judge(_opts([ds], judge_env / "pixels", backend_factory=lambda d, c: _Recorder()))
    judge(_opts([ds], judge_env / "free", detector="random"))  # reads no pixels
    shown = {r.sample_id: r.extra["frame_indices"] for r in read_predictions(judge_env / "pixels")}
    free = {r.sample_id: r.extra["frame_indices"] for r in read_predictions(judge_env / "free")}
    assert free == shown and len(shown) == 2


def test_prune_keeps_what_runs_read(judge_env):
    import time

    from failbench_hf.judge import episodes

    root = judge_env / "judge"

    def folder(name: str, **meta) -> Path:
        (root / name).mkdir(parents=True)
        full = {"format": episodes._FORMAT, "origin": "o", "input": "now", **meta}
        (root / name / MARKER).write_text(json.dumps(full))
        return root / name

    keep = folder("current")
    shard = folder("other-shard")  # the same input's other shard
    older = folder("older", input="before")  # the same inputs, older content
    other = folder("other-origin", origin="p", input="x")
    old_format = folder("old-format", format=episodes._FORMAT - 1, origin="p")
    unused = folder("unused", origin="q")
    past = time.time() - (episodes.UNUSED_DAYS + 1) * 86400
    os.utime(unused / MARKER, (past, past))
    (root / "not-ours").mkdir()
    removed = episodes.prune(root, keep, "o", "now")
    assert set(removed) == {older, old_format, unused}
    assert all(p.is_dir() for p in (keep, shard, other, root / "not-ours"))

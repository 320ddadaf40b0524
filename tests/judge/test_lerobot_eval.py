"""``failbench judge`` on a ``lerobot-eval`` output folder as lerobot 0.4.4 writes it.

The fixture tests/judge/data/lerobot-eval-pusht was written by lerobot-eval itself
(tests/judge/make_lerobot_eval_output.py; versions in lerobot-eval-pusht.provenance.json): PushT,
a tiny random ACT policy, 12 episodes of which lerobot renders the first 10. The hostile and
multi-task variants below are edits of it, or written from lerobot_eval.py's code (said so).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from failbench_hf.cli import main
from failbench_hf.eval.predictions import read_predictions
from failbench_hf.judge import JudgeInputError, read_episodes
from failbench_hf.judge.lerobot_eval import read_lerobot_eval

FIXTURE = Path(__file__).parent / "data" / "lerobot-eval-pusht"
PUSHT = "Push the T-shaped block onto the T-shaped target."


def _info(folder: Path = FIXTURE) -> dict:
    return json.loads((folder / "eval_info.json").read_text())


@pytest.fixture
def copy(tmp_path) -> Path:
    return Path(shutil.copytree(FIXTURE, tmp_path / "eval_act"))


def test_the_real_output_read_as_lerobot_wrote_it():
    notes: list[str] = []
    episodes = read_lerobot_eval(FIXTURE, note=notes.append)
    successes = _info()["per_task"][0]["metrics"]["successes"]
    assert len(successes) == 12
    assert [e.episode_id for e in episodes] == [
        f"lerobot-eval-pusht/pusht/episode_{i:06d}" for i in range(10)
    ]
    assert [e.label for e in episodes] == [int(s) for s in successes[:10]]
    assert {e.task for e in episodes} == {"pusht"}  # the group: PushT has one task id
    assert episodes[3].cameras["render"].path == FIXTURE / "videos/pusht_0/eval_episode_3.mp4"
    assert len(notes) == 1 and "2 episode(s) have no rendered video" in notes[0]
    assert "pusht_0 episodes 10-11" in notes[0]


def test_judge_a_lerobot_eval_folder_end_to_end(judge_env, copy, capsys):
    out = judge_env / "run"
    args = ["judge", str(copy), "--detector", "always-success", "--out", str(out),
            "--no-progress", "--bootstrap", "50"]  # fmt: skip
    assert main(args) == 1  # no instruction for the task: said in one line, nothing written
    err = capsys.readouterr().err
    assert "task(s) without an instruction: ['pusht']" in err and "--instruction pusht=" in err
    assert len(err.strip().splitlines()) == 2  # the skip note and the error
    assert not out.exists()
    assert main([*args, "--instruction", f"pusht={PUSHT}"]) == 0
    err = capsys.readouterr().err
    assert "episodes 10-11" in err
    records = {r.sample_id: r for r in read_predictions(out)}
    successes = _info(copy)["per_task"][0]["metrics"]["successes"]
    assert {sid: r.label for sid, r in records.items()} == {
        f"eval_act/pusht/episode_{i:06d}": int(successes[i]) for i in range(10)
    }
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert {r["policy"] for r in rows} == {"eval_act"}


def test_recorded_absolute_paths_are_never_followed(copy, tmp_path):
    # lerobot records where it ran; the folder may have moved, and a recorded path must not send
    # a file from outside the folder to a model.
    outside = tmp_path / "secret.mp4"
    shutil.copy(FIXTURE / "videos/pusht_0/eval_episode_0.mp4", outside)
    info = _info(copy)
    info["per_task"][0]["metrics"]["video_paths"] = [str(outside)] * 10
    (copy / "eval_info.json").write_text(json.dumps(info))
    episodes = read_lerobot_eval(copy)
    assert all(e.cameras["render"].path.is_relative_to(copy) for e in episodes)


def test_an_episode_whose_video_is_gone_is_named_and_skipped(copy):
    (copy / "videos/pusht_0/eval_episode_4.mp4").unlink()
    notes: list[str] = []
    episodes = read_lerobot_eval(copy, note=notes.append)
    assert [e.extra["eval_episode"] for e in episodes] == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    assert "pusht_0 episodes 4, 10-11" in notes[0]


def test_a_fifo_in_place_of_a_video_is_an_error(copy):
    video = copy / "videos/pusht_0/eval_episode_2.mp4"
    video.unlink()
    os.mkfifo(video)
    with pytest.raises(JudgeInputError, match=r"episode 2: .*eval_episode_2.mp4 is a FIFO"):
        read_lerobot_eval(copy)


@pytest.mark.parametrize(
    "edit, why",
    [
        (lambda i: i.pop("per_task"), "expected lerobot-eval's eval_info.json"),
        (lambda i: i.update(per_task=[]), "per_task lists no task"),
        (lambda i: i["per_task"][0].update(task_group="../../etc"), "is not a plain name"),
        (lambda i: i["per_task"][0].update(task_group=None), "task_group None"),
        (lambda i: i["per_task"][0].update(task_id="0"), "task_id '0' is not"),
        (lambda i: i["per_task"][0].update(metrics=[]), "no metrics.successes list"),
        (lambda i: i["per_task"][0]["metrics"].update(successes="yes"), "no metrics.successes"),
        (lambda i: i["per_task"][0]["metrics"]["successes"].__setitem__(1, "meh"), "'meh' is"),
        (lambda i: i["per_task"][0]["metrics"]["successes"].__setitem__(1, None), "is empty"),
        (lambda i: i["per_task"].append(i["per_task"][0]), "pusht_0 is given twice"),
        (lambda i: i["per_task"].__setitem__(0, 7), r"per_task\[0\]: expected an object"),
    ],
)
def test_a_damaged_eval_info_is_one_line_naming_it(copy, edit, why):
    info = _info(copy)
    edit(info)
    (copy / "eval_info.json").write_text(json.dumps(info))
    with pytest.raises(JudgeInputError, match=rf"eval_info.json.*{why}") as err:
        read_lerobot_eval(copy)
    assert len(str(err.value).splitlines()) == 1


def test_nan_as_lerobot_writes_it_for_an_empty_group_is_read(copy):
    # json.dump writes float("nan") as NaN: eval_policy_all's pc_success of a group with no
    # successes list. Python's json reads it; the reader must too.
    text = (copy / "eval_info.json").read_text()
    info = json.loads(text)
    info["per_group"]["pusht"]["pc_success"] = float("nan")
    (copy / "eval_info.json").write_text(json.dumps(info, indent=2))
    assert "NaN" in (copy / "eval_info.json").read_text()
    assert len(read_lerobot_eval(copy)) == 10


def test_several_tasks_of_a_group_written_from_the_code(tmp_path):
    # FROM THE CODE (not a lerobot run): a LIBERO-like suite, one task_group with task ids 0
    # and 1, videos under videos/<group>_<id>/ as run_one() names them.
    folder = tmp_path / "eval_pi0"
    per_task = []
    for tid, successes in ((0, [True, False]), (1, [False, True])):
        videos = folder / "videos" / f"libero_spatial_{tid}"
        videos.mkdir(parents=True)
        paths = []
        for i in range(len(successes)):
            shutil.copy(
                FIXTURE / "videos/pusht_0/eval_episode_0.mp4", videos / f"eval_episode_{i}.mp4"
            )
            paths.append(
                f"/home/someone/outputs/eval/videos/libero_spatial_{tid}/eval_episode_{i}.mp4"
            )
        metrics = {"sum_rewards": [0.0] * 2, "max_rewards": [0.0] * 2, "successes": successes,
                   "video_paths": paths}  # fmt: skip
        per_task.append({"task_group": "libero_spatial", "task_id": tid, "metrics": metrics})
    (folder / "eval_info.json").write_text(json.dumps({"per_task": per_task, "per_group": {},
                                                       "overall": {}}))  # fmt: skip
    episodes = read_episodes(
        [str(folder)],
        instructions={"libero_spatial_0": "pick up the black bowl", "libero_spatial": "other"},
    )
    assert [(e.task, e.label) for e in episodes] == [
        ("libero_spatial_0", 1),
        ("libero_spatial_0", 0),
        ("libero_spatial_1", 0),
        ("libero_spatial_1", 1),
    ]
    # matched by task first, then by the task group
    assert [e.instruction for e in episodes] == ["pick up the black bowl"] * 2 + ["other"] * 2


def test_regenerated_by_lerobot_eval_gives_the_same_shape(tmp_path):
    """Where lerobot-eval and gym-pusht are installed (FAILBENCH_LEROBOT_EVAL_PYTHON names that
    python), regenerating the fixture gives the same tables: the same keys, outcomes and video
    names (rewards and pixels may differ across torch builds)."""
    python = os.environ.get("FAILBENCH_LEROBOT_EVAL_PYTHON")
    if not python:
        pytest.skip("FAILBENCH_LEROBOT_EVAL_PYTHON is not set (a python with lerobot 0.4.4)")
    out = tmp_path / "lerobot-eval-pusht"
    script = Path(__file__).parent / "make_lerobot_eval_output.py"
    subprocess.run([python, str(script), str(out)], check=True, capture_output=True)
    new, old = _info(out), _info()
    assert new.keys() == old.keys()
    for a, b in zip(new["per_task"], old["per_task"], strict=True):
        assert (a["task_group"], a["task_id"]) == (b["task_group"], b["task_id"])
        assert a["metrics"].keys() == b["metrics"].keys()
        assert a["metrics"]["successes"] == b["metrics"]["successes"]
    assert sorted(p.name for p in out.glob("videos/*/*.mp4")) == sorted(
        p.name for p in FIXTURE.glob("videos/*/*.mp4")
    )

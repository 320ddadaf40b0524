"""``failbench judge`` end to end: LeRobot input written by lerobot itself, tables, resume, a
killed run, bad input named by episode, shards and merge."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from killresume import failbench, kill_then_resume

from failbench_hf.cli import main
from failbench_hf.eval.predictions import read_predictions
from failbench_hf.eval.runner import RunOptions
from failbench_hf.judge import JudgeInputError, JudgeOptions, judge
from failbench_hf.media.reference import VideoRange, read_range

from .conftest import judge_opts, write_table
from .lerobot_data import LEROBOT_DATASET

REPO = Path(__file__).resolve().parents[2]


def _lerobot_dataset() -> Path:
    return LEROBOT_DATASET


def test_lerobot_dataset_written_by_lerobot(judge_env):
    ds = _lerobot_dataset()
    expected = json.loads((ds / "expected.json").read_text())
    out = judge_env / "run"
    result = judge(
        JudgeOptions(
            inputs=[str(ds / "policy_a"), str(ds / "policy_b")],
            run=RunOptions(
                task="failbench",
                detector="always-success",
                out=out,
                progress=False,
                print_table=False,
            ),
            label_column="next.success",
            bootstrap=200,
        )
    )
    assert result.run.exit_code == 0
    records = {r.sample_id: r for r in read_predictions(out)}
    assert set(records) == set(expected)  # keyed by the user's episode ids
    assert {sid: r.label for sid, r in records.items()} == {
        sid: e["label"] for sid, e in expected.items()
    }
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert {r["episode_id"]: r["policy"] for r in rows} == {
        sid: e["policy"] for sid, e in expected.items()
    }
    summary = result.summary
    assert summary["by_policy"]["policy_a"]["n"] == 3
    assert summary["label_agreement"]["policy_a"]["true_success_rate"] == pytest.approx(2 / 3)
    # The references are the right episodes: the wrist camera's red level is 30 * episode, the
    # front camera's grey level ramps 40 + 20 * frame over the episode's 6 frames. The folder
    # holds no media: the frames are read from lerobot's own shared files.
    import datasets

    rows = datasets.load_dataset(str(result.dataset), split="test")
    for row in rows:
        ep = int(row["sample_id"].rsplit("_", 1)[1])
        assert [v["role"] for v in row["views"]] == ["fixed", "wrist"]
        assert row["videos"] == [] and [r["frames"] for r in row["references"]] == [6, 6]
        assert all(Path(r["path"]).is_relative_to(ds) for r in row["references"])
        front, wrist = (
            read_range(VideoRange(Path(r["path"]), r["start_s"], r["end_s"], r["digest"]), 6).frames
            for r in row["references"]
        )
        assert len(front) == 6
        assert np.allclose(front.mean(axis=(1, 2, 3)), 40 + 20 * np.arange(6), atol=6)
        assert abs(wrist[..., 0].mean() - 30 * ep) < 6


def test_table_input_resume_and_calibration(judge_env, capsys):
    table = write_table(judge_env / "data", 6)
    out = judge_env / "run"
    log = judge_env / "requested.txt"
    first = judge(judge_opts(table, out, limit=3, model_args={"log_requests": str(log)}))
    assert first.run.n_new == 3 and first.run.exit_code == 0
    again = judge(judge_opts(table, out, model_args={"log_requests": str(log)}))
    assert (again.run.n_done_before, again.run.n_new) == (3, 3)
    asked = log.read_text().split()
    assert len(asked) == 6 == len(set(asked))  # nothing asked twice
    ids = [r["episode_id"] for r in map(json.loads, (out / "episodes.jsonl").open())]
    assert ids == [f"ep{i:03d}" for i in range(6)]
    import pyarrow.parquet as pq

    assert pq.read_table(out / "episodes.parquet").num_rows == 6
    # A calibration from a real FailBench run of the same detector: the summary is redone
    # without asking anything again.
    cal = judge_env / "cal"
    assert main(["eval", "--task", "failbench", "--detector", "random", "--dataset", "mini",
                 "--out", str(cal), "--no-progress"]) == 0  # fmt: skip
    capsys.readouterr()
    third = judge(
        judge_opts(table, out, calibrate_on=str(cal), subsets=["phail", "roboarena"],
              model_args={"log_requests": str(log)})
    )  # fmt: skip
    assert third.run.n_new == 0 and len(log.read_text().split()) == 6
    s = third.summary
    assert s["calibration"]["subsets"] == ["roboarena", "phail"]
    assert "corrected" in s["by_policy"]["A"]
    assert s["label_agreement"]["all"]["n"] == 6
    # 4 samples a class (the random baseline comes out 1.00 / 0.75 on them): warned, no ranking.
    assert s["ranking"] is None and "below 25 a class" in s["ranking_note"]
    assert "below 25 a class" in s["calibration"]["warnings"][0]


def test_missing_video_names_the_episode_and_keeps_the_run(judge_env):
    table = write_table(judge_env / "data", 4)
    out = judge_env / "run"
    judge(judge_opts(table, out))
    before = (out / "predictions.jsonl").read_bytes()
    (judge_env / "data" / "videos" / "2_wrist.mp4").unlink()
    (judge_env / "cache").rename(judge_env / "old-cache")  # the input is read again
    with pytest.raises(JudgeInputError, match=r"episode 'ep002'.*2_wrist\.mp4 does not exist"):
        judge(judge_opts(table, out))
    assert (out / "predictions.jsonl").read_bytes() == before


def test_camera_matching_no_view_names_the_episode(judge_env, capsys):
    table = write_table(judge_env / "data", 2)
    code = main(["judge", str(table), "--detector", "random", "--out", str(judge_env / "run"),
                 "--camera", "front=fixed", "--no-progress"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1
    assert "episode 'ep000'" in err and "['wrist'] match no view" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (judge_env / "run").exists()
    # Mapped (or skipped), it runs; the view names are the user's cameras.
    assert main(["judge", str(table), "--detector", "random", "--out", str(judge_env / "run"),
                 "--camera", "front=fixed", "--camera", "wrist=skip", "--no-progress"]) == 0  # fmt: skip


def test_episode_with_no_frames(judge_env):
    table = write_table(judge_env / "data", 2)
    (judge_env / "data" / "videos" / "1_front.mp4").write_bytes(b"")
    with pytest.raises(JudgeInputError, match=r"episode 'ep001'"):
        judge(judge_opts(table, judge_env / "run"))


def test_shards_and_merge(judge_env, capsys):
    table = write_table(judge_env / "data", 8)
    for i in range(2):
        judge(judge_opts(table, judge_env / f"shard{i}", shard=(i, 2), detector="always-success"))
    shard_ids = [{r.sample_id for r in read_predictions(judge_env / f"shard{i}")} for i in (0, 1)]
    assert not shard_ids[0] & shard_ids[1] and len(shard_ids[0] | shard_ids[1]) == 8
    merged = judge_env / "merged"
    code = main(["judge", "--merge", str(judge_env / "shard0"), str(judge_env / "shard1"),
                 "--out", str(merged)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert len(read_predictions(merged)) == 8
    summary = json.loads((merged / "judge.json").read_text())
    assert summary["overall"]["observed"]["estimate"] == 1.0 and summary["n_episodes"] == 8
    # The same shard twice is refused.
    code = main(["judge", "--merge", str(judge_env / "shard0"), str(judge_env / "shard0"),
                 "--out", str(judge_env / "m2")])  # fmt: skip
    assert code == 1 and "both shard 0/2" in capsys.readouterr().err


def _cmd(table: Path, out: Path, log: Path) -> list[str]:
    return failbench(
        "judge", str(table),
        "--detector", "always-failure", "--model-args", f"delay_s=0.25,log_requests={log}",
        "--out", str(out), "--no-progress",
    )  # fmt: skip


def test_sigkill_mid_judge_then_resume(judge_env):
    table = write_table(judge_env / "data", 12)
    out, log = judge_env / "run", judge_env / "requested.txt"
    resumed = kill_then_resume(_cmd(table, out, log), out, log, kill_after=3)
    done = resumed.done_after_kill
    assert 3 <= len(done) < 12
    rerun = resumed.rerun
    assert rerun.returncode == 0, rerun.stderr
    asked_again = resumed.asked_again
    assert not set(asked_again) & done and len(asked_again) == len(set(asked_again))
    assert len(read_predictions(out)) == 12
    assert "12 of 12 episodes judged" in rerun.stdout
    assert "by policy:" in rerun.stdout


def test_browse_a_judged_run_of_unlabelled_episodes(judge_env, capsys):
    table = write_table(judge_env / "data", 6)
    rows = [json.loads(line) for line in table.read_text().splitlines()]
    table.write_text("".join(json.dumps({k: v for k, v in r.items() if k != "label"}) + "\n"
                             for r in rows))  # fmt: skip
    out = judge_env / "run"
    result = judge(judge_opts(table, out, model_args={"seed": 3}))
    assert result.summary["label_agreement"] is None
    failures = {r.sample_id for r in read_predictions(out) if r.prediction == 0}
    assert {r.label for r in read_predictions(out)} == {-1}
    assert 0 < len(failures) < 6
    site = judge_env / "browse"
    code = main(["browse", str(out), "--out", str(site), "--filter", "verdict=failure",
                 "--no-progress"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    index = (site / "index.html").read_text()
    assert f"<b>{len(failures)}</b> samples" in index and "unlabelled" in index
    assert len(list((site / "samples").glob("*.html"))) == len(failures)
    for sid in failures:
        assert sid in index


def test_no_label_is_never_accepted_for_a_failbench_row(judge_env, capsys):
    """Records may say -1 (no label) for judged episodes only: on FailBench rows the runner's
    resume check and `failbench score` refuse it, as any label that is not the dataset's."""
    run = judge_env / "eval"
    args = ["eval", "--task", "failbench", "--detector", "random", "--dataset", "mini",
            "--out", str(run), "--limit", "3", "--no-progress"]  # fmt: skip
    assert main(args) == 0
    lines = (run / "predictions.jsonl").read_text().splitlines()
    first = json.loads(lines[0]) | {"label": -1}
    (run / "predictions.jsonl").write_text("\n".join([json.dumps(first), *lines[1:]]) + "\n")
    capsys.readouterr()
    assert main(args) == 1
    assert "has label -1; the dataset says" in capsys.readouterr().err
    assert main(["score", str(run)]) != 0
    assert "label" in capsys.readouterr().err


class _FlakyBackend:
    """Answers "success", except that the episodes in ``fail`` get a failed request."""

    batch_size = 1

    def __init__(self, fail: set[str]):
        self.fail = fail

    def generate(self, requests):
        from failbench_hf.eval.backends.base import ModelResponse, RequestFailure

        return [
            RequestFailure("HTTP 503 (server busy)")
            if r.sample_id in self.fail
            else ModelResponse("success")
            for r in requests
        ]

    def describe(self):
        return {"backend": "flaky test backend"}

    def close(self):
        pass


def test_failed_requests_are_never_answers_and_are_retried(judge_env):
    table = write_table(judge_env / "data", 4)
    out = judge_env / "run"
    first = judge(judge_opts(table, out, backend_factory=lambda d, c: _FlakyBackend({"ep001"})))
    assert first.run.exit_code == 1 and first.run.pending == 1
    assert "ep001" not in {r.sample_id for r in read_predictions(out)}
    failures = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    assert [f["sample_id"] for f in failures] == ["ep001"]
    assert first.summary["n_episodes"] == 3  # the summary covers the answered episodes only
    assert first.summary["n_pending"] == 1
    assert first.text.startswith("INCOMPLETE (3 of 4 episodes judged)")
    second = judge(judge_opts(table, out, backend_factory=lambda d, c: _FlakyBackend(set())))
    assert (second.run.exit_code, second.run.n_new) == (0, 1)
    assert second.summary["n_episodes"] == 4 and second.summary["n_pending"] == 0
    assert not second.text.startswith("INCOMPLETE")


def test_episodes_are_written_in_batches(judge_env, monkeypatch):
    from failbench_hf.judge import episodes

    monkeypatch.setattr(episodes, "BATCH", 2)
    table = write_table(judge_env / "data", 5)
    result = judge(judge_opts(table, judge_env / "run", detector="always-failure"))
    files = sorted(p.name for p in (result.dataset / "data").iterdir())
    assert files == [f"test-{i:05d}-of-00003.parquet" for i in range(3)]
    assert len(read_predictions(judge_env / "run")) == 5
    assert result.summary["overall"]["observed"]["estimate"] == 0.0


def test_merge_refuses_a_flipped_prediction_naming_its_line(judge_env, capsys):
    """A judged shard whose prediction was flipped, its answer left as it was, is refused by
    ``judge --merge`` naming the line, as by every reader of predictions."""
    table = write_table(judge_env / "data", 6)
    for i in range(2):
        judge(judge_opts(table, judge_env / f"shard{i}", shard=(i, 2), detector="random"))
    path = judge_env / "shard1" / "predictions.jsonl"
    records = [json.loads(x) for x in path.read_text().splitlines()]
    records[0]["prediction"] = 1 - records[0]["prediction"]
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    code = main(["judge", "--merge", str(judge_env / "shard0"), str(judge_env / "shard1"),
                 "--out", str(judge_env / "merged")])  # fmt: skip
    err = capsys.readouterr().err
    assert code != 0 and f"{path}:1: sample {records[0]['sample_id']!r} has prediction" in err
    assert "by the task's parser" in err and "Traceback" not in err
    assert not (judge_env / "merged" / "predictions.jsonl").exists()


def test_accelerate_ranks_write_their_own_shards(judge_env, monkeypatch, capsys):
    table = write_table(judge_env / "data", 6)
    out = judge_env / "run"
    for rank in (0, 1):
        monkeypatch.setenv("RANK", str(rank))
        monkeypatch.setenv("WORLD_SIZE", "2")
        result = judge(judge_opts(table, out, detector="always-failure"))
        assert result.run.out == out / f"shard-{rank}-of-2"
    monkeypatch.delenv("RANK")
    monkeypatch.delenv("WORLD_SIZE")
    shards = sorted(str(p) for p in out.glob("shard-*-of-2"))
    assert main(["judge", "--merge", *shards, "--out", str(judge_env / "merged")]) == 0
    assert len(read_predictions(judge_env / "merged")) == 6
    assert "by policy:" in capsys.readouterr().out


def test_hub_id_read_from_the_cache_when_offline(judge_env, monkeypatch, capsys):
    """A Hub id, with the Hub switched off, is read from the Hugging Face cache's snapshot at
    the commit its ref points at (the runner's own offline rule), and recorded as id@commit."""
    import shutil

    ds = _lerobot_dataset()
    cache = judge_env / "hub"
    sha = "0123456789abcdef0123456789abcdef01234567"
    repo = cache / "datasets--someone--policy_a"
    shutil.copytree(ds / "policy_a", repo / "snapshots" / sha)
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(sha)
    import huggingface_hub.constants

    # The library reads HF_HUB_CACHE once, at import: set both.
    monkeypatch.setenv("HF_HUB_CACHE", str(cache))
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    from failbench_hf.judge import read_episodes

    episodes = read_episodes(["someone/policy_a"], label_column="next.success")
    assert [e.episode_id for e in episodes] == [f"policy_a/episode_{i:06d}" for i in range(3)]
    assert {e.source for e in episodes} == {f"someone/policy_a@{sha}"}
    assert {e.policy for e in episodes} == {"policy_a"}
    assert "read from the Hugging" in capsys.readouterr().err

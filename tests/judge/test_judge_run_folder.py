"""The judge's run folder is the run folder's (``eval.rundir``): it holds the run's own files
only, each written through an unguessable temporary name, and judge-merge is merge.

Each case failed before: ``failbench judge data/episodes.jsonl --out data`` overwrote the
user's input table with the judge's ``episodes.jsonl``; a user's ``judge.txt``, ``judge.json``
or ``episodes.*`` in ``--out`` were replaced silently by ``judge`` and ``judge --merge``;
``--out`` = a LeRobot dataset wrote seven files into it; ``episodes.parquet`` went through the
fixed name ``.episodes.parquet.tmp``, so a link planted there was written through and
``episodes.parquet`` became that link; the rank hint said ``failbench merge`` (which refuses a
judged run); judge-merge lacked merge's shard-count check.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from failbench_hf.cli import main
from failbench_hf.eval.predictions import read_predictions
from failbench_hf.eval.runner import RunOptions
from failbench_hf.judge import JudgeOptions, judge

from .conftest import write_table

pytestmark = pytest.mark.usefixtures("judge_env")


def _judge(capsys, *args: str) -> tuple[int, str]:
    capsys.readouterr()
    code = main(["judge", *args, "--detector", "always-success", "--no-progress"])
    return code, capsys.readouterr().err


def _tree(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def test_the_input_table_in_out_is_never_overwritten(judge_env, capsys):
    table = write_table(judge_env / "data", 3)
    before = _tree(judge_env / "data")
    code, err = _judge(capsys, str(table), "--out", str(judge_env / "data"))
    assert code == 1 and err.count("\n") == 1, err
    assert f"holds the input {table}" in err
    assert _tree(judge_env / "data") == before
    # Run beside it, the same command works, and its rerun too.
    for _ in range(2):
        code, err = _judge(capsys, str(table), "--out", str(judge_env / "run"))
        assert code == 0, err
    assert _tree(judge_env / "data") == before


@pytest.mark.parametrize("name", ["judge.txt", "judge.json", "episodes.parquet", "episodes.jsonl"])
def test_a_users_file_named_like_a_judge_file_is_kept(judge_env, capsys, name):
    table = write_table(judge_env / "data", 2)
    shard = judge_env / "shard"
    assert _judge(capsys, str(table), "--out", str(shard))[0] == 0
    for out in (judge_env / "mine", judge_env / "mine-merged"):
        out.mkdir()
        (out / name).write_text("the user's own\n")
    code, err = _judge(capsys, str(table), "--out", str(judge_env / "mine"))
    assert code == 1 and err.count("\n") == 1 and f"holds {name} but no config.json" in err, err
    capsys.readouterr()
    code = main(["judge", "--merge", str(shard), "--out", str(judge_env / "mine-merged")])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and f"holds {name} but no config.json" in err, err
    for out in (judge_env / "mine", judge_env / "mine-merged"):
        assert _tree(out) == {name: b"the user's own\n"}


def test_a_lerobot_dataset_as_out_is_refused_before_it_is_read(judge_env, capsys):
    from .test_judge import _lerobot_dataset

    ds = Path(shutil.copytree(_lerobot_dataset() / "policy_a", judge_env / "policy_a"))
    before = _tree(ds)
    code, err = _judge(capsys, str(ds), "--out", str(ds))
    assert code == 1 and err.count("\n") == 1 and "is the input" in err, err
    # Another dataset's folder as --out: what it holds is not a run's.
    other = Path(shutil.copytree(ds, judge_env / "other"))
    code, err = _judge(capsys, str(ds), "--out", str(other))
    assert code == 1 and err.count("\n") == 1 and "which no run wrote" in err, err
    assert _tree(ds) == before and _tree(other) == before


def test_a_planted_temporary_link_is_never_written_through(judge_env, capsys):
    from failbench_hf.judge.summary import write_episode_table

    table = write_table(judge_env / "data", 2)
    out = judge_env / "run"
    assert _judge(capsys, str(table), "--out", str(out))[0] == 0
    victim = judge_env / "victim.txt"
    victim.write_text("precious\n")
    (out / ".episodes.parquet.tmp").symlink_to(victim)
    # The rerun is refused: the folder holds a file no run wrote.
    code, err = _judge(capsys, str(table), "--out", str(out))
    assert code == 1 and ".episodes.parquet.tmp" in err and err.count("\n") == 1, err
    # And the table's writer itself never goes through a guessable name.
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    write_episode_table(out, rows)
    assert victim.read_text() == "precious\n"
    parquet = out / "episodes.parquet"
    assert parquet.is_file() and not parquet.is_symlink()
    assert (out / ".episodes.parquet.tmp").is_symlink()  # left as it was, not followed


def test_the_rank_hint_names_judge_merge_and_shards_of_different_counts_are_refused(
    judge_env, monkeypatch, capsys
):
    table = write_table(judge_env / "data", 6)
    base = JudgeOptions(
        inputs=[str(table)],
        run=RunOptions(
            task="failbench",
            detector="always-success",
            out=judge_env / "ranks",
            progress=False,
            print_table=False,
        ),  # fmt: skip
        bootstrap=50,
    )
    monkeypatch.setenv("RANK", "0")
    monkeypatch.setenv("WORLD_SIZE", "2")
    capsys.readouterr()
    judge(base)
    err = capsys.readouterr().err
    assert "failbench judge --merge" in err and "failbench merge " not in err, err
    monkeypatch.delenv("RANK")
    monkeypatch.delenv("WORLD_SIZE")
    # An explicit --shard writes into --out itself (as failbench eval does).
    halves = []
    for i, n in ((0, 2), (1, 3)):
        out = judge_env / f"s{i}of{n}"
        run = dataclasses.replace(base.run, out=out, shard=(i, n))
        judge(dataclasses.replace(base, run=run))
        assert (out / "predictions.jsonl").is_file() and not list(out.glob("shard-*"))
        halves.append(str(out))
    capsys.readouterr()
    assert main(["judge", "--merge", *halves, "--out", str(judge_env / "m")]) == 1
    err = capsys.readouterr().err
    assert "split the data differently (shard counts [2, 3])" in err, err
    assert not (judge_env / "m").exists()


def test_merge_and_ensemble_refuse_an_out_with_a_users_file_and_take_the_lock(judge_env, capsys):
    from failbench_hf.eval.runlock import RunLock

    table = write_table(judge_env / "data", 2)
    shard = judge_env / "shard"
    assert _judge(capsys, str(table), "--out", str(shard))[0] == 0
    out = judge_env / "merged"
    out.mkdir()
    with RunLock(out):  # another writer holds --out: merge waits for nobody
        capsys.readouterr()
        assert main(["judge", "--merge", str(shard), "--out", str(out)]) == 1
        assert "is being written by another" in capsys.readouterr().err
    assert main(["judge", "--merge", str(shard), "--out", str(out)]) == 0
    assert len(read_predictions(out)) == 2
    notes = judge_env / "notes"
    notes.mkdir()
    (notes / "todo.md").write_text("mine")
    capsys.readouterr()
    assert main(["merge", str(shard), "--out", str(notes)]) == 1
    err = capsys.readouterr().err
    assert "holds todo.md, which no run wrote" in err and err.count("\n") == 1, err
    assert _tree(notes) == {"todo.md": b"mine"}

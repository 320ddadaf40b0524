"""`failbench harness-tasks`: the task folder a harness runs on a local build or a revision.

Every harness test runs on a folder this command wrote (tests/harness/common.py include_dir);
here: lm-eval itself on a written folder against `failbench score`, what a Hub revision
becomes, and the inputs it refuses.
"""

from __future__ import annotations

import json

import pytest
import yaml

from failbench_hf.cli import main
from failbench_hf.commands import harness_tasks

from .common import REPO, failbench_eval_and_score, require_harness, score_json


def test_lm_eval_runs_the_written_folder_on_a_local_build(
    mini_dataset, harness_cache, tmp_path, capsys
):
    require_harness("lm_eval")
    from lm_eval.evaluator import simple_evaluate
    from lm_eval.tasks import TaskManager

    from .test_lm_eval import _model

    out = tmp_path / "tasks"
    capsys.readouterr()
    args = ["harness-tasks", "--harness", "lm-eval", "--dataset", str(mini_dataset)]
    assert main([*args, "--out", str(out)]) == 0
    assert f"--include_path {out}" in capsys.readouterr().out
    shipped = sorted(p.name for p in (REPO / "tasks" / "lm_eval").iterdir())
    assert sorted(p.name for p in out.iterdir() if p.name != harness_tasks.MARKER) == shipped
    template = yaml.safe_load((out / "_default_template_yaml").read_text().replace("!function", ""))
    assert template["dataset_path"] == str(mini_dataset.resolve())
    tm = TaskManager(include_path=str(out), include_defaults=False)
    got = simple_evaluate(
        model=_model(), tasks=["failbench_pooled"], task_manager=tm, bootstrap_iters=0
    )["results"]["failbench_pooled"]
    expected = score_json(
        failbench_eval_and_score(mini_dataset, tmp_path / "run", "frames"), capsys
    )
    for key in ("micro_ba", "macro_ba", "macro_ba_real", "macro_ba_sim", "n_invalid"):
        assert got[f"{key},none"] == expected[key], key
    # Written again over the same folder: replaced whole (its marker says this command wrote it).
    assert main([*args, "--out", str(out)]) == 0
    assert not list(tmp_path.glob(".tasks.*"))


def test_a_hub_revision_is_pinned_to_its_commit(tmp_path, monkeypatch):
    """``--revision`` is resolved as `failbench eval` resolves it (here stood in for: no network
    in tests) and written as the commit, which lm-eval and lmms-eval pass to load_dataset."""
    from failbench_hf.eval import dataset

    commit = "0123456789abcdef0123456789abcdef01234567"
    seen = []

    def resolve(spec, revision):
        seen.append((spec, revision))
        return spec, commit

    monkeypatch.setattr(dataset, "resolve_dataset", resolve)
    for harness in ("lmms-eval", "lm-eval"):
        out = tmp_path / harness
        harness_tasks.write_task_folder(harness, "someone/failbench-fork", "v2", out)
        text = (out / "_default_template_yaml").read_text()
        template = yaml.safe_load(text.replace("!function", ""))
        assert template["dataset_path"] == "someone/failbench-fork"
        assert template["dataset_kwargs"] == {"revision": commit}
        assert json.loads((out / harness_tasks.MARKER).read_text())["harness"] == harness
    assert seen == [("someone/failbench-fork", "v2")] * 2


def test_bad_inputs_are_one_line_errors(mini_dataset, tmp_path, capsys):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    cases = [  # a folder refused, a missing and a damaged input: 1; options at odds: 2
        (["--dataset", str(mini_dataset), "--out", str(foreign)], "harness-tasks wrote (no", 1),
        (["--dataset", str(tmp_path / "nope"), "--out", str(tmp_path / "o")], "no such folder", 1),
        (["--dataset", str(foreign), "--out", str(tmp_path / "o")], "holds no README.md", 1),
        (
            ["--dataset", str(mini_dataset), "--revision", "v1", "--out", str(tmp_path / "o")],
            "a folder has no revisions",
            2,
        ),
    ]
    for extra, message, status in cases:
        capsys.readouterr()
        assert main(["harness-tasks", "--harness", "lm-eval", *extra]) == status
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and err.count("\n") == 1, err
    assert (foreign / "notes.txt").read_text() == "keep me"
    assert not (tmp_path / "o").exists()


def test_a_file_the_user_added_is_kept_and_out_dot_is_a_one_line_error(
    mini_dataset, tmp_path, monkeypatch, capsys
):
    """Before, a second run deleted the user's file with the old folder, and ``--out .`` was
    a raw "[Errno 22] Invalid argument" from renaming the current directory."""
    out = tmp_path / "tasks"
    args = ["harness-tasks", "--harness", "lm-eval", "--dataset", str(mini_dataset)]
    assert main([*args, "--out", str(out)]) == 0
    (out / "my_task.yaml").write_text("task: mine\n")
    capsys.readouterr()
    assert main([*args, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "did not write (my_task.yaml)" in err and err.count("\n") == 1, err
    assert (out / "my_task.yaml").read_text() == "task: mine\n"
    assert not list(tmp_path.glob(".tasks.*"))
    (out / "my_task.yaml").unlink()
    assert main([*args, "--out", str(out)]) == 0  # its own files only: replaced
    monkeypatch.chdir(out)
    capsys.readouterr()
    assert main([*args, "--out", "."]) == 1
    err = capsys.readouterr().err
    assert "is the current directory" in err and err.count("\n") == 1, err
    assert "Errno" not in err and (out / "_default_template_yaml").is_file()


@pytest.mark.parametrize("harness", ["lmms-eval", "lm-eval"])
def test_the_shipped_templates_name_the_command(harness):
    text = (
        REPO / "tasks" / harness_tasks.HARNESSES[harness] / "_default_template_yaml"
    ).read_text()
    assert f"failbench harness-tasks --harness {harness}" in text

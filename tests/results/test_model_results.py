"""The model page's scores: ``push_submission`` opens the leaderboard PR and prints the command
that opens the model repo's PR; run as printed, it adds ``.eval_results/failbench.yaml`` (the
Hub's form, read back with huggingface_hub's own parser) whose ``source`` is that first PR.

Against the loopback Hub (tests/hubserver.py), through the real huggingface_hub
(``create_commit(create_pr=True)`` over HTTP), each script in its own process as a user runs
it. The benchmark is a Hub dataset at a pinned commit (mini's files published on the loopback
Hub, read from the Hugging Face cache); the token is in HF_TOKEN only.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hubserver import FakeHub
from minirun import make_run

from failbench_hf.cli import main

REPO = Path(__file__).resolve().parents[2]
TOKEN = "hf_loopbackSECRETtoken0123456789"
BENCH = "owner/bench"
MODEL = "baselines/random"


@pytest.fixture(scope="module")
def submission(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("modelpr")
    run = make_run(root / "run", "random")
    out = root / "sub"
    assert main(["submit", str(run), "--out", str(out), "--model", MODEL, "--params", "1B"]) == 0
    return out


def _env(hub: FakeHub, cache: Path) -> dict[str, str]:
    # The Hub is on (for the PRs); datasets is offline, so the benchmark is read at its pinned
    # commit from the Hugging Face cache (resolve_dataset's offline path).
    return {**os.environ, "PYTHONPATH": str(REPO), "HF_ENDPOINT": hub.endpoint,
            "HF_HUB_OFFLINE": "0", "HF_DATASETS_OFFLINE": "1", "HF_HUB_CACHE": str(cache),
            "HF_HUB_DISABLE_XET": "1", "HF_TOKEN": TOKEN}  # fmt: skip


def _run(argv: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300, cwd=REPO)


def _script(name: str, *args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return _run([sys.executable, str(REPO / "upload_scripts" / name), *args], env)


def _on_the_hub(submission: Path, tmp_path: Path, hub: FakeHub) -> tuple[Path, str, dict]:
    """Publish mini as BENCH, cache it, and point a copy of the submission at BENCH@commit."""
    from failbench_hf.builder.mini import ensure_mini_dataset

    sha = hub.repo(BENCH).commit_tree(ensure_mini_dataset())
    env = _env(hub, tmp_path / "hf")
    got = _run([sys.executable, "-c", "from huggingface_hub import snapshot_download as d;"
                f" print(d({BENCH!r}, repo_type='dataset'))"], env)  # fmt: skip
    assert got.returncode == 0, got.stderr[-2000:]
    sub = Path(shutil.copytree(submission, tmp_path / "sub"))
    meta = yaml.safe_load((sub / "metadata.yaml").read_text())
    meta["dataset"].update(id=BENCH, revision=sha)
    (sub / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return sub, sha, env


def test_the_model_repo_pr_carries_the_scores_linked_to_the_submission(submission, tmp_path):
    from huggingface_hub import parse_eval_result_entries

    with FakeHub() as hub:
        sub, sha, env = _on_the_hub(submission, tmp_path, hub)
        hub.repo("org/results").commit({"README.md": b"# results\n"})
        hub.repo(MODEL, "model").commit({"README.md": b"# random\n"})

        first = _script("push_submission.py", str(sub), "--repo", "org/results", env=env)
        assert first.returncode == 0, first.stderr[-3000:]
        results = hub.repo("org/results")
        (sub_pr,) = results.pulls
        sub_url = f"{hub.endpoint}/datasets/org/results/discussions/1"
        assert first.stdout.splitlines()[0] == sub_url
        (follow,) = [ln for ln in first.stdout.splitlines() if ln.startswith("then ")]
        # The printed follow-up runs as printed.
        command = shlex.split(follow.split(": ", 1)[1])
        assert command[2:] == [str(sub), "--source", sub_url]
        n_requests = len(hub.requests)

        dry = tmp_path / "dry"
        staged = _run([*command, "--dry-run", str(dry)], env)
        assert staged.returncode == 0, staged.stderr[-3000:]
        assert len(hub.requests) == n_requests  # a dry run sends nothing
        assert f"would go to a pull request on {MODEL}" in staged.stdout

        second = _run(command, env)
        assert second.returncode == 0, second.stderr[-3000:]
        model_url = f"{hub.endpoint}/{MODEL}/discussions/1"
        assert second.stdout.strip() == model_url
        (pr,) = hub.repo(MODEL, "model").pulls

    # The PR adds exactly the Hub's .eval_results file, beside the repo's own files.
    assert set(pr.files) == {"README.md", ".eval_results/failbench.yaml"}
    assert pr.title == "Add FailBench eval results" and sub_url in pr.description
    text = pr.files[".eval_results/failbench.yaml"]
    assert text == (dry / ".eval_results" / "failbench.yaml").read_bytes()
    assert text.decode() in staged.stdout  # the dry run printed what is sent
    entries = parse_eval_result_entries(yaml.safe_load(text))
    assert entries and {(e.dataset_id, e.dataset_revision) for e in entries} == {(BENCH, sha)}
    assert {(e.source_url, e.source_name) for e in entries} == {
        (sub_url, "FailBench leaderboard submission")
    }
    # The same scores as the leaderboard PR's eval_results file, which has no source yet.
    board = parse_eval_result_entries(
        yaml.safe_load(sub_pr.files["eval_results/baselines__random.yaml"])
    )
    assert [(e.task_id, e.value) for e in entries] == [(e.task_id, e.value) for e in board]
    assert entries[0].task_id == "failbench" and all(e.source_url is None for e in board)
    # The token reached the Hub from HF_TOKEN only, and nothing else.
    posts = [a for (method, _), a in zip(hub.requests, hub.authorizations, strict=True)
             if method == "POST"]  # fmt: skip
    assert len(posts) == 4 and set(posts) == {f"Bearer {TOKEN}"}
    said = first.stdout + first.stderr + staged.stdout + staged.stderr + second.stdout
    uploaded = b"".join([*sub_pr.files.values(), *pr.files.values()])
    assert TOKEN not in said + second.stderr and TOKEN.encode() not in uploaded


def test_the_model_repo_pr_is_refused_for_a_score_not_on_the_hub(submission, tmp_path):
    """Scored on mini: the model page would show a test dataset's score as the benchmark's."""
    with FakeHub() as hub:
        env = _env(hub, tmp_path / "hf")
        url = f"{hub.endpoint}/datasets/org/results/discussions/1"
        proc = _script("push_model_results.py", str(submission), "--source", url, env=env)
        assert proc.returncode == 1 and "Traceback" not in proc.stderr
        assert "scored on mini" in proc.stderr and f"nothing to open on {MODEL}" in proc.stderr
        # The leaderboard PR's script says the same of mini (the scripts know --dataset mini).
        board = _script("push_submission.py", str(submission), "--dry-run", "x", env=env)
        assert board.returncode == 1 and "scored on mini (sha256-content:" in board.stderr
        assert hub.requests == []


@pytest.mark.parametrize(
    "source, said",
    [
        (f"https://user:{TOKEN}@huggingface.co/datasets/o/r/discussions/1", "user name or pass"),
        ("ftp://huggingface.co/datasets/o/r", "expected an http(s) URL"),
        ("see my PR", "no spaces"),
        ("", "no spaces"),
    ],
)
def test_the_source_must_be_a_public_url(source, said):
    from failbench_hf.pull_requests import check_source_url
    from failbench_hf.results.leaderboard.submission import SubmissionError

    with pytest.raises(SubmissionError, match=re.escape(said)) as info:
        check_source_url(source)
    assert TOKEN not in str(info.value)


def test_a_token_in_the_source_url_is_refused_before_anything_is_read(submission, tmp_path):
    with FakeHub() as hub:
        env = _env(hub, tmp_path / "hf")
        source = f"https://user:{TOKEN}@huggingface.co/datasets/o/r/discussions/1"
        proc = _script("push_model_results.py", str(submission), "--source", source, env=env)
        # --source is typed on the command line: a usage error (2), like a malformed --repo.
        assert proc.returncode == 2 and "user name or password" in proc.stderr
        assert TOKEN not in proc.stderr + proc.stdout and hub.requests == []


def test_a_dry_run_stages_its_own_folder_and_refuses_anyone_elses(tmp_path):
    from failbench_hf.atomic import FolderRefused
    from failbench_hf.pull_requests import MODEL_RESULTS_PATH, write_dry_run

    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    with pytest.raises(FolderRefused, match="--dry-run"):
        write_dry_run({MODEL_RESULTS_PATH: b"- x\n"}, mine, "push_model_results")
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]
    dry = tmp_path / "dry"
    (staged,) = write_dry_run({MODEL_RESULTS_PATH: b"- a\n"}, dry, "push_model_results")
    assert staged == dry / ".eval_results" / "failbench.yaml" and staged.read_bytes() == b"- a\n"
    # A second dry run replaces the first whole.
    write_dry_run({"other.yaml": b"- b\n"}, dry, "push_model_results")
    assert not staged.exists() and (dry / "other.yaml").read_bytes() == b"- b\n"

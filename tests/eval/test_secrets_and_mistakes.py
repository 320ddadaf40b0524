"""Secrets in URLs and model args never reach a run's files or the terminal; a user's mistakes
(a dataset name, an offline Hub, a missing localizer key, ranks) get an answer that helps; the
runner survives a reply that is not text; memory bounds (prefetch bytes, longest side)."""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace

import pytest
from backends.fake_servers import serving
from minirun import run

from failbench_hf.cli import main
from failbench_hf.eval.backends.base import Backend, BackendError, ModelRequest, ModelResponse
from failbench_hf.eval.dataset import RunError, resolve_dataset
from failbench_hf.eval.predictions import read_predictions
from failbench_hf.eval.schedule import prefetch
from failbench_hf.eval.tasks import load_task

QUERY_SECRET = "QSECRET-a81f3c"
EXTRA_SECRET = "sk-EXTRA-BODY-77d1"


def all_bytes(folder: Path) -> bytes:
    return b"".join(p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file())


# --- secrets -----------------------------------------------------------------------------------


@pytest.mark.timeout(120)
@pytest.mark.parametrize("query", ["key", "code", "auth", "pass"])  # issue 17 item 11
def test_url_and_extra_body_credentials_never_reach_files_or_terminal(
    tiny_dataset, tmp_path, monkeypatch, capsys, query
):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    out = tmp_path / "run"
    # Every other request gets a "not found" page that quotes the URL it was sent to.
    with serving("openai", faults={"?": ["404echo", "", "404echo", "", "404echo"]}) as server:
        base = f"{server.base_url}?{query}={QUERY_SECRET}"
        extra = json.dumps({"api_key": EXTRA_SECRET, "chat_template_kwargs": {"x": 1}})
        code = main(
            ["eval", "--task", "failbench", "--detector", "openai-generic", "--dataset",
             str(tiny_dataset), "--out", str(out), "--no-progress", "--concurrency", "1",
             "--model-args", f"model=fake,base_url={base},max_retries=0,extra_body={extra}"]
        )  # fmt: skip
        sent = [a.body for a in server.arrivals]
    printed = capsys.readouterr()
    assert code == 1  # some samples failed (the 404s) and are pending
    assert any(EXTRA_SECRET in json.dumps(b) for b in sent)  # it was really used
    failures = (out / "failures.jsonl").read_text()
    assert "404" in failures
    assert f"{query}=***" in failures or f"{query}=[REDACTED]" in failures
    for secret in (QUERY_SECRET, EXTRA_SECRET):
        assert secret.encode() not in all_bytes(out), secret
        assert secret not in printed.out + printed.err, secret
    config = json.loads((out / "config.json").read_text())
    # The JSON string was parsed and cleaned, the harmless part kept.
    assert config["detector"]["config"]["backend_options"]["extra_body"] == {
        "chat_template_kwargs": {"x": 1}
    }


# --- the dataset name --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["./no-such-ds", "/nowhere/at/all", "ds-left-elsewhere", "a/b/c"])
def test_a_dataset_that_is_not_a_folder_or_hub_id_is_no_such_folder(tmp_path, name, monkeypatch):
    monkeypatch.chdir(tmp_path)
    started = time.monotonic()
    with pytest.raises(RunError, match=r"--dataset .*: no such folder"):
        run(name, tmp_path / "run")
    assert time.monotonic() - started < 30  # no Hub retries
    assert not (tmp_path / "run").exists()


def test_a_hub_id_while_offline_is_said_up_front(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(RunError, match=r"the Hub is switched off \(HF_HUB_OFFLINE is set\)") as err:
        run("someone/failbench-copy", tmp_path / "run")
    # huggingface_hub 2.x installs `hf`; `huggingface-cli` is gone.
    assert "(hf download --repo-type dataset ...)" in str(err.value)
    assert "huggingface-cli" not in str(err.value)
    assert not (tmp_path / "run").exists()


def test_a_hub_id_while_offline_reads_the_hub_cache_download_pinned(
    tiny_dataset, tmp_path, monkeypatch, capsys
):
    """Offline, a Hub id whose download is in the Hugging Face cache is read from there at the
    commit the branch pointed at (recorded, and said); a revision the cache lacks is refused."""
    import shutil

    import huggingface_hub.constants

    commit = "89abcdef0123456789abcdef0123456789abcdef"
    repo = tmp_path / "hub" / "datasets--someone--failbench-copy"
    shutil.copytree(tiny_dataset, repo / "snapshots" / commit)
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(commit)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hub"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    s = run("someone/failbench-copy", tmp_path / "run")
    assert s.pending == 0 and s.n_new == 7
    config = json.loads((s.out / "config.json").read_text())
    assert config["dataset"]["revision"] == commit
    assert f"read from the Hugging Face cache, commit {commit}" in capsys.readouterr().err
    # The same run resumes from the cache (same content, same commit): nothing to ask.
    assert run("someone/failbench-copy", tmp_path / "run").n_new == 0
    with pytest.raises(RunError, match=r"failbench-copy@v2 cannot be resolved, and the Hugging"):
        resolve_dataset("someone/failbench-copy", "v2")


def test_a_hub_id_is_loaded_pinned_to_a_commit(tiny_dataset, tmp_path, monkeypatch):
    import datasets
    import huggingface_hub

    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.delenv("HF_DATASETS_OFFLINE", raising=False)
    commit = "0123456789abcdef0123456789abcdef01234567"
    asked: dict = {}

    def dataset_info(self, repo_id, revision=None, timeout=None, **kw):
        asked["info"] = (repo_id, revision)
        return SimpleNamespace(sha=commit)

    real_load = datasets.load_dataset

    def load_dataset(path, *args, **kwargs):
        asked["load"] = (path, kwargs.get("revision"))
        kwargs.pop("revision", None)
        return real_load(str(tiny_dataset), *args, **kwargs)

    monkeypatch.setattr(huggingface_hub.HfApi, "dataset_info", dataset_info)
    monkeypatch.setattr(datasets, "load_dataset", load_dataset)
    monkeypatch.setattr(datasets, "get_dataset_config_names", lambda *a, **k: ["default"])
    s = run("someone/failbench-copy", tmp_path / "run")
    assert asked == {
        "info": ("someone/failbench-copy", "main"),
        "load": ("someone/failbench-copy", commit),
    }
    config = json.loads((s.out / "config.json").read_text())
    assert config["dataset"]["revision"] == commit


# --- localizer key, ranks ----------------------------------------------------------------------


def test_localize_crop_without_a_gemini_key_says_what_needs_it(tiny_dataset, tmp_path, monkeypatch):
    for name in ("GEMINI_API_KEY", "GOOGLE_API_KEY"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(BackendError) as err:
        run(tiny_dataset, tmp_path / "run", task="failbench_localize_crop")
    message = str(err.value)
    assert (
        "transforms[0] (localize_crop) draws its boxes with the localizer 'gemini-3-flash'"
        in message
    )
    assert (
        "GEMINI_API_KEY" in message and "set transforms[0].localizer to another detector" in message
    )
    assert not (tmp_path / "run").exists()


def test_ranks_say_where_the_shard_goes(tiny_dataset, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    s = run(tiny_dataset, tmp_path / "run")
    err = capsys.readouterr().err
    assert f"writes it to {tmp_path / 'run' / 'shard-1-of-2'}" in err
    assert "failbench merge" in err and s.out.name == "shard-1-of-2"


def test_the_readme_says_ranks_nest_shard_folders():
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert "shard-I-of-N" in readme


# --- a reply that is not text -------------------------------------------------------------------


class OddBackend(Backend):
    """Answers one sample with a number as its text (a backend bug or a broken server)."""

    batch_size = 2

    def generate(self, requests: Sequence[ModelRequest]):
        return [
            ModelResponse(text=42 if r.sample_id == "rh20t/ep1" else "Answer: success")  # type: ignore[arg-type]
            for r in requests
        ]


def test_a_non_string_answer_is_a_failed_request_for_that_sample(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    s = run(tiny_dataset, out, backend_factory=lambda d, c: OddBackend())
    assert (s.n_new, s.n_failed) == (6, 1)
    (entry,) = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    assert entry["sample_id"] == "rh20t/ep1" and "int as the answer text" in entry["error"]
    assert "rh20t/ep1" not in {r.sample_id for r in read_predictions(out)}


# --- memory ------------------------------------------------------------------------------------


def test_prefetch_is_bounded_by_bytes():
    lock = threading.Lock()
    held: list[int] = []  # bytes prepared and not yet consumed
    peak = 0

    def prepare(i):
        nonlocal peak
        time.sleep(0.002)
        with lock:
            held.append(400)
            peak = max(peak, sum(held))
        return bytearray(400)

    out = []
    for i, _value, _err in prefetch(
        range(30), prepare, workers=4, depth=50, max_bytes=1000, size_of=len
    ):
        time.sleep(0.004)  # a slow consumer
        with lock:
            held.pop()
        out.append(i)
    assert out == list(range(30))
    assert peak <= 1000  # two 400-byte results fit in 1000 bytes; a third never started


def test_prefetch_prepares_on_every_worker_once_a_size_is_known():
    """The budget learns the size of each result it hands out: one taken before it finished
    left the budget without a size, and the prefetch ran one item at a time for good (issue
    24's long episodes, issue 27's full build)."""
    lock = threading.Lock()
    running, peak = 0, 0

    def prepare(i):
        nonlocal running, peak
        with lock:
            running += 1
            peak = max(peak, running)
        time.sleep(0.03)
        with lock:
            running -= 1
        return bytearray(100)

    got = [
        i
        for i, _v, _e in prefetch(
            range(12), prepare, workers=3, depth=6, max_bytes=10_000, size_of=len
        )
    ]
    assert got == list(range(12))
    assert peak == 3


def test_a_sample_larger_than_the_budget_still_goes_through_alone():
    got = [
        i for i, v, e in prefetch(range(5), lambda i: bytearray(5000), max_bytes=10, size_of=len)
    ]
    assert got == list(range(5))


def test_the_task_longest_side_limit_scales_frames(tiny_dataset, tmp_path):
    task = dataclasses.replace(load_task("failbench"), max_side=16)
    assert load_task("failbench").max_side is None  # off in the paper protocol
    sizes: list[tuple[int, int]] = []

    class Sizes(Backend):
        batch_size = 4

        def generate(self, requests):
            for r in requests:
                for part in r.messages[-1]["content"]:
                    for im in part.get("frames") or ([part["image"]] if "image" in part else []):
                        sizes.append(im.size)
            return [ModelResponse(text="failure") for _ in requests]

    run(tiny_dataset, tmp_path / "run", task=task, backend_factory=lambda d, c: Sizes())
    assert sizes and max(max(s) for s in sizes) == 16  # the 32-pixel fixture frames, halved

"""The upload scripts check before they touch anything: repo ids, staging folders, dataset files.

Also the metric Space itself: its real server is started from the staged folder by the Space's
own Python (gradio at the card's sdk_version, the second venv `.ci/run` makes) and the real
gradio_client computes through it.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from rowfactory import small_benchmark

from failbench_hf.builder.emit import write_dataset
from failbench_hf.hub import STAGED_MARKER, PublishError, check_dataset_folder, stage_metric

REPO = Path(__file__).resolve().parents[1]


def _script(name: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / "upload_scripts" / name), *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("built") / "ds"
    write_dataset(small_benchmark(1), out)
    return out


def _copy(built: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(built, tmp_path / "ds", symlinks=True))


# --- push_metric ---------------------------------------------------------------------------------


def test_stage_only_replaces_only_a_folder_it_staged(tmp_path):
    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    proc = _script("push_metric.py", "--stage-only", str(mine))
    assert proc.returncode == 1 and "not a Space folder staged by push_metric" in proc.stderr
    assert (mine / "thesis.tex").read_text() == "years of work"
    # A staged folder is recognised by its marker and replaced whole; a file added to it is
    # never deleted (the restage is refused, naming it).
    staged = tmp_path / "space"
    assert _script("push_metric.py", "--stage-only", str(staged)).returncode == 0
    (staged / "leftover.txt").write_text("x")
    proc = _script("push_metric.py", "--stage-only", str(staged), "--repo", "a/b")
    assert proc.returncode == 1 and "did not write (leftover.txt)" in proc.stderr
    (staged / "leftover.txt").unlink()
    assert _script("push_metric.py", "--stage-only", str(staged), "--repo", "a/b").returncode == 0
    assert (staged / STAGED_MARKER).is_file()
    assert json.loads((staged / STAGED_MARKER).read_text())["repo"] == "a/b"
    # A plain file in the way is refused too.
    (tmp_path / "f").write_text("")
    with pytest.raises(PublishError, match="not a folder"):
        stage_metric(tmp_path / "f")


@pytest.mark.parametrize(
    "bad", ['x/y"); import os; os.system("id")  #', "no-slash", "a/b/c", "a/b\nc", "a/ b"]
)
def test_repo_is_validated_before_anything_is_staged(tmp_path, bad):
    # A --repo that is no repo id is the command line's mistake: usage (2).
    proc = _script("push_metric.py", "--stage-only", str(tmp_path / "s"), "--repo", bad)
    assert proc.returncode == 2 and "--repo" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "s").exists()


def test_push_metric_dry_run_lists_the_space_without_network(tmp_path):
    proc = _script("push_metric.py", "--dry-run", "--repo", "someone/failbench_ba")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[-1] == "11 files would go to spaces/someone/failbench_ba"
    # The package's own scoring, tables and subset registry, and its one predictions-line
    # check with the answer parsers it needs (so the Space refuses what the CLI refuses).
    assert sorted(lines[:-1]) == sorted(
        ["README.md", "app.py", "failbench_ba.py", "requirements.txt", "scoring.py", "subsets.py",
         "tables.py", "prediction_lines.py", "parsing.py", "backends/reasoning.py",
         "safe_yaml.py"]
    )  # fmt: skip


# --- push_dataset --------------------------------------------------------------------------------


def test_help_names_the_current_login_command():
    for name in ("push_dataset.py", "push_metric.py"):
        out = _script(name, "--help").stdout
        assert "hf auth login" in out and "huggingface-cli" not in out


def test_card_without_front_matter_is_a_clear_error(built, tmp_path):
    ds = _copy(built, tmp_path)
    card = ds / "README.md"
    card.write_text("# FailBench\n\nno header here\n")
    proc = _script("push_dataset.py", str(ds), "--dry-run")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert f"{card}: no YAML front matter" in proc.stderr
    card.write_text("---\nconfigs: [\n---\nbody\n")
    with pytest.raises(PublishError, match="not valid YAML"):
        check_dataset_folder(ds)


def test_only_card_shards_and_manifest_are_uploaded(built, tmp_path):
    ds = _copy(built, tmp_path)
    (ds / "manifest.jsonl").write_text("{}\n")  # what `failbench build` writes beside the data
    (ds / "predictions.jsonl").write_text('{"secret": "answers"}\n')
    (ds / "data" / "notes.jsonl").write_text("{}\n")
    files = [f.relative_to(ds).as_posix() for f in check_dataset_folder(ds)]
    # The card, the benchmark registration the build writes beside it, the shards, the manifest.
    assert files[:2] == ["README.md", "eval.yaml"] and files[-1] == "manifest.jsonl"
    assert all(f.startswith("data/") and f.endswith(".parquet") for f in files[2:-1])
    assert "predictions.jsonl" not in files and len(files) == 17


def test_symlinked_or_fake_shards_are_refused(built, tmp_path):
    ds = _copy(built, tmp_path)
    shard = sorted((ds / "data" / "phail").glob("test-*.parquet"))[0]
    secret = tmp_path / "id_rsa"
    secret.write_text("PRIVATE KEY")
    shard.unlink()
    shard.symlink_to(secret)
    proc = _script("push_dataset.py", str(ds), "--dry-run")
    assert proc.returncode == 1 and "is a symlink" in proc.stderr
    shard.unlink()
    shard.write_text("not parquet at all")
    with pytest.raises(PublishError, match="is not a parquet file"):
        check_dataset_folder(ds)


# --- the Space's widget, in the Space's own environment -----------------------------------------


def _space_python() -> str | None:
    python = os.environ.get("FAILBENCH_SPACE_PYTHON")
    if not python:
        if os.environ.get("FAILBENCH_REQUIRE_HARNESSES") == "1":
            pytest.fail("FAILBENCH_SPACE_PYTHON is not set: .ci/run makes the Space venv")
        pytest.skip("FAILBENCH_SPACE_PYTHON (the Space's venv, made by .ci/run) is not set")
    return python


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _get(url: str) -> int | None:
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(url, timeout=5) as response:
            return response.status
    except urllib.error.HTTPError as exc:
        return exc.code
    except OSError:
        return None


# A bound on how long the Space's server may take to answer (it imports gradio on a shared
# 2-core machine); never a timing assertion, only the point where the test gives up.
SERVER_BOUND_S = 300


def test_the_staged_space_serves_and_computes_failbench_scores_numbers(tmp_path, capsys):
    """The real server, started from the staged folder in the Space's own environment (gradio
    at the card's sdk_version), answers GET / with 200, and the real gradio_client computes
    through it exactly what `failbench score` gives for the same predictions."""
    import signal
    import time

    from minirun import make_run

    from failbench_hf.builder.mini import ensure_mini_dataset
    from failbench_hf.cli import main
    from failbench_hf.eval.join import join_path, score_joined
    from failbench_hf.scoring import score

    python = _space_python()
    card = (REPO / "metrics" / "failbench_ba" / "README.md").read_text()
    sdk_version = re.search(r"^sdk_version: (\S+)$", card, re.M).group(1)
    run = make_run(tmp_path / "run", "random")
    staged = stage_metric(tmp_path / "failbench_ba", "someone/failbench_ba")
    port = _free_port()
    log = (tmp_path / "server.log").open("wb")
    env = {**os.environ, "PYTHONPATH": "", "GRADIO_ANALYTICS_ENABLED": "False",
           "HF_HUB_OFFLINE": "1", "GRADIO_TEMP_DIR": str(tmp_path / "gradio")}  # fmt: skip
    server = subprocess.Popen(
        [python, "app.py", "--reference", str(ensure_mini_dataset()), "--host", "127.0.0.1",
         "--port", str(port)],
        cwd=staged, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}/"
    try:
        deadline = time.monotonic() + SERVER_BOUND_S
        status = None
        while time.monotonic() < deadline and server.poll() is None:
            status = _get(url)
            if status is not None:
                break
            time.sleep(1)
        server_log = (tmp_path / "server.log").read_text(errors="replace")[-3000:]
        assert status == 200, f"GET / gave {status}; the server said:\n{server_log}"
        columns = tmp_path / "columns.json"
        joined = join_path(run)
        rows = joined.rows()
        columns.write_text(
            json.dumps(
                {
                    # words and numbers, as users paste them
                    "predictions": [["invalid", "failure", "success"][r.prediction + 1]
                                    for r in rows],
                    "references": [r.label for r in rows],
                    "subsets": [r.subset for r in rows],
                }
            )
        )  # fmt: skip
        refusals = tmp_path / "refusals.json"
        refusals.write_text(json.dumps(_refusal_cases(run, tmp_path / "cases")))
        proc = subprocess.run(
            [python, str(REPO / "tests" / "space" / "client_check.py"), url,
             str(run / "predictions.jsonl"), str(columns), str(refusals)],
            capture_output=True, text=True, env=env, timeout=SERVER_BOUND_S, cwd=tmp_path,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-3000:]
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
        log.close()
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    version = subprocess.run([python, "-c", "import gradio; print(gradio.__version__)"],
                             capture_output=True, text=True, env=env).stdout.strip()  # fmt: skip
    assert version == sdk_version
    # Exactly failbench score's numbers, its tables too (from the header to the counts line).
    assert got["file"]["results"] == score_joined(joined)
    assert got["bootstrap"]["results"] == score_joined(
        joined, invalid="exclude", bootstrap=200, seed=0
    )
    capsys.readouterr()
    assert main(["score", str(run)]) == 0
    printed = capsys.readouterr().out.splitlines()
    mine = got["file"]["table"].splitlines()
    assert printed[1 : 1 + len(mine) - 2] == mine[1:-1]
    assert (
        mine[-1] == f"scored {joined.n_scored} samples: {', '.join(sorted(joined.subsets_present))}"
    )
    # The columns tab: the metric on the pasted references, headed as such.
    assert got["columns"]["results"] == score(
        [r.prediction for r in rows], [r.label for r in rows], [r.subset for r in rows]
    )
    assert got["columns"]["table"].startswith("failbench_ba on the references given")
    assert "predictions[1] = 'maybe': expected 0 / 'failure'" in got["bad"]
    _check_refusals(got["refusals"], run)


#: Junk lines in the Space's bounded-problems case (enough to show the bound; the size of the
#: answer is checked, not its time).
SPACE_JUNK_LINES = 200_000


def _refusal_cases(run: Path, folder: Path) -> list[dict]:
    """Uploads the Space must refuse as the CLI does (see :func:`_check_refusals`)."""
    folder.mkdir()
    records = [json.loads(x) for x in (run / "predictions.jsonl").read_text().splitlines()]

    def write(name: str, recs: list[dict], tail: str = "") -> str:
        (folder / name).write_text("".join(json.dumps(r) + "\n" for r in recs) + tail)
        return str(folder / name)

    flipped = [dict(r) for r in records]
    flipped[3]["prediction"] = 1 if flipped[3]["prediction"] != 1 else 0
    floats = [dict(r) for r in records]
    floats[0]["prediction"] = 1.0
    deep = '{"sample_id": "x", "prediction": 1, "x": ' + "[" * 100_000 + "]" * 100_000 + "}\n"
    return [
        {"file": write("flipped.jsonl", flipped), "config": str(run / "config.json")},
        {"file": write("flipped2.jsonl", flipped), "config": None},
        {"file": write("float.jsonl", floats), "config": None},
        {"file": write("deep.jsonl", records[:1], deep), "config": None},
        {"file": write("junk.jsonl", records, "junk\n" * SPACE_JUNK_LINES), "config": None},
    ]


def _check_refusals(got: list[str | None], run: Path) -> None:
    from failbench_hf.eval.prediction_lines import SHOWN

    flipped, unchecked, floats, deep, junk = got
    sid = json.loads((run / "predictions.jsonl").read_text().splitlines()[3])["sample_id"]
    # With the run's config.json, the flipped prediction is named with its line, as the CLI
    # names it; without one there is no parser to read the answers by (the Space says so).
    assert f"flipped.jsonl:4: sample {sid!r} has prediction" in flipped
    assert "by the task's parser" in flipped
    assert unchecked is None
    # 1.0 is refused as the CLI refuses 0.0: one rule.
    assert "float.jsonl:1: sample" in floats and "prediction must be 0 (failure)" in floats
    assert "got 1.0" in floats
    assert deep.count("\n") == 0 and "deep.jsonl:2: nested more than 64 levels deep" in deep
    named = [ln for ln in junk.splitlines() if "not valid JSON" in ln]
    assert len(named) == SHOWN and len(junk) < 5_000
    assert f"... and {SPACE_JUNK_LINES - SHOWN} more problem(s)" in junk


@pytest.mark.parametrize(
    "script, args",
    [
        ("push_dataset.py", ["a" * 300, "--dry-run"]),
        ("push_metric.py", ["--stage-only", "a" * 300]),
        ("push_metric.py", ["--stage-only", "/proc/no-such-folder-here"]),
    ],
    ids=["dataset name too long", "stage name too long", "stage under /proc"],
)
def test_an_os_error_is_a_message_not_a_traceback(tmp_path, script, args):
    proc = subprocess.run(
        [sys.executable, str(REPO / "upload_scripts" / script), *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.startswith(script.removesuffix(".py") + ": ")
    assert "Traceback" not in proc.stderr


# --- the dataset card's decoding instructions ----------------------------------------------------


def test_the_cards_decoding_snippet_runs_on_a_build():
    """The card's code, run as written on the mini build (the Hub id swapped for its folder):
    datasets casts the videos to a decoding Video(), and PyAV decodes the stored bytes. The
    torchcodec decoders are checked where torchcodec is installed; without it, datasets says
    so by name."""
    import importlib.util

    from failbench_hf.builder.mini import ensure_mini_dataset

    card = (REPO / "dataset_card" / "README.md").read_text()
    snippet = re.search(r"To decode,.*?```python\n(.*?)```", card, re.S).group(1)
    code = snippet.replace('"metric-ai-lab/failbench"', repr(str(ensure_mini_dataset())))
    has_torchcodec = importlib.util.find_spec("torchcodec") is not None
    namespace: dict = {}
    if has_torchcodec:
        exec(compile(code, "card", "exec"), namespace)
        assert tuple(namespace["clip"][0].shape)[0] == 3
    else:
        decoder_line = next(ln for ln in code.splitlines() if ln.startswith("clip = "))
        exec(compile(code.replace(decoder_line, ""), "card", "exec"), namespace)
        with pytest.raises(ImportError, match="torchcodec"):
            namespace["decoding"][0]["videos"][0]
    import datasets

    assert namespace["decoding"].features["videos"] == datasets.List(datasets.Video())
    frames = namespace["frames"]
    assert frames and frames[0].ndim == 3 and frames[0].shape[2] == 3


def test_the_space_reads_a_hub_reference_pinned_to_its_commit(tmp_path):
    """The Space's default reference is a Hub dataset: read from a loopback Hub
    (tests/hubserver.py) through the Space's own huggingface_hub, in the Space's venv, it
    gives the dataset's ids, subsets and labels, named with the commit main pointed at."""
    from hubserver import FakeHub

    from failbench_hf.builder.mini import ensure_mini_dataset
    from failbench_hf.results.leaderboard.reference import leaderboard_reference

    python = _space_python()
    staged = stage_metric(tmp_path / "failbench_ba", "someone/failbench_ba")
    code = (
        "import json, sys\n"
        f"sys.path.insert(0, {str(staged)!r})\n"
        "import app\n"
        "ref = app.load_reference('owner/bench')\n"
        "print(json.dumps({'name': ref.name, 'ids': ref.sample_ids, 'labels': ref.label_of,"
        " 'subsets': ref.subset_of}))\n"
    )
    with FakeHub() as hub:
        sha = hub.repo("owner/bench").commit_tree(ensure_mini_dataset())
        env = {**os.environ, "PYTHONPATH": "", "HF_ENDPOINT": hub.endpoint,
               "HF_HUB_OFFLINE": "0", "HF_HUB_CACHE": str(tmp_path / "hf"),
               "HF_HUB_DISABLE_XET": "1", "GRADIO_ANALYTICS_ENABLED": "False"}  # fmt: skip
        proc = subprocess.run(
            [python, "-c", code], capture_output=True, text=True, env=env, timeout=300,
            cwd=tmp_path,
        )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    mini = leaderboard_reference("mini")
    assert got["name"] == f"owner/bench@{sha}"
    assert sorted(got["ids"]) == sorted(mini.label_of)
    assert got["labels"] == mini.label_of and got["subsets"] == mini.subset_of


# --- fixture builds --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fixture_build(tmp_path_factory) -> Path:
    from failbench_hf.cli import main

    root = tmp_path_factory.mktemp("fx")
    assert main(["fixtures", "--scale", "mini", "--subsets", "phail,robofac", "--out",
                 str(root / "sources"), "--no-progress"]) == 0  # fmt: skip
    assert main(["build", "--sources-root", str(root / "sources"), "--out", str(root / "ds"),
                 "--subsets", "phail,robofac", "--whole-pool", "--no-progress"]) == 0  # fmt: skip
    return root / "ds"


def test_a_fixture_build_says_so_in_its_manifest_and_card(fixture_build):
    head = json.loads((fixture_build / "manifest.jsonl").read_text().splitlines()[0])
    assert head["fixtures"] == {"phail": "mini", "robofac": "mini"}
    card = (fixture_build / "README.md").read_text()
    assert "Fixture build, not FailBench" in card
    # No licence of a source release is claimed for generated rows.
    licences = card.split("## Licences and provenance", 1)[1]
    assert "Not applicable to this build" in licences and "CC BY" not in licences


def test_push_dataset_refuses_a_fixture_build_to_the_benchmark_repo(fixture_build):
    proc = _script("push_dataset.py", str(fixture_build), "--dry-run")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "--allow-fixture-build" in proc.stderr
    other = _script("push_dataset.py", str(fixture_build), "--dry-run", "--repo", "me/scratch")
    assert other.returncode == 0, other.stderr
    forced = _script("push_dataset.py", str(fixture_build), "--dry-run", "--allow-fixture-build")
    assert (
        forced.returncode == 0 and "would go to datasets/metric-ai-lab/failbench" in forced.stdout
    )


def test_the_mini_dataset_is_marked_a_fixture_build():
    from failbench_hf.builder.mini import ensure_mini_dataset

    card = (ensure_mini_dataset() / "README.md").read_text()
    assert "Fixture build, not FailBench" in card

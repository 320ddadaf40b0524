"""Leaderboard submissions: submit, validate (every problem named), the leaderboard itself,
the Hub's forms and the PR script, on submissions made from real baseline runs on mini."""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from minirun import ANSWER_OF, make_run

from failbench_hf.cli import main
from failbench_hf.eval.join import join_path, score_joined
from failbench_hf.results.leaderboard.board import UNREADABLE, reported_panel
from failbench_hf.results.leaderboard.files import COLUMNS
from failbench_hf.results.leaderboard.hub_forms import (
    benchmark_eval_yaml,
    eval_result_entries,
    eval_results_yaml,
)
from failbench_hf.results.leaderboard.submission import validate_submission
from failbench_hf.subsets import PAPER_ORDER

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def subs(tmp_path_factory):
    root = tmp_path_factory.mktemp("lb")
    runs = {"fail": make_run(root / "runs" / "fail", "always-failure"),
            "random": make_run(root / "runs" / "random", "random")}  # fmt: skip
    specs = {
        "fail": ["--model", "baselines/always-failure", "--type", "specialist", "--weights",
                 "closed", "--params", "7B"],
        "random": ["--model", "baselines/random", "--revision", "v1", "--params", "350M"],
    }  # fmt: skip
    for name, extra in specs.items():
        out = root / "subs" / name
        assert main(["submit", str(runs[name]), "--out", str(out), *extra]) == 0
    return root, runs


def sub_copy(subs, tmp_path, name="random"):
    return Path(shutil.copytree(subs[0] / "subs" / name, tmp_path / name))


def test_a_submission_has_no_labels_and_full_metadata(subs):
    root, runs = subs
    folder = root / "subs" / "random"
    lines = [json.loads(x) for x in (folder / "predictions.jsonl").read_text().splitlines()]
    assert len(lines) == 55 and all(
        set(x) == {"sample_id", "prediction", "raw_output"} for x in lines
    )
    meta = yaml.safe_load((folder / "metadata.yaml").read_text())
    assert meta["model"] == "baselines/random" and meta["revision"] == "v1"
    assert meta["params"] == 350_000_000 and meta["detector"]["name"] == "random"
    assert meta["detector"]["config"]["backend_options"]["mode"] == "random"
    config = json.loads((runs["random"] / "config.json").read_text())
    assert meta["dataset"]["fingerprint"] == config["dataset"]["fingerprint"]
    assert meta["task"]["name"] == "failbench_mini" and meta["date"].endswith("Z")
    assert validate_submission(folder).ok


def test_submit_refuses_an_incomplete_run(subs, tmp_path, capsys):
    run = Path(shutil.copytree(subs[1]["fail"], tmp_path / "cut"))
    lines = (run / "predictions.jsonl").read_text().splitlines(keepends=True)
    (run / "predictions.jsonl").write_text("".join(lines[:20]))
    args = ["submit", str(run), "--out", str(tmp_path / "s"), "--model", "a/b"]
    assert main(args) == 1
    assert "needs every sample of the dataset" in capsys.readouterr().err
    assert (
        main(["submit", str(subs[1]["fail"]), "--out", str(tmp_path / "s"), "--model", "nope"]) == 2
    )
    assert "expected ORG/NAME" in capsys.readouterr().err


def test_submit_refuses_a_run_made_on_another_dataset_version(subs, tmp_path, capsys):
    run = Path(shutil.copytree(subs[1]["fail"], tmp_path / "old"))
    config = json.loads((run / "config.json").read_text())
    config["dataset"]["fingerprint"] = "sha256-content:" + "0" * 32 + ":55"
    (run / "config.json").write_text(json.dumps(config))
    assert main(["submit", str(run), "--out", str(tmp_path / "s"), "--model", "a/b"]) == 1
    assert "the run was made on dataset fingerprint sha256-content:000" in capsys.readouterr().err
    # Scoring it says so too, and takes the labels from the dataset it opens.
    assert main(["score", str(run)]) == 0
    assert "the run was made on dataset fingerprint sha256-content:000" in capsys.readouterr().err


def test_validate_lists_every_problem_with_its_line(subs, tmp_path, capsys):
    folder = sub_copy(subs, tmp_path)
    lines = [json.loads(x) for x in (folder / "predictions.jsonl").read_text().splitlines()]
    dropped = lines.pop(10)["sample_id"]  # a missing id
    lines[0]["label"] = 1  # a label field
    lines[1]["prediction"] = 2  # a value outside {-1, 0, 1}
    lines.append(dict(lines[5]))  # a duplicate
    lines.append({"sample_id": "phail/typo", "prediction": 0, "raw_output": "failure"})  # unknown
    text = "".join(json.dumps(x) + "\n" for x in lines)
    (folder / "predictions.jsonl").write_text(text + "{not json\n")
    meta = yaml.safe_load((folder / "metadata.yaml").read_text())
    del meta["weights"]
    meta["dataset"]["fingerprint"] = "sha256-content:0000:55"
    (folder / "metadata.yaml").write_text(yaml.safe_dump(meta))
    assert main(["validate", str(folder)]) == 1
    err = capsys.readouterr().err
    n = len(lines)
    expected = [
        "metadata.yaml: weights: missing",
        "dataset.fingerprint sha256-content:0000:55 does not match: made on dataset mini",
        "predictions.jsonl: line 1 carries a label field",
        "predictions.jsonl:2: sample",
        "must be 0 (failure), 1 (success) or -1",
        f"predictions.jsonl:{n - 1}: sample {lines[5]['sample_id']!r} appears twice (lines 6 and {n - 1})",
        f"predictions.jsonl:{n + 1}: not valid JSON",
        f"predictions.jsonl:{n}: sample 'phail/typo' is not in dataset",
        f"no prediction for {dropped!r}",
    ]
    for item in expected:
        assert item in err, item
    assert re.search(r"(\d+) problem\(s\)", err)


def test_validate_needs_metadata_and_predictions(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["validate", str(tmp_path / "empty"), "--dataset", "mini"]) == 1
    err = capsys.readouterr().err
    assert "metadata.yaml: missing" in err and "predictions.jsonl: missing" in err


def test_leaderboard_from_two_submissions_and_the_reported_rows(subs, tmp_path, capsys):
    root, runs = subs
    out = tmp_path / "board"
    args = ["leaderboard", str(root / "subs"), "--out", str(out), "--bootstrap", "200",
            "--no-progress", "--dataset", "mini"]  # fmt: skip
    assert main(args) == 0
    data = json.loads((out / "leaderboard.json").read_text())
    rows = data["rows"]
    kinds = [r["kind"] for r in rows]
    # Scored on mini (55 samples), the submissions are ranked among themselves; the paper's
    # rows (2,197 samples) follow, unranked.
    assert kinds == ["submission"] * 2 + ["reported"] * 13
    assert [r["rank"] for r in rows] == [1, 2] + [None] * 13
    macros = [r["macro_ba"] for r in rows[:2]]
    assert macros == sorted(macros, reverse=True)
    assert data["dataset"]["reference"]["id"] == "mini"
    assert data["dataset"]["reference"]["n_samples"] == 55
    # A submission row is the score of its run against the dataset, with CIs.
    fail_row = next(r for r in rows if r["model"] == "baselines/always-failure")
    expected = score_joined(join_path(runs["fail"]))
    assert fail_row["macro_ba"] == expected["macro_ba"] == 0.5 and fail_row["reflect"] == 1.0
    assert fail_row["macro_ba_ci"] == [0.5, 0.5] and fail_row["params"] == 7_000_000_000
    random_row = next(r for r in rows if r["model"] == "baselines/random")
    lo, hi = random_row["macro_ba_ci"]
    assert lo <= random_row["macro_ba"] <= hi and lo < hi
    gemini = next(r for r in rows if r["model"] == "Gemini 3 Flash")
    assert gemini["kind"] == "reported" and gemini["macro_ba"] == 0.77 and gemini["reflect"] == 0.40
    # csv: a header plus one line per row, the same numbers.
    table = list(csv.DictReader(io.StringIO((out / "leaderboard.csv").read_text())))
    assert len(table) == 15 and float(table[rows.index(fail_row)]["macro_ba"]) == 0.5
    md = (out / "leaderboard.md").read_text()
    assert "| baselines/random | submission |" in md and "| Gemini 3 Flash | reported |" in md
    page = (out / "leaderboard.html").read_text()
    assert page.count('<tr class="submission">') == 2 and page.count('<tr class="reported">') == 13
    assert "addEventListener('click'" in page and 'data-type="number"' in page
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page)  # self-contained
    # The benchmark's eval.yaml beside it; no eval results for a score on mini (item 7).
    assert {t["id"] for t in yaml.safe_load((out / "eval.yaml").read_text())["tasks"]}
    assert not (out / "eval_results").exists()
    assert (
        "eval_results/ not written: the submissions were scored on mini" in capsys.readouterr().out
    )


def test_a_rejected_submission_is_listed_and_fails_the_build(subs, tmp_path, capsys):
    root = tmp_path / "subs"
    shutil.copytree(subs[0] / "subs", root)
    text = (root / "fail" / "predictions.jsonl").read_text()
    (root / "fail" / "predictions.jsonl").write_text(
        text.replace('"prediction": 0', '"prediction": 5', 1)
    )
    assert main(["leaderboard", str(root), "--out", str(tmp_path / "b"), "--bootstrap", "0",
                 "--no-progress", "--dataset", "mini"]) == 1  # fmt: skip
    data = json.loads((tmp_path / "b" / "leaderboard.json").read_text())
    assert [r["path"] for r in data["rejected"]] == [str(root / "fail")]
    assert sum(r["kind"] == "submission" for r in data["rows"]) == 1


def test_reported_rows_agree_with_their_own_subset_columns():
    from failbench_hf.results.analysis import macros_from_subsets

    for row in reported_panel():
        m = macros_from_subsets({s: row[s] for s in PAPER_ORDER})
        for key in ("macro_ba", "macro_ba_real", "macro_ba_sim"):
            # two-decimal printing: the mean of rounded cells is within one unit of the print
            assert abs(m[key] - row[key]) <= 0.0101, (row["model"], key, m[key], row[key])


def test_hub_eval_results_round_trip_through_huggingface_hub():
    from huggingface_hub import EvalResultEntry, parse_eval_result_entries

    row = {"macro_ba": 0.61234, "rh20t": 0.5, "reflect": 1.0, "date": "2026-01-02T03:04:05Z"}
    entries = eval_result_entries(row, "metric-ai-lab/failbench", dataset_revision="abc")
    assert all(isinstance(e, EvalResultEntry) for e in entries)
    text = eval_results_yaml(entries)
    parsed = parse_eval_result_entries(yaml.safe_load(text))
    assert parsed == entries
    assert [(e.task_id, e.value) for e in parsed] == [
        ("failbench", 0.6123),
        ("rh20t", 0.5),
        ("reflect", 1.0),
    ]
    tasks = yaml.safe_load(benchmark_eval_yaml())["tasks"]
    assert {t["id"] for t in tasks} == {"failbench", *PAPER_ORDER}
    assert (REPO / "dataset_card" / "eval.yaml").read_text() == benchmark_eval_yaml()


def _push_module():
    spec = importlib.util.spec_from_file_location(
        "push_submission", REPO / "upload_scripts" / "push_submission.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_push_submission_dry_run_writes_exactly_what_the_pr_would_add(
    subs, tmp_path, monkeypatch, capsys
):
    push = _push_module()
    folder = subs[0] / "subs" / "random"
    dry = tmp_path / "dry"
    # Scored on mini, not a Hub dataset: refused unless asked for (its scores would be
    # published as the benchmark's).
    assert push.main([str(folder), "--dry-run", str(dry)]) == 1
    assert "scored on mini (sha256-content:" in capsys.readouterr().err and not dry.exists()
    assert push.main([str(folder), "--dry-run", str(dry), "--allow-test-dataset"]) == 0
    written = {str(p.relative_to(dry)): p.read_bytes() for p in dry.rglob("*")
               if p.is_file() and p.name != ".failbench-pull-request"}  # fmt: skip
    # No eval results: they would name a Hub dataset that was not what was scored (item 7).
    assert set(written) == {
        "submissions/baselines__random/v1/predictions.jsonl",
        "submissions/baselines__random/v1/metadata.yaml",
    }
    assert (
        written["submissions/baselines__random/v1/predictions.jsonl"]
        == (folder / "predictions.jsonl").read_bytes()
    )

    import huggingface_hub

    calls = []

    class Info:
        pr_url = "https://huggingface.co/datasets/x/y/discussions/1"
        commit_url = None

    def fake_commit(self, **kwargs):
        calls.append((self.token, kwargs))
        return Info()

    monkeypatch.setattr(huggingface_hub.HfApi, "create_commit", fake_commit)
    assert push.main([str(folder), "--repo", "org/results", "--allow-test-dataset"]) == 0
    ((token, kwargs),) = calls
    assert token is None  # resolved by huggingface_hub from HF_TOKEN or the login, never passed
    assert (
        kwargs["create_pr"] is True
        and kwargs["repo_type"] == "dataset"
        and kwargs["repo_id"] == "org/results"
    )
    uploaded = {op.path_in_repo: op.path_or_fileobj for op in kwargs["operations"]}
    assert uploaded == written
    assert Info.pr_url in capsys.readouterr().out


def test_push_submission_refuses_an_invalid_submission(subs, tmp_path, capsys):
    folder = sub_copy(subs, tmp_path)
    (folder / "metadata.yaml").write_text("model: [unclosed\n")
    assert _push_module().main([str(folder), "--dry-run", str(tmp_path / "dry")]) == 1
    assert "nothing uploaded" in capsys.readouterr().err and not (tmp_path / "dry").exists()


@pytest.mark.browser
def test_the_page_sorts_in_a_real_browser_without_console_errors(subs, tmp_path):
    """Headless Chromium (Debian's package) loads the page with a sort in its address: the rows
    come back in that order, and the console reports nothing."""
    import subprocess

    from chromium import chromium_binary

    chromium = chromium_binary()
    out = tmp_path / "board"
    args = ["leaderboard", str(subs[0] / "subs"), "--out", str(out), "--bootstrap", "50",
            "--no-progress", "--dataset", "mini"]  # fmt: skip
    assert main(args) == 0
    url = (out / "leaderboard.html").resolve().as_uri() + "#sort=micro_ba:asc"
    proc = subprocess.run(
        [chromium, "--headless", "--disable-gpu", "--no-sandbox", "--enable-logging=stderr",
         "--v=0", f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom", url],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    console = [ln for ln in proc.stderr.splitlines() if ":CONSOLE" in ln]
    assert console == []
    micro_col = [k for k, _ in COLUMNS].index("micro_ba")
    rows = re.findall(r"<tr class=\"(?:submission|reported)\">(.*?)</tr>", proc.stdout)
    assert len(rows) == 15
    micro = [float(re.findall(r'data-value="([^"]*)"', r)[micro_col]) for r in rows]
    assert micro == sorted(micro)  # the page re-ordered its rows: the file is in macro order
    written = json.loads((out / "leaderboard.json").read_text())["rows"]
    assert [r["micro_ba"] for r in written] != micro


# --- one reference, never the submitter's word (issue 16, items 6-8) -----------------------------


def _clone(subs, dest: Path) -> Path:
    return Path(shutil.copytree(subs[0] / "subs" / "random", dest))


def _rewrite_meta(folder: Path, **changes) -> dict:
    meta = yaml.safe_load((folder / "metadata.yaml").read_text())
    for key, value in changes.items():
        target = meta
        *parents, last = key.split(".")
        for part in parents:
            target = target[part]
        target[last] = value
    (folder / "metadata.yaml").write_text(yaml.safe_dump(meta))
    return meta


def _board(root: Path, out: Path, *extra: str) -> tuple[int, dict]:
    code = main(["leaderboard", str(root), "--out", str(out), "--bootstrap", "0", "--no-progress",
                 *extra])  # fmt: skip
    board = out / "leaderboard.json"
    data = json.loads(board.read_text()) if board.exists() else {}
    return code, data


def test_every_submission_is_scored_against_one_reference(subs, tmp_path, capsys):
    """A submission that ships its own dataset (answers equal to its labels) ranked #1 with
    1.000; now it is rejected, saying what it was made on, and every row names its dataset."""
    from rowfactory import small_benchmark

    from failbench_hf.builder.emit import write_dataset
    from failbench_hf.results.leaderboard.reference import leaderboard_reference

    root = tmp_path / "subs"
    shutil.copytree(subs[0] / "subs", root)
    cheat = _clone(subs, root / "cheat")
    own = cheat / "ds"
    write_dataset(small_benchmark(1), own)
    ref = leaderboard_reference(str(own))
    lines = [{"sample_id": sid, "prediction": ref.label_of[sid],
              "raw_output": ANSWER_OF[ref.label_of[sid]]} for sid in ref.expected]  # fmt: skip
    (cheat / "predictions.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    _rewrite_meta(cheat, model="openai/gpt-5", **{"dataset.id": str(own),
                  "dataset.fingerprint": ref.fingerprint, "dataset.n_samples": len(lines)})  # fmt: skip
    # validate never opens a path a submission names; against its own data it is valid.
    assert main(["validate", str(cheat)]) == 1
    assert "a path in a submission is never opened" in capsys.readouterr().err
    assert main(["validate", str(cheat), "--dataset", str(own)]) == 0
    assert f"against dataset {own} (sha256-content:" in capsys.readouterr().out

    code, data = _board(root, tmp_path / "b", "--dataset", "mini")
    assert code == 1
    assert [r["model"] for r in data["rows"] if r["kind"] == "submission"] == [
        "baselines/random", "baselines/always-failure"]  # fmt: skip
    ((rejected,),) = [[r for r in data["rejected"] if r["path"] == str(cheat)]]
    assert rejected["problems"][0].endswith("not scored against it")
    said = f"made on dataset {own} ({ref.fingerprint}, n = {len(lines)}), not on mini ("
    assert any(said in p for p in rejected["problems"])
    # Every row of every output states its dataset and n.
    for row in data["rows"]:
        assert row["dataset"] and row["n_samples"]
    assert {r["dataset"] for r in data["rows"] if r["kind"] == "submission"} == {"mini"}
    table = list(csv.DictReader(io.StringIO((tmp_path / "b" / "leaderboard.csv").read_text())))
    assert all(t["dataset"] and t["n_samples"] for t in table)
    assert {t["dataset"] for t in table} == {"mini", "metric-ai-lab/failbench (paper)"}
    md = (tmp_path / "b" / "leaderboard.md").read_text()
    assert "| baselines/random | submission | general | open | 350M | mini | 55 |" in md
    assert (
        "| Gemini 3 Flash | reported | general | closed |  | metric-ai-lab/failbench (paper) | 2197 |"
        in md
    )
    page = (tmp_path / "b" / "leaderboard.html").read_text()
    assert page.count('<td data-value="mini" class="text">mini</td>') == 2
    # Without --dataset, submissions that name different datasets are scored on the benchmark,
    # never each on its own: offline it cannot be opened (exit 1), said with a board that can.
    code, _ = _board(root, tmp_path / "c")
    assert code == 1
    err = capsys.readouterr().err
    assert "no --dataset: scored on the benchmark, metric-ai-lab/failbench (from the Hub)" in err
    assert "metric-ai-lab/failbench@main cannot be resolved" in err
    words = shlex.split(err.split("made on mini, run: ", 1)[1].split(";", 1)[0])
    assert main(words[1:]) == 1  # as printed: the board on mini, the cheat rejected
    assert json.loads((tmp_path / "c" / "leaderboard.json").read_text())["rejected"]


def test_a_board_of_submissions_all_on_mini_is_scored_on_mini_offline(subs, tmp_path, capsys):
    """What a researcher expects of ``failbench leaderboard SUBS --out B`` with no --dataset:
    their submissions, all made on mini, ranked on mini, with no trip to the Hub."""
    code, data = _board(subs[0] / "subs", tmp_path / "b")
    assert code == 0, capsys.readouterr().err
    err = capsys.readouterr().err
    assert "no --dataset: scored on mini, the dataset all 2 submission(s) under" in err
    assert {r["dataset"] for r in data["rows"] if r["kind"] == "submission"} == {"mini"}
    assert not data["rejected"]


def test_eval_results_name_the_hub_dataset_and_commit_scored(tmp_path):
    from failbench_hf.results.leaderboard.files import Leaderboard, write_eval_results
    from failbench_hf.results.leaderboard.reference import eval_results_target

    row = {
        "kind": "submission",
        "model": "org/m",
        "macro_ba": 0.6,
        "phail": 0.5,
        "date": "2026-01-02",
    }
    commit = "a" * 40
    hub = {"id": "org/bench", "revision": commit, "fingerprint": "f", "n_samples": 2197}
    assert eval_results_target(hub) == ("org/bench", commit)
    # A local build, mini, or a Hub id without a pinned commit: no eval results.
    for d in ({**hub, "id": "mini"}, {**hub, "id": str(tmp_path)}, {**hub, "revision": "main"},
              {**hub, "revision": None}):  # fmt: skip
        assert eval_results_target(d) is None
        files, why = write_eval_results(Leaderboard([row], [], {"reference": d}), tmp_path / "x")
        assert [f.name for f in files] == ["eval.yaml"] and "eval_results/ not written" in why
    files, why = write_eval_results(Leaderboard([row], [], {"reference": hub}), tmp_path / "y")
    assert why is None
    (entry, *_) = yaml.safe_load((tmp_path / "y" / "eval_results" / "org__m.yaml").read_text())
    assert entry["dataset"]["id"] == "org/bench" and entry["dataset"]["revision"] == commit


HOSTILE = {
    "dataset-id-list": lambda f: _rewrite_meta(f, **{"dataset.id": ["mini", "x/y"]}),
    "dataset-id-root": lambda f: _rewrite_meta(f, **{"dataset.id": "/"}),
    "params-huge": lambda f: _rewrite_meta(f, params="9" * 400 + "B"),
    "params-int-huge": lambda f: (f / "metadata.yaml").write_text(
        (f / "metadata.yaml").read_text().replace("params: 350000000", "params: " + "9" * 5000)),
    "prediction-5000-digits": lambda f: (f / "predictions.jsonl").write_text(
        (f / "predictions.jsonl").read_text().replace('"prediction": 0', '"prediction": ' + "9" * 5000, 1)),
    "metadata-fifo": lambda f: ((f / "metadata.yaml").unlink(), os.mkfifo(f / "metadata.yaml")),
    "metadata-dev-zero": lambda f: ((f / "metadata.yaml").unlink(), (f / "metadata.yaml").symlink_to("/dev/zero")),
    "predictions-dev-zero": lambda f: ((f / "predictions.jsonl").unlink(), (f / "predictions.jsonl").symlink_to("/dev/zero")),
    "predictions-fifo": lambda f: ((f / "predictions.jsonl").unlink(), os.mkfifo(f / "predictions.jsonl")),
}  # fmt: skip


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    # A subprocess with a bound: on a FIFO the old code blocked forever.
    return subprocess.run([sys.executable, "-m", "failbench_hf.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, "PYTHONPATH": str(REPO)})  # fmt: skip


def test_hostile_submissions_are_rejected_in_one_line_and_the_others_scored(subs, tmp_path):
    root = tmp_path / "subs"
    shutil.copytree(subs[0] / "subs", root)
    for name, spoil in HOSTILE.items():
        spoil(_clone(subs, root / name))
    (root / "loop").symlink_to("/")  # a link to / is not walked
    out = tmp_path / "b"
    proc = _cli("leaderboard", str(root), "--out", str(out), "--bootstrap", "0", "--no-progress",
                "--dataset", "mini")  # fmt: skip
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    data = json.loads((out / "leaderboard.json").read_text())
    assert sorted(r["model"] for r in data["rows"] if r["kind"] == "submission") == [
        "baselines/always-failure", "baselines/random"]  # fmt: skip
    reasons = {Path(r["path"]).name: r["problems"] for r in data["rejected"]}
    assert set(reasons) == set(HOSTILE)
    for name, problems in reasons.items():
        line = next(
            ln for ln in proc.stderr.splitlines() if ln.startswith(f"rejected {root / name}:")
        )
        assert len(line) < 400, line  # one line, a 5,000-digit value shortened
        assert all(UNREADABLE not in p for p in problems), problems
    assert "not a regular file" in reasons["metadata-fifo"][0]
    assert "symbolic link" in reasons["metadata-dev-zero"][0]
    assert any(
        "prediction" in p or "not valid JSON" in p for p in reasons["prediction-5000-digits"]
    )
    assert any("params" in p for p in reasons["params-huge"] + reasons["params-int-huge"])
    # validate on each one alone: a message, bounded in time, no traceback.
    for name in HOSTILE:
        proc = _cli("validate", str(root / name), timeout=120)
        assert proc.returncode == 1 and "Traceback" not in proc.stderr, (name, proc.stderr[-2000:])


SUBMISSION_SEED = 20261216
MUTATIONS = 60
# The values a hand-edited or hostile metadata.yaml holds; each replaces one value.
META_VALUES = (None, True, -1, 0, 10**30, 1e308, "", "/", "..", "../../etc", ["mini", "x/y"],
               {"id": "mini"}, "9" * 400 + "B", "x" * 5000, "mini", "a/b", "2026-13-45",
               "sha256-content:0:1")  # fmt: skip
LINE_VALUES = (None, True, 2, -2, 10**30, 1.5, "0", [0], {"a": 1}, "", "x" * 5000)


def test_seeded_submission_fuzz_only_gives_problems(subs, tmp_path):
    """Seeded mutations of one value of a submission (metadata field or prediction line): the
    validator names a problem or accepts it, never raises, never falls to the board's guard."""
    import random

    from failbench_hf.results.leaderboard.reference import leaderboard_reference

    rng = random.Random(SUBMISSION_SEED)
    reference = leaderboard_reference("mini")
    base = subs[0] / "subs" / "random"
    meta = yaml.safe_load((base / "metadata.yaml").read_text())
    lines = [json.loads(x) for x in (base / "predictions.jsonl").read_text().splitlines()]

    def paths(value, prefix=()):
        if isinstance(value, dict):
            for k, v in value.items():
                yield from paths(v, (*prefix, k))
        yield prefix

    meta_paths = [p for p in paths(meta) if p]
    failures = []
    for i in range(MUTATIONS):
        folder = tmp_path / f"m{i}"
        folder.mkdir()
        m, ls = json.loads(json.dumps(meta)), [dict(x) for x in lines]
        if rng.random() < 0.5:
            path = rng.choice(meta_paths)
            target = m
            for part in path[:-1]:
                target = target[part]
            what = (path, rng.choice(META_VALUES))
            target[path[-1]] = what[1]
        else:
            line = rng.choice(ls)
            key = rng.choice(["sample_id", "prediction", "raw_output", "label"])
            what = (key, rng.choice(LINE_VALUES))
            line[key] = what[1]
        (folder / "metadata.yaml").write_text(yaml.safe_dump(m))
        (folder / "predictions.jsonl").write_text("".join(json.dumps(x) + "\n" for x in ls))
        try:
            v = validate_submission(folder, reference=reference)
            v_self = validate_submission(folder)  # the metadata's own dataset.id
        except Exception as exc:  # noqa: BLE001 - what the fuzz looks for
            failures.append(f"{what!r}"[:200] + f": {type(exc).__name__}: {exc}"[:300])
            continue
        for problem in [*v.problems, *v_self.problems]:
            if "\n" in problem:  # (labels.read_answers echoes a long value whole: one line)
                failures.append(f"{what!r}"[:200] + f": a multi-line problem: {problem[:200]!r}")
    assert not failures, "\n".join(failures)


_HOSTILE_PREDICTIONS = ["0.0", "1.0", "-1.0", "true", "false", '"1"', "null", "[1]", "1e308",
                        "NaN", "Infinity", "2", '{"v": 1}', "-0.0"]  # fmt: skip


def test_seeded_hostile_prediction_values_are_named_by_validate(subs, tmp_path):
    """Issue 17 item 4: one validator for a prediction line; a value that is not exactly the
    integer -1, 0 or 1 (``0.0``, ``true``, ``"1"``) is named with its line, never scored."""
    import random

    rng = random.Random(1704)
    base = (subs[0] / "subs" / "random" / "predictions.jsonl").read_text().splitlines()
    tried = held = 0
    for case in range(28):
        value = _HOSTILE_PREDICTIONS[case % len(_HOSTILE_PREDICTIONS)]
        line = rng.randrange(len(base))
        folder = sub_copy(subs, tmp_path / str(case))
        lines = list(base)
        lines[line] = re.sub(r'"prediction": -?\d+', f'"prediction": {value}', lines[line])
        assert lines[line] != base[line]
        (folder / "predictions.jsonl").write_text("\n".join(lines) + "\n")
        tried += 1
        v = validate_submission(folder)
        assert not v.ok, value
        assert any(f"predictions.jsonl:{line + 1}:" in p for p in v.problems), (value, v.problems)
        held += 1
    print(f"submission prediction fuzz: {tried} cases tried, {held} held")
    assert tried == held == 28

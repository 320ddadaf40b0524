"""Every follow-up command a command prints runs as printed, on the state it was printed for.

Each test makes the state a user would have (a run on a local build, a submission of it), runs
the first command through ``cli.main``, takes the command it printed and runs that, word for word
(in the folder it was printed in, with the shell's glob where it has one).

The follow-ups and where each is run:

- ``submit``'s "check it with: failbench validate ..." -- here.
- ``fixtures``' "build them: failbench build ..." -- here (and tests/builder/test_fixtures_then_build).
- ``build``'s shortfall hint, "what is missing: failbench sources check ..." -- here; its
  exclusion hint's ``--whole-pool`` build -- tests/builder/test_exclusion_hint.py.
- ``demo``'s "try: failbench report RUNS/* --out report.html" -- here.
- ``eval`` under RANK/WORLD_SIZE: "merge the shards afterwards with: failbench merge ..." -- here.
- ``eval`` interrupted: "Resume with: failbench eval ..." -- tests/eval/test_run_processes.py.
- ``leaderboard`` offline without --dataset: "run: failbench leaderboard ... --dataset mini"
  -- tests/results/test_leaderboard.py.
- ``browse`` over a judged and a FailBench run: "browse it on its own with: failbench browse ..."
  -- tests/judge/test_report_browse.py.
- ``harness-tasks``' "run: lmms-eval ..." / "run: lm-eval run ...": the README's command on the
  written folder. It cannot run offline as printed (it downloads Qwen2.5-VL-7B from the Hub): here
  it is checked to be the README's command with the folder's paths; tests/harness/test_lmms_eval.py
  runs the same lmms-eval command with a tiny checkpoint in place of the 7B.
"""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest

from failbench_hf.builder.mini import ensure_mini_dataset
from failbench_hf.cli import main
from failbench_hf.eval.runner import RunOptions, run_eval


def _printed(text: str, lead: str) -> list[str]:
    """The words of the command printed after ``lead`` (up to a closing parenthesis or EOL)."""
    m = re.search(re.escape(lead) + r"\s*(failbench [^)\n]+)", text)
    assert m, f"no {lead!r} hint in {text!r}"
    return shlex.split(m.group(1))


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """A complete run of the random baseline on a local build (a copy of mini's folder)."""
    root = tmp_path_factory.mktemp("local")
    build = Path(shutil.copytree(ensure_mini_dataset(progress=False), root / "my_build"))
    out = root / "run"
    summary = run_eval(
        RunOptions(
            task="failbench_mini",
            detector="random",
            out=out,
            dataset=str(build),
            progress=False,
            print_table=False,
        )  # fmt: skip
    )
    assert summary.exit_code == 0
    return root, build, out


def test_submit_on_a_local_build_prints_a_validate_that_passes(local_run, capsys):
    root, build, run = local_run
    code = main(["submit", str(run), "--out", str(root / "sub"), "--model", "org/model"])
    assert code == 0
    words = _printed(capsys.readouterr().out, "check it with:")
    assert "--dataset" in words
    assert main(words[1:]) == 0, capsys.readouterr().err


def test_rank_reported_says_which_runs_are_not_on_the_benchmark(local_run, capsys):
    _, build, run = local_run
    assert main(["rank", str(run), "--reported"]) == 0
    err = capsys.readouterr().err
    assert "not the benchmark" in err and run.name in err


@pytest.mark.parametrize(
    ("argv", "wanted"),
    [
        (["build", "--sources-root", "sources", "--out", "x", "--subsets", "rh20"], "did you mean 'rh20t'"),
        (["eval", "--task", "failbench_mnii", "--detector", "random", "--out", "r"],
         "did you mean 'failbench_mini'"),
        (["eval", "--task", "failbench_mini", "--detector", "randon", "--out", "r"],
         "did you mean 'random'"),
    ],
)  # fmt: skip
def test_an_unknown_name_is_answered_with_the_close_ones(argv, wanted, tmp_path, capsys):
    argv = [a if a not in ("x", "r", "sources") else str(tmp_path / a) for a in argv]
    assert main(argv) == 2
    assert wanted in capsys.readouterr().err


def test_no_progress_shows_no_bar_not_even_the_libraries(tmp_path, capfd):
    # A fresh folder, so datasets generates its split (and would draw "Generating test split").
    build = shutil.copytree(ensure_mini_dataset(progress=False), tmp_path / "fresh")
    capfd.readouterr()
    argv = ["eval", "--task", "failbench_mini", "--detector", "random", "--dataset", str(build),
            "--out", str(tmp_path / "run"), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    err = capfd.readouterr().err
    assert "%|" not in err and "Generating" not in err, err
    import datasets

    assert datasets.is_progress_bar_enabled()  # the caller's setting is restored


def _printed_line(text: str, lead: str) -> list[str]:
    """The words of the command after ``lead``, to the end of its line."""
    m = re.search(re.escape(lead) + r"\s*(\S[^\n]*)", text)
    assert m, f"no {lead!r} in {text!r}"
    return shlex.split(m.group(1))


def _run_as_printed(words: list[str], cwd: Path, monkeypatch) -> int:
    """``failbench ...`` run word for word in ``cwd``, its globs expanded as a shell would."""
    import glob

    monkeypatch.chdir(cwd)
    assert words[0] == "failbench", words
    expanded = [x for w in words[1:] for x in (sorted(glob.glob(w)) if "*" in w else [w])]
    return main(expanded)


def test_fixtures_prints_the_build_that_builds_them(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["fixtures", "--out", "src", "--scale", "mini", "--subsets", "robofac",
                 "--no-progress"]) == 0  # fmt: skip
    words = _printed_line(capsys.readouterr().out, "build them:")
    assert _run_as_printed(words, tmp_path, monkeypatch) == 0, capsys.readouterr().err
    assert (tmp_path / "DIR" / "manifest.jsonl").is_file()  # --out DIR, as printed


def test_a_shortfall_names_the_sources_check_of_this_root(tmp_path, capsys, monkeypatch):
    root = tmp_path / "src"
    assert main(["fixtures", "--out", str(root), "--scale", "mini", "--subsets", "robofac",
                 "--no-progress"]) == 0  # fmt: skip
    capsys.readouterr()
    argv = ["build", "--sources-root", str(root), "--out", str(tmp_path / "ds"), "--subsets",
            "robofac", "--no-progress"]  # fmt: skip
    assert main(argv) == 1
    words = _printed_line(capsys.readouterr().err, "what is missing:")
    assert words[words.index("--sources-root") + 1] == str(root)
    # It runs and reports on the tree (exit 1: the mini tree cannot give the paper's counts).
    assert _run_as_printed(words, tmp_path, monkeypatch) == 1
    captured = capsys.readouterr()
    assert "robofac" in captured.out and "Traceback" not in captured.err


def test_demo_prints_a_report_over_its_runs(tmp_path, capsys, monkeypatch):
    assert main(["demo", "--out", str(tmp_path / "runs"), "--no-progress"]) == 0
    words = _printed_line(capsys.readouterr().out, "(try:")
    words[-1] = words[-1].rstrip(")")
    assert _run_as_printed(words, tmp_path, monkeypatch) == 0, capsys.readouterr().err
    assert (tmp_path / "report.html").is_file()


def test_ranks_print_the_merge_of_their_shards(local_run, tmp_path, capsys, monkeypatch):
    _, build, _ = local_run
    out = tmp_path / "run"
    argv = ["eval", "--task", "failbench_mini", "--detector", "random", "--dataset", str(build),
            "--out", str(out), "--no-progress"]  # fmt: skip
    for rank in ("0", "1"):
        monkeypatch.setenv("RANK", rank)
        monkeypatch.setenv("WORLD_SIZE", "2")
        assert main(argv) == 0
    monkeypatch.delenv("RANK")
    monkeypatch.delenv("WORLD_SIZE")
    words = _printed_line(capsys.readouterr().err, "merge the shards afterwards with:")
    assert _run_as_printed(words, tmp_path, monkeypatch) == 0, capsys.readouterr().err
    assert (tmp_path / "MERGED" / "predictions.jsonl").is_file()


@pytest.mark.parametrize("harness", ["lmms-eval", "lm-eval"])
def test_harness_tasks_prints_the_readmes_run_on_the_folder(harness, tmp_path, capsys):
    out = tmp_path / "tasks"
    assert main(["harness-tasks", "--harness", harness, "--dataset", "mini", "--out",
                 str(out)]) == 0  # fmt: skip
    words = _printed_line(capsys.readouterr().out, "run:")
    assert "..." not in words
    assert words[words.index("--include_path") + 1] == str(out)
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    start = "lmms-eval --model" if harness == "lmms-eval" else "lm-eval run --model"
    block = readme[readme.index(start) :].split("\n\n", 1)[0].split("\n```", 1)[0]
    documented = shlex.split(block.replace("\\\n", " "))
    # The README's command, with the written folder for tasks/<harness> and results beside it.
    i = documented.index("--include_path")
    del documented[i : i + 2]
    j = documented.index("--output_path")
    del documented[j : j + 2]
    k = words.index("--include_path")
    assert sorted(words[:k]) == sorted(documented)
    assert words[k:] == ["--include_path", str(out), "--output_path", f"{out}-results"]

"""Every follow-up command a command prints runs as printed, on the state it was printed for.

Each test makes the state a user would have (a run on a local build, a submission of it), runs
the first command through ``cli.main``, takes the command it printed and runs that, word for word.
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

"""The exit rule, over every command: 2 for usage, 1 for failure (``failbench --help``).

``failbench_hf.cli.exit_code`` is the one place an error becomes a status. Here every command is
run three ways: with an unknown flag (argparse: 2), with an input that is missing and one that
is damaged (1, said in one line naming it, no traceback), and, for the commands that take a
registry name, with a name that is none (2, with the close ones). A command added to
``failbench_hf/commands`` without a row here fails :func:`test_every_command_has_its_cases`.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from failbench_hf import cli
from failbench_hf.cli import main

# Each command with an input that does not exist: MISSING is a path nothing was written at,
# OUT a fresh output path. demo reads nothing of the user's: it has no row.
MISSING_INPUT = {
    "fixtures": ["fixtures", "--out", "FILE", "--scale", "mini", "--subsets", "reflect"],
    "build": ["build", "--sources-root", "MISSING", "--out", "OUT"],
    "eval": ["eval", "--task", "failbench_mini", "--detector", "random", "--dataset", "MISSING",
             "--out", "OUT"],
    "score": ["score", "MISSING"],
    "merge": ["merge", "MISSING", "--out", "OUT"],
    "report": ["report", "MISSING", "--out", "OUT"],
    "compare": ["compare", "MISSING", "MISSING"],
    "validate": ["validate", "MISSING"],
    "agreement": ["agreement", "MISSING", "MISSING"],
    "breakdown": ["breakdown", "MISSING"],
    "browse": ["browse", "MISSING", "--out", "OUT"],
    "ensemble": ["ensemble", "MISSING", "MISSING", "--out", "OUT"],
    "harness-tasks": ["harness-tasks", "--harness", "lm-eval", "--dataset", "MISSING", "--out",
                      "OUT"],
    "judge": ["judge", "MISSING", "--detector", "random", "--out", "OUT"],
    "leaderboard": ["leaderboard", "MISSING", "--out", "OUT"],
    "rank": ["rank", "MISSING"],
    "reasoning": ["reasoning", "MISSING"],
    "reweight": ["reweight", "MISSING", "--subset", "robofac", "--prior", "1:1"],
    "sources": ["sources", "check", "--sources-root", "MISSING"],
    "submit": ["submit", "MISSING", "--out", "OUT", "--model", "org/model"],
}  # fmt: skip
NO_INPUT = {"demo"}  # builds the embedded mini dataset and runs the baselines on it

# The commands that read a run folder, given one whose files are damaged (DAMAGED).
READS_A_RUN = ["score", "merge", "report", "compare", "agreement", "breakdown", "browse",
               "ensemble", "rank", "reasoning", "reweight", "submit"]  # fmt: skip

# A registry name that is none: a usage error, answered with the close names.
UNKNOWN_NAME = [
    (["build", "--sources-root", "MISSING", "--out", "OUT", "--subsets", "rh20"], "rh20t"),
    (["fixtures", "--out", "OUT", "--subsets", "robofak"], "robofac"),
    (["sources", "check", "--sources-root", "MISSING", "phial"], "phail"),
    (["eval", "--task", "failbench_mnii", "--detector", "random", "--out", "OUT"], "failbench_mini"),
    (["judge", "MISSING", "--task", "failbench_mnii", "--detector", "random", "--out", "OUT"],
     "failbench_mini"),
    (["reweight", "MISSING", "--subset", "robofak", "--prior", "1:1"], "robofac"),
    (["browse", "--filter", "subset=rh20", "--out", "OUT"], "rh20t"),
]  # fmt: skip


def _argv(argv: list[str], tmp_path: Path) -> list[str]:
    (tmp_path / "FILE").write_text("a file where a folder is wanted\n")
    damaged = tmp_path / "DAMAGED"
    if not damaged.exists():
        damaged.mkdir()
        (damaged / "config.json").write_text("{not json")
        (damaged / "predictions.jsonl").write_text('{"sample_id": "phail/x", "predic\n')
    names = ("MISSING", "OUT", "FILE", "DAMAGED")
    return [str(tmp_path / a) if a in names else a for a in argv]


def test_every_command_has_its_cases():
    commands = {n.replace("_", "-") for n in cli._command_names()}
    assert commands == set(MISSING_INPUT) | NO_INPUT


@pytest.mark.parametrize("command", sorted(set(MISSING_INPUT) | NO_INPUT))
def test_an_unknown_flag_is_a_usage_error(command, tmp_path, capsys):
    # The command line is otherwise whole, so the unknown flag is what argparse says.
    words = _argv(MISSING_INPUT.get(command, [command]), tmp_path)
    with pytest.raises(SystemExit) as stop:
        main([*words, "--no-such-flag"])
    assert stop.value.code == 2
    assert "unrecognized arguments: --no-such-flag" in capsys.readouterr().err


def _one_line_failure(argv: list[str], capsys) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 1, (argv, err)
    assert "Traceback" not in err, err
    return err


@pytest.mark.parametrize("command", sorted(MISSING_INPUT))
def test_a_missing_input_is_a_failure_naming_it(command, tmp_path, capsys):
    argv = _argv(MISSING_INPUT[command], tmp_path)
    err = _one_line_failure(argv, capsys)
    named = [str(tmp_path / n) for n in ("MISSING", "FILE")]
    assert any(n in err for n in named), err


@pytest.mark.parametrize("command", READS_A_RUN)
def test_a_damaged_run_is_a_failure_naming_it(command, tmp_path, capsys):
    argv = [a if a != "MISSING" else "DAMAGED" for a in MISSING_INPUT[command]]
    err = _one_line_failure(_argv(argv, tmp_path), capsys)
    assert str(tmp_path / "DAMAGED") in err, err


@pytest.mark.parametrize(("argv", "close"), UNKNOWN_NAME, ids=[a[0] for a, _ in UNKNOWN_NAME])
def test_an_unknown_name_is_a_usage_error_with_the_close_ones(argv, close, tmp_path, capsys):
    code = main(_argv(argv, tmp_path))
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"did you mean '{close}'" in err and "Traceback" not in err, err
    assert err.startswith(f"failbench {argv[0]}: "), err


def test_the_rule_itself():
    """What each kind of error maps to, and that a bug keeps its traceback (None)."""
    from failbench_hf.eval.dataset import RunError
    from failbench_hf.names import UnknownSubset
    from failbench_hf.usage import UsageError

    assert cli.exit_code(KeyboardInterrupt()) == 130
    assert cli.exit_code(UsageError("x")) == cli.exit_code(UnknownSubset("x")) == 2
    for failure in (FileNotFoundError(2, "x"), ValueError("x"), RunError("x")):
        assert cli.exit_code(failure) == 1, failure
    for bug in (TypeError("x"), AttributeError("x"), RuntimeError("x"), KeyError("x")):
        assert cli.exit_code(bug) is None, bug

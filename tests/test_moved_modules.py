"""Modules that moved keep their old import paths for one release (failbench_hf/_moved.py)."""

from __future__ import annotations

import importlib
import importlib.util
import subprocess
import sys

import pytest

from failbench_hf._moved import MOVED, MOVED_PACKAGES

OLD_BUILD = [
    ("failbench_hf.build", "failbench_hf.builder"),
    ("failbench_hf.build.mini", "failbench_hf.builder.mini"),
    ("failbench_hf.build.rules.phail", "failbench_hf.builder.rules.phail"),
]


@pytest.mark.parametrize("old,new", sorted(MOVED.items()) + OLD_BUILD)
def test_old_path_is_the_moved_module_itself(old, new):
    moved = importlib.import_module(new)
    assert importlib.import_module(old) is moved
    assert moved.__name__ == new and moved.__spec__.name == new  # tracebacks say where code is
    parent, _, child = old.rpartition(".")
    assert getattr(importlib.import_module(parent), child) is moved


def test_a_monkeypatch_through_the_old_name_reaches_the_new_module(monkeypatch):
    from failbench_hf import leaderboard as old
    from failbench_hf.results import leaderboard as new

    monkeypatch.setattr(old, "DEFAULT_BOOTSTRAP", 7)
    assert new.DEFAULT_BOOTSTRAP == 7
    monkeypatch.setattr("failbench_hf.eval.report.format_results_table", len)
    assert importlib.import_module("failbench_hf.results.report").format_results_table is len


def test_old_path_first_in_a_fresh_interpreter():
    # Imported by its old name before anything loaded the new one, as a user's script would.
    code = (
        "from failbench_hf.leaderboard import SubmissionError\n"
        "import sys\n"
        "m = sys.modules['failbench_hf.results.leaderboard']\n"
        "assert m.SubmissionError is SubmissionError\n"
        "assert sys.modules['failbench_hf.leaderboard'] is m\n"
        "from failbench_hf.build import builder, mini\n"
        "from failbench_hf.builder import pipeline\n"
        "from failbench_hf.builder.mini import ensure_mini_dataset\n"
        "assert builder is pipeline and mini.ensure_mini_dataset is ensure_mini_dataset\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_moved_package_loads_each_module_once():
    # build.builder is builder.pipeline: one BuildError class, so except clauses written
    # against either name catch what the other raises.
    from failbench_hf.build.builder import BuildError as old_error

    from failbench_hf.builder.pipeline import BuildError

    assert old_error is BuildError
    assert MOVED_PACKAGES == {"failbench_hf.build": "failbench_hf.builder"}
    for name, module in list(sys.modules.items()):
        if name.startswith("failbench_hf.build."):
            assert module.__name__.startswith("failbench_hf.builder"), name


def test_names_that_never_existed_still_fail():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("failbench_hf.no_such_module")
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("failbench_hf.eval.no_such_module")
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("failbench_hf.build.no_such_module")
    assert importlib.util.find_spec("failbench_hf.build.rules.no_such_subset") is None
    assert importlib.util.find_spec("failbench_hf.build.rules.phail") is not None

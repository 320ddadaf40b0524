"""Modules that moved keep their old import paths for one release (failbench_hf/_moved.py)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from failbench_hf._moved import MOVED


@pytest.mark.parametrize("old,new", sorted(MOVED.items()))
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
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_names_that_never_existed_still_fail():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("failbench_hf.no_such_module")
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("failbench_hf.eval.no_such_module")

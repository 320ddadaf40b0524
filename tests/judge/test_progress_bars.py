"""``failbench judge`` draws one progress bar at a time, and none under ``--no-progress``.

The judge indexes the episodes (its bar), the dataset library writes the episode folder and the
runner then asks the detector (its bar): a bar open while the next one starts is drawn nested
under it. Every tqdm bar, ours and the libraries' (``datasets`` draws its bars with a subclass of
tqdm), is counted while it is open.
"""

from __future__ import annotations

import pytest
from tqdm.std import tqdm

from failbench_hf.cli import main

from .conftest import write_table


@pytest.fixture
def bars(monkeypatch):
    """The description of every bar made, and the most bars open at one time."""
    seen = {"descs": [], "most_open": 0}
    made = tqdm.__init__

    def init(self, *args, **kwargs):
        made(self, *args, **kwargs)
        if not self.disable:
            seen["descs"].append(self.desc)
            seen["most_open"] = max(seen["most_open"], sum(not b.disable for b in tqdm._instances))

    monkeypatch.setattr(tqdm, "__init__", init)
    return seen


def _judge(judge_env, *extra: str) -> list[str]:
    table = write_table(judge_env / "data", 4)
    return ["judge", str(table), "--detector", "random", "--out", str(judge_env / "run"),
            "--bootstrap", "20", *extra]  # fmt: skip


def test_one_bar_at_a_time(judge_env, bars, capfd):
    assert main(_judge(judge_env)) == 0
    err = capfd.readouterr().err
    # Not vacuous: the judge's index bar and the run's bar were both drawn, one after the other.
    assert any("index episodes" in d for d in bars["descs"]), bars
    assert any("random" in d for d in bars["descs"]), bars
    assert "index episodes" in err and "%|" in err
    assert bars["most_open"] == 1, bars


def test_no_progress_draws_none(judge_env, bars, capfd):
    assert main(_judge(judge_env, "--no-progress")) == 0
    err = capfd.readouterr().err
    assert bars["descs"] == [] and "%|" not in err and "Generating" not in err, err

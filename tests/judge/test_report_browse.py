"""``failbench report`` and ``failbench browse`` over judged runs: over a folder of mixed runs
they say which are judged runs and go on; the browser plays each episode's video and filters
by policy and task (issue 24)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from failbench_hf.cli import main
from failbench_hf.judge import judge

from .conftest import judge_opts, write_table


@pytest.fixture
def runs(judge_env, capsys):
    table = write_table(judge_env / "data", 6, cameras=("front",))
    rows = [json.loads(line) for line in table.read_text().splitlines()]
    for i, r in enumerate(rows):
        r["task"] = "stack" if i < 3 else "pour"
    table.write_text("".join(json.dumps(r) + "\n" for r in rows))
    folder = judge_env / "runs"
    judge(judge_opts(table, folder / "judged"))
    assert main(["eval", "--task", "failbench", "--detector", "always-success", "--dataset",
                 "mini", "--out", str(folder / "eval"), "--no-progress"]) == 0  # fmt: skip
    capsys.readouterr()
    return folder


def test_report_over_mixed_runs_names_the_judged_one_and_goes_on(runs, judge_env, capsys):
    out = judge_env / "report.html"
    code = main(["report", str(runs / "eval"), str(runs / "judged"), "--out", str(out),
                 "--bootstrap", "50"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    page = out.read_text()
    assert "judged runs (your own episodes, below)" in page
    assert "<h2>Judged run: " in page and "Per-subset scores" in page
    assert 'aria-label="success rates per policy and per task"' in page  # the judge's plot
    assert "policy x task" in page  # its tables
    assert "a judged run" in capsys.readouterr().err
    # A judged run alone: its own section, no FailBench summary.
    assert main(["report", str(runs / "judged"), "--out", str(out)]) == 0
    assert "Per-subset scores" not in out.read_text()


def test_browse_over_mixed_runs_leaves_the_judged_one_out_and_says_so(runs, judge_env, capsys):
    site = judge_env / "site"
    code = main(["browse", str(runs / "judged"), str(runs / "eval"), "--out", str(site),
                 "--no-progress", "--limit", "3"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    index = (site / "index.html").read_text()
    assert "is a judged run" in index and "failbench browse" in index
    assert "<video" not in index
    # The command it names browses the judged run on its own, as printed.
    import html
    import shlex

    said = html.unescape(index).split("browse it on its own with: ", 1)[1]
    words = shlex.split(said.split("<", 1)[0])
    assert words[:3] == ["failbench", "browse", str(runs / "judged")], words
    capsys.readouterr()
    assert main([*words[1:], "--no-progress"]) == 0, capsys.readouterr().err
    out = Path(words[words.index("--out") + 1])
    assert f"wrote {out / 'index.html'}: 6 samples" in capsys.readouterr().out  # its 6 episodes


def test_browser_plays_each_episode_and_filters_by_policy_and_task(runs, judge_env, capsys):
    site = judge_env / "site"
    code = main(["browse", str(runs / "judged"), "--out", str(site), "--no-progress"])
    assert code == 0, capsys.readouterr().err
    index = (site / "index.html").read_text()
    assert '<select data-filter="policy">' in index and '<select data-filter="task">' in index
    assert index.count('data-policy="A"') == 3 and index.count('data-task="pour"') == 3
    pages = sorted((site / "samples").glob("*.html"))
    assert len(pages) == 6
    for page in pages:
        html = page.read_text()
        src = re.search(r"<video class='clip' controls preload='metadata' src='\.\./([^']+)'", html)
        assert src, page
        clip = site / src.group(1)
        data = clip.read_bytes()
        assert data[4:8] == b"ftyp"  # an MP4 the page plays, inside the folder
        from failbench_hf.media import sample_frames

        assert len(sample_frames(data, 2)) == 2
        assert "<th>policy</th>" in html and "<th>task</th>" in html

"""``failbench report``: the HTML page, its SVG plots, and the error-set IoU.

Labels come from the dataset (the run's own or ``--dataset``), never from the records: the
hand-made runs here are joined to a hand-made :class:`failbench_hf.eval.join.Reference` or to a
small dataset written by the test.
"""

from __future__ import annotations

import json
import re
import xml.dom.minidom
from pathlib import Path

import pytest
from minirun import run as _run
from rowfactory import make_row, write_rows

from failbench_hf.cli import main
from failbench_hf.eval.join import Reference, join
from failbench_hf.eval.prediction_lines import Answer, AnswerFile
from failbench_hf.eval.predictions import PredictionRecord
from failbench_hf.results.analysis import agreement, error_sets, iou, pair
from failbench_hf.results.report import load_run, render_report
from failbench_hf.tables import format_results_table

pytestmark = pytest.mark.usefixtures("isolated_cache")

# The dataset's labels of the hand-made runs' samples (all rh20t).
TRUTH = {"x": 0, "y": 1, "z": 0, "w": 1, "q": 0}
REFERENCE = Reference(
    spec="hand-made", location="hand-made", fingerprint="f", revision=None, task_name="t",
    task_subsets=["rh20t"], expected=list(TRUTH), subset_of=dict.fromkeys(TRUTH, "rh20t"),
    label_of=TRUTH, absent_subsets=[],
)  # fmt: skip


def joined(*answers):
    """(sample_id, prediction) pairs joined to REFERENCE: the labels are TRUTH's."""
    file = AnswerFile(Path("hand.jsonl"), [Answer(s, p, i) for i, (s, p) in enumerate(answers)])
    return join(file, REFERENCE)


def rec(sid, label, pred, subset="rh20t"):
    return PredictionRecord(sample_id=sid, subset=subset, label=label, prediction=pred)


def test_error_set_iou():
    a = joined(("x", 1), ("y", 1), ("z", -1), ("w", 0))  # errors x, z, w
    b = joined(("x", 1), ("y", 0), ("z", 0))  # errors x, y (w not answered)
    # Over the shared samples {x, y, z}: A errs on {x, z}, B on {x, y}: 1 / 3.
    _, errors = error_sets({"a": a, "b": b})
    assert iou(errors["a"], errors["b"]) == 1 / 3
    assert iou(errors["a"], errors["a"]) == 1.0
    _, none = error_sets({"a": joined(("q", 0)), "b": joined(("q", 0))})
    assert iou(none["a"], none["b"]) is None


def test_report_for_several_runs(tiny_dataset, tmp_path, capsys):
    for det in ("always-failure", "always-success", "random"):
        _run(tiny_dataset, tmp_path / det, det)
    out = tmp_path / "report.html"
    runs = [str(tmp_path / d) for d in ("always-failure", "always-success", "random")]
    assert main(["report", *runs, "--out", str(out)]) == 0
    page = out.read_text()
    svgs = re.findall(r"<svg.*?</svg>", page, re.S)
    assert svgs
    for svg in svgs:
        xml.dom.minidom.parseString(svg)  # well-formed inline SVG
    # One bar per run per scored subset (rh20t, ur5fail, reflect, simplerenv), and a legend
    # entry per run inside the chart, with the y axis named.
    assert page.count('<rect class="bar"') == 3 * 4
    assert page.count('<rect class="legend"') == 3
    assert (
        "1. always-failure: always-failure / failbench</text>" in page
        and "balanced accuracy (" in page
    )
    # always-success scores 0 on reflect: a thin bar, not a missing one.
    assert re.search(
        r'height="1\.5"[^>]*><title>always-success: always-success / failbench - reflect: 0\.000',
        page,
    )
    assert "always-failure / failbench" in page and "Error-set agreement" in page
    # always-failure and always-success err on disjoint sets: IoU 0.00.
    assert '<td style="background: rgba(78,121,167,0.10)">0.00</td>' in page
    assert 'class="cm"' in page and "reflect" in page
    # Per run: n = 7 samples; baselines have no tokens, so that cell is a dash, not a 0.
    summary = page.split('class="summary"')[1].split("</table>")[0]
    assert "mean latency (s)" in page and summary.count("<td>7</td>") == 3
    assert summary.count("<td>—</td>") >= 3


def test_iou_diagonal_is_undefined_for_a_run_without_errors():
    from failbench_hf.eval.join import score_joined
    from failbench_hf.results.report import RunData, iou_html

    def run_of(j, name):
        res = score_joined(j, strict=False)
        return RunData(path=name, label=name, config=None, joined=j, results=res)

    perfect = run_of(joined(("x", 0), ("y", 1)), "perfect")
    wrong = run_of(joined(("x", 1), ("y", 1)), "wrong")
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", iou_html([perfect, wrong]))
    assert cells == ["—", "0.00", "0.00", "1.00"]  # perfect vs itself: no error set


def test_report_rejects_a_missing_run(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none"), "--out", str(tmp_path / "r.html")]) == 1
    assert "no predictions file" in capsys.readouterr().err


def test_report_names_a_damaged_config(tiny_dataset, tmp_path, capsys):
    _run(tiny_dataset, tmp_path / "r", "always-failure")
    (tmp_path / "r" / "config.json").write_text("{truncated")
    assert main(["report", str(tmp_path / "r"), "--out", str(tmp_path / "r.html")]) == 1
    assert f"{tmp_path / 'r' / 'config.json'}: not a run config" in capsys.readouterr().err


def test_results_table_is_the_shared_formatter(tiny_dataset, tmp_path):
    _run(tiny_dataset, tmp_path / "r", "always-failure")
    table = format_results_table(load_run(tmp_path / "r").results, title="T")
    assert table.startswith("T\n") and "reflect†" in table and "Macro overall" in table
    html = render_report([load_run(tmp_path / "r")])
    assert "Error-set agreement" not in html  # only with several runs


# --- issue 9 (the report) and issue 11 (never overwrite predictions) ----------------------------


def test_per_run_tables_have_their_counts(tiny_dataset, tmp_path):
    _run(tiny_dataset, tmp_path / "r", "always-failure")
    page = render_report([load_run(tmp_path / "r")])
    table = page.split("<pre>")[1]
    # The tiny dataset: rh20t, simplerenv and ur5fail hold 1 failure + 1 success, reflect 1 failure.
    for name in ("rh20t", "simplerenv", "ur5fail"):
        assert re.search(rf"^{name}\s+\w+\s+2\s+1\s+1\s+0\s", table, re.M), table
    assert re.search(r"^reflect†\s+real\s+1\s+1\s+0\s+0\s", table, re.M), table


def test_labels_written_in_the_records_are_never_the_reports(tiny_dataset, tmp_path, capsys):
    _run(tiny_dataset, tmp_path / "r", "always-failure")
    honest = load_run(tmp_path / "r").results
    preds = tmp_path / "r" / "predictions.jsonl"
    lines = [json.loads(x) for x in preds.read_text().splitlines()]
    for x in lines:  # labels set equal to the predictions: "always failure" would be perfect
        x["label"] = x["prediction"]
    preds.write_text("".join(json.dumps(x) + "\n" for x in lines))
    out = tmp_path / "report.html"
    assert main(["report", str(tmp_path / "r"), "--out", str(out), "--bootstrap", "0"]) == 0
    page = out.read_text()
    table = page.split("<pre>")[1]
    # The dataset's classes and chance-level balanced accuracy, not 2 failures scored 1.000.
    for name in ("rh20t", "simplerenv", "ur5fail"):
        assert re.search(rf"^{name}\s+\w+\s+2\s+1\s+1\s+0\s+0\.500\s", table, re.M), table
    assert load_run(tmp_path / "r").results == honest
    cm = page.split('class="cm"><caption>rh20t</caption>')[1].split("</table>")[0]
    assert "<th>success (1)</th>" in cm  # the confusion's rows are the dataset's labels too
    err = capsys.readouterr().err
    assert "3 label(s) disagree with the dataset's" in err and "'rh20t/ep1'" in err
    assert "the dataset&#x27;s are used" in page
    # An id the dataset does not hold is refused, naming it (no page is written over).
    before = out.read_bytes()
    lines.append({"sample_id": "rh20t/forged", "subset": "rh20t", "label": 0, "prediction": 0,
                  "raw_output": "failure"})  # fmt: skip
    preds.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["report", str(tmp_path / "r"), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "'rh20t/forged'" in err and "not in dataset" in err and out.read_bytes() == before


def test_runs_of_one_detector_are_told_apart(tiny_dataset, tmp_path):
    for name in ("seed-a", "seed-b"):
        _run(tiny_dataset, tmp_path / name, "random")
    runs = [load_run(tmp_path / n) for n in ("seed-a", "seed-b")]
    assert runs[0].label == "seed-a: random / failbench"
    assert runs[1].label == "seed-b: random / failbench"
    page = render_report(runs)
    assert "1. seed-a: random / failbench</text>" in page
    assert "2. seed-b: random / failbench</text>" in page


def test_chart_scales_and_draws_confidence_intervals(tiny_dataset, tmp_path):
    _run(tiny_dataset, tmp_path / "r", "random")
    run = load_run(tmp_path / "r", bootstrap=200, seed=1)
    svg = re.search(r"<svg.*?</svg>", render_report([run]), re.S).group(0)
    xml.dom.minidom.parseString(svg)
    head = svg.split(">", 1)[0]
    assert "viewBox=" in head and " width=" not in head and "width: 100%" in head
    # One error bar per bar, spanning the CI the scorer computed.
    assert svg.count('<path class="ci"') == svg.count('<rect class="bar"') == 4
    lo, hi = run.results["ba_rh20t_ci_low"], run.results["ba_rh20t_ci_high"]
    assert f"95% CI [{lo:.3f}, {hi:.3f}]" in svg
    assert load_run(tmp_path / "r").results.get("ba_rh20t_ci_low") is None  # off by default


def test_mcnemar_exact_is_the_paper_value_and_exact_on_small_counts():
    from failbench_hf.results.analysis import mcnemar_exact

    assert round(mcnemar_exact(223, 160), 4) == 0.0015  # the paper's 223 fixes, 160 breaks
    assert mcnemar_exact(0, 5) == 2 / 32  # every discordant pair one way: 2 * (1/2)^5
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0


def test_several_runs_get_a_paired_comparison_and_agreement(tmp_path):
    labels = [0, 1, 0, 1, 0, 1, 0, 1]
    a_pred = [0, 1, 1, 0, 1, -1, 0, 0]  # right on 0, 1, 6
    b_pred = [0, 0, 0, 1, 1, 1, -1, 0]  # right on 0, 2, 3, 5
    c_pred = [1, 0, 1, 0, 1, 0, 1, 0]  # wrong everywhere
    rows = [make_row("rh20t", f"s{i}", lab, n_frames=4) for i, lab in enumerate(labels)]
    dataset = write_rows(tmp_path / "ds", rows)

    def write(name, preds):
        recs = [
            rec(f"rh20t/s{i}", lab, p) for i, (lab, p) in enumerate(zip(labels, preds, strict=True))
        ]
        d = tmp_path / name
        d.mkdir()
        (d / "predictions.jsonl").write_text("".join(r.to_json() + "\n" for r in recs))
        return d

    da, db, dc = write("a", a_pred), write("b", b_pred), write("c", c_pred)
    ja, jb, jc = (load_run(d, dataset=str(dataset)).joined for d in (da, db, dc))
    # Paired where both answered validly: samples 0, 1, 2, 3, 4, 7. A wrong -> B right on 2, 3
    # (fixes); A right -> B wrong on 1 (a break).
    p = pair(ja, jb)
    assert (len(p.sample_ids), *p.discordant()) == (6, 2, 1)
    result = agreement({"a": ja, "b": jb, "c": jc})
    assert (result["all_wrong"], result["n_common"]) == (["rh20t/s4", "rh20t/s7"], 8)
    out = tmp_path / "report.html"
    assert (
        main(["report", str(da), str(db), str(dc), "--dataset", str(dataset), "--out", str(out),
              "--bootstrap", "0"])
        == 0
    )  # fmt: skip
    page = out.read_text()
    compare = page.split('class="compare"')[1].split("</table>")[0]
    assert "<td>6</td><td>2</td><td>1</td><td>1</td>" in compare  # p = 1 for 2 vs 1
    assert "<b>2</b> of the 8 samples every run answered are wrong for every run" in page
    assert "<li>rh20t/s4</li><li>rh20t/s7</li>" in page
    assert "Mean IoU over the 3 pair(s)" in page
    # Without a run config there is no dataset to take labels from: said, not guessed.
    assert main(["report", str(da), "--out", str(tmp_path / "r2.html")]) == 1


def test_runs_that_cannot_be_paired_still_get_their_own_sections(
    tiny_dataset, medium_dataset, tmp_path
):
    # Two halves of one run (disjoint samples): paired over 0, no agreement, both drawn.
    ids = ["rh20t/ep0", "rh20t/ep1", "ur5fail/ep0", "ur5fail/ep1"]
    halves = []
    for name, part in (("h1", ids[:2]), ("h2", ids[2:])):
        d = tmp_path / name
        d.mkdir()
        (d / "predictions.jsonl").write_text(
            "".join(json.dumps({"sample_id": s, "prediction": 0}) + "\n" for s in part)
        )
        halves.append(str(d))
    out = tmp_path / "halves.html"
    args = ["--dataset", str(tiny_dataset), "--bootstrap", "0"]
    assert main(["report", *halves, *args, "--out", str(out)]) == 0
    page = out.read_text()
    assert "<td>0</td><td>0</td><td>0</td><td>1</td>" in page.split('class="compare"')[1]
    assert "Not drawn: the runs have no sample in common." in page
    assert "<h2>1. h1 (incomplete)</h2>" in page and "<h2>2. h2 (incomplete)</h2>" in page
    # Runs made on two datasets: not paired, and the page says how to pair them.
    _run(tiny_dataset, tmp_path / "tiny", "always-failure")
    _run(medium_dataset, tmp_path / "medium", "always-failure")
    two = [str(tmp_path / "tiny"), str(tmp_path / "medium")]
    assert main(["report", *two, "--bootstrap", "0", "--out", str(out)]) == 0
    page = out.read_text()
    assert page.count("scored against different datasets") == 2
    assert "give --dataset to join every run to one" in page
    assert page.count('<table class="cm">') == 4 + 2  # tiny's 4 subsets, medium's 2


def test_report_never_overwrites_predictions_or_other_files(tiny_dataset, tmp_path, capsys):
    _run(tiny_dataset, tmp_path / "r", "always-failure")
    preds = tmp_path / "r" / "predictions.jsonl"
    before = preds.read_bytes()
    assert main(["report", str(tmp_path / "r"), "--out", str(preds)]) == 1
    assert "predictions file" in capsys.readouterr().err and preds.read_bytes() == before
    thesis = tmp_path / "thesis.html"
    thesis.write_text("<html>mine</html>")
    assert main(["report", str(tmp_path / "r"), "--out", str(thesis)]) == 1
    assert "not a failbench report" in capsys.readouterr().err
    assert thesis.read_text() == "<html>mine</html>"
    assert main(["report", str(tmp_path / "r"), "--out", str(tmp_path)]) == 1
    assert "is a folder" in capsys.readouterr().err
    # A report is replaced by a new one.
    out = tmp_path / "report.html"
    for title in ("first", "second"):
        assert main(["report", str(tmp_path / "r"), "--out", str(out), "--title", title]) == 0
    assert "<h1>second</h1>" in out.read_text()


def test_a_failed_write_leaves_the_old_report_whole(tiny_dataset, tmp_path, capsys, monkeypatch):
    import errno

    import failbench_hf.atomic

    _run(tiny_dataset, tmp_path / "r", "always-failure")
    out = tmp_path / "report.html"
    assert main(["report", str(tmp_path / "r"), "--out", str(out)]) == 0
    good = out.read_bytes()

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(failbench_hf.atomic.os, "fsync", full_disk)
    assert main(["report", str(tmp_path / "r"), "--out", str(out), "--title", "new"]) == 1
    assert "No space left on device" in capsys.readouterr().err
    assert out.read_bytes() == good
    # No temp file of the atomic write is left (the per-test cache folder is the fixture's).
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == ["r", "report.html"]


def test_odd_latency_and_extra_do_not_crash_the_report(tiny_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    lines = [
        {"sample_id": "rh20t/ep0", "subset": "rh20t", "label": 0, "prediction": 0,
         "latency_s": "1.5s"},
        {"sample_id": "rh20t/ep1", "subset": "rh20t", "label": 1, "prediction": 1,
         "latency_s": 2.0, "extra": [1, 2], "output_tokens": "many", "attempts": "2"},
    ]  # fmt: skip
    (run / "predictions.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    out = tmp_path / "report.html"
    code = main(["report", str(run), "--dataset", str(tiny_dataset), "--out", str(out)])
    err = capsys.readouterr().err
    # Read as given: the answers are scored, and only the numeric latency counts.
    assert code == 0, err
    assert "Traceback" not in err
    summary = out.read_text().split('class="summary"')[1]
    assert "<td>2.00</td>" in summary


@pytest.mark.browser
def test_report_renders_in_chromium(tiny_dataset, tmp_path):
    from chromium import Chromium, is_blank, local_only

    for det in ("always-failure", "always-success", "random"):
        _run(tiny_dataset, tmp_path / det, det)
    out = tmp_path / "report.html"
    runs = [str(tmp_path / d) for d in ("always-failure", "always-success", "random")]
    assert main(["report", *runs, "--out", str(out), "--bootstrap", "200"]) == 0
    with Chromium() as browser:
        for width in (1024, 380):
            tab = browser.page(width, 768)
            tab.open(out)
            assert tab.errors == [], tab.errors
            assert tab.overflowing() == [], width
            assert local_only(tab.requests) == []
            assert (
                tab.evaluate("document.querySelector('svg').getBoundingClientRect().right") <= width
            )
            assert not is_blank(tab.screenshot())
            tab.close()

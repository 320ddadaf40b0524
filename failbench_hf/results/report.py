"""``failbench report``: one self-contained HTML page for one or more run directories.

The page holds, per run, the paper-style summary, invalid answers and what the answers cost
(mean latency, output tokens, attempts); then the plots:

* per-subset scores as a grouped bar chart (one bar per run, chance line at 0.5; reflect's bar is
  failure recall and is marked);
* the confusion of each subset per run (label x prediction, with invalid answers as their own
  column, cells shaded by the row share);
* with several runs, the agreement of their error sets: IoU = |A n B| / |A u B| over the samples
  every run answered, where an error is a wrong or invalid answer. High IoU between two detectors
  means they fail on the same samples, which is what limits ensembling (paper section 5.3);
  the mean IoU over pairs and the samples every run gets wrong;
* with several runs, a paired comparison of every pair: fixes (A wrong, B right) and breaks over
  the samples both answered validly, and the exact McNemar p-value on those discordant counts.

Labels are the dataset's, never the records': each run is joined to its dataset (the run's own,
from ``config.json``, or ``--dataset``) by :func:`failbench_hf.eval.join.join_path` and scored by
:func:`failbench_hf.eval.join.score_joined`, so the report shows what ``failbench score`` shows,
coverage included (an incomplete run is headed as such and has no macro for a group it lacks).
An id the dataset does not hold is an error; a record whose own label disagrees is noted and
its label ignored. The paired comparison, the error-set IoU and the all-wrong samples are
:mod:`failbench_hf.results.analysis`'s (``compare``, ``error_sets``/``iou``,
``agreement``), the functions behind ``failbench compare`` and ``failbench agreement``.

A judged run (``failbench judge``: the user's own episodes, in no FailBench subset) given among
the runs (``failbench report runs/*``) is named as such and shown in a section of its own: the
judge's plot of its rates per policy and per task and its tables (``judge.json``, ``judge.txt``,
read by :mod:`failbench_hf.judge.summary`), never scored against FailBench's labels.

Scores carry bootstrap 95% confidence intervals (``--bootstrap``, resampled within each subset
and class by :func:`failbench_hf.scoring.score`), drawn as error bars on the chart. Runs are
named by folder, detector and task, so two runs of one detector are told apart.

Plots are inline SVG written here (no plotting dependency; the page has no external assets); the
chart scales to the window. The page is written atomically, and only over a file that is a
report already (it carries a generator marker): a predictions file or any other file given as
``--out`` is refused, never overwritten.
The text tables come from :mod:`failbench_hf.tables`, the one table formatter.
"""

from __future__ import annotations

import html
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..atomic import write_text_atomic
from ..eval.join import Joined, JoinError, check_joined, counts_of, join_path, score_joined
from ..eval.predictions import resolve_predictions_path
from ..eval.runconfig import RunConfig, invalid_policy, read_run_config, run_label
from ..scoring import subset_score_key
from ..subsets import PAPER_ORDER, SUBSETS
from ..tables import SUMMARY_COLUMNS, format_results_table
from .analysis import agreement, compare, error_sets, iou, pair

__all__ = [
    "RunData",
    "load_run",
    "render_report",
    "write_report",
]

GENERATOR = "<meta name='generator' content='failbench report'>"

_PALETTE = ("#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2", "#edc948", "#b07aa1", "#ff9da7")


@dataclass
class RunData:
    """One run as the report reads it: its answers joined to the dataset (``joined.labels``
    are the dataset's) and their scores."""

    path: Path
    label: str
    config: RunConfig | None
    joined: Joined
    results: dict[str, Any]

    @property
    def notes(self) -> list[str]:
        """What the reader should know about this run's records: labels or subsets written in
        them that disagree with the dataset's (ignored)."""
        return [f"{d}; the dataset's are used" for d in self.joined.disagreements]


def load_run(
    path: str | Path, *, dataset: str | None = None, bootstrap: int = 0, seed: int = 0
) -> RunData:
    """A run directory (or a predictions file) with its config, its answers joined to the
    dataset's labels, and their scores.

    The dataset is ``dataset`` if given, else the run's own (``config.json``); a predictions
    file with neither is a ValueError saying to give one. ``bootstrap`` resamples give every
    score a 95% CI (``<key>_ci_low`` / ``_ci_high``).
    """
    p = resolve_predictions_path(path)
    config = read_run_config(p.parent, missing_ok=True)
    joined = join_path(p, dataset=dataset)
    check_joined(joined, allow_disagreements=True)
    if not joined.sample_ids:
        raise ValueError(f"{p}: the run has no finished sample to report")
    results = score_joined(
        joined, invalid=invalid_policy(config), bootstrap=bootstrap, seed=seed, strict=False
    )
    return RunData(p.parent, run_label(p, config), config, joined, results)


# --- SVG pieces --------------------------------------------------------------------------------


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def bar_chart_svg(runs: Sequence[RunData]) -> str:
    """Grouped bars: subsets on x (paper order), one bar per run, score on y in [0, 1].

    The chart carries its own y-axis title and a legend (run number and label per colour), so
    it reads on its own when copied out of the page. A score of 0 is drawn as a thin bar and
    every bar's value is in its tooltip.
    """
    subsets = [s for s in PAPER_ORDER if any(subset_score_key(r.results, s) for r in runs)]
    group_w = max(28, 14 * len(runs) + 10)
    left, top, plot_h = 58, 16, 200
    legend_row = 16
    width = max(left + group_w * len(subsets) + 16, 420)
    axis_bottom = top + plot_h + 70
    height = axis_bottom + legend_row * (len(runs) + 1) + 8
    bar_w = (group_w - 10) / max(1, len(runs))
    # Sized by its viewBox: the chart scales to the page's width instead of clipping.
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}"'
        f' style="width: 100%; max-width: {width * 1.4:.0f}px; height: auto"'
        f' role="img" aria-label="per-subset scores" font-family="sans-serif">'
    ]
    mid = top + plot_h / 2
    out.append(
        f'<text x="12" y="{mid:.1f}" font-size="11" text-anchor="middle"'
        f' transform="rotate(-90 12 {mid:.1f})">balanced accuracy (\u2020 failure recall)</text>'
    )
    for tick in (0.0, 0.25, 0.5, 0.75, 1.0):
        y = top + plot_h * (1 - tick)
        dash = ' stroke-dasharray="4 3"' if tick == 0.5 else ""
        color = "#888" if tick == 0.5 else "#ddd"
        out.append(
            f'<line x1="{left}" y1="{y:.1f}" x2="{width - 10}" y2="{y:.1f}" stroke="{color}"{dash}/>'
        )
        out.append(
            f'<text x="{left - 6}" y="{y + 4:.1f}" font-size="10" text-anchor="end">{tick:.2f}</text>'
        )
    for gi, name in enumerate(subsets):
        x0 = left + gi * group_w + 5
        for ri, run in enumerate(runs):
            key = subset_score_key(run.results, name)
            if key is None:
                continue
            value = float(run.results[key])
            # A 0 would otherwise draw nothing and read as "not scored".
            h = max(plot_h * value, 1.5)
            x = x0 + ri * bar_w
            lo, hi = run.results.get(f"{key}_ci_low"), run.results.get(f"{key}_ci_high")
            ci = f", 95% CI [{lo:.3f}, {hi:.3f}]" if lo is not None and hi is not None else ""
            out.append(
                f'<rect class="bar" x="{x:.1f}" y="{top + plot_h - h:.1f}"'
                f' width="{bar_w - 1:.1f}" height="{h:.1f}" fill="{_PALETTE[ri % len(_PALETTE)]}">'
                f"<title>{_esc(run.label)} - {_esc(name)}: {value:.3f} ({_esc(key)}){ci}</title>"
                "</rect>"
            )
            if ci:
                # The error bar: a vertical line over the CI with caps at both ends.
                cx, cap = x + (bar_w - 1) / 2, min(3.0, (bar_w - 1) / 2)
                y_lo, y_hi = top + plot_h * (1 - lo), top + plot_h * (1 - hi)
                out.append(
                    f'<path class="ci" d="M{cx:.1f} {y_lo:.1f}V{y_hi:.1f}'
                    f"M{cx - cap:.1f} {y_lo:.1f}H{cx + cap:.1f}"
                    f'M{cx - cap:.1f} {y_hi:.1f}H{cx + cap:.1f}" stroke="#222" stroke-width="1"'
                    ' fill="none"/>'
                )
        mark = "" if SUBSETS[name].is_two_class else "\u2020"
        cx = x0 + (group_w - 10) / 2
        out.append(
            f'<text x="{cx:.1f}" y="{top + plot_h + 12}" font-size="10" text-anchor="end"'
            f' transform="rotate(-40 {cx:.1f} {top + plot_h + 12})">{_esc(name + mark)}</text>'
        )
    # Legend: one row per run, then the chance line.
    for ri, run in enumerate(runs):
        y = axis_bottom + ri * legend_row
        out.append(
            f'<rect class="legend" x="{left}" y="{y}" width="10" height="10"'
            f' fill="{_PALETTE[ri % len(_PALETTE)]}"/>'
            f'<text x="{left + 16}" y="{y + 9}" font-size="11">{ri + 1}. {_esc(run.label)}</text>'
        )
    y = axis_bottom + len(runs) * legend_row + 5
    out.append(
        f'<line x1="{left}" y1="{y}" x2="{left + 10}" y2="{y}" stroke="#888" stroke-dasharray="4 3"/>'
        f'<text x="{left + 16}" y="{y + 4}" font-size="11">chance (0.5)</text>'
    )
    out.append("</svg>")
    return "".join(out)


def _shade(share: float, good: bool) -> str:
    # Correct cells shade green, wrong ones red, by their share of the row; an empty cell is
    # left white so that a zero does not read as a small error.
    if share == 0:
        return "background: #fff"
    alpha = 0.12 + 0.6 * share
    rgb = "89,161,79" if good else "225,87,89"
    return f"background: rgba({rgb},{alpha:.2f})"


def confusion_html(run: RunData) -> str:
    """Per subset: rows are labels, columns predicted failure / success / invalid."""
    cells: dict[str, dict[tuple[int, int], int]] = {}
    for r in run.joined.rows():
        c = cells.setdefault(r.subset, {})
        c[(r.label, r.prediction)] = c.get((r.label, r.prediction), 0) + 1
    parts = ['<div class="confusions">']
    for name in [s for s in PAPER_ORDER if s in cells]:
        c = cells[name]
        parts.append(f'<table class="cm"><caption>{_esc(name)}</caption>')
        parts.append(
            "<tr><th>label \\ pred</th><th>failure</th><th>success</th><th>invalid</th></tr>"
        )
        for label, label_name in ((0, "failure"), (1, "success")):
            total = sum(c.get((label, p), 0) for p in (0, 1, -1))
            if total == 0:
                continue
            row = [f"<th>{label_name} ({total})</th>"]
            for pred in (0, 1, -1):
                n = c.get((label, pred), 0)
                style = _shade(n / total, pred == label)
                row.append(f'<td style="{style}">{n}</td>')
            parts.append("<tr>" + "".join(row) + "</tr>")
        parts.append("</table>")
    parts.append("</div>")
    return "".join(parts)


def _joined(runs: Sequence[RunData]) -> dict[str, Joined]:
    # Keyed by position: two runs may carry the same label.
    return {str(i + 1): r.joined for i, r in enumerate(runs)}


def iou_html(runs: Sequence[RunData]) -> str:
    """The error-set IoU matrix between runs (over the samples every run answered, as
    :func:`failbench_hf.results.analysis.agreement` compares them), shaded by value."""
    _, errors = error_sets(_joined(runs))
    sets = list(errors.values())
    head = "".join(f"<th>{i + 1}</th>" for i in range(len(runs)))
    rows = [f'<div class="wrap"><table class="iou"><tr><th></th>{head}</tr>']
    for i, a in enumerate(runs):
        cells = []
        for j in range(len(runs)):
            # The diagonal is 1 only for a run that makes errors at all.
            v = iou(sets[i], sets[j])
            text = "—" if v is None else f"{v:.2f}"
            shade = f"background: rgba(78,121,167,{0.1 + 0.7 * (v or 0):.2f})"
            cells.append(f'<td style="{shade}">{text}</td>')
        rows.append(f"<tr><th>{i + 1}. {_esc(a.label)}</th>{''.join(cells)}</tr>")
    rows.append("</table></div>")
    return "".join(rows)


def _number(value: Any) -> float | None:
    """A finite number from a record's field, or None (a string or NaN latency is not a cost)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _score_cell(results: Mapping[str, Any], key: str) -> str:
    if key not in results:
        return "<td>—</td>"
    lo, hi = results.get(f"{key}_ci_low"), results.get(f"{key}_ci_high")
    ci = f"<br><small>[{lo:.3f}, {hi:.3f}]</small>" if lo is not None and hi is not None else ""
    return f"<td>{results[key]:.3f}{ci}</td>"


def summary_html(runs: Sequence[RunData]) -> str:
    head = "".join(f"<th>{_esc(label)}</th>" for _, label in SUMMARY_COLUMNS)
    rows = [
        f'<div class="wrap"><table class="summary"><tr><th>run</th>{head}<th>n</th>'
        "<th>invalid</th><th>mean latency (s)</th><th>output tokens (total)</th>"
        "<th>mean attempts</th></tr>"
    ]
    for i, r in enumerate(runs):
        vals = "".join(_score_cell(r.results, k) for k, _ in SUMMARY_COLUMNS)
        fields = [a.fields for a in r.joined.answers]
        lat = [v for v in (_number(f.get("latency_s")) for f in fields) if v is not None]
        toks = [v for v in (_number(f.get("output_tokens")) for f in fields) if v is not None]
        att = [v for v in (_number(f.get("attempts")) for f in fields) if v is not None]
        cost = (
            f"<td>{sum(lat) / len(lat):.2f}</td>" if lat else "<td>—</td>",
            f"<td>{sum(toks):.0f}</td>" if toks else "<td>—</td>",
            f"<td>{sum(att) / len(att):.2f}</td>" if att else "<td>—</td>",
        )
        swatch = f'<span class="sw" style="background:{_PALETTE[i % len(_PALETTE)]}"></span>'
        j = r.joined
        partial = (
            ""
            if j.complete
            else f"<br><small>incomplete: {j.n_scored} of {j.n_expected} expected</small>"
        )
        rows.append(
            f"<tr><th>{swatch}{i + 1}. {_esc(r.label)}<br><small>{_esc(r.path)}</small>"
            f"{partial}</th>"
            f"{vals}<td>{r.results['n_samples']}</td><td>{r.results['n_invalid']}</td>"
            f"{''.join(cost)}</tr>"
        )
    rows.append("</table></div>")
    if any(f"{k}_ci_low" in r.results for r in runs for k, _ in SUMMARY_COLUMNS):
        rows.append("<p>In brackets: bootstrap 95% confidence intervals.</p>")
    return "".join(rows)


def compare_html(runs: Sequence[RunData]) -> str:
    """Every pair of runs: paired fixes and breaks, McNemar p, and the macro scores of the
    paired samples (:func:`failbench_hf.results.analysis.compare`)."""
    rows = [
        '<div class="wrap"><table class="compare"><tr><th>A</th><th>B</th><th>paired</th>'
        "<th>fixes (A wrong, B right)</th><th>breaks (A right, B wrong)</th>"
        "<th>McNemar p</th><th>macro A</th><th>macro B</th><th>&Delta; macro</th></tr>"
    ]
    for i, a in enumerate(runs):
        for j in range(i + 1, len(runs)):
            b = runs[j]
            # The row `failbench compare A B` prints: the macros of the paired samples.
            if pair(a.joined, b.joined).sample_ids:  # two datasets: a JoinError, as there
                c = compare(a.joined, b.joined)
            else:  # nothing in common: a row of zeros (compare refuses an empty pairing)
                c = {"n_paired": 0, "fixes": 0, "breaks": 0, "p": 1.0, "overall": {}}
            m = c["overall"].get("macro_ba") or {}
            ma, mb = m.get("a"), m.get("b")
            delta = f"{mb - ma:+.3f}" if ma is not None and mb is not None else "—"
            rows.append(
                f"<tr><th>{i + 1}. {_esc(a.label)}</th><th>{j + 1}. {_esc(b.label)}</th>"
                f"<td>{c['n_paired']}</td><td>{c['fixes']}</td><td>{c['breaks']}</td>"
                f"<td>{c['p']:.4g}</td>"
                f"<td>{'—' if ma is None else f'{ma:.3f}'}</td>"
                f"<td>{'—' if mb is None else f'{mb:.3f}'}</td><td>{delta}</td></tr>"
            )
    rows.append("</table></div>")
    return "".join(rows)


def agreement_html(runs: Sequence[RunData]) -> str:
    """The IoU matrix, its mean over pairs, and the samples every run gets wrong."""
    result = agreement(_joined(runs))
    mean = "—" if result["mean_iou"] is None else f"{result['mean_iou']:.3f}"
    wrong, common = result["all_wrong"], result["n_common"]
    listing = "".join(f"<li>{_esc(s)}</li>" for s in wrong)
    return (
        iou_html(runs)
        + f"<p>Mean IoU over the {result['n_pairs']} pair(s): <b>{mean}</b>.</p>"
        + f"<p><b>{len(wrong)}</b> of the {common} samples every run answered are wrong for"
        f" every run.</p>"
        + (
            f"<details><summary>those {len(wrong)} samples</summary><ul>{listing}</ul></details>"
            if wrong
            else ""
        )
    )


_CSS = """
* { box-sizing: border-box; }
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; font-size: 13px; }
th { background: #f4f4f4; text-align: left; overflow-wrap: break-word; }
.wrap { overflow-x: auto; max-width: 100%; }
.confusions { display: flex; flex-wrap: wrap; gap: 12px; }
.cm caption { font-weight: 600; }
.sw { display: inline-block; width: 10px; height: 10px; margin-right: 6px; }
pre { background: #f8f8f8; padding: 1em; overflow-x: auto; max-width: 100%; }
.note { color: #8a5a00; overflow-wrap: anywhere; }
"""


def _across(section: Callable[[Sequence[RunData]], str], runs: Sequence[RunData]) -> str:
    """A section that compares runs, or what keeps it from being drawn: runs joined to two
    datasets (their samples cannot be paired), or no sample every run answered (disjoint
    shards). The per-run sections are drawn either way."""
    try:
        return section(runs)
    except JoinError as exc:
        two = len({r.joined.reference.fingerprint for r in runs}) > 1
        hint = " (give --dataset to join every run to one)" if two else ""
        return f"<p class='note'>Not drawn: {_esc(exc)}{hint}.</p>"


def render_report(
    runs: Sequence[RunData], title: str = "FailBench report", judged: Sequence[Any] = ()
) -> str:
    """The whole HTML page for ``runs`` (FailBench runs) and ``judged`` runs (:class:`JudgedRun`,
    each in its own section after them)."""
    body = [f"<h1>{_esc(title)}</h1>"]
    if judged:
        names = ", ".join(_esc(j.label) for j in judged)
        body.append(f"<p class='note'>judged runs (your own episodes, below): {names}</p>")
    if not runs:
        body += [judged_html(j) for j in judged]
        return _page_html(title, body)
    body += ["<h2>Summary</h2>", summary_html(runs)]
    body += ["<h2>Per-subset scores</h2>", bar_chart_svg(runs)]
    has_ci = any(k.endswith("_ci_low") for r in runs for k in r.results)
    body.append(
        "<p>Balanced accuracy per subset; \u2020 one class only (reflect): failure recall,"
        " left out of the macros. The dashed line is chance (0.5)."
        + (" Error bars: bootstrap 95% confidence intervals." if has_ci else "")
        + "</p>"
    )
    if len(runs) > 1:
        body += [
            "<h2>Paired comparison</h2>",
            "<p>Over the samples both runs answered validly; exact two-sided McNemar test on"
            " the discordant pairs.</p>",
            _across(compare_html, runs),
            "<h2>Error-set agreement (IoU)</h2>",
            "<p>Over the samples every run answered; an error is a wrong or invalid answer.</p>",
            _across(agreement_html, runs),
        ]
    for i, r in enumerate(runs):
        state = "" if r.joined.complete else " (incomplete)"
        body += [f"<h2>{i + 1}. {_esc(r.label)}{state}</h2>", confusion_html(r)]
        table = format_results_table(r.results, counts=counts_of(r.joined))
        body.append(f"<pre>{_esc(table)}</pre>")
        # What the scores cover, as ``failbench score`` says it, and what was ignored.
        body.append(f"<pre class='coverage'>{_esc(r.joined.describe())}</pre>")
        body += [f"<p class='note'>{_esc(n)}</p>" for n in r.notes]
    body += [judged_html(j) for j in judged]
    return _page_html(title, body)


def _page_html(title: str, body: Sequence[str]) -> str:
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"{GENERATOR}<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{_esc(title)}</title><style>{_CSS}</style></head><body>"
        + "\n".join(body)
        + "</body></html>\n"
    )


def is_report_file(path: Path) -> bool:
    """Whether ``path`` is a page this module wrote (its head carries the generator marker)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return GENERATOR.encode() in head


def check_report_target(out: Path, predictions: Sequence[Path]) -> None:
    """Refuse an ``--out`` that would destroy something: a run's predictions, a folder, or any
    existing file that is not a report."""
    for p in predictions:
        if out.exists() and out.resolve() == p.resolve():
            raise ValueError(
                f"--out {out}: is the predictions file of the run being reported; refusing to"
                " overwrite it (choose another file name, e.g. report.html)"
            )
    if out.is_dir():
        raise ValueError(f"--out {out}: is a folder; give a file name, e.g. {out / 'report.html'}")
    if out.exists() and not is_report_file(out):
        raise ValueError(
            f"--out {out}: exists and is not a failbench report; refusing to overwrite it"
            " (choose another file name, or remove it yourself)"
        )


def write_report(
    run_paths: Sequence[str | Path],
    out: str | Path,
    title: str | None = None,
    *,
    dataset: str | None = None,
    bootstrap: int = 1000,
    seed: int = 0,
) -> Path:
    """Load ``run_paths`` (joined to ``dataset``, else each run's own) and write the HTML
    report to ``out``, atomically. Notes on a run's records (labels that disagree with the
    dataset's, ignored) go to stderr as well as onto the page."""
    from ..judge.task import is_judged_run

    out = Path(out)
    check_report_target(out, [resolve_predictions_path(p) for p in run_paths])
    runs, judged = [], []
    for p in run_paths:
        pred = resolve_predictions_path(p)
        config = read_run_config(pred.parent, missing_ok=True)
        if is_judged_run(config):
            # The user's own episodes (``failbench report runs/*`` over a judged run beside
            # eval runs): shown as the judge summarized them, not scored against FailBench.
            judged.append(load_judged(pred.parent, config))
            print(f"note: {judged[-1].label}: a judged run (your episodes)", file=sys.stderr)
            continue
        runs.append(load_run(p, dataset=dataset, bootstrap=bootstrap, seed=seed))
    for r in runs:
        for n in r.notes:
            print(f"note: {r.label}: {n}", file=sys.stderr)
    return write_text_atomic(out, render_report(runs, title or "FailBench report", judged))


@dataclass
class JudgedRun:
    """A judged run as the report shows it: its summary (``judge.json``) and table text."""

    path: Path
    label: str
    summary: dict[str, Any] | None
    text: str


def load_judged(path: Path, config: dict[str, Any] | None) -> JudgedRun:
    """A judged run's summary and text as the judge wrote them (its reader's)."""
    from ..judge.summary import read_summary, summary_text

    pred = resolve_predictions_path(path)
    return JudgedRun(path, run_label(pred, config), read_summary(path), summary_text(path))


def judged_html(run: JudgedRun) -> str:
    """A judged run's section: its plot (the run folder's ``judge.svg``) and its tables."""
    from ..judge.plot import rates_svg

    head = f"<h2>Judged run: {_esc(run.label)}</h2>"
    if run.summary is None:
        return head + (
            "<p class='note'>no summary yet (the run was stopped before one was written):"
            " rerun its failbench judge command to finish it</p>"
        )
    return head + rates_svg(run.summary, run.label) + f"<pre>{_esc(run.text)}</pre>"

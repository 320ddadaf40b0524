"""``failbench browse``: a folder of static pages to look at samples and at what detectors answered.

The paper's most telling findings came from looking at samples (an apple dropped on the way to the
bowl while the trace says it is in the bowl). This module writes what a researcher opens first:

* ``index.html``: every selected sample as one table row (id, subset, label, instruction, one
  thumbnail, each run's answer and whether it was right), with counts at the top ("59 samples
  wrong for all 3 runs") and client-side filters and sorting in a small hand-written script;
* ``samples/<name>.html``: one page per sample with its instruction, label, the source's raw
  label and provenance, a strip of evenly spaced frames per view (the protocol's sampling,
  :func:`failbench_hf.media.sample_video`; start and end images for frame views), and per run the
  answer, right or wrong, the raw answer and the reasoning trace (collapsed), the localizer's
  box, and for a run that used localize-then-crop the frames it saw with the box drawn on the
  full frame;
* ``thumbs/``: JPEG thumbnails with a bounded longest side, one file per (sample, view, frame),
  written once and shared by every run and page that shows that frame.

The folder opens from disk: no server, no network, no external script, style or font.

Right and wrong are always computed against the dataset's labels (a label written in a run's
predictions file is never trusted): each run's answers are joined to the dataset by
:func:`failbench_hf.labels.join`, the join every score uses; a run holding a sample id the
dataset lacks is an error naming it, a disagreeing label is a note on the page. Building streams over the dataset one row at a time: the only per-sample state kept in
memory is each run's answer (an int), while raw answers and traces wait in a temporary SQLite
file until their sample's page is written, so memory does not grow with the traces' length or the
media. The output is built in a temporary sibling and renamed into place; an existing ``--out``
is only replaced when it is a browser folder this command wrote (it holds the marker file).
"""

from __future__ import annotations

import contextlib
import hashlib
import html
import json
import math
import os
import shutil
import sqlite3
import sys
import tempfile
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import PIL.Image

from .. import media
from ..atomic import swap_folder_and_drop_old
from ..eval.join import Answer, JoinError, Reference, check_joined, join, read_answers, reference_of
from ..eval.predictions import resolve_predictions_path
from ..subsets import LABEL_NAMES, SUBSETS

__all__ = [
    "MARKER",
    "BrowseError",
    "BrowseRun",
    "Filter",
    "build_browser",
    "outcome",
    "parse_filter",
    "select_samples",
]

MARKER = ".failbench-browse"
DEFAULT_FRAMES = 8
DEFAULT_THUMB_SIDE = 160
_ANSWER = {0: "failure", 1: "success", -1: "invalid"}


class BrowseError(ValueError):
    """Bad input for ``failbench browse``; the message names the file, sample or option."""


# --- runs --------------------------------------------------------------------------------------


@dataclass
class BrowseRun:
    """One run as the browser reads it: its name and each sample's answer (0, 1, -1)."""

    index: int
    predictions: Path
    label: str
    config: dict[str, Any] | None
    answers: dict[str, int] = field(default_factory=dict)
    # What the join found about the records (labels that disagree with the dataset's, a torn
    # last line): said on the page, never used.
    notes: list[str] = field(default_factory=list)


def outcome(prediction: int | None, label: int) -> str | None:
    """The run's result on one sample: "right", "wrong" (an invalid answer is wrong), or None
    when the run did not answer it; "unlabelled" for a judged episode with no label."""
    if prediction is None:
        return None
    if label not in (0, 1):
        return "unlabelled"
    return "right" if prediction == label else "wrong"


def label_name(label: int) -> str:
    """failure / success, or "unlabelled" (-1: a judged episode whose data has no label)."""
    return LABEL_NAMES[label] if label in (0, 1) else "unlabelled"


# --- filters -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Filter:
    """One ``--filter``: ``all-wrong``, ``any-wrong``, ``disagree``, ``subset=S`` or ``label=L``."""

    kind: str
    value: str | int | None = None


def parse_filter(text: str) -> Filter:
    """A :class:`Filter` from its command-line spelling, with an error that lists the choices."""
    if text in ("all-wrong", "any-wrong", "disagree"):
        return Filter(text)
    key, sep, value = text.partition("=")
    if sep and key == "subset":
        if value not in SUBSETS:
            raise BrowseError(f"--filter {text}: unknown subset; choose from {', '.join(SUBSETS)}")
        return Filter("subset", value)
    if sep and key == "verdict":
        # The episodes a run called failures (or successes): what a judged run is read for.
        verdicts = {LABEL_NAMES[0]: 0, LABEL_NAMES[1]: 1, "invalid": -1}
        if value not in verdicts:
            raise BrowseError(f"--filter {text}: verdict is failure, success or invalid")
        return Filter("verdict", verdicts[value])
    if sep and key == "label":
        names = {"0": 0, "1": 1, LABEL_NAMES[0]: 0, LABEL_NAMES[1]: 1}
        if value not in names:
            raise BrowseError(f"--filter {text}: label is failure, success, 0 or 1")
        return Filter("label", names[value])
    raise BrowseError(
        f"--filter {text!r}: expected all-wrong, any-wrong, disagree, subset=S, label=L or"
        " verdict=V"
    )


def _keeps(f: Filter, sid: str, subset: str, label: int, runs: Sequence[BrowseRun]) -> bool:
    if f.kind == "subset":
        return subset == f.value
    if f.kind == "label":
        return label == f.value
    answers = [r.answers[sid] for r in runs if sid in r.answers]
    if f.kind == "verdict":
        return f.value in answers
    if f.kind == "disagree":
        # The runs that answered do not all give the same answer (invalid is an answer of its own).
        return len(set(answers)) > 1
    wrong = [a != label for a in answers]
    if f.kind == "any-wrong":
        return any(wrong)
    # all-wrong: every selected run answered the sample, and every one of them got it wrong.
    return len(answers) == len(runs) and all(wrong)


def select_samples(
    sample_ids: Sequence[str],
    subsets: Sequence[str],
    labels: Sequence[int],
    runs: Sequence[BrowseRun],
    filters: Sequence[Filter] = (),
    limit: int | None = None,
) -> list[int]:
    """Row indices (dataset order) that pass every filter, then the first ``limit`` of them."""
    needs = {"all-wrong": 1, "any-wrong": 1, "disagree": 2}
    for f in filters:
        if len(runs) < needs.get(f.kind, 0):
            raise BrowseError(
                f"--filter {f.kind} needs at least {needs[f.kind]} run(s); {len(runs)} given"
            )
    picked = [
        i
        for i, (sid, sub, lab) in enumerate(zip(sample_ids, subsets, labels, strict=True))
        if all(_keeps(f, sid, sub, lab, runs) for f in filters)
    ]
    return picked if limit is None else picked[: max(0, limit)]


# --- detail store ------------------------------------------------------------------------------


class _Details:
    """Each record's raw answer, trace and extras, kept on disk until its sample's page is written."""

    def __init__(self, path: Path):
        self.db = sqlite3.connect(str(path))
        self.db.execute(
            "CREATE TABLE d (run INTEGER, sid TEXT, raw TEXT, reasoning TEXT, extra TEXT,"
            " PRIMARY KEY (sid, run))"
        )

    def add(self, run: int, answers: Sequence[Answer]) -> None:
        def extra(a: Answer) -> str:
            # The runner's ``extra`` (localization, frame indices) as the line wrote it.
            value = a.fields.get("extra")
            return json.dumps(value, default=str) if isinstance(value, Mapping) else "{}"

        self.db.executemany(
            "INSERT INTO d VALUES (?, ?, ?, ?, ?)",
            ((run, a.sample_id, a.raw_output, a.reasoning, extra(a)) for a in answers),
        )
        self.db.commit()

    def of(self, sid: str) -> dict[int, dict[str, Any]]:
        rows = self.db.execute("SELECT run, raw, reasoning, extra FROM d WHERE sid = ?", (sid,))
        return {
            run: {"raw": raw or "", "reasoning": reasoning, "extra": json.loads(extra)}
            for run, raw, reasoning, extra in rows
        }

    def close(self) -> None:
        self.db.close()


def open_runs(paths: Sequence[str | Path]) -> list[BrowseRun]:
    """Each run's predictions file, name and config (its answers are read by :func:`join_runs`
    once the dataset they are joined to is known)."""
    from ..eval.rundir import read_run_config, run_label

    runs = []
    for i, path in enumerate(paths):
        p = resolve_predictions_path(path)
        config = read_run_config(p.parent, missing_ok=True)
        runs.append(BrowseRun(i, p, run_label(p, config), config))
    return runs


def join_runs(
    runs: Sequence[BrowseRun], reference: Reference, details: _Details, hint: str = ""
) -> None:
    """Read each run's answers and join them to the dataset by :func:`failbench_hf.labels.join`
    (the join ``failbench score`` uses): an unreadable line or an id the dataset does not
    hold is an error naming it; a label the records carry that disagrees is a note, and the
    dataset's is used. One run's answers are in memory at a time: its answer per sample is
    kept, its raw answers and traces go to ``details``."""
    for run in runs:
        answers = read_answers(run.predictions)
        if not answers.answers and not answers.problems:
            raise BrowseError(f"{run.predictions}: the run has no finished sample")
        joined = join(answers, reference)
        try:
            check_joined(joined, allow_disagreements=True)
        except JoinError as exc:
            raise BrowseError(f"{exc}{hint}") from exc
        run.answers = dict(zip(joined.sample_ids, joined.predictions, strict=True))
        run.notes = [f"{d}; the dataset's are used" for d in joined.disagreements]
        if joined.torn_line is not None:
            run.notes.append(
                f"{run.predictions}:{joined.torn_line}: the last line is incomplete (a write"
                " cut short); that sample is shown as not answered"
            )
        details.add(run.index, joined.answers)
        del answers, joined


def dataset_spec(given: str | None, runs: Sequence[BrowseRun]) -> str:
    """``--dataset`` when given, else the dataset every run was made on, else ``mini``."""
    if given:
        return given
    specs = set()
    for run in runs:
        ds = (run.config or {}).get("dataset") or {}
        if not isinstance(ds, Mapping):
            continue
        spec = ds.get("spec")
        location = ds.get("location")
        specs.add("mini" if spec == "mini" else (location or spec))
    specs.discard(None)
    if len(specs) > 1:
        raise BrowseError(
            f"the runs were made on different datasets ({', '.join(sorted(specs))}):"
            " pass the one to browse with --dataset"
        )
    return specs.pop() if specs else "mini"


# --- thumbnails --------------------------------------------------------------------------------


def _safe_name(key: str) -> str:
    # Readable and collision-free: media's file-name rule on the text, plus a digest of the
    # exact key (two ids that sanitize alike still get two names).
    return f"{media._safe_key(key)[:60]}-{hashlib.sha256(key.encode('utf-8')).hexdigest()[:10]}"


class _Thumbs:
    """Writes each (sample, view, frame) thumbnail once and returns its path relative to ``out``."""

    def __init__(self, out: Path, max_side: int, quality: int = 88):
        self.out = out
        self.max_side = max_side
        self.quality = quality
        self.written = 0

    def put(
        self, sample_dir: str, view: str, frame: str, picture: PIL.Image.Image | np.ndarray
    ) -> str:
        rel = f"thumbs/{sample_dir}/{_safe_name(view)}-{frame}.jpg"
        target = self.out / rel
        if target.exists():  # the same frame shown again (another run, the index row)
            return rel
        image = picture if isinstance(picture, PIL.Image.Image) else PIL.Image.fromarray(picture)
        image = image.convert("RGB")
        if max(image.size) > self.max_side:
            image.thumbnail((self.max_side, self.max_side), PIL.Image.Resampling.LANCZOS)
        target.parent.mkdir(parents=True, exist_ok=True)
        # 4:4:4 keeps small frames' colours where they are (no chroma smear across cells).
        image.save(target, format="JPEG", quality=self.quality, subsampling=0)
        self.written += 1
        return rel


@dataclass
class _Shot:
    """One thumbnail on a page: its file and the caption under it."""

    src: str
    caption: str
    width: int
    height: int
    frame: str  # "f<index>" (decoded-order index), "start" or "end"


class _ViewFrames:
    """Decoded thumbnail frames of one video view, by frame count asked, decoded on demand."""

    def __init__(self, source: media.VideoSource, label: str, max_side: int):
        self.source = source
        self.label = label
        self.max_side = max_side
        self._by_count: dict[int, media.SampledVideo] = {}

    def sampled(self, count: int) -> media.SampledVideo:
        if count not in self._by_count:
            self._by_count[count] = media.sample_video(
                self.source, count, max_side=self.max_side, name=self.label
            )
        return self._by_count[count]


def _strip_positions(n: int, k: int) -> list[int]:
    """Which of ``n`` frames a strip of at most ``k`` shows: evenly spaced, no repeats."""
    if n <= k:
        return list(range(n))
    return sorted({int(i) for i in media.frame_indices(n, k)})


# --- HTML pieces -------------------------------------------------------------------------------


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


_CSS = """
* { box-sizing: border-box; }
body { font-family: system-ui, sans-serif; margin: 1em; color: #222; max-width: 100%; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.2em; }
table { border-collapse: collapse; max-width: 100%; }
th, td { border: 1px solid #ccc; padding: 3px 6px; font-size: 13px; text-align: left;
  vertical-align: top; overflow-wrap: break-word; }
th { background: #f4f4f4; white-space: nowrap; }
td.nw { white-space: nowrap; } td.id { overflow-wrap: anywhere; min-width: 12em; }
.wrap { overflow-x: auto; max-width: 100%; }
.counts li { margin: 2px 0; }
.controls { display: flex; flex-wrap: wrap; gap: 8px 16px; margin: 0.8em 0; }
.controls label { font-size: 13px; }
.right { background: #dcefd8; } .wrong { background: #f7d4d4; } .none { color: #888; }
.strip { display: flex; flex-wrap: wrap; gap: 6px; margin: 4px 0 10px; }
figure { margin: 0; font-size: 11px; color: #555; text-align: center; }
.frame { position: relative; display: inline-block; line-height: 0; }
.frame img { width: 96px; height: auto; image-rendering: pixelated; border: 1px solid #ccc; }
.box { position: absolute; border: 2px solid #ffe600; box-shadow: 0 0 0 1px #000, inset 0 0 0 1px #000; }
.thumb { width: 48px; height: auto; image-rendering: pixelated; }
details { margin: 4px 0; } summary { cursor: pointer; font-size: 13px; }
pre { background: #f8f8f8; padding: 0.6em; white-space: pre-wrap; overflow-wrap: anywhere;
  max-width: 100%; font-size: 12px; }
.run { border: 1px solid #ddd; padding: 6px 10px; margin: 8px 0; max-width: 100%; }
.badge { display: inline-block; padding: 1px 6px; border-radius: 3px; font-size: 12px; }
.note { color: #8a5a00; }
"""


def _page_open(title: str) -> str:
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<meta name='generator' content='failbench browse'><title>{_esc(title)}</title>"
        f"<style>{_CSS}</style></head><body>"
    )


def _page(title: str, body: str) -> str:
    return f"{_page_open(title)}{body}</body></html>\n"


def _figure(shot: _Shot, prefix: str, box: Sequence[float] | None = None) -> str:
    overlay = ""
    if box is not None:
        # The box (per mille of the full frame) is drawn over the full-frame thumbnail, so the
        # one thumbnail file serves the dataset strip and every run's view of that frame.
        x0, y0, x1, y1 = (max(0.0, min(1000.0, float(v))) / 10 for v in box)
        overlay = (
            f'<span class="box" style="left:{x0:.1f}%;top:{y0:.1f}%;'
            f'width:{x1 - x0:.1f}%;height:{y1 - y0:.1f}%"></span>'
        )
    return (
        f'<figure><span class="frame"><img src="{_esc(prefix + shot.src)}" alt="{_esc(shot.caption)}"'
        f' width="{shot.width}" height="{shot.height}" data-frame="{_esc(shot.frame)}"'
        f' loading="lazy">{overlay}</span>'
        f"<figcaption>{_esc(shot.caption)}</figcaption></figure>"
    )


# Client side: filters and sorting over the rows' data attributes. Hand-written, no library.
_INDEX_SCRIPT = r"""
(function () {
  var body = document.getElementById('rows');
  var rows = Array.prototype.slice.call(body.rows);
  var ctl = document.querySelectorAll('[data-filter]');
  var shown = document.getElementById('shown');
  function keep(tr) {
    for (var i = 0; i < ctl.length; i++) {
      var c = ctl[i], v = c.value, key = c.getAttribute('data-filter');
      if (v === '') continue;
      var have = tr.getAttribute('data-' + key);
      if (key === 'nwrong') {
        var n = +have, runs = +tr.getAttribute('data-nruns');
        if (v === 'none' && n !== 0) return false;
        if (v === 'any' && n === 0) return false;
        if (v === 'all' && !(runs === +body.getAttribute('data-runs') && n === runs)) return false;
        if (v === 'disagree' && tr.getAttribute('data-disagree') !== '1') return false;
      } else if (have !== v) return false;
    }
    return true;
  }
  function order() {
    var s = document.getElementById('sort').value, dir = s.charAt(0) === '-' ? -1 : 1;
    var key = s.replace(/^-/, '');
    return function (a, b) {
      var x = a.getAttribute('data-' + key), y = b.getAttribute('data-' + key);
      var nx = +x, ny = +y;
      var c = (isNaN(nx) || isNaN(ny)) ? (x < y ? -1 : x > y ? 1 : 0) : nx - ny;
      return c !== 0 ? dir * c : (+a.getAttribute('data-order')) - (+b.getAttribute('data-order'));
    };
  }
  function update() {
    var sorted = rows.slice().sort(order()), n = 0;
    for (var i = 0; i < sorted.length; i++) {
      var ok = keep(sorted[i]);
      sorted[i].hidden = !ok;
      if (ok) n++;
      body.appendChild(sorted[i]);
    }
    shown.textContent = n + ' of ' + rows.length + ' samples shown';
  }
  for (var i = 0; i < ctl.length; i++) ctl[i].addEventListener('change', update);
  document.getElementById('sort').addEventListener('change', update);
  update();
})();
"""


def _select(key: str, label: str, options: Sequence[tuple[str, str]]) -> str:
    opts = "".join(f'<option value="{_esc(v)}">{_esc(t)}</option>' for v, t in options)
    return f'<label>{_esc(label)} <select data-filter="{_esc(key)}">{opts}</select></label>'


@dataclass
class _Counts:
    n: int = 0
    all_wrong: int = 0
    any_wrong: int = 0
    disagree: int = 0
    wrong_by_run: list[int] = field(default_factory=list)
    by_subset: dict[str, int] = field(default_factory=dict)


def _count(
    selected: Sequence[int],
    sample_ids: Sequence[str],
    subsets: Sequence[str],
    labels: Sequence[int],
    runs: Sequence[BrowseRun],
) -> _Counts:
    c = _Counts(wrong_by_run=[0] * len(runs))
    for i in selected:
        sid, lab = sample_ids[i], labels[i]
        c.n += 1
        c.by_subset[subsets[i]] = c.by_subset.get(subsets[i], 0) + 1
        if not runs:
            continue
        for f, attr in (
            (Filter("all-wrong"), "all_wrong"),
            (Filter("any-wrong"), "any_wrong"),
            (Filter("disagree"), "disagree"),
        ):
            if _keeps(f, sid, subsets[i], lab, runs):
                setattr(c, attr, getattr(c, attr) + 1)
        for r in runs:
            if outcome(r.answers.get(sid), lab) == "wrong":
                c.wrong_by_run[r.index] += 1
    return c


def _index_head(
    spec: str,
    runs: Sequence[BrowseRun],
    counts: _Counts,
    filters: Sequence[Filter],
    notes: list[str],
) -> str:
    parts = ["<h1>FailBench browser</h1>", f"<p>Dataset: <code>{_esc(spec)}</code>"]
    if filters:
        shown = ", ".join(f.kind + ("" if f.value is None else f"={f.value}") for f in filters)
        parts.append(f"; selected with <code>{_esc(shown)}</code>")
    parts.append("</p><ul class='counts'>")
    subsets = ", ".join(f"{_esc(s)} {n}" for s, n in counts.by_subset.items())
    parts.append(f"<li><b>{counts.n}</b> samples ({subsets})</li>")
    if runs:
        k = len(runs)
        parts.append(
            f"<li><b>{counts.all_wrong}</b> samples wrong for all {k} selected run(s)</li>"
            f"<li><b>{counts.any_wrong}</b> samples wrong for at least one run</li>"
        )
        if k > 1:
            parts.append(f"<li><b>{counts.disagree}</b> samples on which the runs disagree</li>")
        for r in runs:
            answered = sum(1 for _ in r.answers)
            parts.append(
                f"<li>run {r.index + 1}, {_esc(r.label)}: <b>{counts.wrong_by_run[r.index]}</b>"
                f" wrong here ({answered} answered in all)</li>"
            )
    parts.append("</ul>")
    parts += [f"<p class='note'>{_esc(n)}</p>" for n in notes]
    parts.append(
        "<p class='note'>Right and wrong are against the dataset's labels; an invalid answer"
        " counts as wrong here (as in subset scores; micro_ba leaves it out).</p>"
    )
    # Controls.
    subset_opts = [("", "all")] + [(s, s) for s in counts.by_subset]
    ctl = [
        _select("subset", "subset", subset_opts),
        _select("label", "label", [("", "all"), ("failure", "failure"), ("success", "success")]),
    ]
    if runs:
        wrong_opts = [("", "any number"), ("none", "no run"), ("any", "at least one run")]
        wrong_opts.append(("all", "every run"))
        if len(runs) > 1:
            wrong_opts.append(("disagree", "runs disagree"))
        ctl.append(_select("nwrong", "wrong for", wrong_opts))
        for r in runs:
            ctl.append(
                _select(
                    f"r{r.index}",
                    f"run {r.index + 1}",
                    [("", "all"), ("right", "right"), ("wrong", "wrong"), ("none", "not answered")],
                )
            )
    sorts = [("order", "dataset order"), ("sid", "sample id"), ("subset", "subset")]
    if runs:
        sorts += [("-nwrong", "most runs wrong first"), ("nwrong", "fewest runs wrong first")]
    sort = "".join(f'<option value="{v}">{t}</option>' for v, t in sorts)
    ctl.append(f'<label>sort <select id="sort">{sort}</select></label>')
    parts.append(f"<div class='controls'>{''.join(ctl)}</div><p id='shown'></p>")
    heads = "".join(f"<th title='{_esc(r.label)}'>run {r.index + 1}</th>" for r in runs)
    wrong_head = "<th>runs wrong</th>" if runs else ""
    parts.append(
        "<div class='wrap'><table><thead><tr><th>#</th><th>frame</th><th>sample</th>"
        f"<th>subset</th><th>label</th><th>instruction</th>{heads}{wrong_head}</tr></thead>"
        f"<tbody id='rows' data-runs='{len(runs)}'>"
    )
    return "".join(parts)


def _index_row(
    order: int,
    sid: str,
    subset: str,
    label: int,
    instruction: str,
    page: str,
    thumb: _Shot | None,
    runs: Sequence[BrowseRun],
) -> str:
    attrs = {
        "order": str(order),
        "sid": sid,
        "subset": subset,
        "label": label_name(label),
    }
    cells = []
    answers = []
    n_wrong = 0
    for r in runs:
        pred = r.answers.get(sid)
        res = outcome(pred, label)
        attrs[f"r{r.index}"] = res or "none"
        if pred is not None:
            answers.append(pred)
        n_wrong += res == "wrong"
        text = "—" if pred is None else f"{_ANSWER[pred]} ({res})"
        cells.append(f"<td class='nw {res or 'none'}'>{_esc(text)}</td>")
    if runs:
        attrs["nwrong"] = str(n_wrong)
        attrs["nruns"] = str(len(answers))
        attrs["disagree"] = "1" if len(set(answers)) > 1 else "0"
        cells.append(f"<td>{n_wrong}</td>")
    data = " ".join(f'data-{k}="{_esc(v)}"' for k, v in attrs.items())
    short = instruction if len(instruction) <= 140 else instruction[:139] + "\u2026"
    img = (
        f'<img class="thumb" src="{_esc(thumb.src)}" alt="" loading="lazy"'
        f' width="{thumb.width}" height="{thumb.height}">'
        if thumb
        else ""
    )
    return (
        f"<tr {data}><td>{order + 1}</td><td>{img}</td>"
        f'<td class="id"><a href="{_esc(page)}">{_esc(sid)}</a></td>'
        f"<td class='nw'>{_esc(subset)}</td><td class='nw'>{label_name(label)}</td>"
        f"<td class='instruction'>{_esc(short)}</td>"
        f"{''.join(cells)}</tr>\n"
    )


# --- one sample --------------------------------------------------------------------------------


@dataclass
class _SampleMedia:
    """A sample's thumbnails: per view, the protocol strip (and the decoder for runs' frames)."""

    strips: dict[str, list[_Shot]]
    decoders: dict[str, _ViewFrames]
    first: _Shot | None
    errors: list[str] = field(default_factory=list)


def _shot(thumbs: _Thumbs, sample_dir: str, view: str, frame: str, picture, caption: str) -> _Shot:
    src = thumbs.put(sample_dir, view, frame, picture)
    image = picture if isinstance(picture, PIL.Image.Image) else None
    if image is not None:
        w, h = image.size
    else:
        h, w = picture.shape[:2]
    scale = min(1.0, thumbs.max_side / max(w, h))
    return _Shot(src, caption, max(1, round(w * scale)), max(1, round(h * scale)), frame)


def _sample_media(row: Mapping[str, Any], sample_dir: str, thumbs: _Thumbs, k: int) -> _SampleMedia:
    sid = row["sample_id"]
    strips: dict[str, list[_Shot]] = {}
    decoders: dict[str, _ViewFrames] = {}
    errors: list[str] = []
    videos = list(row.get("videos") or [])
    vi = 0
    for v in row["views"]:
        name = v["name"]
        label = f"sample {sid!r}, view {name!r}"
        try:
            if v["media"] == "video":
                if vi >= len(videos):
                    raise media.MediaError(f"{label}: fewer videos than video views")
                entry = videos[vi]
                vi += 1
                source = media.video_source(entry, name=label)
                dec = _ViewFrames(source, label, thumbs.max_side)
                sv = dec.sampled(k)
                decoders[name] = dec
            else:
                start, end = media.start_end_images(row, name)
        except media.MediaError as exc:
            # One unreadable clip is shown as such; it does not stop the browser.
            errors.append(str(exc))
            print(f"warning: {exc}", file=sys.stderr)
            continue
        if v["media"] == "video":
            shots = []
            seen = set()
            for frame, index in zip(sv.frames, sv.indices, strict=True):
                if int(index) in seen:  # a clip shorter than k repeats frames: show each once
                    continue
                seen.add(int(index))
                caption = f"frame {int(index)} of {sv.n_frames}"
                shots.append(_shot(thumbs, sample_dir, name, f"f{int(index)}", frame, caption))
            strips[name] = shots
        else:
            strips[name] = [
                _shot(thumbs, sample_dir, name, "start", start, "start"),
                _shot(thumbs, sample_dir, name, "end", end, "end"),
            ]
    first = None
    for shots in strips.values():
        if shots:
            first = shots[len(shots) // 2]
            break
    return _SampleMedia(strips, decoders, first, errors)


def _run_frames(
    run_index: int,
    run_detail: Mapping[str, Any],
    sm: _SampleMedia,
    sample_dir: str,
    thumbs: _Thumbs,
    k: int,
) -> tuple[list[str], list[str]]:
    """The frames a run saw of each view it localized, with its box; and notes on the boxes."""
    extra = run_detail.get("extra")
    extra = extra if isinstance(extra, Mapping) else {}
    loc = extra.get("localization")
    loc = loc if isinstance(loc, Mapping) else {}
    seen = extra.get("frame_indices")
    seen = seen if isinstance(seen, Mapping) else {}
    parts: list[str] = []
    notes: list[str] = []
    for view, info in loc.items():
        if not isinstance(info, Mapping):
            continue
        box = info.get("box")
        valid = (
            isinstance(box, list | tuple)
            and len(box) == 4
            and all(
                isinstance(b, int | float) and not isinstance(b, bool) and math.isfinite(b)
                for b in box
            )
        )
        render = info.get("render", "?")
        status = info.get("status", "")
        if not valid:
            notes.append(f"{view}: no box ({status or 'none recorded'}), view sent whole")
            continue
        notes.append(
            f"{view}: box x {box[0]:g}-{box[2]:g}, y {box[1]:g}-{box[3]:g} (per mille), render {render}"
        )
        shots: list[_Shot] = []
        if view in sm.decoders:
            indices = seen.get(view)
            dec = sm.decoders[view]
            if isinstance(indices, list) and indices and all(isinstance(i, int) for i in indices):
                sv = dec.sampled(len(indices))
                if [int(i) for i in sv.indices] != indices:
                    notes.append(
                        f"{view}: the run's frame indices are not this clip's protocol sampling"
                        " (another version of the dataset?); showing the protocol's frames"
                    )
            else:
                sv = dec.sampled(k)
            # Each distinct frame the run saw once, then evenly thinned to the strip's length.
            first_pos: dict[int, int] = {}
            for pos, index in enumerate(sv.indices):
                first_pos.setdefault(int(index), pos)
            distinct = list(first_pos)
            for j in _strip_positions(len(distinct), k):
                index = distinct[j]
                caption = f"frame {index} of {sv.n_frames}"
                frame = sv.frames[first_pos[index]]
                shots.append(_shot(thumbs, sample_dir, view, f"f{index}", frame, caption))
        else:  # a start/end frame view: its two images, boxed
            shots = list(sm.strips.get(view, []))
        if shots:
            figs = "".join(_figure(s, "../", box) for s in shots)
            parts.append(
                f"<div>frames seen of <b>{_esc(view)}</b> (box on the full frame; the detector"
                f" was shown the {_esc(render)} rendering)</div>"
                f"<div class='strip' data-view='{_esc(view)}' data-run='{run_index}'>{figs}</div>"
            )
    return parts, notes


def _sample_page(
    row: Mapping[str, Any],
    sm: _SampleMedia,
    sample_dir: str,
    thumbs: _Thumbs,
    runs: Sequence[BrowseRun],
    details: Mapping[int, Mapping[str, Any]],
    k: int,
) -> str:
    sid, label = row["sample_id"], int(row["label"])
    prov = row.get("provenance") or {}
    body = [
        '<p><a href="../index.html">&larr; all samples</a></p>',
        f"<h1>{_esc(sid)}</h1>",
        "<div class='wrap'><table>",
        f"<tr><th>subset</th><td>{_esc(row['subset'])}</td></tr>",
        f"<tr><th>instruction</th><td class='instruction'>{_esc(row['instruction'])}</td></tr>",
        f"<tr><th>label</th><td>{label_name(label)}</td></tr>",
        f"<tr><th>raw label (source)</th><td>{_esc(prov.get('raw_label'))}</td></tr>",
        "</table></div><h2>Provenance</h2><div class='wrap'><table>",
    ]
    for key, value in prov.items():
        if key == "raw_label":
            continue
        if key == "extra" and isinstance(value, str):
            with contextlib.suppress(ValueError):
                value = json.dumps(json.loads(value), ensure_ascii=False, sort_keys=True)
        body.append(f"<tr><th>{_esc(key)}</th><td>{_esc('' if value is None else value)}</td></tr>")
    body.append("</table></div><h2>Views</h2>")
    body += [f"<p class='note'>media not readable: {_esc(e)}</p>" for e in sm.errors]
    for v in row["views"]:
        what = (
            "evenly spaced frames (the protocol's sampling)"
            if v["media"] == "video"
            else "start and end frames"
        )
        figs = "".join(_figure(s, "../") for s in sm.strips.get(v["name"], []))
        body.append(
            f"<div><b>{_esc(v['name'])}</b> ({_esc(v['role'])} camera): {what}</div>"
            f"<div class='strip' data-view='{_esc(v['name'])}'>{figs}</div>"
        )
    if runs:
        body.append("<h2>Runs</h2>")
    for r in runs:
        pred = r.answers.get(sid)
        res = outcome(pred, label)
        head = f"<b>run {r.index + 1}</b>: {_esc(r.label)}"
        if pred is None:
            body.append(
                f"<div class='run' data-run='{r.index}' data-outcome='none'>{head}:"
                " <span class='none'>not answered</span></div>"
            )
            continue
        d = details.get(r.index, {})
        frames, notes = _run_frames(r.index, d, sm, sample_dir, thumbs, k)
        trace = d.get("reasoning")
        body.append(
            f"<div class='run' data-run='{r.index}' data-answer='{_ANSWER[pred]}'"
            f" data-outcome='{res}'>{head}<br>answer <b>{_ANSWER[pred]}</b>"
            f" <span class='badge {res}'>{res}</span>"
            + "".join(f"<div>localizer: {_esc(n)}</div>" for n in notes)
            + "".join(frames)
            + f"<details><summary>raw answer ({len(d.get('raw', ''))} characters)</summary>"
            f"<pre>{_esc(d.get('raw', ''))}</pre></details>"
            + (
                f"<details><summary>reasoning trace ({len(trace)} characters)</summary>"
                f"<pre>{_esc(trace)}</pre></details>"
                if trace
                else "<div class='none'>no reasoning trace</div>"
            )
            + "</div>"
        )
    return _page(sid, "".join(body))


# --- output folder -----------------------------------------------------------------------------


def _check_out(out: Path) -> None:
    if out.exists() or out.is_symlink():
        if not out.is_dir() or out.is_symlink():
            raise BrowseError(f"--out {out}: exists and is not a folder; refusing to replace it")
        if any(out.iterdir()) and not (out / MARKER).is_file():
            raise BrowseError(
                f"--out {out}: a folder that holds files and was not written by failbench browse"
                f" (no {MARKER}); refusing to replace it: choose another folder"
            )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _remove_leftovers(out: Path) -> None:
    """Remove the staging folders of earlier builds of ``out`` whose process has died (a build
    killed mid-way leaves ``.NAME.tmp-browse-PID-*`` or ``.NAME.old-browse-PID-*`` behind)."""
    for kind in ("tmp", "old"):
        for path in out.parent.glob(f".{out.name}.{kind}-browse-*"):
            pid = path.name.rsplit(f".{kind}-browse-", 1)[1].split("-", 1)[0]
            if pid.isdigit() and not _alive(int(pid)):
                shutil.rmtree(path, ignore_errors=True)


@contextlib.contextmanager
def _staging(out: Path) -> Iterator[Path]:
    """A temporary sibling of ``out`` to build in, swapped into place when the build succeeds."""
    out.parent.mkdir(parents=True, exist_ok=True)
    _remove_leftovers(out)
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp = out.parent / f".{out.name}.tmp-browse-{tag}"
    tmp.mkdir()
    try:
        yield tmp
        (tmp / MARKER).write_text("written by failbench browse; the folder may be replaced\n")
        # The old folder's name keeps the pid: _remove_leftovers finds it if this process dies.
        swap_folder_and_drop_old(tmp, out, f".{out.name}.old-browse-{os.getpid()}-")
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


@dataclass
class BrowseResult:
    out: Path
    n_samples: int
    n_thumbnails: int
    runs: list[BrowseRun]


def build_browser(
    runs: Sequence[str | Path],
    out: str | Path,
    *,
    dataset: str | None = None,
    filters: Sequence[str | Filter] = (),
    limit: int | None = None,
    frames: int = DEFAULT_FRAMES,
    thumb_side: int = DEFAULT_THUMB_SIDE,
    progress: bool = True,
) -> BrowseResult:
    """Write the browser for ``runs`` (run folders or predictions files) on ``dataset`` to ``out``."""
    from tqdm.auto import tqdm

    from ..eval.dataset import RunError, open_dataset
    from ..eval.tasks import load_task
    from ..judge.task import is_judged_run, judged_task

    if frames < 1:
        raise BrowseError(f"--frames must be at least 1, got {frames}")
    if thumb_side < 16:
        raise BrowseError(f"--thumb-size must be at least 16 pixels, got {thumb_side}")
    out = Path(out)
    _check_out(out)
    parsed = [f if isinstance(f, Filter) else parse_filter(f) for f in filters]
    with tempfile.TemporaryDirectory(prefix="failbench-browse-") as scratch:
        details = _Details(Path(scratch) / "details.sqlite")
        try:
            loaded = open_runs(runs)
            spec = dataset_spec(dataset, loaded)
            task = load_task("failbench")
            if loaded and all(is_judged_run(r.config) for r in loaded):
                # The user's episodes are in no FailBench subset: the judge's own selection.
                task = judged_task(task)
            try:
                data = open_dataset(spec, task)
            except RunError as exc:
                if dataset:
                    raise
                raise BrowseError(
                    f"{exc} (the runs' own dataset; pass another with --dataset)"
                ) from exc
            # The reference is built from the handle opened here (the pages need its rows),
            # so the dataset is opened once.
            # The hint to give --dataset only when it was not given.
            hint = "" if dataset else "\n(pass the run's dataset with --dataset)"
            join_runs(loaded, reference_of(data, task, spec), details, hint)
            notes = []
            for r in loaded:
                fp = ((r.config or {}).get("dataset") or {}).get("fingerprint")
                if fp and fp != data.fingerprint:
                    notes.append(
                        f"run {r.index + 1} ({r.label}) was made on a dataset with another"
                        f" fingerprint ({fp}; this one is {data.fingerprint})"
                    )
                notes += [f"run {r.index + 1} ({r.label}): {n}" for n in r.notes]
            for n in notes:
                print(f"note: {n}", file=sys.stderr)
            selected = select_samples(
                data.sample_ids, data.subsets, data.labels, loaded, parsed, limit
            )
            counts = _count(selected, data.sample_ids, data.subsets, data.labels, loaded)
            with _staging(out) as tmp:
                thumbs = _Thumbs(tmp, thumb_side)
                (tmp / "samples").mkdir()
                with (tmp / "index.html").open("w", encoding="utf-8") as index:
                    index.write(_page_open("FailBench browser"))
                    index.write(_index_head(spec, loaded, counts, parsed, notes))
                    bar = tqdm(selected, unit="sample", desc="browse", disable=not progress)
                    for order, i in enumerate(bar):
                        row = data.dataset[i]
                        sid = row["sample_id"]
                        name = _safe_name(sid)
                        sm = _sample_media(row, name, thumbs, frames)
                        page = _sample_page(row, sm, name, thumbs, loaded, details.of(sid), frames)
                        (tmp / "samples" / f"{name}.html").write_text(page, encoding="utf-8")
                        index.write(
                            _index_row(
                                order,
                                sid,
                                row["subset"],
                                int(row["label"]),
                                str(row["instruction"]),
                                f"samples/{name}.html",
                                sm.first,
                                loaded,
                            )
                        )
                    bar.close()
                    index.write(f"</tbody></table></div><script>{_INDEX_SCRIPT}</script>")
                    index.write("</body></html>\n")
                n_thumbs = thumbs.written
        finally:
            details.close()
    return BrowseResult(out, len(selected), n_thumbs, loaded)

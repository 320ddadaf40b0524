"""The leaderboard as a value and the files written from it.

:class:`Leaderboard` holds the ranked rows, the rejected submissions and the one dataset they
were scored on. :func:`write_leaderboard` writes ``leaderboard.json``, ``.csv``, ``.md`` and a
self-contained, sortable ``leaderboard.html`` (inline CSS and script, no network), every row
naming its dataset and n; :func:`write_eval_results` writes the benchmark's ``eval.yaml`` and,
only when the reference is a Hub dataset at a pinned commit, each submission's
``eval_results/<org__name>.yaml`` (:mod:`.hub_forms`). Rendering only: the scores come from
:mod:`.board`.
"""

from __future__ import annotations

import csv
import datetime as _dt
import html
import io
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ...atomic import write_json_atomic, write_text_atomic
from ...scoring import SUMMARY_KEYS
from ...subsets import PAPER_ORDER, SUBSETS
from ...version import __version__
from .hub_forms import benchmark_eval_yaml, eval_result_entries, eval_results_yaml, slug
from .reference import PAPER_N, comparable_with_paper, describe_dataset, eval_results_target
from .submission import format_params

#: The summary scores a row carries, shown before the per-subset ones: the macro first (the
#: board is ranked by it), then the others in the order results list them.
SUMMARY = ("macro_ba", *(k for k in SUMMARY_KEYS if k != "macro_ba"))


@dataclass
class Leaderboard:
    """The ranked rows (submissions and the paper's), the rejected submissions with their
    problems, and the one dataset the submissions were scored on."""

    rows: list[dict[str, Any]]
    rejected: list[dict[str, Any]]
    #: ``{"reference": reference_summary(...)}``: the one dataset every submission was scored on.
    dataset: dict[str, Any]

    @property
    def reference(self) -> dict[str, Any]:
        return self.dataset["reference"]


# --- writing -----------------------------------------------------------------------------------

COLUMNS: tuple[tuple[str, str], ...] = (
    ("rank", "#"),
    ("model", "model"),
    ("kind", "kind"),
    ("type", "type"),
    ("weights", "weights"),
    ("params", "params"),
    ("dataset", "dataset"),
    ("n_samples", "n"),
    ("macro_ba", "Macro"),
    ("micro_ba", "Micro"),
    ("macro_ba_real", "Real"),
    ("macro_ba_sim", "Sim"),
    *((s, s + ("†" if not SUBSETS[s].is_two_class else "")) for s in PAPER_ORDER),
)
SCORE_KEYS = {*SUMMARY, *PAPER_ORDER}
# Columns sorted and aligned as numbers.
NUMERIC_KEYS = SCORE_KEYS | {"rank", "params", "n_samples"}


def _cell_text(row: Mapping[str, Any], key: str, digits: int = 3) -> str:
    value = row.get(key)
    if key == "params":
        return format_params(value)
    if value is None:
        return ""
    if key in SCORE_KEYS:
        # The paper prints two decimals; its rows are shown as printed.
        return f"{value:.2f}" if row.get("kind") == "reported" else f"{value:.{digits}f}"
    return str(value)


def _ci_text(row: Mapping[str, Any], key: str) -> str:
    ci = row.get(f"{key}_ci")
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]" if ci else ""


def to_csv(board: Leaderboard) -> str:
    buf = io.StringIO()
    header = []
    for key, _ in COLUMNS:
        header.append(key)
        if key in SCORE_KEYS:
            header += [f"{key}_ci_low", f"{key}_ci_high"]
    extra = ("revision", "detector", "n_invalid", "date", "dataset_id", "dataset_revision",
             "dataset_fingerprint")  # fmt: skip
    header += list(extra)
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in board.rows:
        cells = []
        for key, _ in COLUMNS:
            cells.append("" if row.get(key) is None else row[key])
            if key in SCORE_KEYS:
                ci = row.get(f"{key}_ci") or ["", ""]
                cells += ci
        cells += [row.get(k) if row.get(k) is not None else "" for k in extra]
        writer.writerow(cells)
    return buf.getvalue()


def to_markdown(board: Leaderboard) -> str:
    lines = [
        "# FailBench leaderboard",
        "",
        "Balanced accuracy per subset; Macro averages the 13 two-class subsets, Real / Sim the"
        " real and simulated ones, Micro pools every sample. † reflect has failures only and is"
        " scored by failure recall (in no macro). `reported` rows are the paper's published"
        " numbers (two decimals, no CIs); `submission` rows are scored here against the"
        " dataset's labels, with 95% bootstrap CIs on the summary scores.",
        "",
        f"Every submission is scored against one dataset, `{describe_dataset(board.reference)}`;"
        f" reported rows are the paper's, on its {PAPER_N:,} samples"
        + (
            "."
            if comparable_with_paper(board.reference)
            else ", listed after the submissions and not ranked with them (another dataset)."
        ),
        "",
    ]
    head = [label for _, label in COLUMNS]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join("---:" if k in NUMERIC_KEYS else "---" for k, _ in COLUMNS) + "|")
    for row in board.rows:
        cells = []
        for key, _ in COLUMNS:
            text = _cell_text(row, key)
            if key in SUMMARY and row.get(f"{key}_ci"):
                text += " " + _ci_text(row, key)
            cells.append(text.replace("|", "\\|"))
        lines.append("| " + " | ".join(cells) + " |")
    if board.rejected:
        lines += ["", "## Rejected submissions", ""]
        for r in board.rejected:
            lines.append(
                f"- `{r['path']}`: {len(r['problems'])} problem(s); first: {r['problems'][0]}"
            )
    return "\n".join(lines) + "\n"


_HTML_STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:1.5rem;color:#1b1b1b}
h1{font-size:1.4rem} p{max-width:60rem;line-height:1.4}
.wrap{overflow-x:auto;max-width:100%}
table{border-collapse:collapse;font-size:.85rem}
th,td{padding:.3rem .5rem;border-bottom:1px solid #ddd;text-align:right;white-space:nowrap}
th{position:sticky;top:0;background:#f4f4f4;cursor:pointer;user-select:none}
th:hover{background:#e6e6e6} th.sorted-asc::after{content:" \\25B2"} th.sorted-desc::after{content:" \\25BC"}
td.text,th.text{text-align:left}
tr.reported td{color:#555;background:#fafafa} tr.submission td{font-weight:500}
.ci{display:block;font-size:.7rem;color:#777;font-weight:400}
"""

_HTML_SCRIPT = """
(function(){
  var table=document.getElementById('board');
  var body=table.tBodies[0];
  var heads=table.tHead.rows[0].cells;
  function value(cell,numeric){
    var v=cell.getAttribute('data-value');
    if(numeric){return v===''||v===null?NaN:parseFloat(v);}
    return (v===null?cell.textContent:v).toLowerCase();
  }
  function sortBy(col,desc){
    var th=heads[col];
    var numeric=th.getAttribute('data-type')==='number';
    Array.prototype.forEach.call(heads,function(h){h.classList.remove('sorted-asc','sorted-desc');});
    th.classList.add(desc?'sorted-desc':'sorted-asc');
    var rows=Array.prototype.slice.call(body.rows);
    rows.sort(function(a,b){
      var x=value(a.cells[col],numeric),y=value(b.cells[col],numeric);
      if(numeric){
        if(isNaN(x)&&isNaN(y))return 0; if(isNaN(x))return 1; if(isNaN(y))return -1;
        return desc?y-x:x-y;
      }
      return desc?(x<y?1:x>y?-1:0):(x<y?-1:x>y?1:0);
    });
    rows.forEach(function(r){body.appendChild(r);});
  }
  Array.prototype.forEach.call(heads,function(th,col){
    th.addEventListener('click',function(){sortBy(col,!th.classList.contains('sorted-desc'));});
  });
  // A link may carry its sort: leaderboard.html#sort=macro_ba (descending) or #sort=model:asc.
  var m=/^#sort=([A-Za-z0-9_]+)(?::(asc|desc))?$/.exec(window.location.hash);
  if(m){
    Array.prototype.forEach.call(heads,function(th,col){
      if(th.getAttribute('data-key')===m[1]){sortBy(col,m[2]!=='asc');}
    });
  }
})();
"""


def to_html(board: Leaderboard) -> str:
    """One self-contained page (inline CSS and script, no network): sortable by any column."""
    esc = html.escape
    numeric = NUMERIC_KEYS
    head = "".join(
        f'<th data-key="{k}" data-type="{"number" if k in numeric else "text"}"'
        f' class="{"" if k in numeric else "text"}" title="sort by {esc(label)}">{esc(label)}</th>'
        for k, label in COLUMNS
    )
    body = []
    for row in board.rows:
        cells = []
        for key, _ in COLUMNS:
            raw = row.get(key)
            value = "" if raw is None else (f"{raw:.6f}" if isinstance(raw, float) else str(raw))
            text = esc(_cell_text(row, key))
            if key in SCORE_KEYS and row.get(f"{key}_ci"):
                text += f'<span class="ci">{esc(_ci_text(row, key))}</span>'
            cls = "" if key in numeric else ' class="text"'
            cells.append(f'<td data-value="{esc(value)}"{cls}>{text}</td>')
        body.append(f'<tr class="{esc(str(row.get("kind")))}">{"".join(cells)}</tr>')
    rejected = ""
    if board.rejected:
        items = "".join(
            f"<li><code>{esc(r['path'])}</code>: {esc('; '.join(r['problems'][:3]))}</li>"
            for r in board.rejected
        )
        rejected = f"<h2>Rejected submissions</h2><ul>{items}</ul>"
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>FailBench leaderboard</title><style>{_HTML_STYLE}</style></head><body>"
        "<h1>FailBench leaderboard</h1>"
        "<p>Balanced accuracy per subset (click a column to sort). Macro averages the 13"
        " two-class subsets; Real and Sim the real and simulated ones; Micro pools every"
        " sample. † reflect has failures only: failure recall, in no macro. Grey rows are the"
        " paper's published numbers; the others are submissions scored here against the"
        " dataset's labels, with 95% bootstrap intervals under each score.</p>"
        f"<p>Submissions scored against <code>{esc(describe_dataset(board.reference))}</code>;"
        f" the paper's rows are on its {PAPER_N:,} samples"
        + ("" if comparable_with_paper(board.reference) else ", not ranked with them")
        + ".</p>"
        f'<div class="wrap"><table id="board"><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table></div>{rejected}"
        f"<script>{_HTML_SCRIPT}</script></body></html>\n"
    )


def write_leaderboard(board: Leaderboard, out: str | Path) -> list[Path]:
    """``leaderboard.json``, ``.csv``, ``.md``, ``.html`` in ``out`` (each written atomically)."""
    out = Path(out)
    data = {
        "failbench_version": __version__,
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "dataset": board.dataset,
        "rows": board.rows,
        "rejected": board.rejected,
    }
    return [
        write_json_atomic(out / "leaderboard.json", data),
        write_text_atomic(out / "leaderboard.csv", to_csv(board)),
        write_text_atomic(out / "leaderboard.md", to_markdown(board)),
        write_text_atomic(out / "leaderboard.html", to_html(board)),
    ]


def write_eval_results(board: Leaderboard, out: str | Path) -> tuple[list[Path], str | None]:
    """``out/eval.yaml`` and, when the board's reference is a Hub dataset at a pinned commit
    (:func:`eval_results_target`), for each submission row ``out/eval_results/<org__name>.yaml``
    in the Hub's ``.eval_results`` form naming that dataset and commit. Returns the files and,
    when ``eval_results/`` was not written, why."""
    out = Path(out)
    written = [write_text_atomic(out / "eval.yaml", benchmark_eval_yaml())]
    target = eval_results_target(board.reference)
    if target is None:
        return written, (
            f"eval_results/ not written: the submissions were scored on"
            f" {describe_dataset(board.reference)}, not a Hub dataset at a pinned revision"
        )
    hub_id, commit = target
    for row in board.rows:
        if row.get("kind") != "submission":
            continue
        entries = eval_result_entries(row, hub_id, dataset_revision=commit)
        written.append(
            write_text_atomic(
                out / "eval_results" / f"{slug(row['model'])}.yaml", eval_results_yaml(entries)
            )
        )
    return written, None

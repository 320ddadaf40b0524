"""Paper-style text tables of FailBench results, for terminals and logs.

Two tables, as the paper prints them: per subset (subsets in the results table's order, the
real ones first, reflect marked as scored by failure recall), and the summary (micro, macro,
macro real, macro sim). Every command that shows results (score, eval, demo, compare) prints
through :func:`format_results_table`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence

from .scoring import SUMMARY_KEYS, subset_score_key
from .subsets import PAPER_ORDER, SUBSETS

_SUMMARY_TITLES = {
    "micro_ba": "Micro overall",
    "macro_ba": "Macro overall",
    "macro_ba_real": "Macro Real",
    "macro_ba_sim": "Macro Sim",
}
SUMMARY_COLUMNS: tuple[tuple[str, str], ...] = tuple((k, _SUMMARY_TITLES[k]) for k in SUMMARY_KEYS)


def _fmt(value: float | None, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _ci(results: Mapping, key: str, digits: int) -> str:
    lo, hi = results.get(f"{key}_ci_low"), results.get(f"{key}_ci_high")
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]" if lo is not None and hi is not None else ""


def _render(header: Sequence[str], rows: Sequence[Sequence[str]], right: set[int]) -> list[str]:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]

    def line(cells):
        return "  ".join(
            str(c).rjust(w) if i in right else str(c).ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    return [line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)]


def render_table(header: Sequence[str], rows: Sequence[Sequence[str]], right: set[int]) -> str:
    """A plain aligned text table (columns in ``right`` right-aligned), as every command prints."""
    return "\n".join(_render(header, rows, right))


def format_results_table(
    results: Mapping[str, float | int],
    title: str = "",
    counts: Mapping[str, Mapping[str, int]] | None = None,
    digits: int = 3,
) -> str:
    """The per-subset table and the summary table of one result dict from ``scoring.score``.

    ``counts`` (optional) maps subset -> {"n", "n_failure", "n_success", "n_invalid"} for the
    sample-count columns.
    """
    has_ci = any(k.endswith("_ci_low") for k in results)
    header = ["subset", "domain", "n", "fail", "succ", "invalid", "score", "metric"]
    if has_ci:
        header.append("95% CI")
    rows = []
    for name in PAPER_ORDER:
        key = subset_score_key(dict(results), name)
        if key is None:
            continue
        c = (counts or {}).get(name, {})
        metric = (
            "balanced accuracy"
            if key.startswith("ba_")
            else key.split("_" + name)[0].replace("_", " ")
        )
        mark = "" if key.startswith("ba_") else "†"
        row = [
            name + mark,
            SUBSETS[name].domain,
            str(c.get("n", "")),
            str(c.get("n_failure", "")),
            str(c.get("n_success", "")),
            str(c.get("n_invalid", "")),
            _fmt(float(results[key]), digits),
            metric,
        ]
        if has_ci:
            row.append(_ci(results, key, digits))
        rows.append(row)
    lines = [title] if title else []
    lines += _render(header, rows, right={2, 3, 4, 5, 6})
    if any(r[0].endswith("†") for r in rows):
        lines.append("† one class only: scored by that class's recall, left out of every macro")
    lines.append("")
    summary_header = [label for key, label in SUMMARY_COLUMNS]
    summary_row = [_fmt(results.get(key), digits) for key, _ in SUMMARY_COLUMNS]
    summary_rows = [summary_row]
    if has_ci:
        summary_rows.append([_ci(results, key, digits) for key, _ in SUMMARY_COLUMNS])
    lines += _render(summary_header, summary_rows, right=set(range(len(summary_header))))
    tail = f"samples scored: {results.get('n_samples', '?')}, invalid answers: {results.get('n_invalid', 0)}"
    if "n_excluded" in results:
        tail += f" (excluded: {results['n_excluded']})"
    else:
        tail += " (wrong in subset scores and macros, left out of micro)"
    lines.append(tail)
    return "\n".join(lines)


def subset_counts(records: Iterable) -> dict[str, dict[str, int]]:
    """Per subset: n, failures, successes and invalid answers among the records."""
    counts: dict[str, Counter] = {}
    for r in records:
        c = counts.setdefault(r.subset, Counter())
        c["n"] += 1
        c["n_failure" if r.label == 0 else "n_success"] += 1
        c["n_invalid"] += int(r.prediction == -1)
    return {
        k: {f: v.get(f, 0) for f in ("n", "n_failure", "n_success", "n_invalid")}
        for k, v in counts.items()
    }

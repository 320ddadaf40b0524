"""What a judged run tells the user: a table per episode, a summary per policy and per task.

Files (this module computes them; :mod:`failbench_hf.eval.rundir`, the run folder's owner,
writes and reads them, as it does config.json, predictions.jsonl and failures.jsonl):

    RUN/episodes.parquet, RUN/episodes.jsonl   one row per judged episode: episode_id, policy,
                                               task, instruction, verdict, raw answer,
                                               reasoning, label (when the data has one)
    RUN/judge.json                             the summary as data (:mod:`.estimates`): per
                                               policy, task and policy x task cell the
                                               observed, corrected, labelled and PPI rates with
                                               CIs, the calibration, the ranking, label
                                               agreement, notes naming their group
    RUN/judge.txt                              the same as the tables ``failbench judge``
                                               prints (:mod:`.render`)
    RUN/judge.svg                              the rates per policy and per task with their
                                               CIs (:mod:`.plot`)

What is computed is :mod:`.estimates`'s; this module reads the records into rows and writes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..eval.rundir import (
    EPISODES_JSONL,
    EPISODES_PARQUET,
    JUDGE_PLOT,
    JUDGE_SUMMARY,
    JUDGE_TEXT,
    read_run_file,
    read_run_json,
    write_run_file,
    write_run_json,
)
from .correction import DEFAULT_BOOTSTRAP, Calibration
from .estimates import estimate
from .plot import rates_svg
from .render import render
from .task import episode_of

VERDICTS = {1: "success", 0: "failure", -1: "invalid"}


def episode_table(records: Sequence[Any], data: Any) -> list[dict[str, Any]]:
    """One row per record, in dataset order, with the episode's policy, task and label."""
    meta = data.dataset.select_columns(["sample_id", "instruction", "provenance"])
    info: dict[str, dict[str, Any]] = {}
    for row in meta:
        policy, task = episode_of(row)
        info[row["sample_id"]] = {
            "policy": policy,
            "task": task,
            "instruction": row["instruction"],
            "source": (row["provenance"] or {}).get("source_dataset") or "",
        }
    order = {sid: i for i, sid in enumerate(data.sample_ids)}
    rows = []
    for r in sorted(records, key=lambda r: order.get(r.sample_id, len(order))):
        i = info.get(r.sample_id, {})
        label = None if r.label not in (0, 1) else int(r.label)
        rows.append(
            {
                "episode_id": r.sample_id,
                "policy": i.get("policy", ""),
                "task": i.get("task", ""),
                "instruction": i.get("instruction", ""),
                "verdict": VERDICTS[r.prediction],
                "prediction": int(r.prediction),
                "raw_answer": r.raw_output,
                "reasoning": r.reasoning,
                "parse_reason": (r.extra or {}).get("parse_reason"),
                "label": None if label is None else VERDICTS[label],
                "correct": None if label is None else bool(r.prediction == label),
                "latency_s": r.latency_s,
                "source": i.get("source", ""),
            }
        )
    return rows


def write_episode_table(out: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """``episodes.jsonl`` and ``episodes.parquet``, each written whole by the run folder's
    owner (a mkstemp-named temporary file renamed over the name: never through a link)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    text = "".join(json.dumps(r, ensure_ascii=False, sort_keys=True) + "\n" for r in rows)
    write_run_file(out, EPISODES_JSONL, text.encode("utf-8"))
    buffer = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pylist(list(rows)), buffer)
    write_run_file(out, EPISODES_PARQUET, buffer.getvalue().to_pybytes())


def summarize(
    out: Path,
    records: Sequence[Any],
    data: Any,
    calibration: Calibration | None,
    *,
    bootstrap: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
    title: str = "",
    n_expected: int | None = None,
) -> str:
    """Write the episode table and the summaries of a judged run; return the printed text."""
    rows = episode_table(records, data)
    write_episode_table(out, rows)
    summary = {
        "n_episodes": len(rows),
        # Episodes of the run not answered yet (failed requests or media): rerun to finish.
        "n_pending": max(0, (n_expected or len(rows)) - len(rows)),
        **estimate(rows, calibration, bootstrap=bootstrap, seed=seed),
    }
    write_run_json(out, JUDGE_SUMMARY, summary)
    write_run_file(out, JUDGE_PLOT, rates_svg(summary, title=str(out.name)).encode("utf-8"))
    text = render(summary, title)
    text += (
        f"\n\nepisodes: {out / EPISODES_PARQUET} (and {EPISODES_JSONL}); summary:"
        f" {out / JUDGE_SUMMARY}; plot: {out / JUDGE_PLOT}"
    )
    write_run_file(out, JUDGE_TEXT, (text + "\n").encode("utf-8"))
    return text


def read_summary(run: str | Path) -> dict[str, Any] | None:
    """``RUN/judge.json`` as :func:`summarize` wrote it (read by the run folder's owner), or
    None when the run has none yet (a judged run not summarized: interrupted before its first
    summary). A file that is not that summary is a ValueError naming it."""
    path = Path(run) / JUDGE_SUMMARY
    try:
        summary = read_run_json(Path(run), JUDGE_SUMMARY)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a judged run's summary ({exc})") from exc
    if summary is None:
        return None
    if not isinstance(summary, dict) or not {"by_policy", "by_task", "overall"} <= set(summary):
        raise ValueError(f"{path}: not a judged run's summary (by_policy, by_task, overall)")
    return summary


def summary_text(run: str | Path) -> str:
    """``RUN/judge.txt`` (empty when the run has none yet)."""
    try:
        return read_run_file(Path(run), JUDGE_TEXT).decode("utf-8")
    except FileNotFoundError:
        return ""
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{Path(run) / JUDGE_TEXT}: cannot be read ({exc})") from exc

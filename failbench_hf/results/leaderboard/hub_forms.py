"""The Hub's forms of a FailBench score, built with the installed ``huggingface_hub``.

:func:`eval_result_entries` turns one scored row into ``EvalResultEntry`` objects (the macro
balanced accuracy as task ``failbench``, each subset as its own task) and
:func:`eval_results_yaml` into the ``.eval_results/*.yaml`` text a model repo carries;
:func:`benchmark_eval_yaml` is the ``eval.yaml`` that registers the dataset repo as a benchmark,
with one task per entry the results carry. Kept apart from the board because
:mod:`failbench_hf.pull_requests` builds the same forms for one submission's pull requests.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from ...subsets import PAPER_ORDER, SUBSETS

BENCHMARK_TASK = "failbench"


def eval_result_entries(
    row: Mapping[str, Any],
    dataset_id: str,
    *,
    dataset_revision: str | None = None,
    source_url: str | None = None,
    source_name: str | None = None,
) -> list[Any]:
    """``huggingface_hub.EvalResultEntry`` objects of a scored row: the macro balanced
    accuracy as task ``failbench`` and each subset's score as task ``<subset>``, matching the
    tasks of :func:`benchmark_eval_yaml`. An entry holds one value, so the metric is named in
    ``notes``; ``source_url`` (and its display name) is where the model page links the score."""
    from huggingface_hub import EvalResultEntry

    date = row.get("date")
    entries = []
    if row.get("macro_ba") is not None:
        entries.append(
            EvalResultEntry(
                dataset_id=dataset_id,
                task_id=BENCHMARK_TASK,
                value=round(float(row["macro_ba"]), 4),
                dataset_revision=dataset_revision,
                date=date,
                source_url=source_url,
                source_name=source_name,
                notes="macro balanced accuracy over the 13 two-class subsets",
            )
        )
    for s in PAPER_ORDER:
        if row.get(s) is None:
            continue
        one_class = not (SUBSETS[s].n_failure and SUBSETS[s].n_success)
        entries.append(
            EvalResultEntry(
                dataset_id=dataset_id,
                task_id=s,
                value=round(float(row[s]), 4),
                dataset_revision=dataset_revision,
                date=date,
                source_url=source_url,
                source_name=source_name,
                notes="failure recall (failures only)" if one_class else "balanced accuracy",
            )
        )
    return entries


def eval_results_yaml(entries: Sequence[Any]) -> str:
    """The ``.eval_results/<name>.yaml`` text of ``entries`` (huggingface_hub's own form)."""
    from huggingface_hub import eval_result_entries_to_yaml

    return yaml.safe_dump(eval_result_entries_to_yaml(list(entries)), sort_keys=False)


def benchmark_eval_yaml() -> str:
    """The ``eval.yaml`` that registers the dataset repo as a Hub benchmark: one task for the
    whole benchmark (config ``default``) and one per subset (its own config)."""
    tasks = [{"id": BENCHMARK_TASK, "config": "default", "split": "test"}]
    tasks += [{"id": s, "config": s, "split": "test"} for s in PAPER_ORDER]
    data = {
        "name": "FailBench",
        "description": (
            "FailBench: 2,197 recorded robot manipulation attempts from 14 public sources. Shown"
            " the record of a completed attempt and its instruction, a detector answers whether"
            " it succeeded; scored by balanced accuracy per subset, macro-averaged over the 13"
            " two-class subsets."
        ),
        "evaluation_framework": "failbench-hf",
        "tasks": tasks,
    }
    return yaml.safe_dump(data, sort_keys=False, width=100)


def slug(model: str) -> str:
    """``org/name`` -> ``org__name``, a folder name that keeps both parts."""
    return model.replace("/", "__")

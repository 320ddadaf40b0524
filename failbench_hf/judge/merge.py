"""``failbench judge --merge``: the shards of one judged run into one run folder.

It is ``failbench merge`` (:func:`failbench_hf.eval.merge.merge_runs`: every shard's lock held
while it is read, the shards the same run, no shard twice, one shard count, every record in its
own shard and in no other, ``--out`` refused when it holds anything a run does not write) with
what a judged run's merge does differently, as a :class:`~failbench_hf.eval.merge.MergeKind`:

* each shard of a judged run prepared only its own episodes, so the shards' dataset folders
  (and their fingerprints) differ by design; they must come from the same input instead (the
  same episode list, recorded by :func:`failbench_hf.judge.episodes.write_dataset`);
* every record is checked against the episodes its shard ran on;
* the merged folder gets the judge's episode table and summaries instead of FailBench's score.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from ..eval.dataset import RunError, in_shard, open_dataset
from ..eval.merge import MergeKind, Shard, merge_runs
from ..eval.predictions import PredictionRecord
from ..eval.runconfig import RunConfig
from ..eval.rundir import check_records
from .correction import DEFAULT_BOOTSTRAP, calibration_from_runs
from .episodes import MARKER


class JudgedMerge(MergeKind):
    """The judged run's key, record check (with the calibration, checked against the shards'
    detector protocol) and summary step."""

    what = "judged run"
    items = "episode"

    def __init__(
        self,
        calibrate_on: str | Sequence[str] | None,
        subsets: Sequence[str] | None,
        bootstrap: int,
    ) -> None:
        self.calibrate_on, self.subsets, self.bootstrap = calibrate_on, subsets, bootstrap
        self.calibration: Any = None
        self.handles: list[Any] = []

    def key(self, run: Path, config: RunConfig) -> dict[str, Any]:
        location = config.dataset_location
        marker = Path(location) / MARKER
        try:
            meta = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise RunError(
                f"merge: {run}: not a judged run (its dataset {location} is not a folder of"
                " judged episodes); merge FailBench runs with failbench merge"
            ) from None
        key = {k: v for k, v in config.compat_key().items() if k not in ("dataset", "shard")}
        return {**key, "input": meta.get("input") if isinstance(meta, dict) else None}

    def check(self, shards: Sequence[Shard]) -> None:
        from ..eval.tasks import validate_task
        from .task import judged_task

        # Once the shards' configs are read (and their locks held), before anything is
        # written: a calibration run of another detector protocol than the judged run's is
        # refused (correction.check_same_protocol).
        if self.calibrate_on:
            self.calibration = calibration_from_runs(self.calibrate_on, self.subsets, shards[0][1])
        task_part = shards[0][1].task
        task = judged_task(validate_task(dict(task_part["config"]), Path(task_part["source"])))
        for d, cfg in shards:
            data = open_dataset(cfg.dataset_location, task)
            rows = [i for i, sid in enumerate(data.sample_ids) if in_shard(sid, cfg.shard)]
            check_records(d, data, rows, f"judged shard {cfg.shard}", cfg.parser())
            self.handles.append(data)

    def finish(
        self, out: Path, records: list[PredictionRecord], shards: Sequence[Shard]
    ) -> tuple[dict[str, Any] | None, str]:
        from .summary import summarize

        expected = sum(len(h.sample_ids) for h in self.handles)
        title = f"merged: {out}"
        if len(records) < expected:
            title = f"INCOMPLETE ({len(records)} of {expected} episodes judged): {title}"
        text = summarize(
            out,
            records,
            _combined(self.handles),
            self.calibration,
            bootstrap=self.bootstrap,
            title=title,
            n_expected=expected,
        )
        return None, text


def merge_judged(
    runs: Sequence[str | Path],
    out: str | Path,
    calibrate_on: str | Sequence[str] | None = None,
    subsets: Sequence[str] | None = None,
    bootstrap: int = DEFAULT_BOOTSTRAP,
) -> str:
    """Merge judged shard folders ``runs`` into ``out``; returns the printed summary."""
    if not runs:
        raise RunError("merge: give the judged shard folders")
    return merge_runs(runs, out, JudgedMerge(calibrate_on, subsets, bootstrap)).table


def _combined(handles: Sequence[Any]) -> Any:
    """The shards' datasets read as one (the ids, and the columns the episode table reads)."""
    import datasets

    parts = [h.dataset.select_columns(["sample_id", "instruction", "provenance"]) for h in handles]
    ds = datasets.concatenate_datasets(parts)
    return SimpleNamespace(dataset=ds, sample_ids=[s for h in handles for s in h.sample_ids])

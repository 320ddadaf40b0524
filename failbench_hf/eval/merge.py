"""``failbench merge`` (and ``failbench judge --merge``): shards of one run into one run folder.

Shards (``--shard i/n``, or ranks under ``accelerate launch``) each write their own run
directory. Merging checks that they are the same run (task, detector, dataset fingerprint
equal; only the shard differs), that no two are the same shard, that they split the data the
same way (one shard count), that every record is in its own shard and no sample appears twice,
that every record matches its dataset, then writes one ``predictions.jsonl``, ``config.json``
and the results. Anything else is refused with the reason: mixing runs of different
configurations would make a score of nothing in particular. A shard whose last run left
samples pending (its ``failures.jsonl`` is not empty) is merged, but the summary and the merged
config say so: the score then covers part of that shard.

What differs between a FailBench run and a judged one is a :class:`MergeKind`: what the shards
must share, how their records are checked against their datasets, and what the merged folder
gets at the end (FailBench's score here; the judge's summaries in
:mod:`failbench_hf.judge.merge`). The rest is this module's, once.

Merge takes the run lock (:mod:`.runlock`) of every shard it reads, so a shard whose eval is
still writing is refused rather than merged half-done, and of ``--out``, so an eval or a second
merge cannot write into the folder while it is merged; a refused merge leaves no ``--out``.
An ``--out`` holding anything a run does not write is refused before any shard is read.
"""

from __future__ import annotations

import contextlib
import errno
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..atomic import NotOwnFile
from .dataset import RunError, in_shard
from .join import JoinError, check_joined, join_path
from .prediction_lines import first_seen
from .predictions import PREDICTIONS_FILE, PredictionRecord, iter_numbered, write_predictions
from .runconfig import CONFIG_FILE, RunConfig, config_differences, read_run_config, write_config
from .rundir import (
    RunFolder,
    count_failures,
    refuse_foreign_out,
    score_records,
    write_results,
)
from .runlock import RunFolderBusy, RunLock


@dataclass
class MergeSummary:
    out: Path
    n_records: int
    shards: list[list[int] | None]
    missing_shards: list[int]
    results: dict[str, Any] | None
    # Run directory -> samples its last run left pending (failed requests or media).
    pending: dict[str, int]
    #: The table written to results.txt (headed INCOMPLETE, with its coverage, when it is).
    table: str = ""


Shard = tuple[Path, RunConfig]


class MergeKind:
    """A FailBench evaluation's merge; :mod:`failbench_hf.judge.merge` subclasses it."""

    #: How messages name the runs and their records.
    what = "evaluation"
    items = "sample"

    def key(self, run: Path, config: RunConfig) -> dict[str, Any]:
        """What every shard must share: the run's compat key, the shard aside."""
        return {**config.compat_key(), "shard": None}

    def check(self, shards: Sequence[Shard]) -> None:
        """Refuse, before anything is written, a shard whose records disagree with its dataset.

        The merged score is only as good as its references: each shard is joined to the labels
        of the dataset it ran on (``join.join_path``, the one join every score uses), so a label
        or subset edited in a shard's file, or a sample the dataset does not hold, stops the
        merge naming the samples instead of entering the merged results.
        """
        for d, _ in shards:
            try:
                check_joined(join_path(d))
            except JoinError as exc:
                raise RunError(f"merge: {d}: {exc}") from exc

    def finish(
        self, out: Path, records: list[PredictionRecord], shards: Sequence[Shard]
    ) -> tuple[dict[str, Any] | None, str]:
        """Write the merged folder's results; returns them and the printed table."""
        results = score_records(records, shards[0][1].invalid_policy)
        # Shards that do not add up to the task's selection make an incomplete run, said as
        # `failbench score` says it (write_results, the recipe eval and ensemble use too).
        table = write_results(out, results, records, f"merged: {out}", join_path(out))
        return results, table


def merge_runs(
    runs: Sequence[str | Path], out: str | Path, kind: MergeKind | None = None
) -> MergeSummary:
    """Merge run directories ``runs`` into ``out`` (which must not hold a run yet)."""
    kind = kind or MergeKind()
    if len(runs) < 1:
        raise RunError("merge: give at least one run directory")
    dirs = [Path(r) for r in runs]
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out}: is an existing file; merge into a new directory")
    if out.resolve() in {d.resolve() for d in dirs}:
        raise RunError(f"--out {out}: is one of the runs being merged; merge into a new directory")
    refuse_foreign_out(out, dirs)
    with contextlib.ExitStack() as held:
        # Once per folder: the same run given twice is refused below, not by its own lock.
        for d in {d.resolve(): d for d in dirs}.values():
            _lock_shard(held, d)
        folder = held.enter_context(RunFolder(out))
        summary = _merge_locked(dirs, out, kind, folder)
        return summary


def _lock_shard(held: contextlib.ExitStack, run: Path) -> None:
    """Hold ``run``'s lock while it is read, so an eval still writing it is refused."""
    if not run.is_dir():
        return  # _read_config names the problem
    try:
        held.enter_context(RunLock(run))
    except (RunFolderBusy, NotOwnFile) as exc:
        raise RunError(f"merge: {exc}") from None
    except OSError as exc:
        # A folder we cannot write to cannot be written by an eval either: read it unlocked.
        if exc.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise RunError(f"merge: {run}: cannot lock the run folder ({exc.strerror})") from exc


def _read_config(run: Path) -> RunConfig:
    if not run.is_dir():
        raise RunError(f"{run}: not a run directory" + (" (a file)" if run.exists() else ""))
    return read_run_config(run)


def _merge_locked(dirs: list[Path], out: Path, kind: MergeKind, folder: RunFolder) -> MergeSummary:
    if (out / PREDICTIONS_FILE).exists() or (out / CONFIG_FILE).exists():
        raise RunError(f"{out}: already holds a run; merge into a new directory")
    shards = [(d, _read_config(d)) for d in dirs]
    base = kind.key(*shards[0])
    for d, cfg in shards[1:]:
        diffs = config_differences(base, kind.key(d, cfg))
        if diffs:
            raise RunError(
                f"merge: {d} is a different {kind.what} from {dirs[0]}:\n  "
                + "\n  ".join(diffs[:8])
            )
    seen_shards: dict[tuple[int, int], Path] = {}
    for d, cfg in shards:
        if cfg.shard is None:
            continue
        if cfg.shard in seen_shards:
            i, n = cfg.shard
            raise RunError(f"merge: {d} and {seen_shards[cfg.shard]} are both shard {i}/{n}")
        seen_shards[cfg.shard] = d
    totals = {n for _, n in seen_shards}
    if len(totals) > 1:
        raise RunError(
            f"merge: the runs split the data differently (shard counts {sorted(totals)})"
        )
    missing = []
    if totals:
        (n,) = totals
        missing = sorted(set(range(n)) - {i for i, _ in seen_shards})

    records: list[PredictionRecord] = []
    owner: dict[str, Path] = {}
    for d, cfg in shards:
        shard = cfg.shard
        parser = cfg.parser()
        first_line: dict[str, int] = {}
        for line, r in iter_numbered(d / PREDICTIONS_FILE, parser=parser):
            if shard is not None and not in_shard(r.sample_id, shard):
                raise RunError(
                    f"merge: {d / PREDICTIONS_FILE}:{line}: {kind.items} {r.sample_id!r} is not"
                    f" in shard {shard[0]}/{shard[1]}, which {d / CONFIG_FILE} says this run is"
                )
            earlier = first_seen(first_line, r.sample_id, line)
            if earlier is not None:
                raise RunError(
                    f"merge: {d / PREDICTIONS_FILE}:{line}: {kind.items} {r.sample_id!r} appears"
                    f" twice (lines {earlier} and {line})"
                )
            if r.sample_id in owner:
                raise RunError(
                    f"merge: {kind.items} {r.sample_id!r} is in both {owner[r.sample_id]} and"
                    f" {d}; the runs overlap"
                )
            owner[r.sample_id] = d
            records.append(r)
    if not records:
        raise RunError(f"merge: the runs hold no finished {kind.items}")
    kind.check(shards)

    pending = {d: n for d in dirs if (n := count_failures(d))}
    folder.started = True  # written: an error after this point keeps what is there
    write_predictions(out / PREDICTIONS_FILE, records)
    write_config(out, shards[0][1].merged(shards, pending))
    results, table = kind.finish(out, records, shards)
    return MergeSummary(
        out,
        len(records),
        [list(c.shard) if c.shard else None for _, c in shards],
        missing,
        results,
        {str(d): n for d, n in pending.items()},
        table,
    )

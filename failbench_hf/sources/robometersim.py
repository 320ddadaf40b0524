"""RoboMeterSim (robometer2026): the simulated RBM-EVAL members, Meta-World and LIBERO-90.

Release read here: Robometer's per-dataset RBM tables on the Hub, one repo per member, each
downloaded into ``<owner>/<repo>/`` under the source folder. Robometer pushes every dataset as a
``datasets`` config (``<config>/train-*.parquet``) and uploads its MP4 folder next to it; the
``frames`` column is the clip's path relative to the repo root::

    robometersim/
      aliangdw/metaworld/metaworld_eval/train-00000-of-00001.parquet       + metaworld_eval/...mp4
      abraranwar/libero_rfm/libero256_90/train-*.parquet                    + libero256_90/...mp4
      ykorkmaz/libero_failure_rfm/libero_90_failure/train-*.parquet         + libero_90_failure/...mp4

RBM table columns (verified in Robometer's converter): ``id`` (random UUID), ``task`` (the
instruction), ``lang_vector``, ``data_source``, ``frames``, ``is_robot``, ``quality_label``
(``successful`` / ``suboptimal`` / ``failure``), ``partial_success``.

Why these tables and not the LeRobot v3 export ``robometer/rbm-1m-id-eval``: that export (made by
Robometer's ``push_robometer_to_lerobot_v30.py`` from the ``rbm-1m-id`` eval group) holds
Meta-World eval and ``libero256_90`` but not the LIBERO-90 failures (``libero_90_failure`` is not
in that group), and its LIBERO-90 rows are all demonstrations; so LIBERO could contribute nothing
there. The three tables are the members as the paper describes them (Meta-World and LIBERO-90,
labelled by the env's success predicate), and their columns are documented.

Eligibility (the paper samples policy rollouts; demonstrations are not rollouts):

* ``libero_90_failure``: failed policy rollouts -> eligible (its label is read, not assumed).
* ``libero256_90``: re-rendered LIBERO human demonstrations, every row ``successful`` -> none
  eligible (:data:`DEMO_CONFIGS`). So LIBERO-90 contributes failures only.
* ``metaworld_eval``: Robometer's Meta-World loader first appends, per task, the 5 expert
  trajectories of ``metaworld_video.h5`` (keys 0, 1, 10, 11, 12; labelled ``successful``), then
  the ``GT`` / ``success`` / ``all_fail`` / ``close_succ`` folders, and the converter numbers
  the flattened list (``frames`` = ``<config>/batch_{idx // 1000:04d}/trajectory_{idx:04d}.mp4``)
  but writes the table through ``imap_unordered``: the rows are in completion order, so table
  order says nothing. The h5 experts are each task's :data:`METAWORLD_H5_DEMOS_PER_TASK`
  LOWEST trajectory indices, read from ``frames``, and are dropped by index; one of them not
  ``successful``, a task with fewer rows, or a ``frames`` without a trajectory index is an error.
  The ``GT`` folder's demonstrations cannot be told from policy successes after conversion (both
  are ``successful`` with a random id) and stay in the pool: a known limit of the release.
* ``suboptimal`` (``close_succ``) is dropped everywhere; ``successful`` / ``success`` -> success,
  ``failure`` -> failure; anything else is an error naming the file and row.

A ``task`` that spells an outcome word (success / suboptimal / failure) is an error: LIBERO's
tasks are parsed from file names, and a detector must not be told its label.

View: one third-person video (Meta-World's rendered camera, centre-cropped; LIBERO's
``agentview``, flipped). The simulator is kept so sampling can balance Meta-World against LIBERO.

Ids: the source key is ``<simulator>/<digest>`` (SHA-256 of ``<repo>/<frames>``, 16 hex digits)
and ``episode_id`` the row's ``id`` UUID: the LIBERO failures live in a repo and config named
``..._failure`` and would spell the label in a sample id. ``data_source``, ``repo`` and
``frames`` stay in the attributes (label-bearing provenance: see ``failbench_hf/builder/leaks.py``).
Every ``frames`` path goes through ``resolve_inside`` (an absolute path or a ``..`` out of the
repo is an error) and the clip through ``require_regular_file``.

Evidence:

* RBM columns, ``frames`` relative to the repo root, ``batch_{idx // 1000:04d}`` /
  ``trajectory_{idx:04d}.mp4`` naming and the ``imap_unordered`` writer: robometer/robometer@c7f38e2
  ``dataset_upload/generate_hf_dataset.py`` (``get_trajectory_subdir_path``,
  ``convert_dataset_to_hf_format``) [confirmed]; ``num_workers: 2`` in
  ``dataset_upload/configs/data_gen_configs/metaworld.yaml`` [confirmed];
* experts first per task, keys 0/1/10/11/12, folder -> label map, ``partial_success`` 0:
  ``dataset_upload/dataset_loaders/mw_collected_loader.py``; per-task order kept by
  ``dataset_upload/helpers.py`` ``flatten_task_data`` [confirmed];
* the member repos and configs (``aliangdw/metaworld``, ``abraranwar/libero_rfm``,
  ``ykorkmaz/libero_failure_rfm``): ``robometer/data/dataset_category.py``, dossier group 2 [confirmed];
* that ``libero_90_failure`` rows are pi0 policy rollouts: [GUESS, from the experiment name];
* the one-parquet-per-config Hub layout ``<config>/train-*.parquet``: [GUESS, the ``datasets``
  push convention; the repos were not listed].
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from collections import defaultdict
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import _values
from .base import (
    Candidate,
    FileMedia,
    SourceFormatError,
    View,
    names_outcome,
    read_table,
    require_regular_file,
    resolve_inside,
    unrecognised,
)

SUBSET = "robometersim"
SPLIT = "eval"


@dataclass(frozen=True)
class Member:
    """One RBM-EVAL member table: Hub repo, config (= its ``data_source``), simulator, robot."""

    repo: str
    config: str
    simulator: str
    robot: str
    camera: str


MEMBERS: tuple[Member, ...] = (
    Member("aliangdw/metaworld", "metaworld_eval", "metaworld", "Sawyer (sim)", "rendered"),
    Member("abraranwar/libero_rfm", "libero256_90", "libero", "Franka Panda (sim)", "agentview"),
    Member(
        "ykorkmaz/libero_failure_rfm",
        "libero_90_failure",
        "libero",
        "Franka Panda (sim)",
        "agentview",
    ),
)

# The one label mapping of this source, and the tier it drops.
QUALITY_LABELS: Mapping[str, int] = {"successful": 1, "success": 1, "failure": 0}
DROPPED_LABELS: frozenset[str] = frozenset({"suboptimal"})

# Demonstrations, which are not policy rollouts (see the module docstring).
DEMO_CONFIGS: frozenset[str] = frozenset({"libero256_90"})
METAWORLD_CONFIG = "metaworld_eval"
METAWORLD_H5_DEMOS_PER_TASK = 5

_REQUIRED = ("task", "data_source", "frames", "quality_label")
_TRAJECTORY_RE = re.compile(r"(?:^|/)trajectory_(\d+)\.mp4$")


def _member_rows(source_dir: Path, member: Member) -> tuple[Path, list[tuple[Path, int, dict]]]:
    """The repo root and (shard, row number, row) for one member, shards in name order."""
    repo_root = source_dir / member.repo
    config_dir = repo_root / member.config
    shards = sorted(config_dir.glob("*.parquet")) if config_dir.is_dir() else []
    if not shards:
        raise SourceFormatError(
            config_dir,
            f"missing metadata file: expected the RBM table {member.config}/train-*.parquet of "
            f"the Hub repo {member.repo}",
        )
    rows = []
    for shard in shards:
        table = read_table(shard, _REQUIRED, "RBM table")
        rows += [(shard, n, row) for n, row in enumerate(table)]
    return repo_root, rows


@dataclass(frozen=True)
class _Row:
    shard: Path
    n: int
    row: Mapping[str, Any]
    quality: str
    task: str
    frames: str
    index: int | None  # the converter's trajectory index, from ``frames``


def _parse(shard: Path, n: int, row: Mapping[str, Any], member: Member) -> _Row | None:
    """One checked table row; None (under ``sources check`` only) when its quality_label or
    data_source is not one this adapter knows, after reporting it as unrecognised."""
    at = f"{shard}: row {n}"
    frames = _values.text(row["frames"], "frames", at, max_len=1024)
    quality = _values.text(row["quality_label"], "quality_label", at).lower()
    if quality not in QUALITY_LABELS and quality not in DROPPED_LABELS:
        unrecognised(
            f"{at} ({frames})",
            "quality_label",
            row["quality_label"],
            {*QUALITY_LABELS, *DROPPED_LABELS},
        )
        return None
    if row["data_source"] != member.config:
        # Each config holds one data_source: another one is a table from another member.
        unrecognised(f"{at} ({frames})", "data_source", row["data_source"], (member.config,))
        return None
    task = " ".join(_values.text(row["task"], "task", at).split())
    m = _TRAJECTORY_RE.search(frames)
    return _Row(shard, n, row, quality, task, frames, int(m.group(1)) if m else None)


def _h5_experts(repo_root: Path, member: Member, parsed: list[_Row]) -> set[tuple[Path, int]]:
    """The (shard, row) of each task's h5 expert rows: its lowest trajectory indices."""
    by_task: dict[str, list[_Row]] = defaultdict(list)
    for r in parsed:
        if r.index is None:
            raise SourceFormatError(
                r.shard,
                f"row {r.n}: frames {r.frames!r} does not end in trajectory_<index>.mp4; the h5 "
                "expert rows can only be found by the converter's trajectory index",
            )
        by_task[r.task].append(r)
    experts: set[tuple[Path, int]] = set()
    for task, rows in sorted(by_task.items()):
        rows.sort(key=lambda r: r.index)
        first = rows[:METAWORLD_H5_DEMOS_PER_TASK]
        bad = [r for r in first if QUALITY_LABELS.get(r.quality) != 1]
        if len(first) < METAWORLD_H5_DEMOS_PER_TASK or bad:
            raise SourceFormatError(
                repo_root / member.config,
                f"task {task!r}: expected its {METAWORLD_H5_DEMOS_PER_TASK} lowest trajectory "
                f"indices to be the h5 expert rows (successful); found "
                + ", ".join(f"trajectory {r.index} {r.quality}" for r in first),
            )
        experts |= {(r.shard, r.n) for r in first}
    return experts


def digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def read(source_dir: Path) -> Iterator[Candidate]:
    """The eligible Meta-World and LIBERO-90 policy rollouts of RBM-EVAL, one view each."""
    source_dir = Path(source_dir)
    for member in MEMBERS:
        repo_root, rows = _member_rows(source_dir, member)
        parsed = [r for shard, n, row in rows if (r := _parse(shard, n, row, member))]
        experts = (
            _h5_experts(repo_root, member, parsed) if member.config == METAWORLD_CONFIG else set()
        )
        if member.config in DEMO_CONFIGS:
            continue
        for r in parsed:
            if r.quality in DROPPED_LABELS or (r.shard, r.n) in experts:
                continue
            if names_outcome(r.task):
                raise SourceFormatError(
                    r.shard,
                    f"row {r.n} ({r.frames}): task {r.task!r} names an outcome; not an instruction",
                )
            where = f"{r.shard}: row {r.n}"
            video = resolve_inside(repo_root, r.frames, "frames", where)
            require_regular_file(video, f"video of row {r.n} of {r.shard.name}")
            rel = Path(os.path.relpath(video, os.path.normpath(repo_root))).as_posix()
            row_id = r.row.get("id")
            yield Candidate(
                subset=SUBSET,
                source_key=f"{member.simulator}/{digest(f'{member.repo}/{rel}')}",
                instruction=r.task,
                label=QUALITY_LABELS[r.quality],
                raw_label=str(r.row["quality_label"]),
                task=r.task,
                robot=member.robot,
                split=SPLIT,
                episode_id=row_id if isinstance(row_id, str) and row_id else "",
                views=(
                    View(
                        "third_person",
                        "fixed",
                        "video",
                        camera=member.camera,
                        video=FileMedia(video),
                    ),
                ),
                attributes={
                    "simulator": member.simulator,
                    "data_source": member.config,
                    "repo": member.repo,
                    "frames": rel,
                    "task": r.task,
                    "partial_success": _number(r.row.get("partial_success")),
                    "id": row_id if isinstance(row_id, str) else None,
                },
            )


def _number(value: Any) -> float | None:
    """``partial_success`` as provenance: a finite number, else None (it labels nothing here)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)

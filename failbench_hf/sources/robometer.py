"""RoboMeter OOD (robometer2026): held-out real-robot clips labelled success / suboptimal / failure.

Release read here: the Hub dataset ``robometer/rbm-1m-ood`` (the project page's "OOD Eval Data").
Two states of its layout are described (dossier); both are accepted::

    robometer/                                   per-source export (third-party loaders' view)
      export_summary.json
      train/<source_folder>/metadata.parquet     file_name, quality_label, id, task, data_source,
      train/<source_folder>/video_*.mp4          is_robot (string), partial_success (string)

    robometer/                                   indexed export (its meta/info.json)
      meta/info.json                             "metadata_path": "train/metadata.parquet",
      train/metadata.parquet                     "video_path": "{split}/{file_name}"
      train/<file_name>

The indexed layout is read when ``meta/info.json`` names a ``metadata_path`` (its ``video_path``
must be ``{split}/{file_name}``) or ``train/metadata.parquet`` exists; otherwise the per-source
one. ``file_name`` is resolved against the source folder first, then against ``train/``. The source
folder (per-source layout) or ``data_source`` (indexed layout) names the rig; both the export's
folder names and the canonical RBM dataset names are recognised (:data:`RIGS`). The non-eval
extras shipped beside the six eval rigs (:data:`EXTRAS`: wrist twin, clutter, human, paired,
rewind) are skipped; any other folder or source is an error, so a changed release is noticed.

Label mapping and filters (appendix A), each written once below:

* ``success`` / ``successful`` -> success, ``failure`` -> failure, ``suboptimal`` (the paper's
  "partial progress") is dropped; any other value is an error naming the file and the row.
* The MIT Franka rows come twice, once per camera (``ext`` and ``wrist``, same task and label):
  the wrist copies are dropped. Robometer's MIT loader gives every camera file its own episode
  index (``<config>/shard_XXXX/episode_XXXXXX/<task>_{ext,wrist}.mp4``, the ``ext`` file first)
  and writes the table with ``imap_unordered`` on 4 workers, and the export renames the clips
  ``video_*.mp4`` and keeps only ``file_name`` / ``quality_label`` / ``id`` / ``task`` /
  ``data_source`` / ``is_robot`` / ``partial_success``: neither row order nor ``file_name`` tells
  the copies apart. The camera is read from the RBM table the export was made from, the Hub
  repo ``jesbu1/rfm_new_mit_franka_rfm`` (its parquet files, with ``id`` and the ``frames`` path
  that names the camera), downloaded beside ``train/`` as :data:`RBM_MIT_FOLDER`, and joined to
  the export's rows on ``id``. A row that itself carries such a path (a column of
  :data:`_VIEW_COLUMNS`, as an export that kept ``frames`` would) is read from it. Where the
  path also carries ``episode_<n>``, each wrist row must sit at the index after an ``ext`` row
  of the same task and label (a pair that disagrees is an error). An MIT row whose camera is
  found neither way is an error saying what to download, never a guess from row order. (The
  ``_nowrist`` twin cannot serve: it is another conversion, so its ``id`` UUIDs are its own.)
* The one rig with a moving camera is dropped. The paper does not name it and no source documents
  it; :data:`MOVING_CAMERA_RIG` is INFERRED to be USC xArm (its loader falls back to the
  ``hand_rgb`` wrist camera, and dropping it brings the failure count closest to the paper's 111).

A ``task`` that spells an outcome word (success / suboptimal / failure) is an error: the USC
Koch tasks come from repo names that carry the tier, and must not reach a detector with it.

View: the one remaining video per row is a fixed external camera (:data:`RIG_CAMERAS` records the
camera each rig's loader took). Instruction: ``task``. Key: the video's path under ``train/``
(the ``id`` UUID is regenerated at every conversion).

Paths: ``file_name`` and ``meta/info.json``'s ``metadata_path`` go through ``resolve_inside``
(nothing outside the source folder; a Hub snapshot's symlinked blobs stay readable) and each clip
through ``require_regular_file`` (a FIFO, device or a name too long for the file system is an
error naming the row, not a hang or a traceback).

Evidence:

* the per-source export ``train/<source>/metadata.parquet`` + ``video_*.mp4``, the six eval
  folders and their RBM names, string ``is_robot`` / ``partial_success``: a third-party loader of
  the real export (find_string id 63293090299) and ``export_summary.json`` counts (dossier group 2)
  [confirmed]; the indexed ``meta/info.json`` (``metadata_path``, ``video_path``
  ``{split}/{file_name}``): dossier group 2 [confirmed from the Hub page snapshot];
* MIT copies: robometer/robometer@c7f38e2 ``dataset_upload/dataset_loaders/new_mit_franka_loader.py``
  (one episode index per ``<ts>_{ext,wrist}.mp4`` file, ext before wrist in sorted order,
  ``<task>_{view}.mp4`` under ``shard_XXXX/episode_XXXXXX/``, ``imap_unordered`` on the worker
  pool) [confirmed, read]; the export's columns: its own loader of the real export reads
  ``file_name`` / ``video_file_name``, ``id``, ``task`` / ``language_instruction``,
  ``is_robot``, ``quality_label``, ``partial_success`` and nothing naming a camera (third-party
  id 63293090299) and the indexed ``meta/info.json`` lists the same features [confirmed: no
  camera column]; that the export kept the RBM table's ``id`` for each row (so the join finds
  it): [GUESS; the RBM ids are made per conversion, and a mismatch is an error saying so];
* label spellings ``success`` (export) / ``successful`` (RBM repos) and the tiers: the loaders
  and the export (dossier group 2) [confirmed];
* the moving-camera rig (:data:`MOVING_CAMERA_RIG`): [GUESS, see above].
"""

from __future__ import annotations

import os
import re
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
    is_regular_file,
    names_outcome,
    read_json_object,
    read_table,
    require_regular_file,
    resolve_inside,
    unrecognised,
)

SUBSET = "robometer"
SPLIT = "train"  # the export's only split; it holds the OOD eval clips

# The one label mapping of this source; labels absent here but in DROPPED_LABELS are filtered.
QUALITY_LABELS: Mapping[str, int] = {"success": 1, "successful": 1, "failure": 0}
DROPPED_LABELS: frozenset[str] = frozenset({"suboptimal"})


@dataclass(frozen=True)
class Rig:
    """One OOD rig: its export folder, its canonical RBM dataset name, robot and camera."""

    folder: str
    rbm_name: str
    robot: str
    camera: str


RIGS: Mapping[str, Rig] = {
    r.folder: r
    for r in (
        Rig("usc_trossen", "usc_trossen", "Trossen AI", "undocumented"),
        Rig("mit_franka", "rfm_new_mit_franka_rfm", "Franka", "ext"),
        Rig("utd_so101", "utd_so101_clean_policy_ranking_top", "SO-101", "top"),
        Rig("usc_xarm", "usc_xarm_policy_ranking", "xArm", "f1421749_rgb"),
        Rig("usc_franka", "usc_franka_policy_ranking", "Franka", "camera_south_color"),
        Rig("usc_koch", "usc_koch_p_ranking_all", "Koch", "observation.images.top"),
    )
}
RIG_CAMERAS: Mapping[str, str] = {k: r.camera for k, r in RIGS.items()}
_RIG_BY_NAME: Mapping[str, str] = {
    **{r.folder: k for k, r in RIGS.items()},
    **{r.rbm_name: k for k, r in RIGS.items()},
}
EXTRAS: frozenset[str] = frozenset(
    {
        "utd_so101_wrist",
        "usc_koch_paired",
        "utd_so101_clutter",
        "utd_so101_human",
        "usc_koch_rewind_og",
    }
)

# Filters (appendix A): the rig whose wrist duplicates are dropped, and the moving-camera rig.
WRIST_DUPLICATE_RIG = "mit_franka"
MOVING_CAMERA_RIG = "usc_xarm"  # INFERRED, see the module docstring

_VIEW_COLUMNS = ("frames", "original_path", "source_path", "video_file_name", "file_name")
# The RBM repo of the MIT rig (Hub jesbu1/rfm_new_mit_franka_rfm), downloaded beside train/: its
# parquet tables map each row's id to the converter's <task>_{ext,wrist}.mp4 path.
RBM_MIT_REPO = "jesbu1/rfm_new_mit_franka_rfm"
RBM_MIT_FOLDER = "rfm_new_mit_franka_rfm"
_VIEW_TOKEN_RE = re.compile(r"(?:^|[/_.\-])(ext|wrist)(?:[/_.\-]|$)")
_EPISODE_RE = re.compile(r"(?:^|/)episode_(\d+)(?:/|$)")
_REQUIRED = ("file_name", "quality_label", "task")
# The indexed layout's video template: file_name is relative to the split folder.
_VIDEO_PATH = "{split}/{file_name}"


def _read_table(path: Path) -> list[dict[str, Any]]:
    return read_table(path, _REQUIRED, "metadata file")


def _indexed_metadata(source_dir: Path) -> Path | None:
    """The indexed layout's metadata table: ``meta/info.json``'s ``metadata_path``, if any."""
    info_path = source_dir / "meta" / "info.json"
    if info_path.is_file():
        info = read_json_object(info_path, "meta/info.json")
        if "metadata_path" in info:
            if info.get("video_path", _VIDEO_PATH) != _VIDEO_PATH:
                raise SourceFormatError(
                    info_path, f"video_path {info['video_path']!r}: expected {_VIDEO_PATH!r}"
                )
            named = info["metadata_path"]
            if not isinstance(named, str):
                raise SourceFormatError(info_path, f"metadata_path {named!r:.60} is not a path")
            path = resolve_inside(source_dir, named, "metadata_path", info_path)
            require_regular_file(path, "metadata file named by meta/info.json")
            return path
    fallback = source_dir / SPLIT / "metadata.parquet"
    return fallback if fallback.is_file() else None


def _tables(source_dir: Path) -> Iterator[tuple[str, Path, Path, list[dict[str, Any]]]]:
    """(rig, metadata path, folder file names are relative to, rows) per rig, in rig order."""
    train = source_dir / SPLIT
    indexed = _indexed_metadata(source_dir)
    if indexed is not None:
        rows = _read_table(indexed)
        by_rig: dict[str, list[dict[str, Any]]] = {}
        for n, row in enumerate(rows):
            source = str(row.get("data_source") or "")
            if source in EXTRAS:
                continue
            if source not in _RIG_BY_NAME:
                unrecognised(
                    f"{indexed}: row {n} ({row['file_name']})",
                    "data_source",
                    source,
                    {*_RIG_BY_NAME, *EXTRAS},
                )
                continue
            by_rig.setdefault(_RIG_BY_NAME[source], []).append(row)
        for rig in RIGS:
            if rig in by_rig:
                yield rig, indexed, train, by_rig[rig]
        return
    if not train.is_dir():
        raise SourceFormatError(
            source_dir, "expected train/<source>/metadata.parquet or train/metadata.parquet"
        )
    folders = sorted(p for p in train.iterdir() if p.is_dir())
    for p in folders:
        if p.name not in _RIG_BY_NAME and p.name not in EXTRAS:
            unrecognised(p, "source folder", p.name, {*RIGS, *EXTRAS})
    eval_folders = [p for p in folders if p.name in _RIG_BY_NAME]
    if not eval_folders:
        raise SourceFormatError(train, f"expected the eval source folders {', '.join(RIGS)}")
    for folder in eval_folders:
        path = folder / "metadata.parquet"
        yield _RIG_BY_NAME[folder.name], path, folder, _read_table(path)


def _view_token(row: Mapping[str, Any]) -> tuple[str, int | None] | None:
    """(camera, converter episode index or None) from the first column naming the camera."""
    for column in _VIEW_COLUMNS:
        value = row.get(column)
        if isinstance(value, str) and (m := _VIEW_TOKEN_RE.search(value.replace("\\", "/"))):
            e = _EPISODE_RE.search(value.replace("\\", "/"))
            return m.group(1), int(e.group(1)) if e else None
    return None


def rbm_mit_frames(source_dir: Path) -> dict[str, str] | None:
    """``id`` -> ``frames`` path of the MIT rig's RBM table (:data:`RBM_MIT_FOLDER`), or None
    when that folder is absent."""
    folder = source_dir / RBM_MIT_FOLDER
    if not folder.is_dir():
        return None
    tables = sorted(p for p in folder.rglob("*.parquet") if is_regular_file(p))
    if not tables:
        raise SourceFormatError(
            folder, f"holds no parquet table: expected the {RBM_MIT_REPO} dataset's files"
        )
    out: dict[str, str] = {}
    for table in tables:
        for n, row in enumerate(read_table(table, ("id", "frames"), "RBM table")):
            at = f"{table}: row {n}"
            uid = _values.text(row["id"], "id", at)
            frames = _values.text(row["frames"], "frames", at, max_len=1024)
            if out.setdefault(uid, frames) != frames:
                raise SourceFormatError(at, f"id {uid!r} names two different frames paths")
    return out


def _external_rows(
    path: Path, rows: list[dict[str, Any]], rbm: Mapping[str, str] | None
) -> list[tuple[int, dict[str, Any]]]:
    """The MIT rows without their wrist copies (see the module docstring)."""
    tokens = []
    for r in rows:
        token = _view_token(r)
        if token is None and rbm is not None and str(r.get("id")) in rbm:
            token = _view_token({"frames": rbm[str(r.get("id"))]})
        tokens.append(token)
    unmarked = [n for n, t in enumerate(tokens) if t is None]
    if unmarked:
        first = rows[unmarked[0]]
        if rbm is None:
            why = (
                f"and {RBM_MIT_FOLDER}/ (the RBM repo {RBM_MIT_REPO}, whose 'frames' paths name "
                f"the camera of each id) is not beside train/: download it there"
            )
        else:
            why = (
                f"and their ids are not in {RBM_MIT_FOLDER}/ (the export's ids are not the RBM "
                "repo's, or another revision was downloaded)"
            )
        raise SourceFormatError(
            path,
            f"{len(unmarked)} of {len(rows)} MIT Franka rows (first: row {unmarked[0]}, "
            f"{first.get('file_name')!r}, id {first.get('id')!r}) carry no camera: the wrist "
            f"copies must be dropped, no column among {', '.join(_VIEW_COLUMNS)} names the "
            f"converter's <task>_ext.mp4 / <task>_wrist.mp4 path, {why}; row order cannot pair "
            "them (the table is written by imap_unordered)",
        )
    by_index = {t[1]: (n, rows[n]) for n, t in enumerate(tokens) if t and t[1] is not None}
    for n, t in enumerate(tokens):
        if t and t[0] == "wrist" and t[1] is not None and (t[1] - 1) in by_index:
            m, twin = by_index[t[1] - 1]
            if tokens[m][0] != "ext":
                continue
            a, b = twin, rows[n]
            if (a["task"], a["quality_label"]) != (b["task"], b["quality_label"]):
                raise SourceFormatError(
                    path,
                    f"rows {m} and {n} (episodes {t[1] - 1} and {t[1]}) should be the ext and "
                    "wrist copies of one trajectory but differ in task or quality_label",
                )
    return [
        (n, r) for n, (r, t) in enumerate(zip(rows, tokens, strict=True)) if t and t[0] == "ext"
    ]


def _video(path: Path, n: int, base: Path, train: Path, file_name: str) -> Path:
    """The row's clip: ``file_name`` under its source folder, else under ``train/``."""
    where = f"{path}: row {n}"
    tried = [resolve_inside(base, file_name, "file_name", where)]
    if base != train:
        tried.append(resolve_inside(train, file_name, "file_name", where))
    video = next((p for p in tried if is_regular_file(p)), tried[0])
    require_regular_file(video, f"video file of row {n} of {path.name}")
    return video


def read(source_dir: Path) -> Iterator[Candidate]:
    """The binary-labelled OOD clips of the five fixed-camera rigs, one external view each."""
    source_dir = Path(source_dir)
    train = source_dir / "train"
    for rig, path, base, rows in _tables(source_dir):
        unknown: set[int] = set()  # rows of an unrecognised quality_label (`sources check`)
        for n, row in enumerate(rows):
            at = f"{path}: row {n}"
            _values.text(row["file_name"], "file_name", at, max_len=1024)
            _values.text(row["task"], "task", at)
            quality = _values.text(row["quality_label"], "quality_label", at).lower()
            if quality not in QUALITY_LABELS and quality not in DROPPED_LABELS:
                unrecognised(
                    f"{at} ({row['file_name']})",
                    "quality_label",
                    row["quality_label"],
                    {*QUALITY_LABELS, *DROPPED_LABELS},
                )
                unknown.add(n)
        if rig == MOVING_CAMERA_RIG:
            continue
        if rig == WRIST_DUPLICATE_RIG:
            rbm = rbm_mit_frames(source_dir)
            kept = _external_rows(path, rows, rbm)
        else:
            kept = list(enumerate(rows))
        for n, row in kept:
            quality = str(row["quality_label"]).strip().lower()
            if quality in DROPPED_LABELS or n in unknown:
                continue
            file_name = str(row["file_name"])
            video = _video(path, n, base, train, file_name)
            rel = Path(os.path.relpath(video, os.path.normpath(train)))
            if rel.parts[:1] == ("..",):
                raise SourceFormatError(
                    path, f"row {n}: file_name {file_name!r} points outside {train}"
                )
            key = rel.as_posix()
            task = " ".join(str(row["task"]).split())
            if names_outcome(task):
                raise SourceFormatError(
                    path,
                    f"row {n} ({file_name}): task {task!r} names an outcome; not an instruction",
                )
            yield Candidate(
                subset=SUBSET,
                source_key=key,
                instruction=task,
                label=QUALITY_LABELS[quality],
                raw_label=str(row["quality_label"]),
                task=task,
                robot=RIGS[rig].robot,
                split=SPLIT,
                episode_id=str(row.get("id") or key),
                views=(
                    View(
                        "external",
                        "fixed",
                        "video",
                        camera=RIGS[rig].camera,
                        video=FileMedia(video),
                    ),
                ),
                attributes={
                    "rig": rig,
                    "data_source": str(row.get("data_source") or RIGS[rig].rbm_name),
                    "task": task,
                    "partial_success": row.get("partial_success"),
                    "is_robot": row.get("is_robot"),
                    "id": row.get("id"),
                },
            )

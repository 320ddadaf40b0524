"""A user's episodes (read by :mod:`.inputs`) written as a dataset folder in FailBench's row
schema.

Why a dataset folder: ``failbench judge`` runs the detector through the very runner
``failbench eval`` uses (:func:`failbench_hf.eval.runner.run_eval`), and that runner opens a
dataset folder with its own loader, fingerprints its content and checks every saved record
against it. Writing the user's episodes in the row schema lets all of that apply unchanged
(resume, run lock, failures never recorded as answers, shards), and lets ``failbench browse``
open a judged run the way it opens any other. The folder is marked as not FailBench: every row
is in the subset :data:`USER_SUBSET`, which is not in the 14-subset registry, so
:func:`failbench_hf.schema.validate_row` refuses such a row and no FailBench task selects it
(``failbench judge`` runs the task's protocol on it with the task's ``subsets`` replaced by this
one, in memory). A row whose episode has no label has label ``-1`` (``datasets.ClassLabel``'s
"no label").

The folder holds rows only, no media: each video view is a reference to the user's file
(its path, the episode's time range of it, its frame count and the digest of the packets that
range reads; :mod:`failbench_hf.media.reference`), which the runner reads in place by seeking,
inside the inputs the user named (``failbench judge`` hands it those folders as
``reference_roots``; ``failbench eval`` refuses a dataset whose rows reference files, and a
reference outside the roots is an error, so a folder on disk cannot make the runner read
anything else). Nothing is re-encoded or copied; the detector sees the user's own frames.

The folder lives in the cache (``$FAILBENCH_CACHE/judge/<key>``), keyed by its rows' content
(with the digests, so a video edited in place, even to the same size, gives new rows, a new
folder and a new content fingerprint, which the runner refuses to resume an old run into). The
rows are remade on every judge run (demuxing the ranges, no decoding); a folder is written once
per content. Folders no run will read again are pruned (:func:`prune`: another format, an older
version of the same inputs, or unused for :data:`UNUSED_DAYS` days).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .inputs import NO_LABEL, USER_SUBSET, Episode, JudgeInputError, check_unique, map_views

_FORMAT = 2  # bump when the folder's layout or row content changes
#: The marker file of a folder of judged episodes: what it was made from.
MARKER = "judge-episodes.json"
BATCH = 32  # episodes per parquet file of the folder
#: A folder of judged episodes no judge has used for this long is pruned (see :func:`prune`).
UNUSED_DAYS = 30


# --- the rows ----------------------------------------------------------------------------------


def features() -> Any:
    """FailBench's row features plus ``references``: each video view's reference to the
    user's file (camera, path, time range, frame count, digest;
    :mod:`failbench_hf.media.reference`). ``videos`` and ``frames`` stay empty: the folder
    holds no media."""
    import datasets

    from ..schema import FEATURES

    ref = {
        "camera": datasets.Value("string"),
        "path": datasets.Value("string"),
        "start_s": datasets.Value("float64"),
        "end_s": datasets.Value("float64"),
        "frames": datasets.Value("int64"),
        "digest": datasets.Value("string"),
    }
    # The frames column stays empty; declared undecoded, the runner need not cast it so
    # (eval.dataset.frames_undecoded).
    frames = datasets.List({**FEATURES["frames"].feature, "image": datasets.Image(decode=False)})
    return datasets.Features({**FEATURES, "frames": frames, "references": datasets.List(ref)})


def reference_roots(episodes: Sequence[Episode]) -> list[Path]:
    """The folders the episodes' references may point into: the inputs the user named (a
    LeRobot folder, a Hub snapshot, a table's folder), each an episode's ``root``."""
    roots = {Path(e.root).resolve() for e in episodes if e.root is not None}
    return sorted(roots)


def _label(e: Episode, key: str) -> str:
    return f"episode {e.episode_id!r} ({e.where}): camera {key!r}"


def _resolve(e: Episode, key: str) -> Any:
    """Camera ``key``'s clip as a checked :class:`~failbench_hf.media.reference.VideoRange`:
    a regular file inside the episode's input (the runner checks the same again)."""
    from ..media import MediaError
    from ..media.reference import resolve_reference

    clip = e.cameras[key]
    if e.root is None:
        raise JudgeInputError(f"{_label(e, key)}: the episode names no input folder (root)")
    entry = {"path": str(Path(clip.path).absolute()), "start_s": clip.start_s, "end_s": clip.end_s}
    try:
        return resolve_reference(entry, [Path(e.root)], name=_label(e, key))
    except MediaError as exc:
        raise JudgeInputError(str(exc)) from None


def reference_entry(e: Episode, key: str) -> dict[str, Any]:
    """Camera ``key`` of ``e`` as a ``references`` entry: where its frames lie, how many, and
    the digest of the packets its range reads (demuxed, not decoded:
    :func:`~failbench_hf.media.reference.index_range`)."""
    from ..media import MediaError
    from ..media.reference import index_range

    ref = _resolve(e, key)
    try:
        index = index_range(ref, name=_label(e, key))
    except MediaError as exc:
        raise JudgeInputError(str(exc)) from None
    if len(index.pts) < 1:
        raise JudgeInputError(f"{_label(e, key)}: has no frames in {ref.describe()}")
    return {
        "camera": key,
        "path": str(ref.path),
        "start_s": ref.start_s,
        "end_s": ref.end_s,
        "frames": int(len(index.pts)),
        "digest": index.digest,
    }


def episode_row(e: Episode, cameras: Mapping[str, str] | None) -> dict[str, Any]:
    """One episode as a row of FailBench's schema, in the user subset, its videos given as
    references to the user's files (nothing copied, nothing re-encoded)."""
    triples = map_views(e, cameras)
    references = [reference_entry(e, key) for key, _, _ in triples]
    extra = {"policy": e.policy, "cameras": {t[1]: t[0] for t in triples}, **e.extra}
    return {
        "sample_id": e.episode_id,
        "subset": USER_SUBSET,
        "instruction": e.instruction,
        "label": NO_LABEL if e.label is None else int(e.label),
        "views": [{"name": n, "role": r, "media": "video"} for _, n, r in triples],
        "videos": [],
        "frames": [],
        "references": references,
        "provenance": {
            "source_dataset": e.source,
            "source_split": "",
            "episode_id": e.episode_id,
            "raw_label": None if e.label is None else str(e.label),
            "task": e.task or e.instruction,
            "robot": str(e.extra.get("robot_type") or ""),
            "failure_type": None,
            "failure_origin": USER_SUBSET,
            "rollout_generation": USER_SUBSET,
            "domain": USER_SUBSET,
            "extra": json.dumps(extra, sort_keys=True, default=str),
        },
    }


def episode_rows(
    episodes: Sequence[Episode],
    cameras: Mapping[str, str] | None,
    progress: Callable[[Iterable[Episode]], Iterable[Episode]] | None = None,
) -> list[dict[str, Any]]:
    """Every episode's row. The cheap checks (cameras, files inside the inputs) run for all
    episodes before any file is demuxed, so a bad input is named at once."""
    from concurrent.futures import ThreadPoolExecutor

    check_unique(episodes)
    for e in episodes:
        for key, _, _ in map_views(e, cameras):
            _resolve(e, key)
    # Two at a time: demuxing and hashing run outside the GIL, as the runner's prefetch does.
    with ThreadPoolExecutor(max_workers=2) as pool:
        made = pool.map(lambda e: episode_row(e, cameras), episodes)
        return list((progress or iter)(made))


def folder_key(rows: Sequence[Mapping[str, Any]], split: str) -> str:
    """The rows' content, hashed (with each reference's digest, so an edited video is a new
    key): a rerun on unchanged input reuses the folder, a changed one makes a new one."""
    parts: list[Any] = [_FORMAT, split, list(rows)]
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:24]


def origin_key(episodes: Sequence[Episode], cameras: Mapping[str, str] | None, split: str) -> str:
    """Which inputs a folder was made from, whatever their content: the episodes' sources, the
    camera map and the split. Folders of one origin with other content are older versions."""
    sources = sorted({e.source for e in episodes})
    parts = [split, sorted((cameras or {}).items()), sources]
    return hashlib.sha256(json.dumps(parts, default=str).encode()).hexdigest()[:24]


def prune(root: Path, keep: Path, origin: str, input_key: str) -> list[Path]:
    """Remove the folders of judged episodes under ``root`` that no run will read again;
    returns them. The rule: a folder of another format; a folder of the same ``origin``
    whose whole input is not ``input_key`` (the inputs changed since: an older version; the
    shards of the current input share it and are kept); a folder no judge has used for
    :data:`UNUSED_DAYS` (its marker is touched on each use). Crashed writers' staging folders
    go by the staged folder's one rule (marker and lock: :meth:`StagedFolder.clean_leftovers`),
    and a folder is removed by it too (its own files only, never one someone is writing)."""
    import time

    now = time.time()
    removed: list[Path] = []
    children: list[Path] = []
    with contextlib.suppress(OSError):
        children = list(root.iterdir())
    for child in children:
        if child == keep or not child.is_dir() or child.is_symlink():
            continue
        marker = child / MARKER
        try:
            meta = json.loads(marker.read_text(encoding="utf-8"))
            stale = (
                meta.get("format") != _FORMAT
                or (meta.get("origin") == origin and meta.get("input") != input_key)
                or now - marker.stat().st_mtime > UNUSED_DAYS * 86400
            )
        except (OSError, ValueError, AttributeError):
            continue  # not a folder of judged episodes, or another process's being written
        if stale and _staged(child).remove(child):
            removed.append(child)
    return removed + _staged(keep).clean_leftovers(prefix="")


def _staged(target: Path) -> Any:
    from ..atomic import StagedFolder

    return StagedFolder(target, "judge-episodes", command="failbench judge", flag="episode folder")


def write_dataset(
    rows: Sequence[Mapping[str, Any]],
    split: str,
    root: Path,
    *,
    input_key: str = "",
    origin: str = "",
    roots: Sequence[Path] = (),
) -> Path:
    """The rows (:func:`episode_rows`) as a FailBench-schema dataset folder under ``root``,
    named by their content (made once; built in a staging folder and renamed into place, so a
    reader never sees half of one), then the folders no run will read again pruned
    (:func:`prune`). ``input_key`` is the whole input's key (all shards), ``origin`` the
    inputs' (:func:`origin_key`), ``roots`` the folders its references point into
    (:func:`reference_roots`), recorded for :func:`recorded_roots`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    target = root / folder_key(rows, split)
    input_key = input_key or target.name
    if (target / MARKER).is_file():
        with contextlib.suppress(OSError):
            os.utime(target / MARKER)  # in use: not pruned as unused
        prune(root, target, origin, input_key)
        return target
    from ..atomic import FolderRefused, write_bytes_atomic, write_text_atomic

    # Serialised with pyarrow under the features' schema (which carries them as datasets reads
    # them back): datasets' from_list would hash every batch to fingerprint it, for nothing.
    # The folder is a cache, made again from the user's inputs: its files are not fsynced.
    schema = features().arrow_schema
    staging = _staged(target)  # beside the target, marked, locked, swapped in
    try:
        with staging:
            staged = staging.path
            (staged / "data").mkdir(parents=True)
            starts = range(0, len(rows), BATCH)
            for i, start in enumerate(starts):
                buffer = pa.BufferOutputStream()
                table = pa.Table.from_pylist(list(rows[start : start + BATCH]), schema=schema)
                pq.write_table(table, buffer)
                name = f"{split}-{i:05d}-of-{len(starts):05d}.parquet"
                data = buffer.getvalue().to_pybytes()
                write_bytes_atomic(staged / "data" / name, data, durable=False)
            meta = {
                "format": _FORMAT,
                "episodes": len(rows),
                # The whole input (all shards): shards of one judged run share it.
                "input": input_key,
                "origin": origin,
                # The inputs the user named, inside which the rows' references lie: what
                # `failbench browse` may read the clips from (recorded_roots).
                "roots": [str(Path(r).resolve()) for r in roots],
            }
            write_text_atomic(staged / MARKER, json.dumps(meta), durable=False)
            # Another process made the same folder meanwhile: its copy is kept, ours dropped.
            staging.commit(keep_existing=True)
    except FolderRefused as exc:  # a folder in the cache that no judge wrote
        raise JudgeInputError(f"{exc} (in the cache: remove it)") from None
    prune(root, target, origin, input_key)
    return target


def recorded_roots(folder: str | os.PathLike[str]) -> list[Path]:
    """The input folders :func:`write_dataset` recorded for a folder of judged episodes (none
    for any other folder): the only places a reader other than the judge run itself (``failbench
    browse``) resolves the rows' references in."""
    try:
        meta = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    roots = meta.get("roots") if isinstance(meta, dict) else None
    if not isinstance(roots, list):
        return []
    return [Path(r) for r in roots if isinstance(r, str) and Path(r).is_absolute()]


def is_user_dataset(location: str | os.PathLike[str]) -> bool:
    """Whether a dataset folder is one :func:`write_dataset` made (the judge's marker file)."""
    return (Path(location) / MARKER).is_file()

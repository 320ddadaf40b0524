"""The dataset a run evaluates: shards, opening a dataset, its content fingerprint, selection.

* Shards: ``--shard i/n`` (:func:`parse_shard`), the ranks of ``accelerate launch`` /
  ``torchrun`` (:func:`shard_from_env`), and the split itself (:func:`in_shard`, a hash of the
  sample_id, so shards never depend on order or ``--limit``).
* Opening: ``--dataset`` (``mini``, a folder or a Hub id) is resolved before anything is loaded
  (:func:`resolve_dataset`; offline, a Hub id is read from the Hugging Face cache), then opened
  for the task's split with its index columns read (:func:`open_dataset` -> :class:`DatasetHandle`);
  a local folder is cached by the bytes of its files, never by their times (:func:`_cache_by_bytes`).
  ``mini`` is made by the builder, which eval does not import: the layer above both registers
  its maker (:func:`register_dataset_maker`, from :mod:`failbench_hf.named_datasets`).
* The fingerprint: a digest of everything a detector is shown and scored on
  (:func:`content_fingerprint`), recorded in ``config.json`` so a run is never resumed on other
  data.
* Selection: the task's samples in dataset order (:func:`select_samples`): the one rule the
  runner, the join of answers to labels and the browser use.

:class:`RunError` is defined here, the lowest module that raises it; the run folder
(:mod:`.rundir`) and the loop (:mod:`.runner`) raise the same error.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import sys
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from ..atomic import write_json_atomic
from .tasks import TaskConfig


class RunError(RuntimeError):
    """A run that cannot start or continue; the message says why and what to do."""


# --- datasets the package makes itself ----------------------------------------------------------

#: ``--dataset`` names of datasets the package makes itself -> the function that gives the folder,
#: making it on first use. Filled by :func:`failbench_hf.named_datasets.register` (above eval and
#: the builder), which the ``failbench`` command and the package's entry points call.
_MAKERS: dict[str, Callable[[], Path]] = {}


def register_dataset_maker(name: str, make: Callable[[], Path]) -> None:
    """Let ``--dataset name`` mean the folder ``make()`` gives (made on first use)."""
    _MAKERS[name] = make


def made_dataset(name: str) -> Path | None:
    """The folder of the dataset the package makes under ``name`` (made now if it is not yet),
    or None when ``name`` is no such dataset (a folder or a Hub id)."""
    make = _MAKERS.get(name)
    if make is not None:
        return make()
    if name == "mini":
        raise RunError(
            "--dataset mini: the embedded dataset is made by the builder; call"
            " failbench_hf.named_datasets.register() first (the failbench command and"
            " failbench_hf.evaluate, score and judge_episodes do)"
        )
    return None


# --- shards ------------------------------------------------------------------------------------


def parse_shard(spec: str | None) -> tuple[int, int] | None:
    """``"i/n"`` (0-based ``i``) -> ``(i, n)``; None stays None."""
    if spec is None:
        return None
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(spec))
    if not m:
        raise RunError(f"--shard {spec!r}: expected i/n, e.g. 0/4 (i counts from 0)")
    i, n = int(m.group(1)), int(m.group(2))
    if n < 1 or not 0 <= i < n:
        raise RunError(f"--shard {spec!r}: need 0 <= i < n")
    return i, n


def shard_from_env(env: Mapping[str, str] | None = None) -> tuple[int, int] | None:
    """The shard of this process under ``accelerate launch``/``torchrun`` (RANK, WORLD_SIZE)."""
    env = os.environ if env is None else env
    try:
        world = int(env.get("WORLD_SIZE", "1"))
        rank = int(env.get("RANK", env.get("LOCAL_RANK", "0")))
    except ValueError:
        return None
    if world <= 1:
        return None
    if not 0 <= rank < world:
        raise RunError(f"RANK={rank} is not in [0, WORLD_SIZE={world})")
    return rank, world


def in_shard(sample_id: str, shard: tuple[int, int] | None) -> bool:
    """Deterministic split by a hash of the sample_id (independent of order and --limit)."""
    if shard is None:
        return True
    i, n = shard
    h = int.from_bytes(hashlib.sha256(sample_id.encode("utf-8")).digest()[:8], "big")
    return h % n == i


# --- dataset -----------------------------------------------------------------------------------

# A Hub dataset id: ``owner/name`` (what FailBench and its forks are). Anything else that is
# not an existing folder is a path that does not exist.
_HUB_ID = re.compile(r"[A-Za-z0-9][\w.\-]*/[A-Za-z0-9][\w.\-]*")
_TRUE = {"1", "on", "yes", "true"}


@dataclass
class DatasetHandle:
    """An opened dataset split and the cheap index columns the runner selects with."""

    spec: str
    location: str
    dataset: Any
    sample_ids: list[str]
    subsets: list[str]
    labels: list[int]
    views: list[list[dict[str, Any]]]
    fingerprint: str
    #: The Hub commit a Hub dataset was loaded at (None for a local folder).
    revision: str | None = None
    #: Whether rows reference video files instead of holding them (``failbench judge``'s
    #: episodes, :mod:`failbench_hf.media.reference`): read only under explicit roots.
    references: bool = False


def _subset_config(location: str, task: TaskConfig, revision: str | None) -> str | None:
    """The dataset config of a one-subset task's subset, when the dataset declares one.

    FailBench has one config per subset besides ``default``; loading it reads (or downloads)
    that subset's shards only. A dataset without such configs (a bare parquet folder) is
    loaded whole and filtered by the ``subset`` column instead.
    """
    if len(task.subsets) != 1:
        return None
    import datasets

    try:
        names = datasets.get_dataset_config_names(location, revision=revision)
    except Exception:  # no card: the default config and the filter still work
        return None
    return task.subsets[0] if task.subsets[0] in names else None


def hub_offline() -> str | None:
    """The variable that puts the Hub libraries offline, if one is set (read now, not at
    import, so it is what the user's shell says)."""
    for name in ("HF_HUB_OFFLINE", "HF_DATASETS_OFFLINE"):
        if os.environ.get(name, "").strip().lower() in _TRUE:
            return name
    return None


def resolve_dataset(spec: str, revision: str | None) -> tuple[str, str | None]:
    """``--dataset`` -> ``(location, commit)``: a local folder (commit None), or a Hub id
    pinned to the commit ``revision`` (default ``main``) points at now.

    Decided before anything is loaded, so a mistake is named at once: a name that is not a
    folder and not ``owner/name`` is "no such folder" (``datasets`` would otherwise try the Hub,
    retry for half a minute and then quietly load a stale cached copy of some other folder that
    had the same name); a Hub id while the Hub is switched off is said so up front; a Hub id
    is loaded at a commit hash, which is recorded, so a later resume reads the same data.
    """
    made = made_dataset(spec)
    if made is not None:
        return str(made), None
    path = Path(spec).expanduser()
    if path.exists():
        if not path.is_dir():
            raise RunError(f"--dataset {spec}: {path} is a file; give the dataset's folder")
        return str(path), None
    if not _HUB_ID.fullmatch(spec):
        raise RunError(
            f"--dataset {spec}: no such folder ({path.absolute()}); a Hub dataset is named"
            " owner/name, the embedded one is 'mini'"
        )
    offline = hub_offline()
    if offline:
        cached = _cached_snapshot(spec, revision or "main")
        if cached is not None:
            return cached
        raise RunError(
            f"--dataset {spec}: not a folder here, and the Hub is switched off ({offline} is"
            f" set), so the Hub dataset {spec}@{revision or 'main'} cannot be resolved, and the"
            f" Hugging Face cache holds no download of it. Unset {offline}, or download it"
            " (hf download --repo-type dataset ...) and give its folder"
        )
    try:
        from huggingface_hub import HfApi

        info = HfApi().dataset_info(spec, revision=revision or "main", timeout=30)
    except Exception as exc:  # not found, gated, no network: say which, load nothing
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunError(
            f"--dataset {spec}: no folder of that name here ({path.absolute()}), and the Hub"
            f" dataset {spec}@{revision or 'main'} cannot be resolved ({reason[:300]})"
        ) from exc
    if not getattr(info, "sha", None):
        raise RunError(f"--dataset {spec}: the Hub gave no commit for revision {revision!r}")
    return spec, str(info.sha)


def _cached_snapshot(spec: str, revision: str) -> tuple[str, str] | None:
    """Offline: the Hub cache's complete download of ``spec`` at ``revision`` (the commit a
    ``snapshot_download`` made there, or that a branch name pointed at when it was made), as
    ``(folder, commit)``; None when the cache holds none. A snapshot holding only some of the
    files loads as fewer rows, whose content fingerprint differs, so it is never resumed into a
    run of the whole dataset."""
    from huggingface_hub import snapshot_download

    try:
        folder = Path(
            snapshot_download(spec, repo_type="dataset", revision=revision, local_files_only=True)
        )
    except Exception:  # not in the cache (LocalEntryNotFoundError) or an unreadable cache
        return None
    commit = folder.name
    if not re.fullmatch(r"[0-9a-f]{40}", commit) or not folder.is_dir():
        return None
    print(
        f"note: the Hub is switched off; --dataset {spec}@{revision} is read from the Hugging"
        f" Face cache, commit {commit} ({folder})",
        file=sys.stderr,
    )
    return str(folder), commit


def open_dataset(spec: str, task: TaskConfig) -> DatasetHandle:
    """Open ``spec`` (``mini``, a local directory or a Hub id) for ``task``'s split."""
    import datasets

    location, commit = resolve_dataset(spec, task.revision)
    kwargs: dict[str, Any] = {"split": task.split}
    if commit and not Path(location).is_dir():  # a cached snapshot is a folder at its commit
        kwargs["revision"] = commit
    name = task.dataset_name or _subset_config(location, task, commit)
    try:
        if Path(location).is_dir():
            kwargs["cache_dir"] = _cache_by_bytes(location, name)
        if name:
            ds = datasets.load_dataset(location, name, **kwargs)
        else:
            ds = datasets.load_dataset(location, **kwargs)
    except Exception as exc:  # datasets raises many kinds; name the dataset either way
        raise RunError(f"dataset {spec!r} ({location}): cannot be loaded ({exc})") from exc
    missing = [c for c in ("sample_id", "subset", "label", "views") if c not in ds.column_names]
    if missing:
        raise RunError(f"dataset {spec!r} ({location}): not FailBench rows, missing {missing}")
    index = ds.select_columns(["sample_id", "subset", "label", "views"])[:]
    # predictions.jsonl is keyed by sample_id: a repeated id would be asked twice and then
    # refused mid-run by the store, so it is refused here, before any request.
    repeated = sorted(sid for sid, n in Counter(index["sample_id"]).items() if n > 1)
    if repeated:
        raise RunError(
            f"dataset {spec!r} ({location}): sample_id not unique: {repeated[:5]}"
            + (f" and {len(repeated) - 5} more" if len(repeated) > 5 else "")
        )
    fingerprint = content_fingerprint(ds)
    references = "references" in ds.column_names and any(
        ds.select_columns(["references"]).with_format("arrow")[:]["references"].to_pylist()
    )
    return DatasetHandle(
        spec=spec,
        location=location,
        dataset=frames_undecoded(ds),
        sample_ids=list(index["sample_id"]),
        subsets=list(index["subset"]),
        labels=[int(x) for x in index["label"]],
        views=list(index["views"]),
        fingerprint=fingerprint,
        revision=commit,
        references=references,
    )


def _cache_by_bytes(location: str, name: str | None) -> str:
    """The ``cache_dir`` to load the local folder ``location`` with: a folder of datasets' own
    cache named by a SHA-256 of the files datasets reads from it (its data files, and the card
    whose YAML may declare its configs), so a cache is only ever reused for the same bytes.

    datasets keys a local folder's cache by its files' modification times (``mtime`` in
    ``data_files._get_single_origin_metadata``): a parquet edited in place within the file
    system's time resolution, or copied with its times kept (``cp -p``, ``rsync -t``), loaded
    the old rows. Each file's digest is memoised under its inode, size, mtime and ctime; the
    ctime changes with every write and cannot be set back, so an edit is always hashed again.
    """
    import datasets

    builder = datasets.load_dataset_builder(location, name)
    files = {str(Path(f)) for split in (builder.config.data_files or {}).values() for f in split}
    card = Path(location) / "README.md"
    if card.is_file():
        files.add(str(card))
    h = hashlib.sha256()
    for f in sorted(files):
        h.update(os.path.relpath(f, location).encode("utf-8") + b"\x00" + _file_digest(Path(f)))
    return str(Path(datasets.config.HF_DATASETS_CACHE) / "by-bytes" / h.hexdigest()[:32])


def _file_digest(path: Path) -> bytes:
    """SHA-256 of ``path``'s bytes, memoised under its (inode, size, mtime, ctime)."""
    from ..resources import cache_root

    st = path.stat()
    stamp = [str(path.resolve()), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]
    memo = (
        cache_root()
        / "file-digests"
        / (hashlib.sha256(json.dumps(stamp).encode("utf-8")).hexdigest()[:32] + ".json")
    )
    with contextlib.suppress(OSError, ValueError, KeyError):
        return bytes.fromhex(json.loads(memo.read_text(encoding="utf-8"))["sha256"])
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(1 << 22):
            h.update(chunk)
    with contextlib.suppress(OSError):
        # A cache (a damaged entry is read as a miss): no fsync.
        write_json_atomic(memo, {"sha256": h.hexdigest(), "stat": stamp}, durable=False)
    return h.digest()


def frames_undecoded(ds: Any) -> Any:
    """``ds`` with its ``frames`` images given as the ``{"bytes", "path"}`` the dataset holds,
    not decoded by ``datasets``: it would open a path-only entry itself (a FIFO hangs eval and
    browse, ``/etc/passwd`` is read). The readers decode the bytes by the one rule of what a
    row's media is (:func:`failbench_hf.media.held_media_bytes`). Only the feature's decode
    flag changes; the Arrow data is the same."""
    import datasets

    feature = ds.features.get("frames")
    inner = getattr(feature, "feature", None)
    if isinstance(inner, dict) and isinstance(inner.get("image"), datasets.Image):
        if inner["image"].decode:
            cast = {**inner, "image": datasets.Image(decode=False)}
            ds = ds.cast_column("frames", type(feature)(cast))
    return ds


# The scheme tag of a dataset fingerprint: content (ids, labels, text, media digests) hashed.
FINGERPRINT_SCHEME = "sha256-content"
# ``references``: a judged episode's references to the user's files, each with the digest of
# the packets its range reads (media.reference.index_range), so the fingerprint follows them.
_FINGERPRINT_COLUMNS = (
    "sample_id", "subset", "label", "instruction", "views", "videos", "frames", "references",
)  # fmt: skip


def content_fingerprint(ds: Any) -> str:
    """A digest of what a detector is shown and scored on: every row's id, subset, label,
    instruction, views, and a SHA-256 of each video's and frame's bytes (a judged episode's
    references, with the digest of what each reads, as they are).

    Ids and labels alone let a dataset whose instructions or clips changed resume into an old
    run. The media are read straight from Arrow, a few rows at a time (nothing is decoded, and
    memory stays flat); the result is cached per set of dataset cache files (name, size, mtime)
    so a rerun does not hash the media again.
    """
    key = _fingerprint_cache_key(ds)
    cached = _fingerprint_cache(key)
    if cached is not None and cached.exists():
        with contextlib.suppress(OSError, ValueError):
            value = json.loads(cached.read_text(encoding="utf-8"))["fingerprint"]
            if isinstance(value, str):
                return value
    columns = [c for c in _FINGERPRINT_COLUMNS if c in ds.column_names]
    h = hashlib.sha256()
    for batch in ds.select_columns(columns).with_format("arrow").iter(batch_size=16):
        for row in batch.to_pylist():
            media = row.pop("videos", None) or []
            frames = row.pop("frames", None) or []
            h.update(json.dumps(row, sort_keys=True, default=str).encode("utf-8"))
            for video in media:
                h.update(b"\x00v" + _blob_digest(video))
            for frame in frames:
                image = (frame or {}).get("image")
                where = json.dumps([frame.get("view"), frame.get("position")], default=str)
                h.update(b"\x00f" + where.encode("utf-8") + _blob_digest(image))
            h.update(b"\n")
    value = f"{FINGERPRINT_SCHEME}:{h.hexdigest()[:32]}:{len(ds)}"
    if cached is not None:
        with contextlib.suppress(OSError):
            write_json_atomic(
                cached, {"fingerprint": value, "cache_files": key}, durable=False
            )  # a cache (a damaged entry is read as a miss): no fsync
    return value


def _blob_digest(blob: Any) -> bytes:
    """SHA-256 of a Video/Image cell's bytes (its path when it holds no bytes)."""
    if not isinstance(blob, Mapping):
        return hashlib.sha256(repr(blob).encode("utf-8")).digest()
    data = blob.get("bytes")
    if data is None:
        return hashlib.sha256(b"path:" + str(blob.get("path")).encode("utf-8")).digest()
    return hashlib.sha256(data).digest()


def _fingerprint_cache_key(ds: Any) -> list[list[Any]] | None:
    files = []
    for entry in getattr(ds, "cache_files", None) or []:
        try:
            st = os.stat(entry["filename"])
        except (OSError, KeyError, TypeError):
            return None
        files.append([str(entry["filename"]), st.st_size, st.st_mtime_ns])
    return files or None


def _fingerprint_cache(key: list[list[Any]] | None) -> Path | None:
    if key is None:
        return None
    from ..resources import cache_root

    digest = hashlib.sha256(json.dumps([2, key]).encode("utf-8")).hexdigest()[:32]
    return cache_root() / "fingerprints" / f"{digest}.json"


# --- selection ---------------------------------------------------------------------------------


class ViewFilter(Protocol):
    """What selection asks of a solver: whether a row's views pass the task's view filter."""

    def keeps(self, views: Any) -> bool: ...


def select_samples(
    data: DatasetHandle,
    task: TaskConfig,
    solver: ViewFilter,
    shard: tuple[int, int] | None,
    limit: int | None,
) -> list[int]:
    """Row indices of the task's samples in dataset order: subsets, views, shard, then limit."""
    wanted = set(task.subsets)
    present = set(data.subsets)
    absent = [s for s in task.subsets if s not in present]
    if absent and len(absent) == len(task.subsets):
        raise RunError(
            f"dataset {data.spec!r} has no sample of the task's subsets {task.subsets}"
            f" (it holds {sorted(present)})"
        )
    if absent:
        print(f"note: dataset {data.spec!r} has no sample of {absent}", file=sys.stderr)
    picked = [
        i
        for i, (sid, sub) in enumerate(zip(data.sample_ids, data.subsets, strict=True))
        if sub in wanted and solver.keeps(data.views[i]) and in_shard(sid, shard)
    ]
    if limit is not None:
        picked = picked[: max(0, limit)]
    return picked

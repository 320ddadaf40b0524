"""The eval runner: a task's samples through a detector into a resumable run directory.

Run directory (DESIGN section 6)::

    RUN/config.json        detector, task, model args (secrets dropped), package version,
                           dataset fingerprint, shard: written atomically; a rerun into a run
                           that holds answers must match it
    RUN/predictions.jsonl  one line per finished sample (PredictionStore: append + fsync)
    RUN/failures.jsonl     requests that produced no answer (and samples whose media failed):
                           never answers, retried on the next run
    RUN/results.json       the score() dict over every finished sample, written atomically
    RUN/results.txt        the same as the paper-style table (what the run prints)

How a run goes:

1. The task and detector YAMLs are loaded and validated; ``--model-args`` override detector
   fields. The dataset is opened (``mini``, a directory or a Hub id) and its index columns only
   (ids, subsets, labels, views) are read to select the task's samples: the subsets, rows with a
   view left under the task's view filter, the shard (a hash of the sample_id, so shards never
   depend on order), then ``--limit``. Finished samples (already in ``predictions.jsonl``) are
   skipped and never requested again.
2. Media is prepared ahead of the model in a bounded prefetch: a thread pool with at most
   ``prefetch`` samples decoded and waiting, so memory stays flat whatever the dataset size.
3. Requests go to the backend in batches of ``backend.batch_size``; with ``concurrency > 1``
   that many batches are in flight at once (API backends). Each answer is parsed and appended as
   one record; a :class:`RequestFailure` goes to ``failures.jsonl`` instead.
4. ``results.json`` and a table are written from every finished sample. If any sample is still
   pending (a failed request or unreadable media), the run says how many and returns 1.

Secrets: keys that look like credentials (``api_key``, ``token``, ``secret``...) are dropped from
everything written, and error messages are scrubbed of the values of credential-like environment
variables and options before they reach a file or the terminal.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import sys
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..atomic import write_json_atomic, write_text_atomic
from ..media import MediaError
from ..scoring import score
from .backends.base import Backend, BackendError, ModelResponse, RequestFailure
from .backends.common import mask_url_credentials, url_credentials
from .predictions import (
    PREDICTIONS_FILE,
    PredictionRecord,
    PredictionStore,
    iter_numbered,
    iter_predictions,
    read_predictions,
)
from .runlock import RunFolderBusy, RunLock
from .solver import PreparedSample, Solver
from .tasks import (
    DetectorConfig,
    TaskConfig,
    TaskConfigError,
    TransformConfig,
    bundled_names,
    load_detector,
    load_task,
    load_yaml_with_includes,
)
from .transforms import LOCALIZATIONS_FILE, LocalizationStore, LocalizeCrop

CONFIG_FILE = "config.json"
FAILURES_FILE = "failures.jsonl"
RESULTS_FILE = "results.json"
TABLE_FILE = "results.txt"

# Keys whose values are credentials. "max_new_tokens" must not match: only a whole word
# "token" (optionally prefixed, e.g. "hf_token") counts.
_SECRET_KEY = re.compile(
    r"(?:.*[_\-.])?(?:api[_\-]?key|apikey|key|token|secret|password|passwd|authorization|"
    r"credentials?|access[_\-]?key|private[_\-]?key)",
    re.IGNORECASE,
)
_SECRET_ENV = re.compile(r"(?:KEY|TOKEN|SECRET|PASSWORD|CREDENTIALS?)(?:_|$)", re.IGNORECASE)


class RunError(RuntimeError):
    """A run that cannot start or continue; the message says why and what to do."""


def is_secret_key(key: str) -> bool:
    return bool(_SECRET_KEY.fullmatch(str(key)))


def drop_secrets(value: Any, _memo: dict[int, Any] | None = None) -> Any:
    """``value`` with every mapping entry whose key looks like a credential removed, and the
    password of any ``scheme://user:password@host`` URL and any credential-like query
    parameter (``?key=...``, ``&access_token=...``) masked.

    A string holding a JSON object (``extra_body='{"api_key": ...}'`` from
    ``--model-args``) is parsed and cleaned as the value it stands for. Each distinct container
    is cleaned once (``_memo``), so a YAML document whose aliases share one value many times
    costs its size, not its expanded size.
    """
    memo: dict[int, Any] = {} if _memo is None else _memo
    if isinstance(value, Mapping | list):
        key = id(value)
        if key not in memo:
            if isinstance(value, Mapping):
                memo[key] = {
                    k: drop_secrets(v, memo) for k, v in value.items() if not is_secret_key(k)
                }
            else:
                memo[key] = [drop_secrets(v, memo) for v in value]
        return memo[key]
    if isinstance(value, str):
        parsed = _json_container(value)
        if parsed is not None:
            return drop_secrets(parsed, memo)
        return mask_url_credentials(value)
    return value


def _json_container(text: str) -> dict | None:
    """The JSON object ``text`` holds (``extra_body='{...}'``), else None (most strings are not
    JSON; a JSON list is left as the string it is: it has no keys to hold a credential)."""
    stripped = text.strip()
    if not stripped.startswith("{"):
        return None
    try:
        parsed = json.loads(stripped)
    except (ValueError, RecursionError):
        return None
    return parsed if isinstance(parsed, dict) else None


def secret_values(value: Any, _seen: set[int] | None = None) -> list[str]:
    """The values of every credential-like key in ``value`` (nested mappings, lists and JSON
    strings included) and the credentials in its URLs, for scrubbing error messages."""
    seen: set[int] = set() if _seen is None else _seen
    found: list[str] = []
    if isinstance(value, Mapping | list):
        if id(value) in seen:
            return found
        seen.add(id(value))
        items = value.items() if isinstance(value, Mapping) else ((None, v) for v in value)
        for k, v in items:
            # Short values ("1", a bool) would blank out unrelated text; they are no secret.
            if (
                k is not None
                and is_secret_key(k)
                and isinstance(v, str | int)
                and not isinstance(v, bool)
                and len(str(v)) >= 4
            ):
                found.append(str(v))
            found += secret_values(v, seen)
    elif isinstance(value, str):
        parsed = _json_container(value)
        found += secret_values(parsed, seen) if parsed is not None else url_credentials(value)
    return found


def _secret_values(options: Mapping[str, Any]) -> list[str]:
    found = secret_values(options)
    found += [v for k, v in os.environ.items() if _SECRET_ENV.search(k) and len(v) >= 6]
    return sorted(set(found), key=len, reverse=True)


def redact(text: str, secrets: Iterable[str]) -> str:
    """``text`` without any of ``secrets`` and with URL credentials masked (every message and
    record a run writes or prints goes through here)."""
    for s in secrets:
        if s:
            text = text.replace(s, "***")
    return mask_url_credentials(text)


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
    if spec == "mini":
        from ..build.mini import ensure_mini_dataset

        return str(ensure_mini_dataset()), None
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
            " (huggingface-cli download --repo-type dataset ...) and give its folder"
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
    return DatasetHandle(
        spec=spec,
        location=location,
        dataset=ds,
        sample_ids=list(index["sample_id"]),
        subsets=list(index["subset"]),
        labels=[int(x) for x in index["label"]],
        views=list(index["views"]),
        fingerprint=content_fingerprint(ds),
        revision=commit,
    )


# The scheme tag of a dataset fingerprint: content (ids, labels, text, media digests) hashed.
FINGERPRINT_SCHEME = "sha256-content"
_FINGERPRINT_COLUMNS = ("sample_id", "subset", "label", "instruction", "views", "videos", "frames")


def content_fingerprint(ds: Any) -> str:
    """A digest of what a detector is shown and scored on: every row's id, subset, label,
    instruction, views, and a SHA-256 of each video's and frame's bytes.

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
            write_json_atomic(cached, {"fingerprint": value, "cache_files": key})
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
    from ..build.mini import cache_root

    digest = hashlib.sha256(json.dumps([2, key]).encode("utf-8")).hexdigest()[:32]
    return cache_root() / "fingerprints" / f"{digest}.json"


# --- config ------------------------------------------------------------------------------------


def run_config(
    task: TaskConfig,
    detector: DetectorConfig,
    data: DatasetHandle,
    shard: tuple[int, int] | None,
    model_args: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """What ``config.json`` records; secrets are dropped here, before anything is written.

    ``model_args`` are recorded as given (minus secrets) for the reader; they are already part
    of the detector config, which is what a rerun is compared on.
    """
    return {
        "model_args": drop_secrets(dict(model_args or {})),
        "failbench_version": __version__,
        # A task's transforms may carry a localizer's model_args, credentials included.
        "task": {"name": task.name, "source": str(task.source), "config": drop_secrets(task.raw)},
        "detector": {
            "name": detector.name,
            "source": str(detector.source),
            "config": drop_secrets(detector.raw),
        },
        "dataset": {
            "spec": data.spec,
            "location": data.location,
            "revision": data.revision,
            "fingerprint": data.fingerprint,
        },
        "shard": list(shard) if shard else None,
    }


def invalid_policy(config: Mapping[str, Any] | None) -> str:
    """The task's ``metric.invalid`` ("wrong" or "exclude") recorded in a run's config."""
    metric = ((config or {}).get("task") or {}).get("config", {}).get("metric", "failbench_ba")
    return metric.get("invalid", "wrong") if isinstance(metric, Mapping) else "wrong"


def score_records(records: Sequence[PredictionRecord], invalid: str = "wrong") -> dict[str, Any]:
    """The ``score()`` dict of a run's records (one call for the runner, merge and report)."""
    return score(
        [r.prediction for r in records],
        [r.label for r in records],
        [r.subset for r in records],
        invalid=invalid,
    )


def compat_key(config: Mapping[str, Any]) -> dict[str, Any]:
    """The parts of a config two runs must share to write into the same predictions."""
    return {
        "task": config["task"]["config"],
        "detector": config["detector"]["config"],
        "localizers": config.get("localizers"),
        "dataset": config["dataset"]["fingerprint"],
        "shard": config.get("shard"),
    }


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): value}


def config_differences(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """Human-readable ``key: old -> new`` lines for two compat keys."""
    fa, fb = _flatten(a), _flatten(b)
    lines = []
    for key in sorted(set(fa) | set(fb)):
        if fa.get(key, "<unset>") != fb.get(key, "<unset>"):
            old, new = repr(fa.get(key, "<unset>")), repr(fb.get(key, "<unset>"))
            lines.append(f"{key}: {old[:80]} -> {new[:80]}")
    return lines


def _holds_results(out: Path) -> bool:
    """Whether ``out`` holds answers or localizer boxes that a new config could mix with."""
    names = [PREDICTIONS_FILE, LOCALIZATIONS_FILE, *(p.name for p in out.glob("localizations-*"))]
    return any((out / n).is_file() and (out / n).stat().st_size > 0 for n in names)


def config_shard(config: Mapping[str, Any], where: str | Path) -> tuple[int, int] | None:
    """The ``shard`` of a run config as ``(i, n)``: None, or two whole numbers with
    ``0 <= i < n`` (a hand-edited ``[5, 2]`` is refused, naming the file)."""
    value = config.get("shard")
    if value is None:
        return None
    ok = (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        and value[1] >= 1
        and 0 <= value[0] < value[1]
    )
    if not ok:
        raise RunError(
            f"{where}: shard {value!r} is not [i, n] with 0 <= i < n; the file was edited or"
            " damaged"
        )
    return value[0], value[1]


def read_run_config(run: str | Path) -> dict[str, Any]:
    """``RUN/config.json`` read and checked: a file (not a folder), UTF-8 JSON, a mapping with
    the parts :func:`compat_key` compares and a valid shard. RunError naming the file else."""
    path = Path(run) / CONFIG_FILE
    if path.is_dir():
        raise RunError(f"{path}: is a folder, not a run config")
    if not path.is_file():
        raise RunError(f"{run}: not a run directory (no {CONFIG_FILE})")
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunError(f"{path}: not valid JSON ({exc})") from exc
    except OSError as exc:
        raise RunError(f"{path}: cannot be read ({exc.strerror or exc})") from exc
    if not isinstance(config, dict):
        raise RunError(f"{path}: not a run config (a JSON object is expected)")
    try:
        compat_key(config)
    except (KeyError, TypeError) as exc:
        raise RunError(f"{path}: not a run config (missing {exc})") from exc
    config_shard(config, path)
    return config


def check_config(out: Path, config: dict[str, Any]) -> bool:
    """Refuse a rerun into ``out`` whose config differs from the one its answers were made
    with; returns whether ``config.json`` is to be (re)written. Writes nothing.

    A run that stopped before its first answer holds nothing to mix with, so a rerun with
    corrected settings simply replaces its config.
    """
    path = out / CONFIG_FILE
    if path.is_dir():
        raise RunError(f"{path}: is a folder, not a run config; use a new --out")
    if not _holds_results(out):
        return True
    if not path.exists():
        raise RunError(f"{out}: has {PREDICTIONS_FILE} but no {CONFIG_FILE}; use a new --out")
    try:
        old_key = compat_key(read_run_config(out))
    except RunError as exc:
        raise RunError(f"{exc}; use a new --out") from exc
    diffs = config_differences(old_key, compat_key(config))
    if diffs:
        shown = "\n  ".join(diffs[:8]) + ("\n  ..." if len(diffs) > 8 else "")
        raise RunError(
            f"{out} holds a run with a different configuration; refusing to mix predictions."
            f" Use a new --out, or rerun with the original settings. Differences:\n  {shown}"
        )
    return False


def check_or_write_config(out: Path, config: dict[str, Any]) -> None:
    """:func:`check_config`, then write ``config.json`` (atomically) if it is new."""
    if check_config(out, config):
        write_json_atomic(out / CONFIG_FILE, config)


def check_records(
    out: Path, data: DatasetHandle, allowed: Sequence[int], what: str
) -> frozenset[str]:
    """Check every record already in ``out``'s predictions against the dataset, before any
    request; returns the finished sample ids.

    A record whose sample is not in the dataset or not among the run's samples (``allowed``:
    the task's subsets and views and the shard, before ``--limit``), whose subset or label is
    not the dataset's, or that repeats a sample, is an error naming its line: resuming would
    score it (a flipped label read 1.000, an extra record made 56 of 55) after paying for every
    pending request.
    """
    path = out / PREDICTIONS_FILE
    if not path.is_file() or path.stat().st_size == 0:
        return frozenset()
    row_of = {sid: i for i, sid in enumerate(data.sample_ids)}
    allowed_rows = set(allowed)
    first_line: dict[str, int] = {}
    problems: list[str] = []
    for line, rec in iter_numbered(path):
        sid = rec.sample_id
        where = f"{path}:{line}: sample {sid!r}"
        if sid in first_line:
            problems.append(f"{where} is recorded again (first at line {first_line[sid]})")
            continue
        first_line[sid] = line
        row = row_of.get(sid)
        if row is None:
            problems.append(f"{where} is not in the dataset {data.spec!r}")
            continue
        if row not in allowed_rows:
            problems.append(f"{where} is not among this run's samples ({what})")
        if rec.subset != data.subsets[row]:
            problems.append(
                f"{where} has subset {rec.subset!r}; the dataset says {data.subsets[row]!r}"
            )
        if rec.label != data.labels[row]:
            problems.append(f"{where} has label {rec.label}; the dataset says {data.labels[row]}")
    if problems:
        shown = "\n  ".join(problems[:10])
        more = f"\n  ... and {len(problems) - 10} more" if len(problems) > 10 else ""
        raise RunError(
            f"{path} does not match the dataset ({len(problems)} problem(s)); nothing was"
            f" requested:\n  {shown}{more}\nThe file was edited or belongs to another dataset or"
            " run: use a new --out, or remove the lines named"
        )
    return frozenset(first_line)


def record_backend(path: Path, backend: Backend) -> None:
    """Add what the backend says of itself (library, model, endpoint) to ``config.json``.

    It is descriptive only (``compat_key`` ignores it), so a rerun with, say, another server
    address for the same model still resumes. ``describe()`` holds no secret by contract; keys
    that look like one are dropped all the same.
    """
    config = json.loads(path.read_text(encoding="utf-8"))
    config["backend"] = drop_secrets(backend.describe())
    write_json_atomic(path, config)


# --- prefetch ----------------------------------------------------------------------------------


def prefetch(
    items: Iterable[Any],
    prepare: Callable[[Any], Any],
    *,
    workers: int = 2,
    depth: int = 8,
    max_bytes: int | None = None,
    size_of: Callable[[Any], int] | None = None,
) -> Iterator[tuple[Any, Any | None, BaseException | None]]:
    """``(item, result, error)`` for each item, in order, prepared by a thread pool.

    The window of items being prepared or waiting to be consumed is bounded by ``depth`` items
    and, with ``max_bytes`` and ``size_of`` (bytes a result holds), by bytes: a new item starts
    only while the finished results waiting plus the ones in preparation (counted at the
    largest size seen so far) fit in the budget. A count alone let a few 4K samples hold
    gigabytes; at least one item is always in the window, so a sample larger than the budget
    still goes through, alone. Until a first size is known, one item starts at a time.
    """
    depth = max(1, depth)
    workers = max(1, workers)
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="prefetch")
    window: deque[tuple[Any, Future]] = deque()
    sizes: dict[int, int] = {}  # id(future) -> bytes of its result
    largest: int | None = None

    def size(fut: Future) -> int | None:
        nonlocal largest
        if not fut.done():
            return None
        if id(fut) not in sizes:
            n = 0
            if fut.exception() is None and size_of is not None:
                with contextlib.suppress(Exception):
                    n = int(size_of(fut.result()))
            sizes[id(fut)] = n
            largest = n if largest is None else max(largest, n)
        return sizes[id(fut)]

    def full() -> bool:
        if len(window) >= depth:
            return True
        if max_bytes is None or size_of is None or not window:
            return False
        known = [size(f) for _, f in window]
        if largest is None:
            return True  # nothing measured yet: one sample at a time until one is
        held = sum(n if n is not None else largest for n in known)
        return held + largest > max_bytes

    try:
        for item in items:
            while full():
                it, fut = window.popleft()
                sizes.pop(id(fut), None)
                yield _settle(it, fut)
            window.append((item, pool.submit(prepare, item)))
        while window:
            it, fut = window.popleft()
            yield _settle(it, fut)
    finally:
        for _, fut in window:
            fut.cancel()
        pool.shutdown(wait=True, cancel_futures=True)


def request_nbytes(prep: Any) -> int:
    """Decoded bytes a prepared sample holds: its images and video frames (width x height x
    bands each), which is what prefetch memory is made of."""
    total = 0
    request = getattr(prep, "request", None)
    for message in getattr(request, "messages", None) or []:
        content = message.get("content") if isinstance(message, Mapping) else None
        for part in content if isinstance(content, list) else []:
            if not isinstance(part, Mapping):
                continue
            images = (
                [part.get("image")] if part.get("type") == "image" else part.get("frames") or []
            )
            for im in images:
                if im is not None and hasattr(im, "size"):
                    w, h = im.size
                    total += w * h * len(im.getbands())
    return total


def _settle(item: Any, fut: Future) -> tuple[Any, Any | None, BaseException | None]:
    try:
        return item, fut.result(), None
    except Exception as exc:  # the preparation's own error, reported per sample
        return item, None, exc


def drive(
    items: Iterable[Any],
    prepare: Callable[[Any], PreparedSample],
    generate: Callable[[list[Any]], list[Any]],
    handle: Callable[[list[PreparedSample], list[Any]], None],
    on_prepare_error: Callable[[Any, BaseException], None],
    *,
    batch_size: int,
    concurrency: int,
    workers: int,
    depth: int,
    max_bytes: int | None = None,
) -> None:
    """Prefetch -> batches of ``batch_size`` -> ``generate`` (``concurrency`` batches in
    flight) -> ``handle`` in submission order, on the calling thread (so records are appended
    by one thread only). An exception from ``generate`` or ``handle`` (or Ctrl-C) stops
    everything; the batches still in flight then finish (the pool waits for them anyway) and
    the answers they got are handled before the error propagates, so no paid-for answer is
    lost."""
    with ThreadPoolExecutor(concurrency, thread_name_prefix="generate") as pool:
        inflight: deque[tuple[list[PreparedSample], Future]] = deque()

        def submit(batch: list[PreparedSample]) -> None:
            inflight.append((batch, pool.submit(generate, [p.request for p in batch])))
            while len(inflight) >= concurrency:
                done, fut = inflight.popleft()
                handle(done, fut.result())

        try:
            batch: list[PreparedSample] = []
            # closing(): an error while handling results stops the decoding pool at once
            # rather than whenever the generator is garbage-collected.
            stream = prefetch(
                items,
                prepare,
                workers=workers,
                depth=depth,
                max_bytes=max_bytes,
                size_of=request_nbytes if max_bytes is not None else None,
            )
            with contextlib.closing(stream):
                for item, prep, err in stream:
                    if err is not None:
                        on_prepare_error(item, err)
                        continue
                    batch.append(prep)
                    if len(batch) >= batch_size:
                        submit(batch)
                        batch = []
            if batch:
                submit(batch)
            while inflight:
                done, fut = inflight.popleft()
                handle(done, fut.result())
        except BaseException:
            while inflight:
                done, fut = inflight.popleft()
                # Best effort: the first error is the one reported.
                with contextlib.suppress(Exception):
                    handle(done, fut.result())
            raise


# --- the run -----------------------------------------------------------------------------------


@dataclass
class RunSummary:
    """What a run did. ``exit_code`` is 0 when nothing is pending."""

    out: Path
    n_selected: int
    n_done_before: int
    n_new: int
    n_failed: int
    results: dict[str, Any] | None
    failures: list[dict[str, Any]] = field(default_factory=list)

    @property
    def pending(self) -> int:
        return self.n_selected - self.n_done_before - self.n_new

    @property
    def exit_code(self) -> int:
        return 1 if self.pending else 0


@dataclass
class RunOptions:
    """One ``failbench eval`` invocation. ``task``/``detector`` are names, YAML paths or loaded
    configs; ``backend_factory`` replaces backend construction (tests, embedding programs)."""

    task: str | Path | TaskConfig
    detector: str | Path | DetectorConfig
    out: Path
    model_args: dict[str, Any] = field(default_factory=dict)
    dataset: str | None = None
    limit: int | None = None
    shard: tuple[int, int] | None = None
    concurrency: int | None = None
    prefetch_depth: int | None = None
    prefetch_workers: int = 2
    #: Decoded media the prefetch window may hold, in MiB (None: bounded by count only).
    prefetch_mb: float | None = 1024
    progress: bool = True
    print_table: bool = True
    backend_factory: Callable[[DetectorConfig, int | None], Backend] | None = None
    #: Replaces FailBench's score at the end of the run (``failbench judge``: episodes in no
    #: FailBench subset, maybe unlabelled): called with the run folder, every record and the
    #: dataset, under the run lock; returns the text to print.
    finish: Callable[[Path, list[PredictionRecord], DatasetHandle], str] | None = None


def make_backend(detector: DetectorConfig, concurrency: int | None = None) -> Backend:
    """The detector's backend, constructed from ``model`` + ``backend_options``.

    ``concurrency`` (``--concurrency``) is handed to backends that take a ``concurrency``
    option (the API backends run that many calls at once); it is a run setting, not part of
    the detector, so it never enters ``config.json`` and may differ between reruns.
    """
    import inspect

    from .backends.registry import backend_class, create_backend

    options = dict(detector.backend_options)
    declared = _declared_backend(detector)
    if detector.backend == "transformers" and declared in ("vllm", "openai"):
        # --model-args backend=transformers on a server detector: its options, translated.
        from .backends.registry import require
        from .backends.transformers_backend import options_from_served

        torch = require("torch", backend="transformers", extra="transformers")

        options, record = options_from_served(
            declared, options, cuda_available=torch.cuda.is_available()
        )
        options["translated_from"] = record
    if detector.model is not None:
        options.setdefault("model", detector.model)
    if concurrency is not None and backend_takes(detector.backend, "concurrency"):
        options["concurrency"] = concurrency
    params = inspect.signature(backend_class(detector.backend).__init__).parameters
    missing = [
        k
        for k, p in params.items()
        if k != "self"
        and p.default is inspect.Parameter.empty
        and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
        and k not in options
    ]
    if missing:
        raise BackendError(
            f"detector {detector.name!r} ({detector.source}): backend {detector.backend!r} needs"
            f" {', '.join(missing)}; set it with --model-args "
            + ",".join(f"{k}=..." for k in missing)
        )
    return create_backend(detector.backend, options)


def _declared_backend(detector: DetectorConfig) -> str | None:
    """The backend the detector's YAML file names (before any --model-args override)."""
    if not detector.source.is_file():
        return None
    try:
        return load_yaml_with_includes(detector.source).get("backend")
    except TaskConfigError:
        return None


def backend_takes(name: str, option: str) -> bool:
    """Whether backend ``name``'s constructor has the keyword ``option``."""
    import inspect

    from .backends.registry import backend_class

    return option in inspect.signature(backend_class(name).__init__).parameters


def _load_configs(
    opts: RunOptions,
) -> tuple[TaskConfig, DetectorConfig, list[tuple[TransformConfig, DetectorConfig]]]:
    task = opts.task if isinstance(opts.task, TaskConfig) else load_task(opts.task)
    if isinstance(opts.detector, DetectorConfig):
        detector = opts.detector
    else:
        detector = load_detector(opts.detector, opts.model_args)
    localizers = [(t, load_detector(t.localizer, t.model_args)) for t in task.transforms]
    return task, detector, localizers


def select_samples(
    data: DatasetHandle,
    task: TaskConfig,
    solver: Solver,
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


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; ``summary`` says how far it got (everything finished is saved)."""

    def __init__(self, summary: RunSummary) -> None:
        super().__init__(f"{summary.n_done_before + summary.n_new} of {summary.n_selected} done")
        self.summary = summary


class _RunFolder:
    """The run folder for one invocation: created if need be, locked (:mod:`.runlock`), and,
    if the run is refused before it starts writing, left as it was found: the lock file and a
    folder this invocation created are removed again (a refused run leaves nothing behind)."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.started = False
        self._created: list[Path] = []
        self._lock: RunLock | None = None

    def __enter__(self) -> _RunFolder:
        if self.out.exists() and not self.out.is_dir():
            raise RunError(f"--out {self.out}: is a file, not a run folder")
        missing = [p for p in (self.out, *self.out.parents) if not p.exists()]
        self.out.mkdir(parents=True, exist_ok=True)
        self._created = missing  # deepest first
        try:
            self._lock = RunLock(self.out).acquire()
        except RunFolderBusy as exc:
            raise RunError(str(exc)) from None
        except BaseException:
            self._undo()
            raise
        return self

    def __exit__(self, exc_type: Any, *rest: Any) -> None:
        if self._lock is not None:
            self._lock.release()
        if exc_type is not None and not self.started:
            self._undo()

    def _undo(self) -> None:
        for folder in self._created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty: never removes anything the user put there


def _shard_note(out: Path, shard: tuple[int, int]) -> str:
    i, n = shard
    return (
        f"note: RANK={i}, WORLD_SIZE={n}: this process evaluates shard {i} of {n} and writes it"
        f" to {out / f'shard-{i}-of-{n}'} (each rank has its own folder under --out); merge the"
        f" shards afterwards with: failbench merge {out}/shard-*-of-{n} --out MERGED"
    )


def _localizer_backend(task: TaskConfig, n: int, loc: DetectorConfig) -> Backend:
    """The localizer's backend, or a BackendError that says which transform needs it and how
    to pick another localizer."""
    try:
        return make_backend(loc)
    except BackendError as exc:
        others = []
        for name in bundled_names("detector"):
            with contextlib.suppress(Exception):
                other = load_detector(name)
                if name != loc.name and other.backend in ("openai", "gemini", "vllm"):
                    others.append(f"{name} ({other.backend})")
        raise BackendError(
            f"task {task.name!r}: transforms[{n}] (localize_crop) draws its boxes with the"
            f" localizer {loc.name!r}, which cannot start: {exc}. The localizer runs before the"
            " detector, so the task needs it. Provide what it needs, or pick another localizer:"
            f" copy {task.source} and set transforms[{n}].localizer to another detector, a YAML"
            f" path or a bundled name ({', '.join(others[:6]) or 'see tasks/detectors'}), with"
            f" transforms[{n}].model_args for its settings (e.g. model and base_url)"
        ) from exc


def run_eval(opts: RunOptions) -> RunSummary:
    """Run (or resume) one task x detector evaluation into ``opts.out``.

    Everything that can refuse the run (configs, the dataset, the selection, the run folder's
    lock, its config and existing records, the backends) is settled before the first file is
    written, so a refused run leaves the folder as it was. Once writing, an error writing (a
    full disk) stops the run with what is saved; Ctrl-C raises :class:`RunInterrupted`.
    """
    task, detector, localizers = _load_configs(opts)
    out = Path(opts.out)
    shard = opts.shard
    ranks = shard_from_env()
    if shard is not None and ranks is not None:
        # Every rank would evaluate the same shard into the same files.
        raise RunError(
            f"--shard {shard[0]}/{shard[1]} under a multi-process launch (RANK={ranks[0]},"
            f" WORLD_SIZE={ranks[1]}): drop --shard, the ranks are the shards"
        )
    if shard is None and ranks is not None:
        shard = ranks
        print(_shard_note(out, shard), file=sys.stderr)
        out = out / f"shard-{shard[0]}-of-{shard[1]}"
    data = open_dataset(opts.dataset or task.dataset_path, task)
    from ..build.mini import cache_root

    solver = Solver(task, detector, cache_root() / "media")
    allowed = select_samples(data, task, solver, shard, None)
    selected = allowed[: max(0, opts.limit)] if opts.limit is not None else allowed
    if not selected:
        raise RunError(
            f"task {task.name!r}: no sample selected (shard {shard}, limit {opts.limit})"
        )
    config = run_config(task, detector, data, shard, opts.model_args)
    if localizers:
        config["localizers"] = [drop_secrets(loc.raw) for _, loc in localizers]
    secrets = _secret_values(
        {
            **detector.backend_options,
            "model_args": dict(opts.model_args),
            "localizers": [loc.backend_options for _, loc in localizers],
        }
    )
    what = f"task {task.name!r}" + (f", shard {shard[0]}/{shard[1]}" if shard else "")

    backend: Backend | None = None
    helper_backends: list[Backend] = []
    summary = RunSummary(out, len(selected), 0, 0, 0, None, [])
    store: PredictionStore | None = None
    try:
        with _RunFolder(out) as folder:
            # -- checks: nothing is written until they all pass ---------------------------
            write_config = check_config(out, config)
            done = check_records(out, data, allowed, what)
            pending = [i for i in selected if data.sample_ids[i] not in done]
            summary.n_done_before = len(selected) - len(pending)
            if pending:
                for n, (transform, loc) in enumerate(localizers):
                    loc_backend = _localizer_backend(task, n, loc)
                    helper_backends.append(loc_backend)
                    # One box file per transform, so chained transforms never share entries.
                    name = LOCALIZATIONS_FILE if n == 0 else f"localizations-{n}.jsonl"
                    solver.transforms.append(
                        LocalizeCrop(
                            transform,
                            loc,
                            loc_backend,
                            LocalizationStore(out / name),
                            cache_root() / "media",
                        )
                    )
                backend = (opts.backend_factory or make_backend)(detector, opts.concurrency)
            # -- the run: from here on, files are written --------------------------------
            folder.started = True
            try:
                if write_config:
                    write_json_atomic(out / CONFIG_FILE, config)
                if backend is not None:
                    record_backend(out / CONFIG_FILE, backend)
                store = PredictionStore(out / PREDICTIONS_FILE)
                _evaluate(
                    opts, task, detector, data, solver, backend, store, pending, summary, secrets
                )
                store.close()
                records = read_predictions(out / PREDICTIONS_FILE)
                if records and opts.finish is not None:
                    text = opts.finish(out, records, data)
                    if opts.print_table:
                        print(text)
                elif records:
                    summary.results = score_records(records, task.metric.get("invalid", "wrong"))
                    title = f"{detector.name} on {task.name} ({out})"
                    # The same coverage rule as `failbench score`: a run short of its task's
                    # selection is headed incomplete and withholds the macros it cannot give.
                    from ..labels import join, mark_incomplete, read_answers, reference_of

                    spec = opts.dataset or task.dataset_path
                    joined = join(
                        read_answers(out / PREDICTIONS_FILE),
                        reference_of(data, task, spec, detector=detector, shard=shard),
                    )
                    note = mark_incomplete(summary.results, joined)
                    if note:
                        title = f"INCOMPLETE: {title}"
                    write_json_atomic(out / RESULTS_FILE, summary.results)
                    table = write_table(out, summary.results, records, title, note)
                    if opts.print_table:
                        print(table)
            except KeyboardInterrupt:
                # Counted from the file: Ctrl-C may land between an append and its count.
                with contextlib.suppress(Exception):
                    ids = {data.sample_ids[i] for i in selected}
                    saved = {r.sample_id for r in iter_predictions(out / PREDICTIONS_FILE)}
                    summary.n_new = len(saved & ids) - summary.n_done_before
                raise RunInterrupted(summary) from None
            except OSError as exc:
                # A full disk or a vanished folder: stop cleanly; what was appended is kept
                # (each record is fsynced), and the same command resumes.
                where = f" {exc.filename}" if exc.filename else ""
                raise RunError(
                    f"{out}: stopped: cannot write{where} ({exc.strerror or exc});"
                    f" {summary.n_done_before + summary.n_new} of {summary.n_selected} samples are"
                    f" saved in {out / PREDICTIONS_FILE}. Free space (or fix the folder) and rerun"
                    " the same command to continue"
                ) from exc
    finally:
        if store is not None:
            with contextlib.suppress(OSError):
                store.close()
        for b in [*helper_backends, *([backend] if backend is not None else [])]:
            with contextlib.suppress(Exception):
                b.close()
    return summary


def _evaluate(
    opts: RunOptions,
    task: TaskConfig,
    detector: DetectorConfig,
    data: DatasetHandle,
    solver: Solver,
    backend: Backend | None,
    store: PredictionStore,
    pending: list[int],
    summary: RunSummary,
    secrets: list[str],
) -> None:
    """Ask ``backend`` for every pending sample; answers go to ``store``, failures to
    ``failures.jsonl`` and ``summary``."""
    out = summary.out
    failures_path = out / FAILURES_FILE
    # Old failures are about to be retried; the file then holds this run's failures only.
    with failures_path.open("w", encoding="utf-8") as ffh:

        def record_failure(
            sid: str, subset: str, stage: str, error: str, attempts: int, retryable: bool = True
        ) -> None:
            # ``retryable`` is the backend's view (False: e.g. HTTP 400, the request itself is
            # bad); the sample is asked again on the next run either way, as the file says.
            entry = {
                "sample_id": sid,
                "subset": subset,
                "stage": stage,
                "error": redact(error, secrets),
                "attempts": attempts,
                "retryable": retryable,
                "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            }
            ffh.write(json.dumps(entry, ensure_ascii=False, sort_keys=True) + "\n")
            ffh.flush()
            summary.failures.append(entry)
            summary.n_failed += 1

        if not pending or backend is None:
            return
        batch_size = max(1, int(getattr(backend, "batch_size", 1) or 1))
        # Backends with their own concurrency run a batch's calls at once under one
        # backend-wide limit; two batches stay in flight so a straggler (a request waiting out
        # a Retry-After) does not idle the other slots. For the other backends --concurrency
        # is the number of batches in flight.
        concurrency = 1
        if opts.backend_factory is None and backend_takes(detector.backend, "concurrency"):
            concurrency = 2
        elif opts.concurrency:
            concurrency = max(1, int(opts.concurrency))
        # The window holds the next batch, so it is ready when a slot frees (a window smaller
        # than a batch left the API idle while the rest of the batch decoded: the throughput
        # benchmark measured 0.15 of C/L at C=8). Its memory is bounded by decoded bytes, not by
        # this count (a 4K sample is ~1 GB of frames).
        depth = opts.prefetch_depth or max(4, 2 * opts.prefetch_workers, batch_size)
        max_bytes = int(opts.prefetch_mb * 2**20) if opts.prefetch_mb else None
        bar = _progress(opts.progress, summary.n_selected, summary.n_done_before, task, detector)

        def prepare(i: int) -> PreparedSample:
            return solver.prepare(data.dataset[i])

        def handle(batch: list[PreparedSample], results: list[Any]) -> None:
            if len(results) != len(batch):
                raise RunError(
                    f"backend {detector.backend!r} returned {len(results)} results for"
                    f" {len(batch)} requests"
                )
            for prep, res in zip(batch, results, strict=True):
                if isinstance(res, RequestFailure):
                    record_failure(
                        prep.sample_id, prep.subset, "request", res.error, res.attempts,
                        res.retryable,
                    )  # fmt: skip
                elif isinstance(res, ModelResponse) and not isinstance(res.text, str):
                    # A reply whose text is not text is a failed request for this sample.
                    record_failure(
                        prep.sample_id, prep.subset, "request",
                        f"the backend returned a {type(res.text).__name__} as the answer text,"
                        " not a string", res.attempts,
                    )  # fmt: skip
                elif isinstance(res, ModelResponse):
                    store.append(_record(prep, res, solver))
                    summary.n_new += 1
                else:
                    raise RunError(
                        f"backend {detector.backend!r} returned {type(res).__name__} for"
                        f" sample {prep.sample_id!r}; expected ModelResponse/RequestFailure"
                    )
                bar.update(1)

        def on_prepare_error(i: int, err: BaseException) -> None:
            sid = data.sample_ids[i]
            message = str(err) if isinstance(err, MediaError) else repr(err)
            if sid not in message:
                message = f"sample {sid!r}: {message}"
            stage = getattr(err, "stage", "prepare")
            attempts = getattr(err, "attempts", 1)
            record_failure(sid, data.subsets[i], stage, message, attempts)
            bar.update(1)

        try:
            drive(
                pending,
                prepare,
                backend.generate,
                handle,
                on_prepare_error,
                batch_size=batch_size,
                concurrency=concurrency,
                workers=opts.prefetch_workers,
                depth=depth,
                max_bytes=max_bytes,
            )
        finally:
            bar.close()


def write_table(
    out: Path, results: Mapping[str, Any], records: list, title: str, note: str = ""
) -> str:
    """The readable table of a run (and ``note`` under it), also kept as ``RUN/results.txt``
    (written atomically)."""
    from ..tables import format_results_table, subset_counts

    table = format_results_table(results, title=title, counts=subset_counts(records))
    if note:
        table = f"{table}\n{note}"
    write_text_atomic(out / TABLE_FILE, table + "\n")
    return table


def _record(prep: PreparedSample, res: ModelResponse, solver: Solver) -> PredictionRecord:
    parsed = solver.parser(res.text, res.reasoning)
    extra: dict[str, Any] = {"parse_reason": parsed.reason}
    if parsed.score is not None:
        extra["score"] = parsed.score
    if prep.frame_indices:
        extra["frame_indices"] = prep.frame_indices
    extra.update(prep.extra)
    return PredictionRecord(
        sample_id=prep.sample_id,
        subset=prep.subset,
        label=prep.label,
        prediction=parsed.prediction,
        raw_output=res.text,
        reasoning=parsed.reasoning,
        latency_s=res.latency_s,
        input_tokens=res.input_tokens,
        output_tokens=res.output_tokens,
        attempts=res.attempts,
        extra=extra,
    )


def _progress(enabled: bool, total: int, initial: int, task: TaskConfig, det: DetectorConfig):
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="sample",
        desc=f"{det.name} / {task.name}",
        disable=not enabled,
        dynamic_ncols=True,
        smoothing=0.1,
    )

"""``RUN/config.json``: what a run was made with, as a typed :class:`RunConfig`.

The one owner of the file: :func:`read_run_config` is its only reader (one check, one error: a
RunError naming the file) and :func:`write_config` its only writer; every command that makes a
run builds its config here (:func:`run_config` for eval and judge, :meth:`RunConfig.merged` for
merge and judge-merge, :func:`ensemble_config` for ensemble). Readers use its fields and
properties, never the JSON. The rest of the run folder is :mod:`.rundir`'s.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from ..atomic import read_own_file, write_json_atomic
from ..scoring import INVALID_DEFAULT
from ..version import __version__
from .dataset import DatasetHandle, RunError
from .prediction_lines import Parser, run_parser
from .predictions import PREDICTIONS_FILE
from .secrets import drop_secrets
from .tasks import DetectorConfig, TaskConfig

CONFIG_FILE = "config.json"


class Describes(Protocol):
    """A backend as the run folder sees it (:class:`failbench_hf.eval.backends.base.Backend`):
    what it says of itself for ``config.json``."""

    def describe(self) -> Mapping[str, Any]: ...


@dataclass
class RunConfig:
    """``RUN/config.json``, typed: what a run was made with. Read by :func:`read_run_config`
    and written by :func:`write_config` only; every command that makes a run builds one here
    (:func:`run_config` for eval and judge, :meth:`merged` for merge and judge-merge,
    :func:`ensemble_config` for ensemble).

    ``task`` and ``detector`` are ``{"name", "source", "config"}`` (the YAML as run, secrets
    dropped; an ensemble's detector has no config and names its members); ``dataset`` is
    ``{"spec", "location", "revision", "fingerprint"}``. The optional parts are written only
    when present, so the file of a plain eval is what it has always been.
    """

    task: dict[str, Any]
    detector: dict[str, Any]
    dataset: dict[str, Any]
    shard: tuple[int, int] | None = None
    model_args: dict[str, Any] = field(default_factory=dict)
    failbench_version: str = __version__
    localizers: list[Any] | None = None
    #: How a CPU backend's threads were sized (:meth:`.backends.base.Backend.size_threads`).
    threads: dict[str, Any] | None = None
    #: What the backend says of itself (:func:`record_backend`); descriptive only.
    backend: dict[str, Any] | None = None
    #: The runs a merge was made of: ``[{"run", "shard", "pending"?}, ...]``.
    merged_from: list[dict[str, Any]] | None = None

    @property
    def task_name(self) -> str:
        return str(self.task["name"])

    @property
    def detector_name(self) -> str:
        return str(self.detector["name"])

    @property
    def dataset_location(self) -> str:
        """Where the dataset was read (its folder), else its spec."""
        return self.dataset.get("location") or self.dataset["spec"]

    @property
    def fingerprint(self) -> str | None:
        return self.dataset.get("fingerprint")

    @property
    def invalid_policy(self) -> str:
        """The task's ``metric.invalid`` ("wrong" or "exclude")."""
        metric = (self.task.get("config") or {}).get("metric", "failbench_ba")
        policy = metric.get("invalid") if isinstance(metric, Mapping) else None
        return policy or INVALID_DEFAULT

    def parser(self) -> Parser | None:
        """The parser the run's task and detector name (:func:`.prediction_lines.run_parser`):
        every prediction of the run must follow from its ``raw_output`` by it. None for an
        ensemble (no detector config: its predictions are votes)."""
        return run_parser(self.to_json())

    def compat_key(self) -> dict[str, Any]:
        """The parts two runs must share to write into the same predictions."""
        return {
            "task": self.task["config"],
            "detector": self.detector["config"],
            "localizers": self.localizers,
            "dataset": self.fingerprint,
            "shard": list(self.shard) if self.shard else None,
        }

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "model_args": self.model_args,
            "failbench_version": self.failbench_version,
            "task": self.task,
            "detector": self.detector,
            "dataset": self.dataset,
            "shard": list(self.shard) if self.shard else None,
        }
        for key in ("localizers", "threads", "backend", "merged_from"):
            value = getattr(self, key)
            if value is not None:
                out[key] = value
        return out

    @classmethod
    def from_json(cls, data: Any, where: str | Path) -> RunConfig:
        """A RunConfig from the file's JSON; a RunError naming ``where`` for anything else."""
        if not isinstance(data, dict):
            raise RunError(f"{where}: not a run config (a JSON object is expected)")
        try:
            parts = {k: data[k] for k in ("task", "detector", "dataset")}
            for key, part in parts.items():
                if not isinstance(part, dict):
                    raise TypeError(f"{key} is not an object")
            for key, names in (("task", ("name", "config")), ("detector", ("name", "config"))):
                for name in names:
                    parts[key][name]  # noqa: B018 (what readers show and compare)
            parts["dataset"]["fingerprint"]  # noqa: B018
            if not (parts["dataset"].get("location") or parts["dataset"].get("spec")):
                raise KeyError("dataset location")
        except (KeyError, TypeError) as exc:
            raise RunError(f"{where}: not a run config (missing {exc})") from exc
        optional = {}
        for key, kind in (
            ("localizers", list),
            ("threads", dict),
            ("backend", dict),
            ("merged_from", list),
            ("model_args", dict),
        ):
            value = data.get(key)
            if value is not None and not isinstance(value, kind):
                raise RunError(f"{where}: not a run config ({key} is not a {kind.__name__})")
            if value is not None:
                optional[key] = value
        return cls(
            **parts,
            shard=_shard_of(data.get("shard"), where),
            failbench_version=str(data.get("failbench_version") or ""),
            **optional,
        )

    def merged(
        self, runs: Sequence[tuple[Path, RunConfig]], pending: Mapping[Path, int] | None
    ) -> RunConfig:
        """The config of a merge of ``runs`` (this one first): no shard, and where it came
        from (with each run's pending count, for ``failbench merge``)."""
        sources = []
        for d, c in runs:
            entry: dict[str, Any] = {"run": str(d), "shard": list(c.shard) if c.shard else None}
            if pending is not None:
                entry["pending"] = pending.get(d, 0)
            sources.append(entry)
        return replace(self, shard=None, merged_from=sources)


def run_config(
    task: TaskConfig,
    detector: DetectorConfig,
    data: DatasetHandle,
    shard: tuple[int, int] | None,
    model_args: Mapping[str, Any] | None = None,
    threads: Mapping[str, Any] | None = None,
    localizers: Sequence[Mapping[str, Any]] | None = None,
) -> RunConfig:
    """What ``config.json`` records for an eval or a judge; secrets are dropped here, before
    anything is written.

    ``model_args`` are recorded as given (minus secrets) for the reader; they are already part
    of the detector config, which is what a rerun is compared on. ``threads`` is how a CPU
    backend's threads were sized, recorded only when there is one; like the backend's own
    description it is outside :meth:`RunConfig.compat_key`, so a rerun on another machine (or a
    run from before it was recorded) still resumes. ``localizers``: the localize_crop
    transforms' localizer configs.
    """
    return RunConfig(
        model_args=drop_secrets(dict(model_args or {})),
        # A task's transforms may carry a localizer's model_args, credentials included.
        task={"name": task.name, "source": str(task.source), "config": drop_secrets(task.raw)},
        detector={
            "name": detector.name,
            "source": str(detector.source),
            "config": drop_secrets(detector.raw),
        },
        dataset={
            "spec": data.spec,
            "location": data.location,
            "revision": data.revision,
            "fingerprint": data.fingerprint,
        },
        shard=tuple(shard) if shard else None,
        threads=dict(threads) if threads is not None else None,
        localizers=[drop_secrets(dict(loc)) for loc in localizers] if localizers else None,
    )


def ensemble_config(
    task: Mapping[str, Any],
    detector: Mapping[str, Any],
    dataset: Mapping[str, Any],
    shard: tuple[int, int] | None,
) -> RunConfig:
    """The config of ``failbench ensemble``'s run: the members' task, the vote as detector."""
    return RunConfig(task=dict(task), detector=dict(detector), dataset=dict(dataset), shard=shard)


def invalid_policy(config: RunConfig | None) -> str:
    """The task's ``metric.invalid`` of a run (the scoring default for no config)."""
    return config.invalid_policy if config is not None else INVALID_DEFAULT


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


def _shard_of(value: Any, where: str | Path) -> tuple[int, int] | None:
    """A config's ``shard`` as ``(i, n)``: None, or two whole numbers with ``0 <= i < n``
    (a hand-edited ``[5, 2]`` is refused, naming the file)."""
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


def read_run_config(run: str | Path, *, missing_ok: bool = False) -> RunConfig | None:
    """``RUN/config.json`` read and checked: a file (not a folder, not a link), UTF-8 JSON, the
    shape of :class:`RunConfig` with a valid shard.

    The one reader of ``config.json`` (the runner, merge, judge, the join, report, browse,
    score, ensemble). A problem is a RunError naming the file; with ``missing_ok``, a run
    without a config (a bare predictions file's folder) gives None instead.
    """
    path = Path(run) / CONFIG_FILE
    if path.is_dir():
        raise RunError(f"{path}: is a folder, not a run config")
    if not path.is_file():
        if missing_ok:
            return None
        raise RunError(f"{run}: not a run directory (no {CONFIG_FILE})")
    try:
        data = json.loads(read_own_file(path).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunError(f"{path}: not a run config (not valid JSON: {exc})") from exc
    except RecursionError:  # JSON nested thousands deep: Python's decoder recurses per level
        raise RunError(f"{path}: not a run config (nested too deeply)") from None
    except OSError as exc:
        raise RunError(f"{path}: cannot be read ({exc.strerror or exc})") from exc
    return RunConfig.from_json(data, path)


def write_config(out: Path, config: RunConfig) -> None:
    """Write ``RUN/config.json`` (atomically): the one writer, for eval, judge, merge,
    judge-merge and ensemble."""
    write_json_atomic(out / CONFIG_FILE, config.to_json())


def run_label(predictions: Path, config: RunConfig | None) -> str:
    """How pages name a run: its folder, then detector / task when the run has a config.

    Two runs of one detector (two tasks, two seeds, two model revisions) are told apart by their
    folder names; the folder alone would hide which detector a run was.
    """
    folder = predictions.parent.name if predictions.name == PREDICTIONS_FILE else predictions.stem
    if config is None:
        return folder
    return f"{folder}: {config.detector_name} / {config.task_name}"


def record_backend(out: Path, backend: Describes) -> None:
    """Add what the backend says of itself (library, model, endpoint) to ``config.json``.

    It is descriptive only (``compat_key`` ignores it), so a rerun with, say, another server
    address for the same model still resumes. ``describe()`` holds no secret by contract; keys
    that look like one are dropped all the same.
    """
    config = read_run_config(out)
    write_config(out, replace(config, backend=drop_secrets(dict(backend.describe()))))

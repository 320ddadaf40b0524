"""Leaderboard submissions: the format, their validation, and the leaderboard built from them.

A **submission** is a folder with two files:

* ``predictions.jsonl`` -- one line per sample of the dataset: ``sample_id``, ``prediction``
  (0 failure, 1 success, -1 invalid) and ``raw_output`` (the model's answer). No labels: they
  are the dataset's, and a submission that carries any is refused.
* ``metadata.yaml`` -- the model (``ORG/NAME``) and its revision, its type (general, embodied,
  specialist), weights (open, closed), parameter count, the detector YAML as run, the task, the
  dataset (id, revision, fingerprint), the package version and the date.

:func:`make_submission` writes one from a finished run (``failbench submit``);
:func:`validate_submission` lists every problem with its line (``failbench validate``);
:func:`build_leaderboard` scores every valid submission under a folder against the dataset
with bootstrap CIs and writes ``leaderboard.json``, ``.csv``, ``.md`` and a self-contained,
sortable ``leaderboard.html`` (``failbench leaderboard``), with the paper's published panel as
rows marked ``reported`` (``data/paper_panel.csv``) so a new model is read beside the paper.

Every score goes through :mod:`failbench_hf.labels` (answers joined to the dataset's labels)
and :func:`failbench_hf.scoring.score`. The Hub's forms come from the installed
``huggingface_hub``: :func:`eval_result_entries` builds ``EvalResultEntry`` objects and
:func:`eval_results_yaml` the ``.eval_results/*.yaml`` text a model repo carries;
:func:`benchmark_eval_yaml` is the ``eval.yaml`` that registers the dataset repo as a benchmark,
with one task per entry the results carry.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import html
import io
import json
import os
import re
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .. import __version__
from ..atomic import write_json_atomic, write_text_atomic
from ..eval.join import (
    AnswerFile,
    Joined,
    JoinError,
    Reference,
    join,
    name_some,
    read_answers,
    reference_for,
    score_joined,
)
from ..hub import DEFAULT_DATASET_REPO
from ..safe_yaml import YamlLoadError, safe_load_bounded
from ..scoring import subset_score_key
from ..subsets import PAPER_ORDER, SUBSETS

PREDICTIONS_FILE = "predictions.jsonl"
METADATA_FILE = "metadata.yaml"
MODEL_TYPES = ("general", "embodied", "specialist")
WEIGHTS = ("open", "closed")
# The leaderboard's task: every sample of the dataset, every subset, every view.
LEADERBOARD_TASK = "failbench"
DEFAULT_BOOTSTRAP = 1000
PANEL_FILE = Path(__file__).resolve().parent.parent / "data" / "paper_panel.csv"
SUMMARY = ("macro_ba", "micro_ba", "macro_ba_real", "macro_ba_sim")
HUB_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*/[A-Za-z0-9][A-Za-z0-9_.\-]*")
# A commit sha, tag or branch name; it becomes a folder of the results repo, so no "/" or "..".
_REVISION = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*")
_PARAMS = re.compile(r"\s*(\d{1,16}(?:\.\d{1,16})?)\s*([kKmMbBtT]?)\s*")
_SCALE = {"": 1, "k": 10**3, "m": 10**6, "b": 10**9, "t": 10**12}
# No model has a quadrillion parameters; a count past it is a typo or a hostile file.
MAX_PARAMS = 10**15
# The one dataset the board ranks submissions on unless --dataset names another, once.
BENCHMARK_DATASET = DEFAULT_DATASET_REPO
#: The paper's panel was scored on every sample of the benchmark.
PAPER_N = sum(spec.n for spec in SUBSETS.values())
# A submission's files are read whole: bounds far above any real one (2,197 lines with their
# raw answers), so a link to /dev/zero or a huge file is refused before it is read.
METADATA_LIMIT = 1 << 20
PREDICTIONS_LIMIT = 256 << 20


class SubmissionError(ValueError):
    """A submission that cannot be written or scored; the message says why."""


# --- small parsers -----------------------------------------------------------------------------


def parse_params(value: str | int | None) -> int | None:
    """``"8B"``, ``"7.5b"``, ``"350M"`` or a plain count -> a parameter count; None stays None."""
    if value is None or value == "":
        return None
    if isinstance(value, int) and not isinstance(value, bool):
        if value <= 0:
            raise SubmissionError(f"params {_short(value)}: must be a positive count")
        if value > MAX_PARAMS:
            raise SubmissionError(
                f"params {_short(value)}: more than {MAX_PARAMS:.0e}, not a count"
            )
        return value
    m = _PARAMS.fullmatch(str(value)) if isinstance(value, str | float) else None
    if not m:
        raise SubmissionError(
            f"params {_short(value)}: expected a count such as 8B, 350M or 7000000000"
        )
    count = round(float(m.group(1)) * _SCALE[m.group(2).lower()])
    if count <= 0:
        raise SubmissionError(f"params {value!r}: must be positive")
    if count > MAX_PARAMS:
        raise SubmissionError(f"params {_short(value)}: more than {MAX_PARAMS:.0e}, not a count")
    return count


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: a 5,000-digit number is named, not printed."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"<a {'negative ' if value < 0 else ''}number of about {int(value.bit_length() * 0.30103)} digits>"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def format_params(count: int | None) -> str:
    """A parameter count for people: 8000000000 -> ``8B``."""
    if not count:
        return ""
    for suffix, scale in (("T", 10**12), ("B", 10**9), ("M", 10**6), ("K", 10**3)):
        if count >= scale:
            return f"{count / scale:.3g}{suffix}"
    return str(count)


def check_model_id(model: str) -> str:
    if not isinstance(model, str) or not HUB_ID.fullmatch(model):
        raise SubmissionError(f"model {model!r}: expected ORG/NAME, as on the Hub")
    return model


def is_hub_dataset(value: Any) -> bool:
    """``owner/name`` that is not a folder here: a Hub dataset id (not ``mini``, not a path)."""
    return isinstance(value, str) and bool(HUB_ID.fullmatch(value)) and not Path(value).exists()


def leaderboard_reference(dataset: str, revision: str | None = None) -> Reference:
    """What every submission is scored against: every sample of ``dataset``; a Hub dataset
    pinned to the commit ``revision`` (default ``main``) points at now, recorded in the
    reference's ``revision`` so what was scored can be named (and loaded) again."""
    from ..eval.dataset import RunError, resolve_dataset
    from ..eval.tasks import load_task

    task = load_task(LEADERBOARD_TASK)
    if is_hub_dataset(dataset):
        try:
            _, commit = resolve_dataset(dataset, revision)
        except RunError as exc:
            raise JoinError(str(exc)) from exc
        task = dataclasses.replace(task, revision=commit)
    elif revision is not None:
        raise JoinError(
            f"--revision {revision}: only a Hub dataset has revisions, {dataset!r} is not one"
        )
    return reference_for(dataset, task)


def reference_summary(reference: Reference) -> dict[str, Any]:
    """What a score was computed on, as every row and file states it."""
    return {
        "id": reference.spec,
        "revision": reference.revision,
        "fingerprint": reference.fingerprint,
        "n_samples": len(reference.expected),
    }


def describe_dataset(d: Mapping[str, Any]) -> str:
    """``metric-ai-lab/failbench@abc123 (sha256-content:..., n = 2197)``."""
    at = f"@{d['revision']}" if d.get("revision") else ""
    return f"{d.get('id')}{at} ({d.get('fingerprint')}, n = {d.get('n_samples')})"


def eval_results_target(dataset: Mapping[str, Any]) -> tuple[str, str] | None:
    """``(Hub id, commit)`` that ``.eval_results`` may name for a score on ``dataset`` (a
    :func:`reference_summary`), or None: only a Hub dataset at a pinned commit is named there,
    never ``mini`` or a local build (their scores would be published as the benchmark's). The
    one rule of the leaderboard's ``eval_results/`` and ``push_submission``'s PR."""
    rev = dataset.get("revision")
    if (
        is_hub_dataset(dataset.get("id"))
        and isinstance(rev, str)
        and re.fullmatch(r"[0-9a-f]{40}", rev)
    ):
        return dataset["id"], rev
    return None


# --- submit ------------------------------------------------------------------------------------


def make_submission(
    run: str | Path,
    out: str | Path,
    *,
    model: str,
    revision: str | None = None,
    model_type: str = "general",
    weights: str = "open",
    params: str | int | None = None,
    dataset: str | None = None,
) -> Path:
    """Write a submission folder from a finished run; refuse a run that is not complete.

    The run's answers are joined to every sample of its dataset first, so a run with unknown
    ids, labels that disagree with the dataset or missing samples never becomes a submission.
    """
    from ..eval.join import run_context

    run = Path(run)
    folder = run if run.is_dir() else run.parent
    check_model_id(model)
    if revision is not None and not _REVISION.fullmatch(revision):
        raise SubmissionError(f"--revision {revision!r}: expected a commit or tag name")
    if model_type not in MODEL_TYPES:
        raise SubmissionError(f"--type {model_type!r}: choose one of {', '.join(MODEL_TYPES)}")
    if weights not in WEIGHTS:
        raise SubmissionError(f"--weights {weights!r}: choose one of {', '.join(WEIGHTS)}")
    n_params = parse_params(params)
    context = run_context(folder)
    if context is None:
        raise SubmissionError(f"{folder}: not a run directory (no config.json)")
    ds = dataset or context.dataset
    # The run's own Hub dataset at the commit it was run on (recorded), not today's main.
    run_commit = (context.config.get("dataset") or {}).get("revision")
    pinned = run_commit if dataset is None and is_hub_dataset(ds) else None
    reference = leaderboard_reference(ds, pinned if isinstance(pinned, str) else None)
    if context.fingerprint and context.fingerprint != reference.fingerprint:
        raise SubmissionError(
            f"{folder}: the run was made on dataset fingerprint {context.fingerprint}, but"
            f" {ds!r} has {reference.fingerprint}: a submission must cover the whole dataset"
            " it names (rerun on it, or give the run's own --dataset)"
        )
    answers = read_answers(run)
    joined = join(answers, reference)
    if joined.problems:
        raise SubmissionError(f"{run}: not a valid run:\n  " + "\n  ".join(joined.problems))
    if not joined.complete:
        raise SubmissionError(
            f"{run}: a submission needs every sample of the dataset; {joined.describe()}"
        )
    out = Path(out)
    if (out / PREDICTIONS_FILE).exists() or (out / METADATA_FILE).exists():
        raise SubmissionError(f"{out}: already holds a submission; choose a new --out")
    lines = [
        json.dumps(
            {"sample_id": a.sample_id, "prediction": a.prediction, "raw_output": a.raw_output},
            ensure_ascii=False,
        )
        for a in joined.answers
    ]
    config = context.config
    dataset_id = ds if ds != reference.location else config["dataset"].get("spec", ds)
    metadata = {
        "model": model,
        "revision": revision,
        "type": model_type,
        "weights": weights,
        "params": n_params,
        "detector": {
            "name": config["detector"].get("name"),
            "config": config["detector"].get("config"),
        },
        "task": {"name": config["task"].get("name"), "config": config["task"].get("config")},
        "dataset": {
            "id": dataset_id,
            "revision": reference.revision,
            "fingerprint": reference.fingerprint,
            "n_samples": joined.n_expected,
        },
        "failbench_version": __version__,
        "run_failbench_version": config.get("failbench_version"),
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "n_predictions": len(lines),
    }
    write_text_atomic(out / PREDICTIONS_FILE, "".join(line + "\n" for line in lines))
    write_text_atomic(
        out / METADATA_FILE, yaml.safe_dump(metadata, sort_keys=False, allow_unicode=True)
    )
    return out


# --- validate ----------------------------------------------------------------------------------


@dataclass
class Validation:
    """Every problem of one submission folder (empty: valid), and what was read."""

    folder: Path
    problems: list[str] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)
    joined: Joined | None = None
    #: The dataset the submission was checked against (None when it could not be opened).
    reference: Reference | None = None

    @property
    def ok(self) -> bool:
        return not self.problems


def file_problem(path: Path, limit: int) -> str | None:
    """Why ``path`` cannot be one of a submission's two files, or None: it must be a regular
    file (not a link, a FIFO that blocks a reader forever, or a device such as ``/dev/zero``
    that never ends) of at most ``limit`` bytes. Checked before a byte is read."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return f"{path}: missing"
    except OSError as exc:
        return f"{path}: cannot be read ({exc.strerror or exc})"
    if stat.S_ISLNK(st.st_mode):
        return f"{path}: is a symbolic link; a submission's files are regular files"
    if not stat.S_ISREG(st.st_mode):
        return f"{path}: not a regular file (a FIFO, device, socket or folder)"
    if st.st_size > limit:
        return f"{path}: {st.st_size:,} bytes, more than any submission holds ({limit:,})"
    return None


def _check_metadata(path: Path, problems: list[str]) -> dict[str, Any]:
    problem = file_problem(path, METADATA_LIMIT)
    if problem is not None:
        problems.append(
            f"{path}: missing (a submission needs {METADATA_FILE})"
            if problem.endswith(": missing")
            else problem
        )
        return {}
    try:
        # A submission is untrusted input: an alias bomb is refused, not expanded.
        data = safe_load_bounded(path.read_text(encoding="utf-8"))
    except OSError as exc:
        problems.append(f"{path}: cannot be read ({exc.strerror or exc})")
        return {}
    except (yaml.YAMLError, YamlLoadError, UnicodeDecodeError) as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problems.append(f"{where}: not valid YAML ({getattr(exc, 'problem', exc)})")
        return {}
    except ValueError as exc:  # an integer of more digits than Python converts
        problems.append(f"{path}: not valid YAML ({str(exc)[:120]})")
        return {}
    if not isinstance(data, dict):
        problems.append(f"{path}: expected a mapping of fields, got {type(data).__name__}")
        return {}
    from ..eval.dataset import FINGERPRINT_SCHEME  # imports datasets' helpers: import on use

    def need(key: str, check, message: str) -> None:
        parts = key.split(".")
        value: Any = data
        for part in parts:
            value = value.get(part) if isinstance(value, dict) else None
        if value is None:
            problems.append(f"{path}: {key}: missing")
        elif not check(value):
            problems.append(f"{path}: {key}: {message}, got {_short(value)}")

    need("model", lambda v: isinstance(v, str) and bool(HUB_ID.fullmatch(v)), "expected ORG/NAME")
    need("type", lambda v: v in MODEL_TYPES, f"expected one of {', '.join(MODEL_TYPES)}")
    need("weights", lambda v: v in WEIGHTS, f"expected one of {', '.join(WEIGHTS)}")
    need("detector.name", lambda v: isinstance(v, str) and v, "expected the detector's name")
    need("detector.config", lambda v: isinstance(v, dict), "expected the detector YAML as run")
    need("task.name", lambda v: isinstance(v, str) and v, "expected the task's name")
    need("dataset.id", lambda v: isinstance(v, str) and v, "expected the dataset id")
    need(
        "dataset.fingerprint",
        lambda v: isinstance(v, str) and v.startswith(FINGERPRINT_SCHEME + ":"),
        f"expected the {FINGERPRINT_SCHEME} fingerprint failbench recorded",
    )
    need("failbench_version", lambda v: isinstance(v, str) and v, "expected a version string")
    need("date", _is_iso_date, "expected an ISO-8601 date")
    if data.get("params") is not None:
        try:
            parse_params(data["params"])
        except SubmissionError as exc:
            problems.append(f"{path}: {exc}")
    for key, value in (
        ("revision", data.get("revision")),
        ("dataset.revision", (data.get("dataset") or {}).get("revision")
         if isinstance(data.get("dataset"), dict) else None),
    ):  # fmt: skip
        if value is not None and not (isinstance(value, str) and _REVISION.fullmatch(value)):
            problems.append(f"{path}: {key}: expected a commit or tag name, got {_short(value)}")
    return data


def _is_iso_date(value: Any) -> bool:
    if isinstance(value, _dt.date):
        return True
    try:
        _dt.datetime.fromisoformat(str(value).replace("Z", "+00:00"))
    except ValueError:
        return False
    return True


def metadata_dataset(metadata: Mapping[str, Any]) -> dict[str, Any]:
    """What the metadata says the submission was made on (id, revision, fingerprint, n), each
    value as written when it has the right type, else None."""
    d = metadata.get("dataset")
    d = d if isinstance(d, dict) else {}
    n = d.get("n_samples")
    return {
        "id": d.get("id") if isinstance(d.get("id"), str) else None,
        "revision": d.get("revision") if isinstance(d.get("revision"), str) else None,
        "fingerprint": d.get("fingerprint") if isinstance(d.get("fingerprint"), str) else None,
        "n_samples": n if isinstance(n, int) and not isinstance(n, bool) else None,
    }


def _names_reference(dataset_id: str, reference: Reference) -> bool:
    """Whether a submission's ``dataset.id`` names ``reference``: the same spec, or a path to
    the same folder (compared as paths, nothing is opened)."""
    if dataset_id == reference.spec:
        return True
    if dataset_id == "mini" or is_hub_dataset(dataset_id) or is_hub_dataset(reference.spec):
        return False
    try:
        return Path(dataset_id).expanduser().resolve() == Path(reference.location).resolve()
    except (OSError, ValueError, RuntimeError):
        return False


def validate_submission(
    folder: str | Path,
    dataset: str | None = None,
    *,
    reference: Reference | None = None,
) -> Validation:
    """Check a submission folder; every problem is listed (with its line where it has one).

    Checked: both files regular and of a sane size (never a link, FIFO or device); metadata
    complete and well-formed; every line readable, prediction in {-1, 0, 1}, no label field;
    every sample id of the dataset exactly once (duplicates, unknown ids and missing ids each
    named); the dataset's fingerprint equal to the one the metadata records.

    The dataset is ``reference`` (already opened: the leaderboard's one reference), else
    ``dataset``, else the metadata's ``dataset.id`` at its ``dataset.revision`` -- but only
    when that is ``mini`` or a Hub id: a path written in a submission is never opened (it
    could name any folder of this machine, ``/`` included).
    """
    folder = Path(folder)
    v = Validation(folder)
    v.metadata = _check_metadata(folder / METADATA_FILE, v.problems)
    claimed = metadata_dataset(v.metadata)
    answers: AnswerFile | None = None
    problem = file_problem(folder / PREDICTIONS_FILE, PREDICTIONS_LIMIT)
    if problem is not None:
        v.problems.append(problem)
    else:
        try:
            answers = read_answers(folder / PREDICTIONS_FILE)
        except (FileNotFoundError, OSError) as exc:
            v.problems.append(f"{folder / PREDICTIONS_FILE}: cannot be read ({exc})")
    if answers is not None:
        if answers.torn_line is not None:
            v.problems.append(
                f"{answers.path}:{answers.torn_line}: last line is incomplete (no newline)"
            )
        if answers.labelled_lines:
            many = len(answers.labelled_lines) > 1
            v.problems.append(
                f"{answers.path}: line{'s' if many else ''} {name_some(answers.labelled_lines)}"
                f" carr{'y' if many else 'ies'} a label field; a submission has none (labels"
                " are the dataset's)"
            )
    if reference is None:
        ds = dataset
        if ds is None:
            ds = claimed["id"]
            if ds is not None and ds != "mini" and not is_hub_dataset(ds):
                v.problems.append(
                    f"{folder / METADATA_FILE}: dataset.id {_short(ds)} is not a Hub dataset"
                    " id or 'mini'; a path in a submission is never opened: give the dataset"
                    " with --dataset"
                )
                return v
        if not ds:
            v.problems.append(f"{folder}: no dataset to validate against (metadata or --dataset)")
            return v
        revision = claimed["revision"] if dataset is None and is_hub_dataset(ds) else None
        try:
            reference = leaderboard_reference(ds, revision)
        except JoinError as exc:
            v.problems.append(f"dataset {ds!r}: {exc}")
            return v
    ds = reference.spec
    v.reference = reference
    if claimed["id"] is not None and not _names_reference(claimed["id"], reference):
        v.problems.append(
            f"{folder / METADATA_FILE}: dataset.id {_short(claimed['id'])} is not the dataset"
            f" checked against, {describe_dataset(reference_summary(reference))}; not scored"
            " against it"
        )
    recorded = claimed["fingerprint"]
    if recorded and recorded != reference.fingerprint:
        v.problems.append(
            f"{folder / METADATA_FILE}: dataset.fingerprint {recorded} does not match: made on"
            f" dataset {describe_dataset(claimed)}, not on"
            f" {describe_dataset(reference_summary(reference))}; not scored against it"
        )
    if answers is None:
        return v
    v.joined = join(answers, reference)
    # Every problem on its own line: the file's lines, then each id the dataset lacks or the
    # benchmark does not ask for, then disagreements, then each missing id.
    v.problems.extend(answers.problems)
    v.problems.extend(
        f"{answers.path}:{a.line}: sample {_short(a.sample_id)} is not in dataset {ds!r}"
        for a in v.joined.unknown
    )
    v.problems.extend(
        f"{answers.path}:{a.line}: sample {_short(a.sample_id)} is not one of the benchmark's"
        " samples"
        for a in v.joined.outside
    )
    v.problems.extend(v.joined.disagreements)
    for subset, ids in v.joined.missing.items():
        v.problems.extend(f"{answers.path}: no prediction for {sid!r} ({subset})" for sid in ids)
    if reference.absent_subsets:
        v.problems.append(
            f"dataset {ds!r} has no sample of {', '.join(reference.absent_subsets)}: not a"
            " complete FailBench"
        )
    return v


# --- scoring into rows -------------------------------------------------------------------------


def score_submission(
    validation: Validation, *, bootstrap: int = DEFAULT_BOOTSTRAP, seed: int = 0
) -> dict[str, Any]:
    """The leaderboard row of a valid submission (scores with bootstrap CIs)."""
    if not validation.ok or validation.joined is None:
        raise SubmissionError(
            f"{validation.folder}: invalid submission:\n  " + "\n  ".join(validation.problems)
        )
    results = score_joined(validation.joined, bootstrap=bootstrap, seed=seed)
    meta = validation.metadata
    row: dict[str, Any] = {
        "kind": "submission",
        "model": meta["model"],
        "revision": meta.get("revision"),
        "detector": (meta.get("detector") or {}).get("name"),
        "type": meta["type"],
        "weights": meta["weights"],
        "params": parse_params(meta.get("params")),
        "date": str(meta["date"]),
        "n_samples": results["n_samples"],
        "n_invalid": results["n_invalid"],
        "path": str(validation.folder),
        **_dataset_fields(reference_summary(validation.joined.reference)),
    }
    for key in SUMMARY:
        _put(row, key, results, key)
    for s in PAPER_ORDER:
        key = subset_score_key(results, s)
        if key is not None:
            _put(row, s, results, key)
    return row


def _dataset_fields(d: Mapping[str, Any]) -> dict[str, Any]:
    """The columns that say what a row was scored on: every row of every output carries them."""
    at = f"@{d['revision'][:12]}" if d.get("revision") else ""
    return {
        "dataset": f"{d.get('id')}{at}",
        "dataset_id": d.get("id"),
        "dataset_revision": d.get("revision"),
        "dataset_fingerprint": d.get("fingerprint"),
    }


#: What the paper's rows were scored on (its release: every sample of the benchmark).
PAPER_DATASET = {
    "id": f"{BENCHMARK_DATASET} (paper)",
    "revision": None,
    "fingerprint": None,
    "n_samples": PAPER_N,
}


def _put(row: dict[str, Any], name: str, results: Mapping[str, Any], key: str) -> None:
    row[name] = results.get(key)
    if f"{key}_ci_low" in results:
        row[f"{name}_ci"] = [results[f"{key}_ci_low"], results[f"{key}_ci_high"]]


def reported_panel(path: Path = PANEL_FILE) -> list[dict[str, Any]]:
    """The paper's published panel as leaderboard rows marked ``reported``."""
    rows = []
    with path.open(newline="", encoding="utf-8") as fh:
        for number, raw in enumerate(csv.DictReader(fh), start=2):
            try:
                row: dict[str, Any] = {
                    "kind": "reported",
                    "model": raw["model"],
                    "hub_model": raw["hub_model"] or None,
                    "type": raw["type"],
                    "weights": raw["weights"],
                    "params": parse_params(raw["params"] or None),
                    "source": "paper (tab:results, tab:results-subsets)",
                    # The paper scored its panel on the full benchmark.
                    "n_samples": PAPER_N,
                    **_dataset_fields(PAPER_DATASET),
                }
                for key in (*SUMMARY, *PAPER_ORDER):
                    row[key] = float(raw[key])
            except (KeyError, ValueError, SubmissionError) as exc:
                raise SubmissionError(f"{path}:{number}: bad reported row ({exc})") from exc
            rows.append(row)
    return rows


def find_submissions(root: str | Path) -> list[Path]:
    """Every folder under ``root`` (``root`` included) that holds an entry named
    ``metadata.yaml`` of any kind (a FIFO or a link is a submission to reject, not to skip).
    Links to folders are not followed: a link to ``/`` does not walk the file system."""
    root = Path(root)
    if not root.is_dir():
        raise SubmissionError(f"{root}: not a folder of submissions")
    found = []
    for here, dirs, files in os.walk(root, followlinks=False):
        dirs.sort()
        if METADATA_FILE in files or METADATA_FILE in dirs:
            found.append(Path(here))
    return sorted(found)


@dataclass
class Leaderboard:
    rows: list[dict[str, Any]]
    rejected: list[dict[str, Any]]
    #: ``{"reference": reference_summary(...)}``: the one dataset every submission was scored on.
    dataset: dict[str, Any]

    @property
    def reference(self) -> dict[str, Any]:
        return self.dataset["reference"]


def comparable_with_paper(reference: Mapping[str, Any]) -> bool:
    """Whether the paper's rows rank beside submissions scored on ``reference``: only on the
    benchmark itself (its Hub dataset, every one of its samples)."""
    return (
        reference.get("n_samples") == PAPER_N
        and eval_results_target(reference) is not None
        and reference.get("id") == BENCHMARK_DATASET
    )


def build_leaderboard(
    root: str | Path,
    dataset: str | None = None,
    *,
    revision: str | None = None,
    bootstrap: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
    include_reported: bool = True,
    progress: bool = True,
) -> Leaderboard:
    """Validate and score every submission under ``root`` against ONE reference; add the
    paper's rows.

    The reference is ``dataset`` (given once, for every submission) or the benchmark
    (:data:`BENCHMARK_DATASET` at ``revision``, default ``main``, pinned to its commit).
    What a submission's metadata names is checked against it, never used instead: one made on
    another dataset (``mini``, a build shipped in its own folder) is rejected, saying what it
    was made on. An invalid or hostile submission is listed in ``rejected`` with its problems
    and the others are scored. Rows are sorted by macro BA; the paper's rows are ranked among
    them only when the reference is the benchmark (:func:`comparable_with_paper`), else they
    are listed after, unranked.
    """
    from tqdm.auto import tqdm

    reference = leaderboard_reference(dataset or BENCHMARK_DATASET, revision)
    summary = reference_summary(reference)
    folders = find_submissions(root)
    rows, rejected = [], []
    for folder in tqdm(folders, desc="submissions", unit="sub", disable=not progress):
        try:
            v = validate_submission(folder, reference=reference)
            row = score_submission(v, bootstrap=bootstrap, seed=seed) if v.ok else None
        except Exception as exc:  # a bug must not take the board down; the fuzz test bans this
            v = Validation(
                folder, problems=[f"{folder}: {UNREADABLE} ({type(exc).__name__}: {exc})"]
            )
            row = None
        if row is None:
            rejected.append({"path": str(folder), "problems": v.problems})
            continue
        rows.append(row)
    ranked = rows
    unranked: list[dict[str, Any]] = []
    if include_reported:
        if comparable_with_paper(summary):
            ranked = rows + reported_panel()
        else:
            unranked = reported_panel()
    key = lambda r: (r.get("macro_ba") is None, -(r.get("macro_ba") or 0.0))  # noqa: E731
    ranked.sort(key=key)
    unranked.sort(key=key)
    for rank, row in enumerate(ranked, start=1):
        row["rank"] = rank
    for row in unranked:
        row["rank"] = None
    return Leaderboard(ranked + unranked, rejected, {"reference": summary})


#: The reason a submission that crashed the scorer is rejected with (never expected).
UNREADABLE = "could not be scored"


# --- writing -----------------------------------------------------------------------------------

COLUMNS: tuple[tuple[str, str], ...] = (
    ("rank", "#"),
    ("model", "model"),
    ("kind", "kind"),
    ("type", "type"),
    ("weights", "weights"),
    ("params", "params"),
    ("dataset", "dataset"),
    ("n_samples", "n"),
    ("macro_ba", "Macro"),
    ("micro_ba", "Micro"),
    ("macro_ba_real", "Real"),
    ("macro_ba_sim", "Sim"),
    *(
        (s, s + ("†" if not (SUBSETS[s].n_failure and SUBSETS[s].n_success) else ""))
        for s in PAPER_ORDER
    ),
)
SCORE_KEYS = {*SUMMARY, *PAPER_ORDER}
# Columns sorted and aligned as numbers.
NUMERIC_KEYS = SCORE_KEYS | {"rank", "params", "n_samples"}


def _cell_text(row: Mapping[str, Any], key: str, digits: int = 3) -> str:
    value = row.get(key)
    if key == "params":
        return format_params(value)
    if value is None:
        return ""
    if key in SCORE_KEYS:
        # The paper prints two decimals; its rows are shown as printed.
        return f"{value:.2f}" if row.get("kind") == "reported" else f"{value:.{digits}f}"
    return str(value)


def _ci_text(row: Mapping[str, Any], key: str) -> str:
    ci = row.get(f"{key}_ci")
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]" if ci else ""


def to_csv(board: Leaderboard) -> str:
    buf = io.StringIO()
    header = []
    for key, _ in COLUMNS:
        header.append(key)
        if key in SCORE_KEYS:
            header += [f"{key}_ci_low", f"{key}_ci_high"]
    extra = ("revision", "detector", "n_invalid", "date", "dataset_id", "dataset_revision",
             "dataset_fingerprint")  # fmt: skip
    header += list(extra)
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in board.rows:
        cells = []
        for key, _ in COLUMNS:
            cells.append("" if row.get(key) is None else row[key])
            if key in SCORE_KEYS:
                ci = row.get(f"{key}_ci") or ["", ""]
                cells += ci
        cells += [row.get(k) if row.get(k) is not None else "" for k in extra]
        writer.writerow(cells)
    return buf.getvalue()


def to_markdown(board: Leaderboard) -> str:
    lines = [
        "# FailBench leaderboard",
        "",
        "Balanced accuracy per subset; Macro averages the 13 two-class subsets, Real / Sim the"
        " real and simulated ones, Micro pools every sample. † reflect has failures only and is"
        " scored by failure recall (in no macro). `reported` rows are the paper's published"
        " numbers (two decimals, no CIs); `submission` rows are scored here against the"
        " dataset's labels, with 95% bootstrap CIs on the summary scores.",
        "",
        f"Every submission is scored against one dataset, `{describe_dataset(board.reference)}`;"
        f" reported rows are the paper's, on its {PAPER_N:,} samples"
        + (
            "."
            if comparable_with_paper(board.reference)
            else ", listed after the submissions and not ranked with them (another dataset)."
        ),
        "",
    ]
    head = [label for _, label in COLUMNS]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join("---:" if k in NUMERIC_KEYS else "---" for k, _ in COLUMNS) + "|")
    for row in board.rows:
        cells = []
        for key, _ in COLUMNS:
            text = _cell_text(row, key)
            if key in SUMMARY and row.get(f"{key}_ci"):
                text += " " + _ci_text(row, key)
            cells.append(text.replace("|", "\\|"))
        lines.append("| " + " | ".join(cells) + " |")
    if board.rejected:
        lines += ["", "## Rejected submissions", ""]
        for r in board.rejected:
            lines.append(
                f"- `{r['path']}`: {len(r['problems'])} problem(s); first: {r['problems'][0]}"
            )
    return "\n".join(lines) + "\n"


_HTML_STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:1.5rem;color:#1b1b1b}
h1{font-size:1.4rem} p{max-width:60rem;line-height:1.4}
.wrap{overflow-x:auto;max-width:100%}
table{border-collapse:collapse;font-size:.85rem}
th,td{padding:.3rem .5rem;border-bottom:1px solid #ddd;text-align:right;white-space:nowrap}
th{position:sticky;top:0;background:#f4f4f4;cursor:pointer;user-select:none}
th:hover{background:#e6e6e6} th.sorted-asc::after{content:" \\25B2"} th.sorted-desc::after{content:" \\25BC"}
td.text,th.text{text-align:left}
tr.reported td{color:#555;background:#fafafa} tr.submission td{font-weight:500}
.ci{display:block;font-size:.7rem;color:#777;font-weight:400}
"""

_HTML_SCRIPT = """
(function(){
  var table=document.getElementById('board');
  var body=table.tBodies[0];
  var heads=table.tHead.rows[0].cells;
  function value(cell,numeric){
    var v=cell.getAttribute('data-value');
    if(numeric){return v===''||v===null?NaN:parseFloat(v);}
    return (v===null?cell.textContent:v).toLowerCase();
  }
  function sortBy(col,desc){
    var th=heads[col];
    var numeric=th.getAttribute('data-type')==='number';
    Array.prototype.forEach.call(heads,function(h){h.classList.remove('sorted-asc','sorted-desc');});
    th.classList.add(desc?'sorted-desc':'sorted-asc');
    var rows=Array.prototype.slice.call(body.rows);
    rows.sort(function(a,b){
      var x=value(a.cells[col],numeric),y=value(b.cells[col],numeric);
      if(numeric){
        if(isNaN(x)&&isNaN(y))return 0; if(isNaN(x))return 1; if(isNaN(y))return -1;
        return desc?y-x:x-y;
      }
      return desc?(x<y?1:x>y?-1:0):(x<y?-1:x>y?1:0);
    });
    rows.forEach(function(r){body.appendChild(r);});
  }
  Array.prototype.forEach.call(heads,function(th,col){
    th.addEventListener('click',function(){sortBy(col,!th.classList.contains('sorted-desc'));});
  });
  // A link may carry its sort: leaderboard.html#sort=macro_ba (descending) or #sort=model:asc.
  var m=/^#sort=([A-Za-z0-9_]+)(?::(asc|desc))?$/.exec(window.location.hash);
  if(m){
    Array.prototype.forEach.call(heads,function(th,col){
      if(th.getAttribute('data-key')===m[1]){sortBy(col,m[2]!=='asc');}
    });
  }
})();
"""


def to_html(board: Leaderboard) -> str:
    """One self-contained page (inline CSS and script, no network): sortable by any column."""
    esc = html.escape
    numeric = NUMERIC_KEYS
    head = "".join(
        f'<th data-key="{k}" data-type="{"number" if k in numeric else "text"}"'
        f' class="{"" if k in numeric else "text"}" title="sort by {esc(label)}">{esc(label)}</th>'
        for k, label in COLUMNS
    )
    body = []
    for row in board.rows:
        cells = []
        for key, _ in COLUMNS:
            raw = row.get(key)
            value = "" if raw is None else (f"{raw:.6f}" if isinstance(raw, float) else str(raw))
            text = esc(_cell_text(row, key))
            if key in SCORE_KEYS and row.get(f"{key}_ci"):
                text += f'<span class="ci">{esc(_ci_text(row, key))}</span>'
            cls = "" if key in numeric else ' class="text"'
            cells.append(f'<td data-value="{esc(value)}"{cls}>{text}</td>')
        body.append(f'<tr class="{esc(str(row.get("kind")))}">{"".join(cells)}</tr>')
    rejected = ""
    if board.rejected:
        items = "".join(
            f"<li><code>{esc(r['path'])}</code>: {esc('; '.join(r['problems'][:3]))}</li>"
            for r in board.rejected
        )
        rejected = f"<h2>Rejected submissions</h2><ul>{items}</ul>"
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>FailBench leaderboard</title><style>{_HTML_STYLE}</style></head><body>"
        "<h1>FailBench leaderboard</h1>"
        "<p>Balanced accuracy per subset (click a column to sort). Macro averages the 13"
        " two-class subsets; Real and Sim the real and simulated ones; Micro pools every"
        " sample. † reflect has failures only: failure recall, in no macro. Grey rows are the"
        " paper's published numbers; the others are submissions scored here against the"
        " dataset's labels, with 95% bootstrap intervals under each score.</p>"
        f"<p>Submissions scored against <code>{esc(describe_dataset(board.reference))}</code>;"
        f" the paper's rows are on its {PAPER_N:,} samples"
        + ("" if comparable_with_paper(board.reference) else ", not ranked with them")
        + ".</p>"
        f'<div class="wrap"><table id="board"><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table></div>{rejected}"
        f"<script>{_HTML_SCRIPT}</script></body></html>\n"
    )


def write_leaderboard(board: Leaderboard, out: str | Path) -> list[Path]:
    """``leaderboard.json``, ``.csv``, ``.md``, ``.html`` in ``out`` (each written atomically)."""
    out = Path(out)
    data = {
        "failbench_version": __version__,
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "dataset": board.dataset,
        "rows": board.rows,
        "rejected": board.rejected,
    }
    return [
        write_json_atomic(out / "leaderboard.json", data),
        write_text_atomic(out / "leaderboard.csv", to_csv(board)),
        write_text_atomic(out / "leaderboard.md", to_markdown(board)),
        write_text_atomic(out / "leaderboard.html", to_html(board)),
    ]


# --- the Hub's forms ---------------------------------------------------------------------------

BENCHMARK_TASK = "failbench"


def eval_result_entries(
    row: Mapping[str, Any],
    dataset_id: str,
    *,
    dataset_revision: str | None = None,
    source_url: str | None = None,
) -> list[Any]:
    """``huggingface_hub.EvalResultEntry`` objects of a scored row: the macro balanced
    accuracy as task ``failbench`` and each subset's score as task ``<subset>``, matching the
    tasks of :func:`benchmark_eval_yaml`. An entry holds one value, so the metric is named in
    ``notes``."""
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


def write_eval_results(board: Leaderboard, out: str | Path) -> tuple[list[Path], str | None]:
    """``out/eval.yaml`` and, when the board's reference is a Hub dataset at a pinned commit
    (:func:`eval_results_target`), for each submission row ``out/eval_results/<org__name>.yaml``
    in the Hub's ``.eval_results`` form naming that dataset and commit. Returns the files and,
    when ``eval_results/`` was not written, why."""
    out = Path(out)
    written = [write_text_atomic(out / "eval.yaml", benchmark_eval_yaml())]
    target = eval_results_target(board.reference)
    if target is None:
        return written, (
            f"eval_results/ not written: the submissions were scored on"
            f" {describe_dataset(board.reference)}, not a Hub dataset at a pinned revision"
        )
    hub_id, commit = target
    for row in board.rows:
        if row.get("kind") != "submission":
            continue
        entries = eval_result_entries(row, hub_id, dataset_revision=commit)
        written.append(
            write_text_atomic(
                out / "eval_results" / f"{slug(row['model'])}.yaml", eval_results_yaml(entries)
            )
        )
    return written, None


__all__ = [
    "SubmissionError",
    "Validation",
    "build_leaderboard",
    "benchmark_eval_yaml",
    "eval_result_entries",
    "eval_results_yaml",
    "make_submission",
    "reported_panel",
    "score_submission",
    "validate_submission",
    "write_leaderboard",
]

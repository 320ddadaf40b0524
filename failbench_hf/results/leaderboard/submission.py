"""Leaderboard submissions: the format, writing one from a run, and validating a folder.

A **submission** is a folder with two files:

* ``predictions.jsonl`` -- one line per sample of the dataset: ``sample_id``, ``prediction``
  (0 failure, 1 success, -1 invalid) and ``raw_output`` (the model's answer). No labels: they
  are the dataset's, and a submission that carries any is refused.
* ``metadata.yaml`` -- the model (``ORG/NAME``) and its revision, its type (general, embodied,
  specialist), weights (open, closed), parameter count, the detector (its name, backend kind and
  protocol: the YAML as run without the machine's settings), the task, the dataset (id,
  revision, fingerprint), the package version and the date. It is published (a public pull
  request): nothing of the machine that ran the evaluation goes in it, no URL, host, port, path
  or key (:func:`public_detector`, :func:`public_settings`; a local build's id is ``local``).

:func:`make_submission` writes one from a finished run (``failbench submit``);
:func:`validate_submission` lists every problem with its line (``failbench validate``), and
is what the leaderboard and ``upload_scripts/push_submission.py`` run before scoring. A
submission is untrusted input (it may come from a pull request): its files are checked for
kind and size before a byte is read, its YAML is loaded with bounds, and a path it names is
never opened. Answers are joined to the dataset's labels by :mod:`failbench_hf.eval.join`.
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import os
import re
import stat
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ...atomic import write_text_atomic
from ...eval.join import Joined, JoinError, Reference, join, name_some
from ...eval.prediction_lines import (
    AnswerFile,
    Parser,
    PredictionsFormatError,
    Problems,
    parser_spec,
    run_parser,
)
from ...eval.predictions import read_answers
from ...safe_yaml import YamlLoadError, safe_load_bounded
from ...usage import UsageError
from ...version import __version__
from .reference import (
    HUB_ID,
    describe_dataset,
    is_hub_dataset,
    leaderboard_reference,
    reference_summary,
)

PREDICTIONS_FILE = "predictions.jsonl"
METADATA_FILE = "metadata.yaml"
MODEL_TYPES = ("general", "embodied", "specialist")
WEIGHTS = ("open", "closed")
# A commit sha, tag or branch name; it becomes a folder of the results repo, so no "/" or "..".
_REVISION = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*")
_PARAMS = re.compile(r"\s*(\d{1,16}(?:\.\d{1,16})?)\s*([kKmMbBtT]?)\s*")
_SCALE = {"": 1, "k": 10**3, "m": 10**6, "b": 10**9, "t": 10**12}
# No model has a quadrillion parameters; a count past it is a typo or a hostile file.
MAX_PARAMS = 10**15
# A submission's files are read whole: bounds far above any real one (2,197 lines with their
# raw answers), so a link to /dev/zero or a huge file is refused before it is read.
METADATA_LIMIT = 1 << 20
PREDICTIONS_LIMIT = 256 << 20


#: What ``dataset.id`` says of a run on a local build: its path is the machine's, not the
#: submission's (the fingerprint names the data; ``--dataset`` gives the folder to validate).
LOCAL_DATASET_ID = "local"

#: The backend options a submission carries: what the model is and is shown, and how it is
#: asked to decode (the protocol). Every other option (``base_url``, ``api_key_env``,
#: concurrency, retries, time-outs, devices, batch sizes, engine settings) belongs to the
#: machine that ran it and stays there.
PROTOCOL_OPTIONS = frozenset(
    {
        "model", "revision", "api_version", "mode", "seed", "p_success", "dtype", "adapter",
        "translated_from", "image_format", "jpeg_quality", "image_detail", "send_video_as",
        "video_as", "video_num_frames", "limit_mm_per_prompt", "max_model_len", "prompt_format",
        "max_tokens_param", "max_new_tokens", "reasoning_effort", "thinking_budget",
        "thinking_level", "include_thoughts", "extra_body", "chat_template_kwargs",
        "processor_kwargs",
    }
)  # fmt: skip
#: Settings of the machine, dropped wherever they appear (a task's localizer ``model_args``).
MACHINE_OPTIONS = frozenset(
    {
        "base_url", "api_key_env", "concurrency", "max_retries", "backoff_base_s",
        "backoff_max_s", "max_retry_after_s", "timeout_s", "video_url_scheme", "device",
        "batch_size", "attn_implementation", "trust_remote_code", "tensor_parallel_size",
        "gpu_memory_utilization", "enforce_eager", "engine_kwargs", "delay_s", "log_requests",
    }
)  # fmt: skip
# A value that is a place on some machine: a path (absolute, home, relative, Windows), a URL,
# or a host:port.
_PLACE = re.compile(
    r"""\s*(?:
        [~/\\] | \.{1,2}[/\\] | [A-Za-z]:[/\\]          # a path: absolute, home, relative, Windows
        | [a-zA-Z][a-zA-Z0-9+.\-]*://                   # a URL
        | [\w\-]*[A-Za-z.][\w.\-]*:\d{1,5}(?:/|$)        # host:port (not a ratio like 16:9)
        | \[[0-9A-Fa-f:.]+\]                            # an IPv6 address
    )""",
    re.VERBOSE,
)
_URL_IN_TEXT = re.compile(r"[a-zA-Z][a-zA-Z0-9+.\-]*://\S*")


class SubmissionError(ValueError):
    """A submission that cannot be written or scored; the message says why."""


class SubmissionArgumentError(SubmissionError, UsageError):
    """A model id, revision, type, weights or params given to :func:`make_submission` that is
    not one: the command line's mistake (``failbench submit --model nope``)."""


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


# --- submit ------------------------------------------------------------------------------------


def public_settings(value: Any) -> Any:
    """``value`` as a submission may carry it: credentials dropped (:func:`.secrets.drop_secrets`),
    every :data:`MACHINE_OPTIONS` key and every value naming a place (a path, a URL, a
    host:port) left out, and a URL inside a text (a prompt) replaced by ``<url>``."""
    from ...eval.secrets import drop_secrets

    def public(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {
                k: public(x)
                for k, x in v.items()
                if k not in MACHINE_OPTIONS and not (isinstance(x, str) and _PLACE.match(x))
            }
        if isinstance(v, list):
            return [public(x) for x in v if not (isinstance(x, str) and _PLACE.match(x))]
        if isinstance(v, str):
            return _URL_IN_TEXT.sub("<url>", v)
        return v

    return public(drop_secrets(value))


def public_detector(detector: Mapping[str, Any]) -> dict[str, Any]:
    """A run's ``config.json`` detector entry as a submission names it: the detector, its
    backend kind and its protocol (the detector YAML as run, backend options limited to
    :data:`PROTOCOL_OPTIONS`), never where or how the machine reached the model."""
    config = dict(detector.get("config") or {})
    options = config.get("backend_options")
    if isinstance(options, Mapping):
        config["backend_options"] = {k: v for k, v in options.items() if k in PROTOCOL_OPTIONS}
    return {
        "name": detector.get("name"),
        "backend": config.get("backend"),
        "config": public_settings(config),
    }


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
    from ...eval.join import run_context

    run = Path(run)
    folder = run if run.is_dir() else run.parent
    try:  # what the user typed for the metadata: a wrong one is a usage error
        check_model_id(model)
        if revision is not None and not _REVISION.fullmatch(revision):
            raise SubmissionError(f"--revision {revision!r}: expected a commit or tag name")
        if model_type not in MODEL_TYPES:
            raise SubmissionError(f"--type {model_type!r}: choose one of {', '.join(MODEL_TYPES)}")
        if weights not in WEIGHTS:
            raise SubmissionError(f"--weights {weights!r}: choose one of {', '.join(WEIGHTS)}")
        n_params = parse_params(params)
    except SubmissionError as exc:
        raise SubmissionArgumentError(str(exc)) from None
    if not run.exists():
        raise SubmissionError(f"{run}: no such run folder or predictions file")
    context = run_context(folder)
    if context is None:
        raise SubmissionError(f"{folder}: not a run directory (no config.json)")
    ds = dataset or context.dataset
    # The run's own Hub dataset at the commit it was run on (recorded), not today's main.
    run_commit = context.config.dataset.get("revision")
    pinned = run_commit if dataset is None and is_hub_dataset(ds) else None
    reference = leaderboard_reference(ds, pinned if isinstance(pinned, str) else None)
    if context.fingerprint and context.fingerprint != reference.fingerprint:
        raise SubmissionError(
            f"{folder}: the run was made on dataset fingerprint {context.fingerprint}, but"
            f" {ds!r} has {reference.fingerprint}: a submission must cover the whole dataset"
            " it names (rerun on it, or give the run's own --dataset)"
        )
    answers = read_answers(run, context.parser())
    joined = join(answers, reference)
    if joined.problems:
        raise SubmissionError(f"{run}: not a valid run:\n  " + "\n  ".join(joined.problems.lines()))
    if not joined.complete:
        raise SubmissionError(
            f"{run}: a submission needs every sample of the dataset; {joined.describe()}"
        )
    out = Path(out)
    if (out / PREDICTIONS_FILE).exists() or (out / METADATA_FILE).exists():
        raise SubmissionError(f"{out}: already holds a submission; choose a new --out")
    # The reasoning trace goes along where a backend gave it apart from the answer: a thinking
    # detector's parser reads it (require_reasoning), and every reader checks each prediction
    # against its answer by that parser.
    lines = [
        json.dumps(
            {"sample_id": a.sample_id, "prediction": a.prediction, "raw_output": a.raw_output}
            | ({"reasoning": a.reasoning} if a.reasoning is not None else {}),
            ensure_ascii=False,
        )
        for a in joined.answers
    ]
    config = context.config
    dataset_id = ds if ds != reference.location else config.dataset.get("spec", ds)
    if dataset_id != "mini" and not is_hub_dataset(dataset_id):
        dataset_id = LOCAL_DATASET_ID
    metadata = {
        "model": model,
        "revision": revision,
        "type": model_type,
        "weights": weights,
        "params": n_params,
        "detector": public_detector(config.detector),
        "task": {
            "name": config.task_name,
            "config": public_settings(config.task.get("config")),
        },
        "dataset": {
            "id": dataset_id,
            "revision": reference.revision,
            "fingerprint": reference.fingerprint,
            "n_samples": joined.n_expected,
        },
        "failbench_version": __version__,
        "run_failbench_version": config.failbench_version,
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
    """The problems of one submission folder (none: valid; the first
    :data:`~failbench_hf.eval.prediction_lines.SHOWN` kept, the rest counted), and what was
    read."""

    folder: Path
    problems: Problems = field(default_factory=Problems)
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


def _check_metadata(path: Path, problems: Problems) -> dict[str, Any]:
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
    from ...eval.dataset import FINGERPRINT_SCHEME  # imports datasets' helpers: import on use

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


def claimed_dataset(folder: str | Path) -> str | None:
    """The ``dataset.id`` the submission in ``folder`` says it was made on, read as
    :func:`validate_submission` reads its metadata (bounded, never a link); None if unreadable."""
    path = Path(folder) / METADATA_FILE
    return metadata_dataset(_check_metadata(path, Problems()))["id"]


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
    if dataset_id == LOCAL_DATASET_ID:  # a local build, named by its fingerprint alone
        return reference.spec != "mini" and not is_hub_dataset(reference.spec)
    if dataset_id == "mini" or is_hub_dataset(dataset_id) or is_hub_dataset(reference.spec):
        return False
    try:
        return Path(dataset_id).expanduser().resolve() == Path(reference.location).resolve()
    except (OSError, ValueError, RuntimeError):
        return False


@functools.cache
def _bundled_parser_specs() -> tuple[dict[str, Any], ...]:
    """The parser specs the package's own tasks and detectors use."""
    from ...eval.tasks import bundled_names, load_detector, load_task

    specs = [load_task(n).parser for n in bundled_names("task")]
    specs += [d.parser for n in bundled_names("detector") if (d := load_detector(n)).parser]
    return tuple(specs)


def submission_parser(metadata: Mapping[str, Any]) -> Parser | None:
    """The parser a submission's metadata names (its detector's, else its task's), which every
    prediction must follow from: the one check of :func:`.predictions.run_parser`. A submission
    is untrusted, and a parser spec may hold a regular expression, so it must be one the
    package's own tasks or detectors use; another is a PredictionsFormatError."""
    spec = parser_spec(metadata)
    if spec is not None and spec not in _bundled_parser_specs():
        raise PredictionsFormatError(
            f"parser {_short(spec)} is not one of the bundled tasks' or detectors' parsers; a"
            " submission's answers are checked by a parser the package ships"
        )
    return run_parser(metadata)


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
            answers = read_answers(folder / PREDICTIONS_FILE, submission_parser(v.metadata))
        except PredictionsFormatError as exc:
            v.problems.append(f"{folder / METADATA_FILE}: {exc}")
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

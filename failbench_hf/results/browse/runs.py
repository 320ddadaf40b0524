"""``failbench browse``: the runs it shows and the samples it selects.

Each run's predictions file, name and config (:func:`open_runs`), its answers joined to the
dataset (:func:`join_runs`, with raw answers and traces parked in the on-disk :class:`Details`
until their sample's page is written), the dataset the runs were made on (:func:`dataset_spec`)
and the ``--filter`` selection (:func:`parse_filter`, :func:`select_samples`).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...eval.join import JoinError, Reference, check_joined, join
from ...eval.prediction_lines import Answer, PredictionsFormatError
from ...eval.predictions import read_answers, resolve_predictions_path
from ...eval.runconfig import RunConfig
from ...names import did_you_mean
from ...subsets import LABEL_NAMES, SUBSETS
from ...usage import UsageError


class BrowseError(ValueError):
    """Bad input for ``failbench browse``; the message names the file, sample or option."""


class BrowseUsageError(BrowseError, UsageError):
    """An option spelled wrong or one the runs given cannot serve (``--filter disagree`` with one
    run): the command line's mistake, not the data's."""


# --- runs --------------------------------------------------------------------------------------


@dataclass
class BrowseRun:
    """One run as the browser reads it: its name and each sample's answer (0, 1, -1)."""

    index: int
    predictions: Path
    label: str
    config: RunConfig | None
    answers: dict[str, int] = field(default_factory=dict)
    # What the join found about the records (labels that disagree with the dataset's, a torn
    # last line): said on the page, never used.
    notes: list[str] = field(default_factory=list)


def outcome(prediction: int | None, label: int) -> str | None:
    """The run's result on one sample: "right", "wrong" (an invalid answer is wrong), or None
    when the run did not answer it; "unlabelled" for a judged episode with no label."""
    if prediction is None:
        return None
    if label not in (0, 1):
        return "unlabelled"
    return "right" if prediction == label else "wrong"


def label_name(label: int) -> str:
    """failure / success, or "unlabelled" (-1: a judged episode whose data has no label)."""
    return LABEL_NAMES[label] if label in (0, 1) else "unlabelled"


# --- filters -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Filter:
    """One ``--filter``: ``all-wrong``, ``any-wrong``, ``disagree``, ``subset=S``, ``label=L``,
    ``verdict=V`` or ``failure_type=T`` (the row's ``provenance.failure_type``, exact)."""

    kind: str
    value: str | int | None = None


def parse_filter(text: str) -> Filter:
    """A :class:`Filter` from its command-line spelling, with an error that lists the choices."""
    if text in ("all-wrong", "any-wrong", "disagree"):
        return Filter(text)
    key, sep, value = text.partition("=")
    if sep and key == "subset":
        if value not in SUBSETS:
            raise BrowseUsageError(
                f"--filter {text}: unknown subset{did_you_mean(value, SUBSETS)};"
                f" choose from {', '.join(SUBSETS)}"
            )
        return Filter("subset", value)
    if sep and key == "verdict":
        # The episodes a run called failures (or successes): what a judged run is read for.
        verdicts = {LABEL_NAMES[0]: 0, LABEL_NAMES[1]: 1, "invalid": -1}
        if value not in verdicts:
            raise BrowseUsageError(f"--filter {text}: verdict is failure, success or invalid")
        return Filter("verdict", verdicts[value])
    if sep and key == "failure_type":
        if not value:
            raise BrowseUsageError(
                f"--filter {text}: give the failure type, e.g. failure_type=slip"
            )
        return Filter("failure_type", value)
    if sep and key == "label":
        names = {"0": 0, "1": 1, LABEL_NAMES[0]: 0, LABEL_NAMES[1]: 1}
        if value not in names:
            raise BrowseUsageError(f"--filter {text}: label is failure, success, 0 or 1")
        return Filter("label", names[value])
    raise BrowseUsageError(
        f"--filter {text!r}: expected all-wrong, any-wrong, disagree, subset=S, label=L,"
        " verdict=V or failure_type=T"
    )


def filter_keeps(
    f: Filter,
    sid: str,
    subset: str,
    label: int,
    runs: Sequence[BrowseRun],
    failure_type: str | None = None,
) -> bool:
    if f.kind == "failure_type":
        return failure_type == f.value
    if f.kind == "subset":
        return subset == f.value
    if f.kind == "label":
        return label == f.value
    answers = [r.answers[sid] for r in runs if sid in r.answers]
    if f.kind == "verdict":
        return f.value in answers
    if f.kind == "disagree":
        # The runs that answered do not all give the same answer (invalid is an answer of its own).
        return len(set(answers)) > 1
    wrong = [a != label for a in answers]
    if f.kind == "any-wrong":
        return any(wrong)
    # all-wrong: every selected run answered the sample, and every one of them got it wrong.
    return len(answers) == len(runs) and all(wrong)


def select_samples(
    sample_ids: Sequence[str],
    subsets: Sequence[str],
    labels: Sequence[int],
    runs: Sequence[BrowseRun],
    filters: Sequence[Filter] = (),
    limit: int | None = None,
    failure_types: Sequence[str | None] | None = None,
) -> list[int]:
    """Row indices (dataset order) that pass every filter, then the first ``limit`` of them."""
    types = list(failure_types) if failure_types is not None else [None] * len(sample_ids)
    needs = {"all-wrong": 1, "any-wrong": 1, "disagree": 2}
    for f in filters:
        if len(runs) < needs.get(f.kind, 0):
            raise BrowseUsageError(
                f"--filter {f.kind} needs at least {needs[f.kind]} run(s); {len(runs)} given"
            )
    picked = [
        i
        for i, (sid, sub, lab, ft) in enumerate(
            zip(sample_ids, subsets, labels, types, strict=True)
        )
        if all(filter_keeps(f, sid, sub, lab, runs, ft) for f in filters)
    ]
    return picked if limit is None else picked[: max(0, limit)]


# --- detail store ------------------------------------------------------------------------------


class Details:
    """Each record's raw answer, trace and extras, kept on disk until its sample's page is written."""

    def __init__(self, path: Path):
        self.db = sqlite3.connect(str(path))
        self.db.execute(
            "CREATE TABLE d (run INTEGER, sid TEXT, raw TEXT, reasoning TEXT, extra TEXT,"
            " PRIMARY KEY (sid, run))"
        )

    def add(self, run: int, answers: Sequence[Answer]) -> None:
        def extra(a: Answer) -> str:
            # The runner's ``extra`` (localization, frame indices) as the line wrote it.
            value = a.fields.get("extra")
            return json.dumps(value, default=str) if isinstance(value, Mapping) else "{}"

        self.db.executemany(
            "INSERT INTO d VALUES (?, ?, ?, ?, ?)",
            ((run, a.sample_id, a.raw_output, a.reasoning, extra(a)) for a in answers),
        )
        self.db.commit()

    def of(self, sid: str) -> dict[int, dict[str, Any]]:
        rows = self.db.execute("SELECT run, raw, reasoning, extra FROM d WHERE sid = ?", (sid,))
        return {
            run: {"raw": raw or "", "reasoning": reasoning, "extra": json.loads(extra)}
            for run, raw, reasoning, extra in rows
        }

    def close(self) -> None:
        self.db.close()


def open_runs(paths: Sequence[str | Path]) -> list[BrowseRun]:
    """Each run's predictions file, name and config (its answers are read by :func:`join_runs`
    once the dataset they are joined to is known)."""
    from ...eval.runconfig import read_run_config, run_label

    runs = []
    for i, path in enumerate(paths):
        p = resolve_predictions_path(path)
        config = read_run_config(p.parent, missing_ok=True)
        runs.append(BrowseRun(i, p, run_label(p, config), config))
    return runs


def join_runs(
    runs: Sequence[BrowseRun], reference: Reference, details: Details, hint: str = ""
) -> None:
    """Read each run's answers and join them to the dataset by :func:`failbench_hf.eval.join.join`
    (the join ``failbench score`` uses): an unreadable line or an id the dataset does not
    hold is an error naming it; a label the records carry that disagrees is a note, and the
    dataset's is used. One run's answers are in memory at a time: its answer per sample is
    kept, its raw answers and traces go to ``details``."""
    for run in runs:
        try:
            answers = read_answers(
                run.predictions, run.config.parser() if run.config is not None else None
            )
        except PredictionsFormatError as exc:
            raise BrowseError(f"{run.predictions.parent}: {exc}") from None
        if not answers.answers and not answers.problems:
            raise BrowseError(f"{run.predictions}: the run has no finished sample")
        joined = join(answers, reference)
        try:
            check_joined(joined, allow_disagreements=True)
        except JoinError as exc:
            raise BrowseError(f"{exc}{hint}") from exc
        run.answers = dict(zip(joined.sample_ids, joined.predictions, strict=True))
        run.notes = [f"{d}; the dataset's are used" for d in joined.disagreements]
        if joined.torn_line is not None:
            run.notes.append(
                f"{run.predictions}:{joined.torn_line}: the last line is incomplete (a write"
                " cut short); that sample is shown as not answered"
            )
        details.add(run.index, joined.answers)
        del answers, joined


def dataset_spec(given: str | None, runs: Sequence[BrowseRun]) -> str:
    """``--dataset`` when given, else the dataset every run was made on, else ``mini``."""
    if given:
        return given
    specs = set()
    for run in runs:
        ds = run.config.dataset if run.config else {}
        if not isinstance(ds, Mapping):
            continue
        spec = ds.get("spec")
        location = ds.get("location")
        specs.add("mini" if spec == "mini" else (location or spec))
    specs.discard(None)
    if len(specs) > 1:
        raise BrowseError(
            f"the runs were made on different datasets ({', '.join(sorted(specs))}):"
            " pass the one to browse with --dataset"
        )
    return specs.pop() if specs else "mini"

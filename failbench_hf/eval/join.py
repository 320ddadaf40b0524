"""Scores come from the dataset's labels: the join of answers onto the dataset, with coverage.

Every score the package reports of a finished run or a submission (``failbench score``, the
leaderboard, ``validate``, every analysis in :mod:`failbench_hf.results.analysis`) goes through
:func:`join`: the answers' sample ids are looked up in the dataset's index (``sample_id``,
``subset``, ``label``), and the label scored is the dataset's. A label written in the answers
is never used; one that disagrees with the dataset is a problem naming the samples (a file whose
labels were set equal to its predictions is refused, not scored 1.000). An id the dataset does
not hold, or one outside the task's selection, is a problem naming it.

What was expected is the task's selection on the dataset (its subsets, its view filter, the
run's shard: :func:`failbench_hf.eval.dataset.select_samples`, the same rule the runner used),
so a score always says what it covers: n scored of N expected, the subsets present, and the
subsets the task names that have no sample at all (a dataset built with a few subsets only).
A :class:`Joined` that is not complete gives no macro average over a group that lacks one of
its subsets (:func:`score_joined`); a run cut off mid-write (a torn last line) is reported.

Answers are read by :func:`failbench_hf.eval.predictions.read_answers`, which collects every
problem with its line instead of stopping at the first, so ``validate`` can list them all. It
reads a run's ``predictions.jsonl`` and a submission's (which has no labels) alike. The run's
``config.json`` is read by :func:`failbench_hf.eval.runconfig.read_run_config` and the dataset
opened by :func:`failbench_hf.eval.dataset.open_dataset`: this module never imports the runner.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from ..scoring import INVALID_DEFAULT, ScoringInputError, score
from ..subsets import PAPER_ORDER
from ..tables import subset_counts
from ..usage import UsageError
from .dataset import RunError, made_dataset, open_dataset, select_samples
from .prediction_lines import (
    SHOWN,
    Answer,
    AnswerFile,
    PredictionsFormatError,
    Problems,
)
from .predictions import read_answers, resolve_predictions_path
from .runconfig import CONFIG_FILE, RunConfig, invalid_policy, read_run_config
from .rundir import withhold_macros
from .tasks import (
    TaskConfig,
    TaskConfigError,
    load_detector,
    load_task,
    validate_detector,
    validate_task,
)

__all__ = [
    "JoinError",
    "Joined",
    "Reference",
    "RunContext",
    "ScoredRow",
    "check_joined",
    "counts_of",
    "join",
    "join_path",
    "name_some",
    "reference_for",
    "reference_of",
    "results_with_coverage",
    "run_context",
    "score_joined",
    "score_path",
]


class JoinError(ValueError):
    """Answers that cannot be scored against the dataset; the message names what is wrong."""


class JoinUsageError(JoinError, UsageError):
    """A task or ``--subsets`` the command line names that is none: a usage error (exit 2)."""


def _join_error(exc: Exception) -> JoinError:
    """``exc`` (a task's or dataset's error) as a JoinError, a usage error if it was one."""
    return (JoinUsageError if isinstance(exc, UsageError) else JoinError)(str(exc))


def name_some(items: Sequence[str], shown: int = SHOWN) -> str:
    """``a, b, c and 7 more``: the first ``shown`` items of a list for an error message."""
    head = ", ".join(str(x) for x in items[:shown])
    return head + (f" and {len(items) - shown} more" if len(items) > shown else "")


# --- the dataset side --------------------------------------------------------------------------


@dataclass
class Reference:
    """The dataset's truth for one task: what is expected, in dataset order, and every label.

    ``expected`` are the task's selection (subsets, view filter, shard); ``subset_of`` and
    ``label_of`` cover every row of the opened dataset, so an id outside the selection can be
    told apart from one the dataset does not hold. ``absent_subsets`` are subsets the task
    names that have no row in the dataset. ``roles_of`` is each row's view roles in order (the
    crop comparison leaves out the samples whose only view is a wrist camera).
    """

    spec: str
    location: str
    fingerprint: str
    revision: str | None
    task_name: str
    task_subsets: list[str]
    expected: list[str]
    subset_of: dict[str, str]
    label_of: dict[str, int]
    absent_subsets: list[str]
    roles_of: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: Each row's ``failure_type`` (provenance; None for successes and where the source gives
    #: none), for the breakdown by failure type.
    failure_type_of: dict[str, str | None] = field(default_factory=dict)

    @property
    def expected_by_subset(self) -> dict[str, int]:
        return dict(Counter(self.subset_of[s] for s in self.expected))


def _view_filter_solver(task: Any, detector: Any | None) -> Any:
    # Imported here: the solver loads the media stack, which a join of answers needs only to
    # apply the view filter (the analyses and the leaderboard import this module for less).
    from ..resources import cache_root
    from .solver import Solver

    # Which rows a task keeps depends on the task's view filter alone (Solver.keeps reads task
    # fields only), so a predictions file without a recorded detector is filtered with a
    # baseline detector: the same rule the runner applied, not a second copy of it.
    return Solver(task, detector or load_detector("always-failure"), cache_root() / "media")


# Opened references, by the dataset folder's state and the task: the analyses and the leaderboard
# join many runs to one dataset, and reopening it for each costs a load_dataset call.
_REFERENCES: dict[tuple[Any, ...], Reference] = {}


def _folder_state(dataset: str) -> tuple[Any, ...] | None:
    """A local dataset folder's files with sizes and mtimes (any change changes it), or None
    for a Hub id (never cached here: ``datasets`` keeps its own cache of downloads)."""
    folder = made_dataset(dataset)
    if folder is None:
        folder = Path(dataset).expanduser()
        if not folder.is_dir():
            return None
    files = []
    for f in sorted(folder.rglob("*")):
        if f.is_file():
            st = f.stat()
            files.append((str(f.relative_to(folder)), st.st_size, st.st_mtime_ns))
    return (str(folder.resolve()), tuple(files))


def reference_for(
    dataset: str,
    task: Any = "failbench",
    *,
    detector: Any | None = None,
    shard: tuple[int, int] | None = None,
) -> Reference:
    """The :class:`Reference` of ``task`` (a name, a YAML path or a TaskConfig) on ``dataset``
    (``mini``, a directory or a Hub id), opened with the runner's own loader.

    A local folder's reference is kept for the process while none of its files changes;
    callers share it and must not modify it."""
    try:
        task_cfg = task if isinstance(task, TaskConfig) else load_task(task)
        state = _folder_state(dataset)
        key = (dataset, state, json.dumps(task_cfg.raw, sort_keys=True, default=str), shard)
        if state is not None and key in _REFERENCES:
            return _REFERENCES[key]
        data = open_dataset(dataset, task_cfg)
    except (RunError, TaskConfigError) as exc:
        raise _join_error(exc) from exc
    reference = reference_of(data, task_cfg, dataset, detector=detector, shard=shard)
    if state is not None:
        _REFERENCES[key] = reference
    return reference


def reference_of(
    data: Any,
    task_cfg: Any,
    spec: str,
    *,
    detector: Any | None = None,
    shard: tuple[int, int] | None = None,
) -> Reference:
    """The :class:`Reference` of ``task_cfg`` (a TaskConfig) on a dataset the caller has opened
    already (a :class:`failbench_hf.eval.dataset.DatasetHandle`), so a reader that also needs
    the rows themselves (the browser's frames) opens the dataset once."""
    present = set(data.subsets)
    absent = [s for s in task_cfg.subsets if s not in present]
    if len(absent) == len(task_cfg.subsets):
        expected: list[str] = []
    else:
        solver = _view_filter_solver(task_cfg, detector)
        expected = [data.sample_ids[i] for i in select_samples(data, task_cfg, solver, shard, None)]
    return Reference(
        spec=spec,
        location=data.location,
        fingerprint=data.fingerprint,
        revision=task_cfg.revision,
        task_name=task_cfg.name,
        task_subsets=list(task_cfg.subsets),
        expected=expected,
        subset_of=dict(zip(data.sample_ids, data.subsets, strict=True)),
        label_of=dict(zip(data.sample_ids, data.labels, strict=True)),
        absent_subsets=absent,
        roles_of={
            sid: tuple(str(v.get("role")) for v in views)
            for sid, views in zip(data.sample_ids, data.views, strict=True)
        },
        failure_type_of=_failure_types(data),
    )


def _failure_types(data: Any) -> dict[str, str | None]:
    """``sample_id -> provenance.failure_type`` of an opened dataset (empty without the column)."""
    ds = data.dataset
    if "provenance" not in ds.column_names:
        return {}
    column = ds.select_columns(["provenance"]).with_format("arrow")[:]["provenance"]
    types = column.combine_chunks().field("failure_type").to_pylist()
    return dict(zip(data.sample_ids, types, strict=True))


@dataclass
class RunContext:
    """What a run directory's ``config.json`` says the answers were made against."""

    task: Any
    detector: Any | None
    dataset: str
    fingerprint: str | None
    shard: tuple[int, int] | None
    config: RunConfig

    def parser(self) -> Any:
        """The parser the run's task and detector name (:meth:`.runconfig.RunConfig.parser`):
        every prediction of the run must follow from its ``raw_output`` by it. None for an
        ensemble (no detector config: its predictions are votes)."""
        try:
            return self.config.parser()
        except PredictionsFormatError as exc:
            raise JoinError(f"{self.dataset}: {exc}") from None


def run_context(directory: str | Path) -> RunContext | None:
    """The task, detector, dataset and shard recorded in ``directory/config.json`` (a run), or
    None when there is no config. A config that cannot be read is a JoinError naming it."""
    try:
        config = read_run_config(directory, missing_ok=True)
    except RunError as exc:
        raise JoinError(str(exc)) from None
    if config is None:
        return None
    path = Path(directory) / CONFIG_FILE
    try:
        task_part = config.task
        task = validate_task(dict(task_part["config"]), Path(task_part.get("source", path)))
        det_part = config.detector
        detector = None
        if det_part.get("config"):
            # Only the task decides which samples are expected; a detector this version
            # cannot validate (a plugin backend not installed here) leaves that unchanged.
            with contextlib.suppress(TaskConfigError):
                detector = validate_detector(
                    dict(det_part["config"]), Path(det_part.get("source", path))
                )
        location = config.dataset_location
        # A local dataset is reopened where it was; "mini" and Hub ids by their name.
        dataset = location if Path(location).exists() else config.dataset["spec"]
    except (OSError, KeyError, TypeError, TaskConfigError) as exc:
        raise JoinError(f"{path}: cannot read the run's task and dataset ({exc})") from exc
    return RunContext(task, detector, dataset, config.fingerprint, config.shard, config)


class ScoredRow(NamedTuple):
    sample_id: str
    subset: str
    label: int
    prediction: int


# --- the join ----------------------------------------------------------------------------------


@dataclass
class Joined:
    """Answers joined to the dataset: aligned lists in dataset order, problems and coverage.

    ``labels`` are the dataset's. ``problems`` hold every reason the answers cannot be trusted
    (unknown ids, ids outside the task's selection, labels or subsets that disagree with the
    dataset, unreadable lines); ``missing`` the expected ids without an answer, per subset.
    """

    reference: Reference
    answers: list[Answer]
    sample_ids: list[str]
    subsets: list[str]
    labels: list[int]
    predictions: list[int]
    missing: dict[str, list[str]]
    problems: Problems
    torn_line: int | None
    source: str
    # The parts of ``problems``, for a caller that lists them one per line (validate).
    unknown: list[Answer] = field(default_factory=list)
    outside: list[Answer] = field(default_factory=list)
    disagreements: list[str] = field(default_factory=list)
    #: The problems that are not a disagreeing label or subset (see :attr:`unplaceable`).
    unplaced: Problems = field(default_factory=Problems)

    def rows(self) -> list[ScoredRow]:
        """One (sample_id, subset, label, prediction) per scored sample, labels the dataset's."""
        return [
            ScoredRow(*t)
            for t in zip(self.sample_ids, self.subsets, self.labels, self.predictions, strict=True)
        ]

    @property
    def unplaceable(self) -> list[str]:
        """The problems that are not a disagreeing label or subset: unreadable lines, ids the
        dataset does not hold, ids outside the task's selection. A reader that shows the
        dataset's labels (the report, the browser) refuses these and only notes a file's own
        label that disagrees, since that label is never used."""
        return self.unplaced

    @property
    def n_scored(self) -> int:
        return len(self.sample_ids)

    @property
    def n_expected(self) -> int:
        return len(self.reference.expected)

    @property
    def n_missing(self) -> int:
        return sum(len(v) for v in self.missing.values())

    @property
    def subsets_present(self) -> list[str]:
        have = set(self.subsets)
        return [s for s in PAPER_ORDER if s in have]

    @property
    def subsets_lacking(self) -> list[str]:
        """Subsets the task names that have no scored sample (absent from the dataset, or
        every one of their samples unanswered)."""
        have = set(self.subsets)
        return [s for s in PAPER_ORDER if s in self.reference.task_subsets and s not in have]

    @property
    def complete(self) -> bool:
        return (
            not self.missing
            and not self.reference.absent_subsets
            and self.torn_line is None
            and self.n_scored > 0
        )

    def coverage(self) -> dict[str, Any]:
        """What the score covers, as JSON-ready data (for --json, results and leaderboards)."""
        per_subset = {}
        expected = self.reference.expected_by_subset
        scored = Counter(self.subsets)
        for s in PAPER_ORDER:
            if s in expected or s in self.reference.task_subsets:
                per_subset[s] = {
                    "scored": scored.get(s, 0),
                    "expected": expected.get(s, 0),
                    "in_dataset": s not in self.reference.absent_subsets,
                }
        return {
            "complete": self.complete,
            "n_scored": self.n_scored,
            "n_expected": self.n_expected,
            "n_missing": self.n_missing,
            "task": self.reference.task_name,
            "subsets_expected": [s for s in PAPER_ORDER if s in self.reference.task_subsets],
            "subsets_present": self.subsets_present,
            "subsets_absent_from_dataset": list(self.reference.absent_subsets),
            "per_subset": per_subset,
            "torn_last_line": self.torn_line,
            "dataset": {
                "spec": self.reference.spec,
                "fingerprint": self.reference.fingerprint,
                "revision": self.reference.revision,
            },
        }

    def describe(self) -> str:
        """One paragraph saying what is covered, for the top of a table."""
        c = self.coverage()
        lines = [
            f"coverage: {c['n_scored']} of {c['n_expected']} expected samples scored"
            f" (task {c['task']}); subsets present {len(c['subsets_present'])} of"
            f" {len(c['subsets_expected'])}"
        ]
        if self.reference.absent_subsets:
            lines.append(
                f"  the dataset has no sample of {len(self.reference.absent_subsets)} subset(s)"
                f" the task names: {', '.join(self.reference.absent_subsets)}"
            )
        for s, ids in self.missing.items():
            lines.append(
                f"  {s}: {c['per_subset'][s]['scored']} of {c['per_subset'][s]['expected']}"
                f" answered; missing {name_some(ids, 5)}"
            )
        if self.torn_line is not None:
            lines.append(
                f"  {self.source}:{self.torn_line}: the last line is incomplete (a write cut"
                " short, e.g. a crash); that sample is counted as missing"
            )
        return "\n".join(lines)


def _disagreements(
    answers: Iterable[Answer], what: str, truth: Mapping[str, Any], note: str
) -> str | None:
    """One problem naming the answers whose ``what`` (label or subset) is not the dataset's."""
    bad = [
        (a, getattr(a, what))
        for a in answers
        if getattr(a, what) is not None
        and a.sample_id in truth
        and getattr(a, what) != truth[a.sample_id]
    ]
    if not bad:
        return None
    return f"{len(bad)} {what}(s) disagree with the dataset's{note}: " + name_some(
        [
            f"{a.sample_id!r} line {a.line} says {v!r}, dataset {truth[a.sample_id]!r}"
            for a, v in bad
        ]
    )


def join(answers: AnswerFile, reference: Reference) -> Joined:
    """Join ``answers`` to ``reference``: dataset labels, problems, coverage (never raises)."""
    unplaced = Problems(answers.problems)
    by_id = {a.sample_id: a for a in answers.answers}
    expected = set(reference.expected)
    unknown = [a for a in answers.answers if a.sample_id not in reference.subset_of]
    outside = [
        a
        for a in answers.answers
        if a.sample_id in reference.subset_of and a.sample_id not in expected
    ]
    if unknown:
        unplaced.append(
            f"{len(unknown)} sample id(s) not in dataset {reference.spec!r}:"
            f" {name_some([f'{a.sample_id!r} (line {a.line})' for a in unknown])}"
        )
    if outside:
        unplaced.append(
            f"{len(outside)} sample id(s) outside task {reference.task_name!r}'s selection:"
            f" {name_some([f'{a.sample_id!r} (line {a.line})' for a in outside])}"
        )
    disagreements = [
        problem
        for what, truth, note in (
            ("label", reference.label_of, " (labels are the dataset's, never the file's)"),
            ("subset", reference.subset_of, ""),
        )
        if (problem := _disagreements(answers.answers, what, truth, note))
    ]
    problems = Problems(unplaced)
    problems.extend(disagreements)
    ordered = [by_id[s] for s in reference.expected if s in by_id]
    missing: dict[str, list[str]] = {}
    for sid in reference.expected:
        if sid not in by_id:
            missing.setdefault(reference.subset_of[sid], []).append(sid)
    missing = {s: missing[s] for s in PAPER_ORDER if s in missing}
    return Joined(
        reference=reference,
        answers=ordered,
        sample_ids=[a.sample_id for a in ordered],
        subsets=[reference.subset_of[a.sample_id] for a in ordered],
        labels=[reference.label_of[a.sample_id] for a in ordered],
        predictions=[a.prediction for a in ordered],
        missing=missing,
        problems=problems,
        torn_line=answers.torn_line,
        source=str(answers.path),
        unknown=unknown,
        outside=outside,
        disagreements=disagreements,
        unplaced=unplaced,
    )


def join_path(
    path: str | Path,
    dataset: str | None = None,
    task: Any | None = None,
    *,
    check_fingerprint: bool = False,
    subsets: Sequence[str] | None = None,
) -> Joined:
    """Read a run directory or predictions file and join it to its dataset.

    The dataset is ``dataset`` if given, else the run's (``config.json``); the task is ``task``
    if given, else the run's, else ``failbench`` (all subsets). A file with neither a run
    config nor ``dataset`` is a JoinError: there would be no labels to score against.
    With ``check_fingerprint``, a dataset whose fingerprint differs from the run's is an error;
    otherwise it is a note on stderr. ``subsets`` narrows the task to those subsets (the
    paper's Guardian-vs-InternVL3 comparison on eleven, L757): the other subsets' answers are
    set aside, so the scores and macros are over the named subsets only.
    """
    file = resolve_predictions_path(path)
    context = run_context(file.parent)
    if dataset is None and context is None:
        raise JoinError(
            f"{file}: no run {CONFIG_FILE} beside it, so no dataset to take labels from;"
            " give --dataset (mini, a directory or a Hub id)"
        )
    ds = dataset or context.dataset
    task_cfg = task or (context.task if context else "failbench")
    if subsets is not None:
        task_cfg = _narrowed(task_cfg, subsets)
    reference = reference_for(
        ds,
        task_cfg,
        detector=context.detector if context and task is None else None,
        shard=context.shard if context and task is None else None,
    )
    # Compared only under the run's own task: another task may open another config.
    if (
        context
        and task is None
        and context.fingerprint
        and context.fingerprint != reference.fingerprint
    ):
        message = (
            f"{file.parent}: the run was made on dataset fingerprint {context.fingerprint};"
            f" {ds!r} now has {reference.fingerprint}"
        )
        if check_fingerprint:
            raise JoinError(message)
        print(f"note: {message}; labels are taken from {ds!r}", file=sys.stderr)
    answers = read_answers(file, context.parser() if context else None)
    if subsets is not None:
        # An id the dataset does not hold stays in, so the join still names it.
        keep = set(reference.task_subsets)
        answers = dataclasses.replace(
            answers,
            answers=[
                a
                for a in answers.answers
                if a.sample_id not in reference.subset_of
                or reference.subset_of[a.sample_id] in keep
            ],
        )
    return join(answers, reference)


def _narrowed(task: Any, subsets: Sequence[str]) -> TaskConfig:
    """``task`` restricted to ``subsets`` (each one of the task's), a JoinError otherwise."""
    try:
        cfg = task if isinstance(task, TaskConfig) else load_task(task)
    except TaskConfigError as exc:
        raise _join_error(exc) from exc
    wanted = list(dict.fromkeys(subsets))
    unknown = [s for s in wanted if s not in cfg.subsets]
    if unknown or not wanted:
        raise JoinUsageError(
            f"--subsets: {', '.join(unknown) or '(none given)'} not among task {cfg.name!r}'s"
            f" subsets ({', '.join(cfg.subsets)})"
        )
    kept = [s for s in cfg.subsets if s in set(wanted)]
    # The raw mapping keys the reference cache, so it must say the narrowed subsets too.
    return dataclasses.replace(cfg, subsets=kept, raw={**cfg.raw, "subsets": kept})


# --- scoring a join ----------------------------------------------------------------------------


def check_joined(joined: Joined, *, allow_disagreements: bool = False) -> None:
    """A JoinError listing every problem of ``joined`` (with ``allow_disagreements``, only the
    :attr:`Joined.unplaceable` ones); nothing when there is none."""
    problems = joined.unplaceable if allow_disagreements else joined.problems
    if problems:
        raise JoinError(
            f"{joined.source}: cannot be scored against dataset {joined.reference.spec!r}:\n  "
            + "\n  ".join(problems.lines())
        )


def score_joined(
    joined: Joined,
    *,
    invalid: str = INVALID_DEFAULT,
    bootstrap: int = 0,
    seed: int = 0,
    strict: bool = True,
) -> dict[str, Any]:
    """``scoring.score`` of a join (the dataset's labels), with macros over a group that lacks
    a subset withheld. With ``strict`` (the default) a join with problems is a JoinError."""
    if strict:
        check_joined(joined)
    if not joined.sample_ids:
        raise JoinError(f"{joined.source}: no answer of the task's samples to score")
    try:
        results = score(
            joined.predictions,
            joined.labels,
            joined.subsets,
            invalid=invalid,
            bootstrap=bootstrap,
            seed=seed,
        )
    except ScoringInputError as exc:
        raise JoinError(f"{joined.source}: {exc}") from exc
    withhold_macros(results, joined)
    return results


def score_path(
    predictions: str | Path,
    dataset: str | None = None,
    task: Any | None = None,
    *,
    subsets: Sequence[str] | None = None,
    invalid: str | None = None,
    bootstrap: int = 0,
    seed: int = 0,
) -> tuple[dict[str, Any], Joined]:
    """``failbench score``: a run directory or predictions file joined to its dataset
    (:func:`join_path`) and scored (:func:`score_joined`). ``invalid`` defaults to the run's own
    task setting (``metric.invalid`` in ``config.json``), so the score matches the run's
    ``results.json``; "wrong" for a predictions file outside a run directory. ``subsets``
    narrows the task (:func:`join_path`)."""
    file = resolve_predictions_path(predictions)
    joined = join_path(file, dataset=dataset, task=task, subsets=subsets)
    if invalid is None:
        invalid = invalid_policy(read_run_config(file.parent, missing_ok=True))
    return score_joined(joined, invalid=invalid, bootstrap=bootstrap, seed=seed), joined


def counts_of(joined: Joined) -> dict[str, dict[str, int]]:
    """Per subset: n, failures, successes (the dataset's labels) and invalid answers."""
    return subset_counts(joined.rows())


def results_with_coverage(results: Mapping[str, Any], joined: Joined) -> dict[str, Any]:
    """``results`` plus a ``coverage`` entry (what ``--json`` prints and leaderboards keep)."""
    return {**results, "coverage": joined.coverage()}

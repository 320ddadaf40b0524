"""The run folder: every file of a run but ``config.json`` (:mod:`.runconfig`) and the lines of
``predictions.jsonl`` (:mod:`.predictions`), with one reader and one writer each.

Run directory (DESIGN section 6)::

    RUN/config.json        what the run was made with (:class:`.runconfig.RunConfig`); a rerun
                           into a run that holds answers must match it
    RUN/predictions.jsonl  one line per finished sample (:mod:`.predictions`: append, group fsync)
    RUN/failures.jsonl     requests that produced no answer (and samples whose media failed):
                           never answers, retried on the next run (:class:`FailureLog`)
    RUN/results.json       the score() dict over every finished sample, written atomically
    RUN/results.txt        the same as the paper-style table (what the run prints)
    RUN/localizations*.jsonl  a localize_crop transform's boxes (:class:`LocalizationStore`)
    RUN/episodes.parquet, episodes.jsonl, judge.json, judge.txt
                           a judged run's table and summaries (:mod:`failbench_hf.judge.summary`
                           computes them; :func:`write_run_file` writes them)
    RUN/.failbench-eval.lock  held while eval, judge, merge or ensemble writes the folder
                           (:mod:`.runlock`, taken by :class:`RunFolder`)

Every file is one of :data:`WRITTEN_FILES`: a link at any of their names is refused, files
written whole go through a mkstemp-named temporary sibling (:func:`write_run_file`), files
appended to are opened by :func:`~failbench_hf.atomic.open_own_file`, and an ``--out`` that
holds anything else, or an input, is refused before anything is read
(:func:`refuse_foreign_out`). ``results.json`` and ``results.txt``
are written by :func:`write_results` only, the one recipe of ``eval``, ``merge`` and
``ensemble``: a run that does not cover its task's selection is headed INCOMPLETE, records its
``coverage`` and gives no macro over a group that lacks a subset (:func:`mark_incomplete`, the
rule ``failbench score`` applies too).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import IO, Any, Protocol

from ..atomic import (
    NotOwnFile,
    open_own_file,
    read_own_file,
    refuse_not_own,
    write_bytes_atomic,
    write_json_atomic,
    write_text_atomic,
)
from ..scoring import INVALID_DEFAULT, MACRO_GROUPS, score
from ..subsets import SUBSETS
from ..tables import format_results_table, subset_counts
from .dataset import DatasetHandle, RunError
from .prediction_lines import Parser, Problems, first_seen, parser_problem
from .predictions import PREDICTIONS_FILE, PredictionRecord, iter_numbered
from .runconfig import CONFIG_FILE, RunConfig, config_differences, read_run_config
from .runlock import LOCK_FILE, RunFolderBusy, RunLock
from .secrets import redact

__all__ = [
    "CONFIG_FILE",
    "FAILURES_FILE",
    "PREDICTIONS_FILE",
    "RESULTS_FILE",
    "TABLE_FILE",
    "FailureLog",
    "RunError",
    "RunFolder",
    "write_results",
]

FAILURES_FILE = "failures.jsonl"
RESULTS_FILE = "results.json"
TABLE_FILE = "results.txt"
LOCALIZATIONS_FILE = "localizations.jsonl"
# A judged run's own files (written by :mod:`failbench_hf.judge.summary` through this module).
EPISODES_PARQUET = "episodes.parquet"
EPISODES_JSONL = "episodes.jsonl"
JUDGE_SUMMARY = "judge.json"
JUDGE_TEXT = "judge.txt"
JUDGE_PLOT = "judge.svg"
JUDGE_FILES = (EPISODES_PARQUET, EPISODES_JSONL, JUDGE_SUMMARY, JUDGE_TEXT, JUDGE_PLOT)


# --- config.json -------------------------------------------------------------------------------


def score_records(
    records: Sequence[PredictionRecord], invalid: str = INVALID_DEFAULT
) -> dict[str, Any]:
    """The ``score()`` dict of a run's records (one call for the runner, merge and report)."""
    return score(
        [r.prediction for r in records],
        [r.label for r in records],
        [r.subset for r in records],
        invalid=invalid,
    )


def _holds_results(out: Path) -> bool:
    """Whether ``out`` holds answers or localizer boxes that a new config could mix with."""
    names = [PREDICTIONS_FILE, *(n for n in _names(out) if _LOCALIZATIONS.fullmatch(n))]
    return any((out / n).is_file() and (out / n).stat().st_size > 0 for n in names)


def check_config(out: Path, config: RunConfig) -> bool:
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
        old_key = read_run_config(out).compat_key()
    except RunError as exc:
        raise RunError(f"{exc}; use a new --out") from exc
    diffs = config_differences(old_key, config.compat_key())
    if diffs:
        shown = "\n  ".join(diffs[:8]) + ("\n  ..." if len(diffs) > 8 else "")
        raise RunError(
            f"{out} holds a run with a different configuration; refusing to mix predictions."
            f" Use a new --out, or rerun with the original settings. Differences:\n  {shown}"
        )
    return False


def check_records(
    out: Path,
    data: DatasetHandle,
    allowed: Sequence[int],
    what: str,
    parser: Parser | None = None,
) -> frozenset[str]:
    """Check every record already in ``out``'s predictions against the dataset, before any
    request; returns the finished sample ids.

    A record whose sample is not in the dataset or not among the run's samples (``allowed``:
    the task's subsets and views and the shard, before ``--limit``), whose subset or label is
    not the dataset's, or that repeats a sample, is an error naming its line: resuming would
    score it (a flipped label read 1.000, an extra record made 56 of 55) after paying for every
    pending request. With the task's ``parser`` (the solver's: what made each prediction from
    its answer), a record whose ``prediction`` does not follow from its ``raw_output`` (and
    whether it had a reasoning trace) is named as edited too: predictions flipped to the labels
    with the answers left as they were would otherwise score 1.000.
    """
    path = out / PREDICTIONS_FILE
    if not path.is_file() or path.stat().st_size == 0:
        return frozenset()
    row_of = {sid: i for i, sid in enumerate(data.sample_ids)}
    allowed_rows = set(allowed)
    first_line: dict[str, int] = {}
    problems = Problems()
    for line, rec in iter_numbered(path):
        sid = rec.sample_id
        where = f"{path}:{line}: sample {sid!r}"
        earlier = first_seen(first_line, sid, line)
        if earlier is not None:
            problems.append(f"{where} is recorded again (first at line {earlier})")
            continue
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
        if parser is not None:
            problem = parser_problem(asdict(rec), f"{path}:{line}", parser)
            if problem:
                problems.append(problem)
    if problems:
        shown = "\n  ".join(problems.lines())
        raise RunError(
            f"{path} does not match the dataset ({len(problems)} problem(s)); nothing was"
            f" requested:\n  {shown}\nThe file was edited or belongs to another dataset or"
            " run: use a new --out, or remove the lines named"
        )
    return frozenset(first_line)


# --- the folder, its lock and its failure log --------------------------------------------------


#: The files of a run folder that eval, judge, merge, judge-merge and ensemble write: none may
#: be a link or a FIFO (a folder unpacked from someone's archive must not reach outside itself).
#: The localize_crop transforms' box files (``localizations-<n>.jsonl`` for the n-th) are too.
WRITTEN_FILES = (
    LOCK_FILE,
    CONFIG_FILE,
    PREDICTIONS_FILE,
    FAILURES_FILE,
    RESULTS_FILE,
    TABLE_FILE,
    LOCALIZATIONS_FILE,
    *JUDGE_FILES,
)
_LOCALIZATIONS = re.compile(r"localizations(-[1-9][0-9]*)?\.jsonl")
# What a crashed whole-file write leaves (write_bytes_atomic's mkstemp name) and the folders a
# multi-process launch writes its ranks to.
_TEMP = re.compile(r"\.(.+)\.[A-Za-z0-9_]{6,}\.tmp")
_RANK_FOLDER = re.compile(r"shard-[0-9]+-of-[0-9]+")


def localizations_file(n: int) -> str:
    """The box file of a run's ``n``-th localize_crop transform."""
    return LOCALIZATIONS_FILE if n == 0 else f"localizations-{n}.jsonl"


def is_run_file(name: str) -> bool:
    """Whether ``name`` is one of the files a run folder holds."""
    return name in WRITTEN_FILES or bool(_LOCALIZATIONS.fullmatch(name))


def _names(out: Path) -> list[str]:
    try:
        return sorted(os.listdir(out))
    except (FileNotFoundError, NotADirectoryError):
        return []


def refuse_foreign_files(out: Path) -> None:
    """A RunError naming the first of ``out``'s run files that is a symbolic link, a hard link
    shared with another file, a FIFO or a folder; checked before anything is written. (Each
    in-place open also refuses links itself: :func:`..atomic.open_own_file`.)"""
    for name in [*WRITTEN_FILES, *(n for n in _names(out) if _LOCALIZATIONS.fullmatch(n))]:
        try:
            refuse_not_own(out / name)
        except NotOwnFile as exc:
            raise RunError(str(exc)) from None


def refuse_foreign_out(
    out: str | Path, inputs: Sequence[str | Path] = (), *, flag: str = "--out"
) -> None:
    """Refuse, in one line and before anything is read, an ``out`` a run cannot be written to
    without touching what is not the run's: one of ``inputs`` lies in it (or is it), it holds a
    file or folder a run does not write (someone's dataset, notes, a table), or it holds run
    files without the ``config.json`` every run writes first (a user's own ``judge.txt``)."""
    out = Path(out)
    real = out.resolve()
    for item in inputs:
        path = Path(item).expanduser()
        if path.exists() and (path.resolve() == real or real in path.resolve().parents):
            what = "is the input" if path.resolve() == real else f"holds the input {item}"
            raise RunError(
                f"{flag} {out}: {what}; a run folder holds only the run's own files (an input"
                " is never written over): give a new or empty folder"
            )
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir() or out.is_symlink():
        raise RunError(f"{flag} {out}: is not a folder; give a new or empty run folder")
    names = _names(out)
    foreign = [
        n
        for n in names
        if not (is_run_file(n) or _TEMP.fullmatch(n) and is_run_file(_TEMP.fullmatch(n)[1]))
        and not (_RANK_FOLDER.fullmatch(n) and (out / n).is_dir())
    ]
    if foreign:
        shown = ", ".join(foreign[:3]) + (
            f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        )
        raise RunError(
            f"{flag} {out}: holds {shown}, which no run wrote; a run folder holds only a run's"
            " own files (never replaced or mixed with others): give a new or empty folder"
        )
    stray = [n for n in names if is_run_file(n) and n != LOCK_FILE]
    if stray and CONFIG_FILE not in names:
        raise RunError(
            f"{flag} {out}: holds {', '.join(stray[:3])} but no {CONFIG_FILE}, so no run wrote"
            " them; they are never replaced: give a new or empty folder"
        )


def write_run_file(out: Path, name: str, data: bytes) -> Path:
    """Write the whole run file ``out/name`` atomically (a mkstemp-named temporary sibling,
    so a planted ``.name.tmp`` link is never written through, then a rename over the name,
    which replaces a link there instead of following it)."""
    if not is_run_file(name):
        raise ValueError(f"{name}: not a file of a run folder")
    return write_bytes_atomic(out / name, data)


def write_run_json(out: Path, name: str, data: Any) -> Path:
    """:func:`write_run_file` of indented, key-sorted JSON."""
    text = json.dumps(data, indent=2, sort_keys=True, ensure_ascii=False, default=str) + "\n"
    return write_run_file(out, name, text.encode("utf-8"))


def read_run_file(out: Path, name: str) -> bytes:
    """The bytes of the run file ``out/name``; a link at its name is refused (NotOwnFile)."""
    if not is_run_file(name):
        raise ValueError(f"{name}: not a file of a run folder")
    return read_own_file(out / name)


def read_run_json(out: Path, name: str) -> Any:
    """A run's JSON file (``results.json``, ``judge.json``), or None when there is none."""
    try:
        return json.loads(read_run_file(out, name).decode("utf-8"))
    except FileNotFoundError:
        return None


class LocalizationStore:
    """``localizations*.jsonl``: one line per (sample, view) localized, appended (and fsynced)
    as each box is found; read back on resume. Never written through a link."""

    def __init__(self, path: Path):
        self.path = path
        self._lock = threading.Lock()
        self.entries: dict[tuple[str, str], dict[str, Any]] = {}
        try:
            data = read_own_file(path)
        except FileNotFoundError:
            data = b""
        for raw in data.split(b"\n"):
            try:
                entry = json.loads(raw)
            except json.JSONDecodeError:
                continue  # an empty or torn last line: that view is localized again
            self.entries[(entry["sample_id"], entry["view"])] = entry

    def get(self, sample_id: str, view: str) -> dict[str, Any] | None:
        return self.entries.get((sample_id, view))

    def put(self, entry: dict[str, Any]) -> None:
        with self._lock:
            fd = open_own_file(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
            with os.fdopen(fd, "ab") as fh:
                fh.write(json.dumps(entry, sort_keys=True).encode("utf-8") + b"\n")
                fh.flush()
                os.fsync(fh.fileno())
            self.entries[(entry["sample_id"], entry["view"])] = entry


class RunFolder:
    """The run folder for one invocation: created if need be, locked (:mod:`.runlock`), and,
    if the run is refused before it starts writing, left as it was found: the lock file and a
    folder this invocation created are removed again (a refused run leaves nothing behind).
    A folder whose run files are links (:func:`refuse_foreign_files`) is refused."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.started = False
        self._created: list[Path] = []
        self._lock: RunLock | None = None

    def __enter__(self) -> RunFolder:
        if self.out.exists() and not self.out.is_dir():
            raise RunError(f"--out {self.out}: is a file, not a run folder")
        missing = [p for p in (self.out, *self.out.parents) if not p.exists()]
        self.out.mkdir(parents=True, exist_ok=True)
        self._created = missing  # deepest first
        try:
            refuse_foreign_files(self.out)
            self._lock = RunLock(self.out).acquire()
        except (RunFolderBusy, NotOwnFile) as exc:
            self._undo()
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


class FailureLog:
    """``RUN/failures.jsonl`` of one run: the requests that produced no answer and the samples
    whose media failed, one JSON line each, flushed as it happens. Never answers: each sample
    listed is asked again on the next run.

    Opening it empties the file (the old failures are about to be retried, so it then holds this
    run's failures only). Every error message is redacted of ``secrets`` before it is written.
    """

    def __init__(self, out: Path, secrets: Sequence[str]) -> None:
        self.path = out / FAILURES_FILE
        self._secrets = list(secrets)
        self._fh: IO[str] | None = None

    def __enter__(self) -> FailureLog:
        fd = open_own_file(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        self._fh = os.fdopen(fd, "w", encoding="utf-8")
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fh is not None:
            self._fh.close()

    def record(
        self,
        sample_id: str,
        subset: str,
        stage: str,
        error: str,
        attempts: int,
        retryable: bool = True,
    ) -> dict[str, Any]:
        """Write one failure; returns the entry as written. ``retryable`` is the backend's view
        (False: e.g. HTTP 400, the request itself is bad); the sample is asked again on the next
        run either way, as the file says."""
        assert self._fh is not None, "FailureLog.record outside its with block"
        entry = {
            "sample_id": sample_id,
            "subset": subset,
            "stage": stage,
            "error": redact(error, self._secrets),
            "attempts": attempts,
            "retryable": retryable,
            "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        self._fh.write(json.dumps(entry, ensure_ascii=False, sort_keys=True) + "\n")
        self._fh.flush()
        return entry


def count_failures(run: Path) -> int:
    """How many samples ``run``'s last run left pending (lines of its ``failures.jsonl``)."""
    path = run / FAILURES_FILE
    if not path.is_file():
        return 0
    text = path.read_text(encoding="utf-8", errors="replace")
    return sum(1 for line in text.splitlines() if line.strip())


# --- results.json and results.txt --------------------------------------------------------------


class Coverage(Protocol):
    """What the results recipe asks of a join of answers to the dataset
    (:class:`failbench_hf.eval.join.Joined`)."""

    @property
    def complete(self) -> bool: ...

    @property
    def subsets_lacking(self) -> list[str]: ...

    def coverage(self) -> dict[str, Any]: ...

    def describe(self) -> str: ...


def macros_withheld(joined: Coverage) -> list[str]:
    """The macro keys an incomplete join must not report: those whose group lacks a subset."""
    lacking = [s for s in joined.subsets_lacking if SUBSETS[s].is_two_class]
    return [key for key, member in MACRO_GROUPS.items() if any(member(s) for s in lacking)]


def withhold_macros(results: dict[str, Any], joined: Coverage) -> None:
    """Drop from ``results`` (in place) the macros, and their CIs, that :func:`macros_withheld`
    says ``joined`` must not report."""
    for key in macros_withheld(joined):
        for k in (key, f"{key}_ci_low", f"{key}_ci_high"):
            results.pop(k, None)


def mark_incomplete(results: dict[str, Any], joined: Coverage) -> str:
    """The rule ``failbench score`` applies, for the results a run, merge or ensemble writes
    itself: if ``joined`` does not cover its task's selection (``--limit``, samples pending,
    subsets absent from the dataset), drop the macros it must not report and record its
    coverage in ``results`` (in place). Returns the coverage paragraph, or '' for a complete
    run."""
    if joined.complete:
        return ""
    withhold_macros(results, joined)
    results["coverage"] = joined.coverage()
    return joined.describe()


def write_results(
    out: Path,
    results: dict[str, Any],
    records: Sequence[PredictionRecord],
    title: str,
    joined: Coverage,
) -> str:
    """Write ``RUN/results.json`` and ``RUN/results.txt`` (atomically) and return the table.

    The one recipe of every command that writes a run's results (eval, merge, ensemble):
    :func:`mark_incomplete` first, so a run short of its task's selection records its
    ``coverage``, loses the macros it cannot give and is headed ``INCOMPLETE:``, with the
    coverage paragraph under its table. ``results`` is updated in place.
    """
    note = mark_incomplete(results, joined)
    if note:
        title = f"INCOMPLETE: {title}"
    write_json_atomic(out / RESULTS_FILE, results)
    return write_table(out, results, records, title, note)


def write_table(
    out: Path, results: Mapping[str, Any], records: list, title: str, note: str = ""
) -> str:
    """The readable table of a run (and ``note`` under it), also kept as ``RUN/results.txt``
    (written atomically)."""
    table = format_results_table(results, title=title, counts=subset_counts(records))
    if note:
        table = f"{table}\n{note}"
    write_text_atomic(out / TABLE_FILE, table + "\n")
    return table

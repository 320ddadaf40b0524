"""``predictions.jsonl``: the append-only, resumable record of a run's finished samples.

One JSON object per line, one line per finished sample, written whole to the file (one
unbuffered write) as each sample finishes, so a run killed at any moment loses nothing that had
finished: a killed process's writes are the kernel's, not its own. They are fsynced by a group
commit, one fsync per short window (:data:`COMMIT_WINDOW_S`) rather than one per answer, so what
a crash of the machine itself (power, kernel) can lose is the answers of the last window, never a
wrong line: those samples are not in the file and a resume asks them again. A torn last line
(the process or machine died mid-write) is detected on reopening and cut off before appending
resumes.
A rerun reads the finished ``sample_id``s and skips them. Only answers are written here: a request
that failed is never a prediction.

The same file is the leaderboard's submission format and what ``failbench score`` reads. Two
readers, one line check (:func:`~.prediction_lines.line_problems`, with the parser the run's
task and detector name: :func:`run_parser`) and one duplicate-id check (:func:`first_seen`):

* :func:`iter_numbered` / :func:`read_predictions`: the run's own records
  (:class:`PredictionRecord`), stopping at the first bad line (a resume must not guess);
* :func:`read_answers`: the answers of a run or a submission (which has no labels) for scoring,
  collecting the problems with their lines instead of stopping at the first, so ``validate``
  can list them (the first :data:`~.prediction_lines.SHOWN`, then the count of the rest).
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from ..atomic import open_own_file
from .prediction_lines import (
    AnswerFile,
    Parser,
    PredictionsFormatError,
    first_seen,
    line_problems,
    numbered_lines,
    parse_object,
    read_answer_lines,
)

PREDICTIONS_FILE = "predictions.jsonl"
REQUIRED_FIELDS = ("sample_id", "subset", "label", "prediction")
#: The group commit's window: an answer is on disk (fsynced) at most this long after it was
#: written. An fsync per answer was 6% of a run's CPU at 128 answers/s (issue 27) and is a
#: disk flush per answer; a window this short costs a crash of the machine a fraction of a
#: second of answers, which the resume asks again.
COMMIT_WINDOW_S = 0.2


@dataclass
class PredictionRecord:
    """One finished sample. ``prediction`` is 0 failure, 1 success, -1 invalid (unparseable);
    ``label`` 0 or 1, or -1 for a judged episode whose data gives no label."""

    sample_id: str
    subset: str
    label: int
    prediction: int
    raw_output: str = ""
    reasoning: str | None = None
    latency_s: float | None = None
    input_tokens: int | None = None
    output_tokens: int | None = None
    attempts: int = 1
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self), ensure_ascii=False, sort_keys=True)

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], where: str = "", parser: Parser | None = None
    ) -> PredictionRecord:
        problems = line_problems(data, where, record=True, parser=parser)
        if problems:
            raise PredictionsFormatError(problems[0])
        known = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in data.items() if k in known}
        unknown = {k: v for k, v in data.items() if k not in known}
        if unknown:
            kwargs["extra"] = {**kwargs.get("extra", {}), **unknown}
        return cls(**kwargs)


def resolve_predictions_path(path: str | Path) -> Path:
    """A run directory or a ``.jsonl`` file -> the predictions file, with a clear error."""
    p = Path(path)
    if p.is_dir():
        p = p / PREDICTIONS_FILE
    if not p.is_file():
        raise FileNotFoundError(
            f"{p}: no predictions file (expected a run directory or a .jsonl file)"
        )
    return p


def iter_numbered(
    path: str | Path, *, allow_torn_tail: bool = True, parser: Parser | None = None
) -> Iterator[tuple[int, PredictionRecord]]:
    """``(line number, record)`` of a predictions file (or run directory), in file order.

    A last line without its newline is a write cut short by a crash; it is skipped when
    ``allow_torn_tail`` (the default), an error otherwise. Any other bad line is an error naming
    the file and the line number; with ``parser`` (:func:`run_parser`), so is a record whose
    prediction does not follow from its ``raw_output``.
    """
    p = resolve_predictions_path(path)
    for number, raw in numbered_lines(p):
        where = f"{p}:{number}"
        if raw is None:
            if not allow_torn_tail:
                raise PredictionsFormatError(f"{where}: last line is incomplete")
            return
        data = parse_object(raw, where)
        yield number, PredictionRecord.from_dict(data, where, parser)


def iter_predictions(
    path: str | Path, *, allow_torn_tail: bool = True
) -> Iterator[PredictionRecord]:
    """Records of a predictions file (or run directory), in file order (see
    :func:`iter_numbered`)."""
    for _, record in iter_numbered(path, allow_torn_tail=allow_torn_tail):
        yield record


def read_predictions(path: str | Path, parser: Parser | None = None) -> list[PredictionRecord]:
    """All records, one per sample; a sample_id written twice is an error naming both lines."""
    records = []
    first_line: dict[str, int] = {}
    p = resolve_predictions_path(path)
    for line, r in iter_numbered(p, parser=parser):
        earlier = first_seen(first_line, r.sample_id, line)
        if earlier is not None:
            raise PredictionsFormatError(
                f"{p}:{line}: sample {r.sample_id!r} appears twice (lines {earlier} and {line})"
            )
        records.append(r)
    return records


class PredictionStore:
    """Append-only writer for a run's ``predictions.jsonl``, safe against crashes.

    Opening repairs a torn last line (it is cut off: that sample had not finished). ``append``
    writes one whole line with one unbuffered write before returning, so a record the caller saw
    written survives SIGKILL of the process; with ``fsync`` a group commit (a thread) fsyncs the
    file at most ``commit_window_s`` after a write and ``close`` fsyncs what is left, so a crash
    of the machine loses at most the last window's records, whole lines the resume asks again.
    An fsync that fails (a full disk, often reported only there) takes back every line it did
    not make durable and is raised by the next ``append`` or by ``close``: the file then holds
    durable, whole records only. The file is opened without following a link
    (:func:`failbench_hf.atomic.open_own_file`): a ``predictions.jsonl`` linked into another
    run is refused, never appended to. ``append`` checks the record by :func:`line_problems`
    first, so the file never holds a line its own readers refuse.
    """

    def __init__(
        self, path: str | Path, *, fsync: bool = True, commit_window_s: float | None = None
    ):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fsync = fsync
        self._window = COMMIT_WINDOW_S if commit_window_s is None else commit_window_s
        self._repair_tail()
        self._done = (
            {r.sample_id for r in iter_predictions(self.path)} if self.path.exists() else set()
        )
        # Unbuffered: a write that failed (a full disk) must not linger in a buffer and land
        # later, on close, after the line was taken back.
        fd = open_own_file(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        self._fh = os.fdopen(fd, "ab", buffering=0)
        # The group commit: ``_unsynced`` lists (end offset, sample_id) of the lines written
        # since ``_synced``, the end of what the last fsync covered.
        self._lock = threading.Lock()
        self._dirty = threading.Event()
        self._closing = threading.Event()
        self._synced = self._fh.tell()
        self._unsynced: list[tuple[int, str]] = []
        self._error: OSError | None = None
        self._committer: threading.Thread | None = None

    def _repair_tail(self) -> None:
        if not self.path.exists() and not self.path.is_symlink():
            return
        with os.fdopen(open_own_file(self.path, os.O_RDWR), "r+b") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):
                fh.truncate(data.rfind(b"\n") + 1)
                fh.flush()
                os.fsync(fh.fileno())

    @property
    def done(self) -> frozenset[str]:
        """sample_ids already finished."""
        return frozenset(self._done)

    def append(self, record: PredictionRecord) -> None:
        self._raise_commit_error()
        if record.sample_id in self._done:
            raise ValueError(f"{self.path}: sample {record.sample_id!r} is already recorded")
        line = record.to_json()
        problems = line_problems(json.loads(line), f"{self.path} (a new line)", record=True)
        if problems:
            # A bug upstream (a backend's usage not checked): refused before it is written,
            # rather than written and then refused by every reader and every resume.
            raise PredictionsFormatError(problems[0])
        with self._lock:
            start = self._fh.tell()
            try:
                data = memoryview(line.encode("utf-8") + b"\n")
                while data:
                    data = data[self._fh.write(data) :]
            except OSError as exc:
                # A full disk: take the line back, so the file holds whole records only and
                # the caller knows this one is not among them.
                with contextlib.suppress(OSError, ValueError):
                    self._fh.truncate(start)
                raise self._append_error(exc) from exc
            self._done.add(record.sample_id)
            if self._fsync:
                self._unsynced.append((self._fh.tell(), record.sample_id))
        if self._fsync:
            if self._committer is None:
                self._committer = threading.Thread(
                    target=self._commit_loop, name="predictions-commit", daemon=True
                )
                self._committer.start()
            self._dirty.set()

    def extend(self, records: Iterable[PredictionRecord]) -> None:
        for r in records:
            self.append(r)

    def _append_error(self, exc: OSError) -> OSError:
        return OSError(
            exc.errno, f"cannot append to {self.path}: {exc.strerror or exc}", str(self.path)
        )

    def _commit_loop(self) -> None:
        while not self._closing.is_set():
            self._dirty.wait()
            # The window: the writes of the next ``_window`` seconds share this fsync.
            self._closing.wait(self._window)
            self._dirty.clear()
            self._commit()

    def _commit(self) -> None:
        """fsync what is written; on failure take back every line the fsync did not cover."""
        with self._lock:
            if not self._unsynced or self._error is not None or self._fh.closed:
                return
            end = self._unsynced[-1][0]
            fd = self._fh.fileno()
        # Outside the lock: an append during the flush is written, and waits for the next one.
        try:
            os.fsync(fd)
        except OSError as exc:
            error = exc
        else:
            with self._lock:
                self._synced = end
                self._unsynced = [u for u in self._unsynced if u[0] > end]
            return
        with self._lock:
            # Linux marks the pages clean even when writing them failed: whether these lines
            # reached the disk is unknown, so they (and any written since) are cut off and
            # asked again by the resume.
            with contextlib.suppress(OSError, ValueError):
                self._fh.truncate(self._synced)
                os.fsync(self._fh.fileno())
            for _, sample_id in self._unsynced:
                self._done.discard(sample_id)
            self._unsynced.clear()
            self._error = self._append_error(error)

    def _raise_commit_error(self) -> None:
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        if self._fh.closed:
            return
        self._closing.set()
        self._dirty.set()
        if self._committer is not None:
            self._committer.join()
        try:
            self._commit()
        finally:
            self._fh.close()
        self._raise_commit_error()

    def __enter__(self) -> PredictionStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_predictions(path: str | Path, records: Iterable[PredictionRecord]) -> Path:
    """Write a whole ``predictions.jsonl`` at once (merge, judge-merge, ensemble), atomically:
    a mkstemp-named temporary sibling renamed over the name, so a reader sees the old file or
    the new one and a planted link is replaced, never written through. Each record is checked
    as :meth:`PredictionStore.append` checks it, and no sample may be given twice."""
    from ..atomic import write_bytes_atomic

    path = Path(path)
    seen: dict[str, int] = {}
    lines = []
    for n, record in enumerate(records, start=1):
        earlier = first_seen(seen, record.sample_id, n)
        if earlier is not None:
            raise ValueError(f"{path}: sample {record.sample_id!r} is given twice ({earlier}, {n})")
        line = record.to_json()
        problems = line_problems(json.loads(line), f"{path} (line {n})", record=True)
        if problems:
            raise PredictionsFormatError(problems[0])
        lines.append(line + "\n")
    return write_bytes_atomic(path, "".join(lines).encode("utf-8"))


# --- answers, for scoring ----------------------------------------------------------------------


def read_answers(path: str | Path, parser: Parser | None = None) -> AnswerFile:
    """:func:`~.prediction_lines.read_answer_lines` of a predictions file, or of a run or
    submission directory's. Raises FileNotFoundError for a missing file only."""
    return read_answer_lines(resolve_predictions_path(path), parser)

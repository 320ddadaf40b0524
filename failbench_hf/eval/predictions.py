"""``predictions.jsonl``: the append-only, resumable record of a run's finished samples.

One JSON object per line, one line per finished sample, appended and flushed (and fsynced) as
each sample finishes, so a run killed at any moment loses nothing that had finished. A torn last
line (the process died mid-write) is detected on reopening and cut off before appending resumes.
A rerun reads the finished ``sample_id``s and skips them. Only answers are written here: a request
that failed is never a prediction.

The same file is the leaderboard's submission format and what ``failbench score`` reads.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

PREDICTIONS_FILE = "predictions.jsonl"
REQUIRED_FIELDS = ("sample_id", "subset", "label", "prediction")


class PredictionsFormatError(ValueError):
    """A predictions file that cannot be read; the message names the file and the line."""


@dataclass
class PredictionRecord:
    """One finished sample. ``prediction`` is 0 failure, 1 success, -1 invalid (unparseable)."""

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
    def from_dict(cls, data: dict[str, Any], where: str = "") -> PredictionRecord:
        missing = [k for k in REQUIRED_FIELDS if k not in data]
        if missing:
            raise PredictionsFormatError(f"{where}: missing field(s) {missing}")
        if not isinstance(data["sample_id"], str) or not data["sample_id"]:
            raise PredictionsFormatError(f"{where}: sample_id must be a non-empty string")
        if data["label"] not in (0, 1) or isinstance(data["label"], bool):
            raise PredictionsFormatError(f"{where}: label must be 0 or 1, got {data['label']!r}")
        if data["prediction"] not in (-1, 0, 1) or isinstance(data["prediction"], bool):
            raise PredictionsFormatError(
                f"{where}: prediction must be 0, 1 or -1 (invalid), got {data['prediction']!r}"
            )
        _check_optional_fields(data, where)
        known = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in data.items() if k in known}
        unknown = {k: v for k, v in data.items() if k not in known}
        if unknown:
            kwargs["extra"] = {**kwargs.get("extra", {}), **unknown}
        return cls(**kwargs)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_optional_fields(data: dict[str, Any], where: str) -> None:
    """The optional fields have the types score and report rely on (a string latency or a
    list as ``extra`` used to crash them far from the line that held it)."""
    if not isinstance(data.get("subset"), str):
        raise PredictionsFormatError(
            f"{where}: subset must be a string, got {data.get('subset')!r}"
        )
    if "extra" in data and not isinstance(data["extra"], dict):
        raise PredictionsFormatError(
            f"{where}: extra must be a mapping (a JSON object), got {type(data['extra']).__name__}"
        )
    for key in ("raw_output",):
        if key in data and not isinstance(data[key], str):
            raise PredictionsFormatError(f"{where}: {key} must be a string, got {data[key]!r:.80}")
    if data.get("reasoning") is not None and not isinstance(data["reasoning"], str):
        raise PredictionsFormatError(f"{where}: reasoning must be a string or null")
    latency = data.get("latency_s")
    if latency is not None and not (_is_number(latency) and latency >= 0):
        raise PredictionsFormatError(
            f"{where}: latency_s must be a number of seconds (>= 0) or null, got {latency!r:.80}"
        )
    for key in ("input_tokens", "output_tokens"):
        value = data.get(key)
        if value is not None and (
            not isinstance(value, int) or isinstance(value, bool) or value < 0
        ):
            raise PredictionsFormatError(
                f"{where}: {key} must be a whole number (>= 0) or null, got {value!r:.80}"
            )
    attempts = data.get("attempts", 1)
    if not isinstance(attempts, int) or isinstance(attempts, bool) or attempts < 0:
        raise PredictionsFormatError(
            f"{where}: attempts must be a whole number, got {attempts!r:.80}"
        )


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


def split_lines(path: Path) -> tuple[list[tuple[int, bytes]], int | None]:
    """The non-blank lines of a JSON Lines file with their numbers, and the number of a torn
    last line (written without its newline: a write cut short by a crash), which is not
    among them; None when the file is complete. The one line splitter of every reader of
    predictions (the runner's records, ``labels.read_answers`` for scores and submissions)."""
    lines = path.read_bytes().split(b"\n")
    tail = lines.pop()  # after the last newline: b"" for a complete file
    torn = len(lines) + 1 if tail.strip() else None
    return [(n, raw) for n, raw in enumerate(lines, start=1) if raw.strip()], torn


def parse_object(raw: bytes, where: str) -> dict[str, Any]:
    """One line parsed as a JSON object, or a PredictionsFormatError naming ``where``."""
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        why = exc.msg if isinstance(exc, json.JSONDecodeError) else "not UTF-8"
        raise PredictionsFormatError(f"{where}: not valid JSON ({why})") from exc
    except ValueError as exc:  # an integer of more digits than Python converts (5,000 nines)
        raise PredictionsFormatError(f"{where}: not valid JSON ({str(exc)[:80]})") from exc
    except RecursionError:
        raise PredictionsFormatError(f"{where}: nested too deeply") from None
    if not isinstance(data, dict):
        raise PredictionsFormatError(f"{where}: expected a JSON object, got {type(data).__name__}")
    return data


def iter_numbered(
    path: str | Path, *, allow_torn_tail: bool = True
) -> Iterator[tuple[int, PredictionRecord]]:
    """``(line number, record)`` of a predictions file (or run directory), in file order.

    A last line without its newline is a write cut short by a crash; it is skipped when
    ``allow_torn_tail`` (the default), an error otherwise. Any other bad line is an error naming
    the file and the line number.
    """
    p = resolve_predictions_path(path)
    lines, torn = split_lines(p)
    if torn is not None and not allow_torn_tail:
        raise PredictionsFormatError(f"{p}:{torn}: last line is incomplete")
    for number, raw in lines:
        where = f"{p}:{number}"
        data = parse_object(raw, where)
        yield number, PredictionRecord.from_dict(data, where)


def iter_predictions(
    path: str | Path, *, allow_torn_tail: bool = True
) -> Iterator[PredictionRecord]:
    """Records of a predictions file (or run directory), in file order (see
    :func:`iter_numbered`)."""
    for _, record in iter_numbered(path, allow_torn_tail=allow_torn_tail):
        yield record


def read_predictions(path: str | Path) -> list[PredictionRecord]:
    """All records, one per sample; a sample_id written twice is an error naming both lines."""
    records = list(iter_predictions(path))
    seen: dict[str, int] = {}
    for i, r in enumerate(records, start=1):
        if r.sample_id in seen:
            raise PredictionsFormatError(
                f"{resolve_predictions_path(path)}: sample {r.sample_id!r} appears twice"
                f" (records {seen[r.sample_id]} and {i})"
            )
        seen[r.sample_id] = i
    return records


class PredictionStore:
    """Append-only writer for a run's ``predictions.jsonl``, safe against crashes.

    Opening repairs a torn last line (it is cut off: that sample had not finished). ``append``
    writes one line, flushes and fsyncs before returning, so a record the caller saw written
    survives SIGKILL and power loss alike.
    """

    def __init__(self, path: str | Path, *, fsync: bool = True):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fsync = fsync
        self._repair_tail()
        self._done = (
            {r.sample_id for r in iter_predictions(self.path)} if self.path.exists() else set()
        )
        # Unbuffered: a write that failed (a full disk) must not linger in a buffer and land
        # later, on close, after the line was taken back.
        self._fh = self.path.open("ab", buffering=0)

    def _repair_tail(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            with self.path.open("r+b") as fh:
                fh.truncate(cut)
                fh.flush()
                os.fsync(fh.fileno())

    @property
    def done(self) -> frozenset[str]:
        """sample_ids already finished."""
        return frozenset(self._done)

    def append(self, record: PredictionRecord) -> None:
        if record.sample_id in self._done:
            raise ValueError(f"{self.path}: sample {record.sample_id!r} is already recorded")
        start = self._fh.tell()
        try:
            data = memoryview(record.to_json().encode("utf-8") + b"\n")
            while data:
                data = data[self._fh.write(data) :]
            if self._fsync:
                os.fsync(self._fh.fileno())
        except OSError as exc:
            # A full disk (ENOSPC, often reported only at fsync): take the line back, so the
            # file holds whole records only and the caller knows this one is not among them.
            with contextlib.suppress(OSError, ValueError):
                self._fh.truncate(start)
            raise OSError(
                exc.errno, f"cannot append to {self.path}: {exc.strerror or exc}", str(self.path)
            ) from exc
        self._done.add(record.sample_id)

    def extend(self, records: Iterable[PredictionRecord]) -> None:
        for r in records:
            self.append(r)

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> PredictionStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

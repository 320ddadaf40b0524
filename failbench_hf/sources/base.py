"""What every source adapter yields: candidates with their views, labels and provenance.

A :class:`Candidate` is one attempt as its source describes it, before sampling. It holds no
pixels: each view points at its media through a :class:`MediaRef` that reads the bytes only when
the builder emits the row, so a pool of ten thousand candidates costs kilobytes.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import stat
import tarfile
import zipfile
import zlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..subsets import SUBSETS


class SourceFormatError(ValueError):
    """A source release that does not look as its publisher ships it.

    The message names the file and what was expected there, so a maintainer can tell a wrong
    download from a changed release.
    """

    def __init__(self, path: str | Path, message: str):
        self.path = str(path)
        super().__init__(f"{path}: {message}")


class MediaRef(ABC):
    """Where one video or image lives; :meth:`read_bytes` fetches it when the row is emitted."""

    suffix: str = ".mp4"

    @abstractmethod
    def read_bytes(self) -> bytes:
        """The media file's bytes."""

    @abstractmethod
    def describe(self) -> str:
        """Where the media comes from, for error messages (a path, a container member)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.describe()})"


@dataclass(frozen=True, repr=False)
class FileMedia(MediaRef):
    """A media file on disk, used as it is."""

    path: Path

    @property
    def suffix(self) -> str:  # type: ignore[override]
        return self.path.suffix.lower()

    def read_bytes(self) -> bytes:
        require_regular_file(self.path, "media file")
        try:
            return self.path.read_bytes()
        except OSError as exc:
            raise SourceFormatError(self.path, f"cannot read media file ({exc.strerror})") from exc

    def describe(self) -> str:
        return str(self.path)


@dataclass(frozen=True, repr=False)
class LoadedMedia(MediaRef):
    """Media that a loader pulls out of a container (an HDF5 blob, a zip member, a clip cut)."""

    loader: Callable[[], bytes]
    description: str
    suffix: str = ".mp4"  # type: ignore[misc]

    def read_bytes(self) -> bytes:
        return self.loader()

    def describe(self) -> str:
        return self.description


@dataclass(frozen=True)
class View:
    """One camera view of a candidate: name and role as the registry spells them, and media.

    A video view sets ``video``; a start/end-frame view sets ``start_frame`` and ``end_frame``.
    ``camera`` keeps the source's own camera name (a serial, a feature key) for provenance.
    """

    name: str
    role: str
    media: str
    camera: str = ""
    video: MediaRef | None = None
    start_frame: MediaRef | None = None
    end_frame: MediaRef | None = None

    def __post_init__(self) -> None:
        if self.media == "video" and self.video is None:
            raise ValueError(f"video view {self.name!r} needs a video")
        if self.media == "frames" and (self.start_frame is None or self.end_frame is None):
            raise ValueError(f"frame view {self.name!r} needs a start and an end frame")


@dataclass(frozen=True)
class Candidate:
    """One attempt from a source's release, labelled by the paper's mapping, before sampling.

    ``source_key`` is the source's own id for the attempt (episode folder, segment, clip + task),
    unique within the subset and stable across downloads; ``sample_id`` is derived from it.
    ``attributes`` carries what the sampling rule stratifies on (task, policy, rig, session,
    failure type, score ...) and any source-only provenance; it must be JSON-serialisable.
    RoboRewardBench re-ships RoboArena episodes as re-encoded cuts: roboarena candidates record
    ``attributes["session"]`` (uuid) and ``["letter"]``, and the builder drops the episodes
    RoboReward names (``build.builder.drop_overlap``).
    """

    subset: str
    source_key: str
    instruction: str
    label: int
    raw_label: str
    task: str
    robot: str
    views: tuple[View, ...]
    split: str = ""
    episode_id: str = ""
    failure_type: str | None = None
    attributes: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.subset not in SUBSETS:
            raise ValueError(f"unknown subset {self.subset!r}")
        if self.label not in (0, 1):
            raise ValueError(
                f"{self.subset}/{self.source_key}: label must be 0 or 1, got {self.label!r}"
            )
        if not self.source_key or "\n" in self.source_key:
            raise ValueError(f"{self.subset}: bad source key {self.source_key!r}")
        if not self.instruction.strip():
            raise ValueError(f"{self.subset}/{self.source_key}: empty instruction")

    @property
    def sample_id(self) -> str:
        return f"{self.subset}/{self.source_key}"


# Outcome words that have no place in an instruction: sources whose task text is built from
# folder or repo names (RoboMeter's USC Koch repos carry a success/suboptimal/failure tier)
# refuse a task that spells one, rather than hand a detector its label.
_OUTCOME_WORDS = re.compile(r"\b(?:succe\w*|fail\w*|subopt\w*)", re.IGNORECASE)


def names_outcome(text: str) -> bool:
    """Whether ``text`` contains a word of the success/suboptimal/failure vocabulary."""
    return _OUTCOME_WORDS.search(text) is not None


# --- strict JSON: the one reader of every adapter's metadata files -----------------------------

# Longest integer literal accepted (ids, counts, nanosecond timestamps fit in 20 digits); CPython
# itself raises a bare ValueError past 4,300 digits.
MAX_INT_DIGITS = 24


class _Refused(ValueError):
    """Raised inside the JSON hooks; turned into a SourceFormatError by :func:`loads`."""


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    # A duplicate key silently drops the first value (the REFLECT task list would lose an
    # episode): refused.
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _Refused(f"duplicate key {key[:80]!r} in one object")
        out[key] = value
    return out


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _Refused(f"number {text[:40]} overflows a float")
    return value


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _Refused(f"integer of {len(text)} digits (more than {MAX_INT_DIGITS})")
    return int(text)


def _constant(name: str) -> float:
    raise _Refused(f"{name} is not a number JSON allows")


def loads(text: str, where: str | Path) -> Any:
    """``text`` parsed as strict JSON; any refusal is a SourceFormatError naming ``where``.

    Refused: duplicate keys, ``NaN`` / ``Infinity``, floats that overflow, integers of more
    than :data:`MAX_INT_DIGITS` digits, and nesting deep enough to hit the recursion limit.
    """
    try:
        return json.loads(
            text,
            object_pairs_hook=_pairs,
            parse_float=_float,
            parse_int=_int,
            parse_constant=_constant,
        )
    except _Refused as exc:
        raise SourceFormatError(where, str(exc)) from None
    except json.JSONDecodeError as exc:
        raise SourceFormatError(
            where, f"not valid JSON ({exc.msg} at {exc.lineno}:{exc.colno})"
        ) from None
    except (ValueError, RecursionError) as exc:
        raise SourceFormatError(where, f"not readable JSON ({type(exc).__name__})") from None


def _read_text(path: Path, what: str) -> str:
    # A FIFO would block the read forever and a device never ends: refused before opening.
    require_regular_file(path, what)
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SourceFormatError(path, f"cannot read {what} ({exc})") from None


def read_json(path: Path, what: str = "metadata file") -> Any:
    """The strict JSON value in ``path`` (see :func:`loads`); a missing file names ``what``."""
    return loads(_read_text(path, what), path)


def read_json_object(path: Path, what: str = "metadata file") -> dict[str, Any]:
    """A strict JSON file that must hold one object; missing, invalid or other JSON is an error."""
    data = read_json(path, what)
    if not isinstance(data, dict):
        raise SourceFormatError(path, f"{what} must hold a JSON object, not {type(data).__name__}")
    return data


def read_jsonl(path: Path, what: str = "metadata file") -> Iterator[tuple[int, dict[str, Any]]]:
    """(line number, object) for each non-blank line of a JSON Lines file, parsed strictly.

    The one JSONL reader of the adapters: a missing file, a line that is not strict JSON (see
    :func:`loads`) and a line that is not a JSON object are each a :class:`SourceFormatError`
    naming the file and line.
    """
    for no, line in enumerate(_read_text(path, what).splitlines(), start=1):
        if not line.strip():
            continue
        obj = loads(line, f"{path}: line {no}")
        if not isinstance(obj, dict):
            raise SourceFormatError(path, f"line {no}: expected a JSON object, got {obj!r:.60}")
        yield no, obj


def read_table(
    path: Path, required: Iterable[str] = (), what: str = "metadata table"
) -> list[dict[str, Any]]:
    """The rows of a parquet table as dicts; a missing, unreadable or column-short file is a
    :class:`SourceFormatError` naming it (pyarrow raises many types for a corrupt file)."""
    import pyarrow.parquet as pq  # here, not at import: most adapters read no parquet

    require_regular_file(path, what)
    try:
        table = pq.read_table(path)
    except Exception as exc:
        raise SourceFormatError(path, f"{what} is not a readable parquet file ({exc})") from exc
    missing = [c for c in required if c not in table.column_names]
    if missing:
        raise SourceFormatError(path, f"{what}: expected the column(s) {', '.join(missing)}")
    return table.to_pylist()


def resolve_inside(
    root: Path, relative: str | os.PathLike[str], what: str, where: str | Path
) -> Path:
    """``root / relative``, refused unless it stays lexically inside ``root``.

    The one containment rule for paths that a source's metadata names (a ``file_name`` column,
    a ``frames`` path, a folder name): an absolute path or one whose ``..`` climbs out of
    ``root`` is a :class:`SourceFormatError` naming ``where`` (the metadata file and row) and
    ``what``; so a release can never pull the builder machine's files into the dataset, nor its
    paths into a sample id. Lexical, not ``resolve()``: a Hub snapshot's files are symlinks into
    its blob store, outside the snapshot folder, and must stay readable.
    """
    text = os.fspath(relative)
    if not text or "\x00" in text:
        raise SourceFormatError(where, f"{what} {text!r} is not a path")
    if os.path.isabs(text) or text.startswith(("/", "\\")):
        raise SourceFormatError(
            where, f"{what} {text!r} is absolute; expected a path inside {root}"
        )
    joined = os.path.normpath(os.path.join(os.fspath(root), text))
    rel = os.path.relpath(joined, os.path.normpath(os.fspath(root)))
    if rel == ".." or rel.startswith(".." + os.sep):
        raise SourceFormatError(where, f"{what} {text!r} points outside {root}")
    return Path(joined)


def require_regular_file(path: Path, what: str = "file") -> None:
    """Refuse a device, FIFO, socket or folder where a file is expected.

    ``/dev/zero`` read as a clip runs the builder out of memory and a FIFO blocks it forever;
    both are refused before any byte is read. A symlink is followed (Hub snapshots use them).
    """
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise SourceFormatError(path, f"missing {what}") from None
    except OSError as exc:
        raise SourceFormatError(path, f"cannot stat {what} ({exc.strerror})") from exc
    if not stat.S_ISREG(mode):
        raise SourceFormatError(
            path, f"{what} is not a regular file (a device, FIFO, socket or folder)"
        )


# Exceptions a file-format library raises for a damaged file (h5py raises RuntimeError for a
# bad heap, KeyError for a broken link, OSError for a bad superblock; zipfile raises
# BadZipFile or zlib.error, tarfile TarError). TypeError stays out: it is a bug of ours.
LIBRARY_ERRORS: tuple[type[BaseException], ...] = (
    OSError,
    RuntimeError,
    KeyError,
    ValueError,
    EOFError,
    zlib.error,
    zipfile.BadZipFile,
    tarfile.TarError,
)


@contextlib.contextmanager
def library_errors(path: Path, what: str = "file") -> Iterator[None]:
    """Turn what a library raises while it reads ``path`` into a :class:`SourceFormatError`.

    The package's own errors (a :class:`SourceFormatError` raised inside, for a value the file
    holds) pass through as they are; anything in :data:`LIBRARY_ERRORS` becomes one naming the
    file and ``what`` it was read as, so a damaged release is an error, never a traceback.
    """
    try:
        yield
    except SourceFormatError:
        raise
    except LIBRARY_ERRORS as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SourceFormatError(path, f"damaged {what}: {detail}") from exc


def open_source_file(path: Path, opener: Callable[[Path], Any], what: str = "file") -> Any:
    """``opener(path)`` after :func:`require_regular_file`, its errors as :func:`library_errors`.

    The one way an adapter hands a source file to a library (h5py, zipfile, tarfile): a FIFO
    or device is refused before the library opens it (it would block or never end), and a file
    the library cannot open is an error naming it.
    """
    require_regular_file(path, what)
    with library_errors(path, what):
        return opener(path)


# --- values an adapter does not recognise ---------------------------------------------------------


@dataclass(frozen=True)
class Unrecognised:
    """One metadata value outside an adapter's vocabulary, where it was seen, and what was known."""

    field: str
    value: str  # as shown: the repr of what the metadata held ('meh', 12, ['Success'])
    where: str
    expected: tuple[str, ...] = ()


class UnrecognisedValueError(SourceFormatError):
    """A metadata value the adapter does not know (a label spelling, a camera name ...)."""

    def __init__(self, record: Unrecognised):
        self.record = record
        known = f"; expected one of {list(record.expected)}" if record.expected else ""
        super().__init__(record.where, f"unknown {record.field} {record.value}{known}")


_collector: ContextVar[list[Unrecognised] | None] = ContextVar("unrecognised", default=None)


def unrecognised(where: str | Path, field: str, value: Any, expected: Iterable[Any] = ()) -> None:
    """Report a value outside the adapter's vocabulary.

    Normally raises :class:`UnrecognisedValueError`: a build must never guess at a value it does
    not know. Inside :func:`collecting_unrecognised` (``failbench sources check``) it records
    the value and returns, and the adapter skips the item it belongs to and reads on, so one pass
    over a release lists every unknown value instead of stopping at the first.
    """
    shown = repr(value)
    if len(shown) > 80:  # a megabyte "label" is shown by its start
        shown = shown[:77] + "..."
    record = Unrecognised(field, shown, str(where), tuple(sorted(map(str, expected))))
    sink = _collector.get()
    if sink is None:
        raise UnrecognisedValueError(record)
    sink.append(record)


@contextlib.contextmanager
def collecting_unrecognised() -> Iterator[list[Unrecognised]]:
    """Collect what :func:`unrecognised` reports in this context instead of raising it."""
    sink: list[Unrecognised] = []
    token = _collector.set(sink)
    try:
        yield sink
    finally:
        _collector.reset(token)


def is_regular_file(path: Path) -> bool:
    """Whether ``path`` is a regular file; False (never an exception) for any OS error.

    ``Path.is_file()`` raises for a name the file system cannot hold (``ENAMETOOLONG``); an
    adapter choosing between candidate locations uses this, then :func:`require_regular_file`
    on the one it keeps, so the error names the real problem.
    """
    try:
        return stat.S_ISREG(path.stat().st_mode)
    except (OSError, ValueError):
        return False

"""One line of a predictions file: how it is parsed and checked, for every reader of one.

A run's ``predictions.jsonl``, a shard being merged, a leaderboard submission and a file
uploaded to the metric's Space are all read line by line through these functions, so a line
refused by one reader is refused by every reader, with the same words and its line number:

* :func:`parse_object`: the line as a JSON object (nesting bounded by :data:`MAX_DEPTH`);
* :func:`line_problems`: what the line holds (a ``sample_id``; a ``prediction`` that is the
  integer -1, 0 or 1, never ``1.0`` or ``true``; a label 0, 1 or -1), and, given the parser the
  run's task and detector name, that the prediction follows from the line's ``raw_output``
  (:func:`parser_problem`): a file whose predictions were flipped to the labels, its answers
  left as they were, would otherwise score 1.000;
* :func:`numbered_lines`: the lines, streamed, a torn last line told apart, and
  :func:`first_seen`, the one duplicate-id check;
* :func:`run_parser`: the parser a run's ``config.json`` or a submission's ``metadata.yaml``
  names;
* :class:`Problems`: a problem list that keeps the first :data:`SHOWN` and counts the rest, so
  a file of three million bad lines costs ten messages and a number, not three million.

The module needs the standard library only (and :mod:`.parsing`, imported when a parser is
made): the Space (``metrics/failbench_ba``) links both beside ``scoring.py`` and uses them
without the package installed.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: How many problems any list of them names before it gives the count of the rest.
SHOWN = 10
#: How deep a predictions line may nest (a record is two levels deep; its ``extra`` a few more).
#: Deeper is refused before it is parsed: Python's JSON decoder recurses once per level.
MAX_DEPTH = 64

VALID_PREDICTIONS = (-1, 0, 1)
# -1: an episode with no label (``failbench judge`` on the user's own data). A FailBench run's
# records are checked against the dataset's 0/1 labels before any use, so a -1 beside a
# FailBench row is refused there (eval.join, the runner's resume check).
VALID_LABELS = (-1, 0, 1)
_LABELS_SAID = "0, 1 or -1 (no label)"

#: A parser as :func:`failbench_hf.eval.parsing.make_parser` makes it: (text, reasoning) ->
#: a result with a ``prediction``.
Parser = Callable[[str, "str | None"], Any]


class PredictionsFormatError(ValueError):
    """A predictions file that cannot be read; the message names the file and the line."""


class Problems:
    """A list of problems that keeps the first ``shown`` and counts the rest.

    ``len()`` and truth are of every problem added; iterating gives the kept ones, and
    :meth:`lines` those plus one line with the count of the rest, which is what a reader shows.
    """

    def __init__(self, items: Iterable[str] = (), shown: int = SHOWN) -> None:
        self.shown = shown
        self.kept: list[str] = []
        self.more = 0
        self.extend(items)

    def append(self, problem: str) -> None:
        if len(self.kept) < self.shown:
            self.kept.append(problem)
        else:
            self.more += 1

    def extend(self, problems: Iterable[str]) -> None:
        if isinstance(problems, Problems):
            for p in problems.kept:
                self.append(p)
            self.more += problems.more
            return
        for p in problems:
            self.append(p)

    def __iadd__(self, problems: Iterable[str]) -> Problems:
        self.extend(problems)
        return self

    def __len__(self) -> int:
        return len(self.kept) + self.more

    def __bool__(self) -> bool:
        return bool(self.kept) or self.more > 0

    def __iter__(self) -> Iterator[str]:
        return iter(self.kept)

    def __getitem__(self, index: int) -> str:
        return self.kept[index]

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Problems):
            return self.kept == other.kept and self.more == other.more
        return isinstance(other, list) and self.lines() == other

    __hash__ = None  # type: ignore[assignment]  (mutable, like a list)

    def lines(self) -> list[str]:
        """The kept problems, then ``... and N more problem(s)`` when some were only counted."""
        tail = [f"... and {self.more} more problem(s)"] if self.more else []
        return [*self.kept, *tail]


def shown_lines(problems: Iterable[str]) -> list[str]:
    """:meth:`Problems.lines` of any list of problems (the first :data:`SHOWN`, then a count)."""
    return (problems if isinstance(problems, Problems) else Problems(problems)).lines()


_BRACKETS = re.compile(rb'[\[\]{}]|"(?:[^"\\]|\\.)*"')


def nesting_depth(raw: bytes, limit: int = MAX_DEPTH) -> int:
    """How deep ``raw`` (a JSON text) nests, counted up to ``limit + 1`` (strings skipped)."""
    if raw.count(b"[") + raw.count(b"{") <= limit:
        return 0  # cannot be deeper than its brackets: the common case costs two counts
    depth = 0
    for m in _BRACKETS.finditer(raw):
        c = m.group()
        if c in (b"[", b"{"):
            depth += 1
            if depth > limit:
                return depth
        elif c in (b"]", b"}"):
            depth -= 1
    return 0


def parse_object(raw: bytes, where: str) -> dict[str, Any]:
    """One line parsed as a JSON object, or a PredictionsFormatError naming ``where``."""
    if nesting_depth(raw) > MAX_DEPTH:
        raise PredictionsFormatError(
            f"{where}: nested more than {MAX_DEPTH} levels deep; a predictions line is a flat"
            " JSON object"
        )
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


def short(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters (a number too long to print is named)."""
    try:
        text = repr(value)
    except ValueError:  # an int of more digits than Python converts to text
        return "<a number too long to print>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_int_in(value: Any, allowed: Iterable[int]) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value in tuple(allowed)


def parser_problem(data: Mapping[str, Any], where: str, parser: Parser) -> str | None:
    """Why the line's ``prediction`` does not follow from its ``raw_output`` (and its
    ``reasoning``, when it has one) by ``parser``, or None when it does."""
    sid = data.get("sample_id")
    raw = data.get("raw_output")
    if not isinstance(raw, str):
        return (
            f"{where}: sample {str(sid)[:80]!r} has no raw_output (the model's answer) to check"
            " its prediction against"
        )
    reasoning = data.get("reasoning")
    parsed = parser(raw, reasoning if isinstance(reasoning, str) else None).prediction
    if parsed != data.get("prediction"):
        return (
            f"{where}: sample {str(sid)[:80]!r} has prediction {data.get('prediction')}, but its"
            f" raw_output {raw[:60]!r} reads as {parsed} by the task's parser"
        )
    return None


def line_problems(
    data: Mapping[str, Any],
    where: str,
    *,
    record: bool = False,
    parser: Parser | None = None,
) -> list[str]:
    """Every problem of one parsed predictions line (``where`` is ``path:line``): the one check
    of what a line holds, for the run's records and for answers alike.

    Every line needs a non-empty ``sample_id`` and a ``prediction`` that is the integer -1, 0
    or 1; a ``label``, where there is one, is 0, 1 or -1. A run's record (``record``) must also
    hold its ``label`` and ``subset``, and its optional fields must have the types score and
    report rely on. With ``parser`` (the one the run's task and detector name), the prediction
    must be what the parser reads in the line's ``raw_output``. Without a usable ``sample_id``
    nothing else is checked (the problem could not name the sample).
    """
    sid = data.get("sample_id")
    if not isinstance(sid, str) or not sid:
        return [f"{where}: sample_id missing or not a non-empty string"]
    shown = sid[:80]
    problems = []
    if "prediction" not in data:
        problems.append(f"{where}: sample {shown!r} has no prediction")
    elif not _is_int_in(data["prediction"], VALID_PREDICTIONS):
        problems.append(
            f"{where}: sample {shown!r}: prediction must be 0 (failure), 1 (success) or -1"
            f" (invalid), got {short(data['prediction'])}"
        )
    label = data.get("label")
    if record and "label" not in data:
        problems.append(f"{where}: sample {shown!r} has no label")
    elif label is not None and not _is_int_in(label, VALID_LABELS):
        problems.append(
            f"{where}: sample {shown!r}: label must be {_LABELS_SAID}, got {short(label)}"
        )
    elif record and label is None:
        problems.append(f"{where}: sample {shown!r}: label must be {_LABELS_SAID}, got None")
    if record and not problems:
        problem = optional_field_problem(data, where)
        if problem:
            problems.append(problem)
    if parser is not None and not problems:
        problem = parser_problem(data, where, parser)
        if problem:
            problems.append(problem)
    return problems


def _is_number(value: Any) -> bool:
    import math

    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def optional_field_problem(data: Mapping[str, Any], where: str) -> str | None:
    """Why a record's optional fields do not have the types score and report rely on (a string
    latency or a list as ``extra`` used to crash them far from the line that held it)."""
    if not isinstance(data.get("subset"), str):
        return f"{where}: subset must be a string, got {short(data.get('subset'), 80)}"
    if "extra" in data and not isinstance(data["extra"], dict):
        return (
            f"{where}: extra must be a mapping (a JSON object), got {type(data['extra']).__name__}"
        )
    if "raw_output" in data and not isinstance(data["raw_output"], str):
        return f"{where}: raw_output must be a string, got {short(data['raw_output'], 80)}"
    if data.get("reasoning") is not None and not isinstance(data["reasoning"], str):
        return f"{where}: reasoning must be a string or null"
    latency = data.get("latency_s")
    if latency is not None and not (_is_number(latency) and latency >= 0):
        return f"{where}: latency_s must be a number of seconds (>= 0) or null, got {short(latency, 80)}"
    for key in ("input_tokens", "output_tokens"):
        value = data.get(key)
        if value is not None and (
            not isinstance(value, int) or isinstance(value, bool) or value < 0
        ):
            return f"{where}: {key} must be a whole number (>= 0) or null, got {short(value, 80)}"
    attempts = data.get("attempts", 1)
    if not isinstance(attempts, int) or isinstance(attempts, bool) or attempts < 0:
        return f"{where}: attempts must be a whole number, got {short(attempts, 80)}"
    return None


def numbered_lines(path: Path) -> Iterator[tuple[int, bytes | None]]:
    """The non-blank lines of a JSON Lines file with their numbers, read as a stream; a torn
    last line (written without its newline: a write cut short by a crash) comes last as
    ``(number, None)``. The one line splitter of every reader of predictions (the runner's
    records, :func:`read_answers` for scores and submissions)."""
    with path.open("rb") as fh:
        for number, raw in enumerate(fh, start=1):
            if not raw.endswith(b"\n"):
                if raw.strip():
                    yield number, None
                return
            if raw.strip():
                yield number, raw


def first_seen(first_line: dict[str, int], sample_id: str, line: int) -> int | None:
    """The one duplicate-id check of every predictions reader (and merge): the line
    ``sample_id`` was first seen at, when it is a repeat; else None, and it is noted at
    ``line`` in ``first_line``."""
    if sample_id in first_line:
        return first_line[sample_id]
    first_line[sample_id] = line
    return None


def parser_spec(config: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The ``parser:`` a run's task and detector name, as a mapping: the detector's, else the
    task's (what the solver read each answer with), from the ``task.config`` and
    ``detector.config`` that a run's ``config.json`` and a submission's ``metadata.yaml`` both
    record. None for a run without a detector config (an ensemble: its predictions are votes
    of other runs, not read from an answer) or without a config at all (a bare file)."""

    def part(name: str) -> Mapping[str, Any]:
        value = (config or {}).get(name)
        value = value.get("config") if isinstance(value, Mapping) else None
        return value if isinstance(value, Mapping) else {}

    detector = part("detector")
    spec = (detector.get("parser") or part("task").get("parser")) if detector else None
    return {"name": spec} if isinstance(spec, str) else spec


def run_parser(config: Mapping[str, Any] | None) -> Parser | None:
    """The parser of :func:`parser_spec`: every prediction of the run (or submission) must be
    what it reads in the line's ``raw_output``. A spec that does not make a parser is a
    PredictionsFormatError."""
    from .parsing import ParserConfigError, make_parser  # on use: a line check needs no parser

    spec = parser_spec(config)
    if spec is None:
        return None
    try:
        return make_parser(spec)
    except ParserConfigError as exc:
        raise PredictionsFormatError(f"the run's parser cannot be made: {exc}") from None


# --- answers, for scoring ----------------------------------------------------------------------


@dataclass(frozen=True)
class Answer:
    """One answered sample as the file gives it. ``label``/``subset`` are the file's claims:
    checked against the dataset, never scored."""

    sample_id: str
    prediction: int
    line: int
    label: int | None = None
    subset: str | None = None
    raw_output: str = ""
    reasoning: str | None = None
    # Every other field of the line as written (latency_s, output_tokens, attempts, the runner's
    # ``extra``), for readers that show more than the score (the report, the browser).
    fields: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)


# The keys :class:`Answer` reads into its own attributes; the rest of a line goes to ``fields``.
_ANSWER_KEYS = frozenset({"sample_id", "prediction", "label", "subset", "raw_output", "reasoning"})


@dataclass
class AnswerFile:
    """What :func:`read_answers` found: the readable answers, the problems (``path:line: ...``;
    the first :data:`~.prediction_lines.SHOWN` kept, the rest counted), and the line number of
    a torn last line (a write cut short), if any."""

    path: Path
    answers: list[Answer]
    problems: Problems = field(default_factory=Problems)
    torn_line: int | None = None
    labelled_lines: list[int] = field(default_factory=list)


def read_answer_lines(
    path: Path, parser: Parser | None = None, name: str | None = None
) -> AnswerFile:
    """Every answer of a predictions file, read as a stream: the one reader of answers, for
    scores, submissions and the Space.

    Never stops at the first bad line: each problem is recorded with its line (not JSON, not an
    object, nested too deep, no ``sample_id``, a prediction that is not the integer -1, 0 or 1,
    a label outside {-1, 0, 1}, a sample id written twice; with ``parser``, the one the run's
    task and detector name (:func:`run_parser`), a prediction that does not follow from its
    ``raw_output``). A last line without its newline is a torn write: recorded in
    ``torn_line`` and not read. Problems name the file as ``name`` (the Space gives an
    upload's own name, not the server's temporary path), else by its path.
    """
    p = path
    out = AnswerFile(path=p, answers=[])
    first_line: dict[str, int] = {}
    for number, raw in numbered_lines(p):
        if raw is None:
            out.torn_line = number
            break
        where = f"{name or p}:{number}"
        try:
            data = parse_object(raw, where)
        except PredictionsFormatError as exc:
            out.problems.append(str(exc))
            continue
        problems = line_problems(data, where, parser=parser)
        out.problems += problems
        sid = data.get("sample_id")
        if not isinstance(sid, str) or not sid:
            continue
        earlier = first_seen(first_line, sid, number)
        if earlier is not None:
            out.problems.append(
                f"{where}: sample {sid[:80]!r} appears twice (lines {earlier} and {number})"
            )
            continue
        if problems:
            continue
        if "label" in data:
            out.labelled_lines.append(number)
        subset = data.get("subset")
        out.answers.append(
            Answer(
                sample_id=sid,
                prediction=int(data["prediction"]),
                line=number,
                label=data.get("label"),
                subset=subset if isinstance(subset, str) else None,
                raw_output=str(data.get("raw_output") or ""),
                reasoning=data.get("reasoning") if isinstance(data.get("reasoning"), str) else None,
                fields={k: v for k, v in data.items() if k not in _ANSWER_KEYS},
            )
        )
    return out

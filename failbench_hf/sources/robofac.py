"""RoboFAC, real-robot split (Lu et al., MINT-SJTU): SO-100 teleoperation with injected errors.

Expected tree under the source folder (a snapshot of ``MINT-SJTU/RoboFAC-dataset``; only the
real-world parts are read, ``simulation_data``, ``training_qa.json`` and ``test_qa_sim`` may be
present and are ignored)::

    realworld_data/so100_<task>_error/videos/chunk-000/observation.images.<cam>/episode_XXXXXX.mp4
    test_qa_realworld/annos_per_video_split{0..6}.json

Each QA file is a JSON object keyed by video id (a UUID); a value is ``{"video": <path of the
annotated video>, "task": <CamelCase task name>, "annos": {<QA type>: [{"from": "human",
"value": "<image>\\n<question>"}, {"from": "assistant", "value": <answer>}]}}``. Questions
start with ``<image>\\n`` in the release (``<video>\\n`` in other RoboFAC files): either prefix
is stripped, as the official evaluator drops the first 8 characters.

What FailBench takes from it:

* **Unit**: one real episode, identified from the annotated video's path
  (``so100_<task>_error/.../episode_XXXXXX.mp4``) and keyed ``<task>/episode_XXXXXX``: the
  folder's ``_error`` suffix is on every episode, successes included, and is kept out of the key
  (which names the row and its media files). If several QA items annotate the same episode (e.g. one per camera)
  they are one candidate, and their labels and failure types must agree.
* **Label**: the ``Failure detection`` answer, ``Yes`` or ``No``. Which one means failure is not
  documented, so it is derived from the question text (:func:`yes_means`): a question about
  success ("... successfully ...") makes ``Yes`` a success, a question about failure ("... any
  failure/error ...") makes ``Yes`` a failure. The options list "(Your answer should choose one
  of the following options: [...])" is ignored for this. Every item must give the same polarity;
  a question that names both or neither, or an item whose polarity differs from the first one
  read, is a :class:`SourceFormatError` naming both.
* **Failure type**: the ``Failure identification`` answer, matched against the paper's six types
  (:data:`FAILURE_TYPES`); a failure whose answer names none or several is an error.
* **Instruction**: the ``Task identification`` answer. The real recordings' LeRobot task strings
  encode the injected error ("... with position offset when grasping", "... without errors"),
  so any such clause is stripped (:func:`strip_injected_error`) and an instruction that still
  mentions an error, offset or deviation is refused rather than passed to a detector.
* **View** (one external camera): ``observation.images.above``, the fixed camera above the table.
  The dossier has seen the keys ``above`` and ``rightfront``; ``above`` is the one a
  third-party loader that walks every task folder reads, so it is taken as present for all six
  tasks. The episode's ``above`` file is used whichever camera the QA item annotated; a missing
  file is a :class:`SourceFormatError`. Videos are AV1.

Evidence (each assumption -> where it rests):

* ``video`` / ``task`` / ``annos``, the QA types, the evaluator's ``question[8:]``:
  MINT-SJTU/RoboFAC@feb60e3 ``evaluation/eval.py``.
* A full real record (``<image>\\n`` prefix, answers literally ``Yes.`` / ``No.``, the
  ``video`` path form relative to ``realworld_data/``, UUID keys, three failure types offered),
  602 episodes = 480 failures + 122 successes, two views ``above`` and ``rightfront`` per
  episode, each its own record, always agreeing: third-party find_string id 74075529181; the
  detection question always asks whether the task succeeded (``Yes.`` = success), id
  76335900972.
* Still a guess: the exact detection-question wordings (polarity is derived from each
  question's text and must agree), and whether any real record uses ``<video>\\n``.

Mismatches fail with the file, the video id and what was expected.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import _values
from .base import (
    Candidate,
    FileMedia,
    SourceFormatError,
    View,
    read_json,
    require_regular_file,
    resolve_inside,
    unrecognised,
)

SUBSET = "robofac"
ROBOT = "SO-100"
SPLIT = "test_qa_realworld"
VIDEO_ROOT = "realworld_data"
QA_DIR = "test_qa_realworld"
QA_GLOB = "annos_per_video_split*.json"
CAMERA = "observation.images.above"
TASKS: tuple[str, ...] = (
    "pick_cube_in_box",
    "push_cube",
    "pull_cube",
    "pull_cube_by_tool",
    "insert_cylinder",
    "stack_cube",
)
DETECTION = "Failure detection"
IDENTIFICATION = "Failure identification"
TASK_ID = "Task identification"
# The paper's taxonomy (Task Planning / Motion Planning / Execution Control), as the
# ``Failure identification`` answers name them (matched case-insensitively).
FAILURE_TYPES: tuple[str, ...] = (
    "step omission",
    "wrong object",
    "position deviation",
    "orientation deviation",
    "grasping error",
    "timing error",
)

_VIDEO_PATH = re.compile(
    r"(?:^|/)(?P<folder>so100_(?P<task>[a-z0-9_]+?)_error)/videos/(?P<chunk>chunk-\d+)/"
    r"observation\.images\.(?P<cam>[A-Za-z0-9_]+)/episode_(?P<ep>\d+)\.mp4$"
)
_OPTIONS = re.compile(
    r"\(\s*your answer should choose one of the following options:.*?\)", re.I | re.S
)
_SUCCESS_WORDS = re.compile(r"\b(?:succe\w*|complet\w*|accomplish\w*)", re.I)
_FAILURE_WORDS = re.compile(r"\b(?:fail\w*|error\w*|mistake\w*|wrong\w*|anomal\w*)", re.I)
_MEDIA_PREFIX = re.compile(r"^\s*<(?:image|video)>\s*")
_YES_NO = re.compile(r"^\W*(yes|no)\b", re.I)
# "with position offset when grasping", "with gripper error when pulling", "without errors"
_INJECTED = re.compile(
    r"[\s,;]*\bwith(?:out)?\s+(?:[a-z]+\s+){0,3}?(?:errors?|offsets?|deviations?)"
    r"(?:\s+when\s+[a-z/]+(?:\s+(?:it|the\s+[a-z]+))?)?",
    re.I,
)
_LEAK_WORDS = re.compile(r"\b(?:errors?|offsets?|deviations?|fail\w*)\b", re.I)


def yes_means(question: str) -> int | None:
    """1 if a ``Yes`` answers "it succeeded", 0 if "it failed", None if the text cannot tell."""
    text = _OPTIONS.sub(" ", question)
    succ, fail = bool(_SUCCESS_WORDS.search(text)), bool(_FAILURE_WORDS.search(text))
    if succ == fail:
        return None
    return 1 if succ else 0


def strip_injected_error(text: str) -> str:
    """``text`` without a "with(out) ... error/offset ... when ..." clause, tidied."""
    out = _INJECTED.sub("", text)
    out = re.sub(r"\s+([.,;!?])", r"\1", " ".join(out.split()))
    return out.strip(" ,;")


def _turns(item: Mapping[str, Any], qtype: str, where: str, path: Path) -> tuple[str, str] | None:
    annos = item.get("annos")
    if not isinstance(annos, Mapping):
        raise SourceFormatError(path, f"{where}: expected an 'annos' object")
    conv = annos.get(qtype)
    if conv is None:
        return None
    if (
        not isinstance(conv, list)
        or len(conv) < 2
        or not all(isinstance(t, Mapping) and isinstance(t.get("value"), str) for t in conv[:2])
        or conv[0].get("from") != "human"
        or conv[1].get("from") not in ("assistant", "gpt")
    ):
        raise SourceFormatError(
            path, f"{where}: {qtype!r} must be [{{from: human}}, {{from: assistant}}] turns"
        )
    where_at = f"{path}: {where}, {qtype!r}"
    question = question_text(_values.text(conv[0]["value"], "question", where_at))
    return question, _values.text(conv[1]["value"], "answer", where_at, required=False)


def question_text(value: str) -> str:
    """A human turn without its media placeholder: ``<image>\\n`` (the real-world release) or
    ``<video>\\n`` (other RoboFAC files)."""
    return _MEDIA_PREFIX.sub("", value, count=1).strip()


def failure_type_of(answer: str, where: str, path: Path) -> str | None:
    """The one taxonomy type the ``Failure identification`` answer names.

    An answer naming none goes to :func:`~.base.unrecognised` (None: skip the item, under
    ``sources check`` only); one naming several is ambiguous, a format error.
    """
    low = " ".join(re.sub(r"[^a-z]+", " ", answer.lower()).split())
    hits = [t for t in FAILURE_TYPES if t in low]
    if not hits:
        unrecognised(
            f"{path}: {where}",
            f"failure type in the {IDENTIFICATION!r} answer",
            answer,
            FAILURE_TYPES,
        )
        return None
    if len(hits) > 1:
        raise SourceFormatError(
            path,
            f"{where}: {IDENTIFICATION!r} answer {answer!r} names several failure types "
            f"{hits}; expected one of {FAILURE_TYPES}",
        )
    return hits[0]


def _qa_files(source_dir: Path) -> list[Path]:
    qa_dir = source_dir / QA_DIR
    files = sorted(qa_dir.glob(QA_GLOB), key=lambda p: int(re.sub(r"\D", "", p.stem) or 0))
    if not files:
        raise SourceFormatError(
            qa_dir / "annos_per_video_split0.json",
            f"missing metadata file: expected {QA_DIR}/{QA_GLOB} (the real-world test QA)",
        )
    return files


@dataclass
class _Polarity:
    """What 'Yes' means in the detection question, fixed by the first item read: every other
    item must agree (``yes`` is the label 'Yes' stands for; ``file`` / ``vid`` name that item)."""

    yes: int | None = None
    file: str = ""
    vid: str = ""

    def check(self, yes: int, path: Path, vid: str, where: str) -> None:
        if self.yes is None:
            self.yes, self.file, self.vid = yes, str(path), vid
        elif self.yes != yes:
            raise SourceFormatError(
                path,
                f"{where}: 'Yes' means {'success' if yes else 'failure'} here but "
                f"{'success' if self.yes else 'failure'} for {self.vid!r} in "
                f"{self.file}: the {DETECTION!r} polarity must be the same for every item",
            )


def _label(item: Mapping[str, Any], where: str, path: Path, vid: str, polarity: _Polarity):
    """(label, raw answer, failure type) of one QA record, or None when a value is not
    recognised (listed by ``sources check``)."""
    detection = _turns(item, DETECTION, where, path)
    if detection is None:
        raise SourceFormatError(path, f"{where}: no {DETECTION!r} QA")
    question, answer = detection
    yes = yes_means(question)
    if yes is None:
        raise SourceFormatError(
            path,
            f"{where}: cannot tell from the {DETECTION!r} question whether 'Yes' means "
            f"success or failure: {question!r}",
        )
    polarity.check(yes, path, vid, where)
    ans = _YES_NO.match(answer)
    if ans is None:
        unrecognised(f"{path}: {where}", f"{DETECTION!r} answer", answer, ("No", "Yes"))
        return None
    label = yes if ans[1].lower() == "yes" else 1 - yes
    ftype = None
    if label == 0:
        ident = _turns(item, IDENTIFICATION, where, path)
        if ident is None:
            raise SourceFormatError(path, f"{where}: a failure without {IDENTIFICATION!r}")
        ftype = failure_type_of(ident[1], where, path)
        if ftype is None:
            return None
    return label, answer, ftype


def _instruction(item: Mapping[str, Any], where: str, path: Path) -> str:
    """The record's task-identification answer with any injected error stripped."""
    task_id = _turns(item, TASK_ID, where, path)
    if task_id is None or not task_id[1]:
        raise SourceFormatError(path, f"{where}: no {TASK_ID!r} answer to instruct with")
    instruction = strip_injected_error(task_id[1])
    if not instruction or _LEAK_WORDS.search(instruction):
        raise SourceFormatError(
            path,
            f"{where}: the {TASK_ID!r} answer {task_id[1]!r} still names an injected "
            "error after stripping; refusing to use it as the instruction",
        )
    return instruction


def _entry(path: Path, vid: str, item: Any, polarity: _Polarity) -> tuple[str, dict] | None:
    """(episode key, entry) of one QA record, checked; None when a value is not recognised."""
    where = f"video id {vid[:80]!r}"
    _values.text(vid, "video id", f"{path}: {where}", max_len=200)
    if not isinstance(item, Mapping) or not isinstance(item.get("video"), str):
        raise SourceFormatError(path, f"{where}: expected an object with a 'video' path")
    _values.text(item["video"], "video", f"{path}: {where}", max_len=1024)
    qa_task = _values.text(item.get("task"), "task", f"{path}: {where}", required=False)
    m = _VIDEO_PATH.search(item["video"].replace("\\", "/"))
    if m is None:
        raise SourceFormatError(
            path,
            f"{where}: video {item['video']!r}: expected a path ending in so100_<task>"
            "_error/videos/<chunk>/observation.images.<cam>/episode_<n>.mp4",
        )
    labelled = _label(item, where, path, vid, polarity)
    if labelled is None:
        return None  # listed by `sources check`
    label, answer, ftype = labelled
    instruction = _instruction(item, where, path)
    episode = f"episode_{int(m['ep']):06d}"
    # Keyed by task, not by folder: every folder is named so100_<task>_error, successes
    # included, and the key becomes the sample id and the media file names.
    key = f"{m['task']}/{episode}"
    return key, {
        "label": label,
        "raw_label": answer,
        "failure_type": ftype,
        "instruction": instruction,
        "task": m["task"],
        "folder": m["folder"],
        "chunk": m["chunk"],
        "episode": episode,
        "video_ids": [vid],
        "annotated": [f"observation.images.{m['cam']}"],
        "qa_files": [path.name],
        "qa_task": qa_task or None,
        "where": (path, where),
    }


def _merge(episodes: dict[str, dict[str, Any]], key: str, entry: dict[str, Any]) -> None:
    """Add one view's record of an episode; the views of one episode must agree."""
    seen = episodes.get(key)
    if seen is None:
        episodes[key] = entry
        return
    path, where = entry["where"]
    if (seen["label"], seen["failure_type"]) != (entry["label"], entry["failure_type"]):
        raise SourceFormatError(
            path,
            f"{where}: episode {key} is also {seen['where'][1]} in {seen['where'][0]}, "
            f"with a different label or failure type",
        )
    seen["video_ids"] += entry["video_ids"]
    seen["annotated"] += entry["annotated"]
    seen["qa_files"] += entry["qa_files"]


def _candidate(key: str, e: Mapping[str, Any], video_root: Path) -> Candidate:
    """The episode's candidate, with its ``above`` video found and checked."""
    path, where = e["where"]
    rel = f"{e['folder']}/videos/{e['chunk']}/{CAMERA}/{e['episode']}.mp4"
    video = resolve_inside(video_root, rel, "video", f"{path}: {where}")
    if _values.kind(video, "video", f"{path}: {where}") is None:
        raise SourceFormatError(
            video, f"missing the {CAMERA} video of the episode annotated in {path} ({where})"
        )
    require_regular_file(video, "video")
    return Candidate(
        subset=SUBSET,
        source_key=key,
        instruction=e["instruction"],
        label=e["label"],
        raw_label=e["raw_label"],
        task=e["task"],
        robot=ROBOT,
        views=(View("external", "fixed", "video", camera=CAMERA, video=FileMedia(video)),),
        split=SPLIT,
        episode_id=e["episode"],
        failure_type=e["failure_type"],
        # Provenance without the folder names: every one ends in "_error", successes
        # included, and a word like that has no place next to a sample (the task and the
        # episode id locate the files).
        attributes={
            "qa_task": e["qa_task"],
            "qa_video_ids": e["video_ids"],
            "qa_files": e["qa_files"],
            "annotated_cameras": e["annotated"],
        },
    )


def read(source_dir: Path) -> Iterator[Candidate]:
    """One candidate per annotated real-world episode, labelled by its failure-detection QA."""
    source_dir = Path(source_dir)
    video_root = source_dir / VIDEO_ROOT
    if not video_root.is_dir():
        raise SourceFormatError(video_root, "missing the real-world video tree realworld_data/")
    polarity = _Polarity()
    episodes: dict[str, dict[str, Any]] = {}
    for path in _qa_files(source_dir):
        data = read_json(path, "QA annotations")
        if not isinstance(data, dict):
            raise SourceFormatError(path, "expected a JSON object keyed by video id")
        for vid, item in data.items():
            found = _entry(path, vid, item, polarity)
            if found is not None:
                _merge(episodes, *found)
    for key, e in sorted(episodes.items()):
        yield _candidate(key, e, video_root)

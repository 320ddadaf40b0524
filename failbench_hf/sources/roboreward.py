"""RoboRewardBench (roboreward2026): real-robot clips scored 1-5 for task progress, one camera each.

Release layout read here (Hub dataset ``teetone/RoboReward``; only its ``test`` split, which is
RoboRewardBench and fully human-verified)::

    roboreward/
      test/metadata.jsonl          {"file_name", "task", "reward": 1-5, "gpt5_mini_check"}
      test/<sub_source>/*.mp4      file_name is relative to test/; its first component is the
                                   source dataset (robo_arena, droid, bridge, fractal20220817_data...)
      train/ val/                  not read

Clip names (real test names at revision d69d5b92)::

    <sub>/<sub>_originalsplit_train_index_<N>.mp4                     an original episode
    <sub>/<sub>_originalsplit_train_index_<N>_attempt_1_score_<S>.mp4  a temporal clip, S = reward
    robo_arena/<session uuid>_<A|B>_<left|right|wrist>.mp4              one camera of a RoboArena
                                                                       episode (policy letter)

Label mapping (appendix A): reward 5 (perfect completion) is a success; 2 (minimal progress) and
3 (partial completion) are failures; 4 (near completion, ambiguous) and 1 (no success, mostly
counterfactual instruction swaps) are not candidates. Any other reward is an error.

Keys: there is no episode id, and one clip can carry several (task, reward) rows (counterfactual
relabelling re-uses a video with another instruction), so a candidate is one (file_name, task)
pair. The file name of a temporal clip spells its score (``..._score_2.mp4``), and the key becomes
the sample id and the media file names, so neither may contain it: the source key is
``<sub_source>/<digest>`` with the first 16 hex digits of SHA-256 of ``file_name + "\\n" + task``
(as simplerenv hashes its outcome-named member paths), and ``episode_id`` is
``<sub_source>/<clip digest>`` (SHA-256 of the file name alone, so the rows of one clip share
it). To find the clip of a row, hash the file names of ``metadata.jsonl``. Two rows with the
same key and different rewards are an error; an exact repeat of a row is read once.

View: each clip shows one camera. RoboArena clips name theirs (``_left`` / ``_right`` is the
exterior camera, a fixed view; ``_wrist`` is the wrist camera); a ``robo_arena`` name not of that
form is an error. For every other sub-source RoboReward does not publish which camera it kept;
``data/roboreward_views.json`` is failbench-hf's INFERRED table (sub-source -> role, robot). A
sub-source not in the table is an error naming it.

Paths: every ``file_name`` goes through ``resolve_inside`` (an absolute path or ``..`` that
leaves ``test/`` is an error naming the line) and every clip through ``require_regular_file`` (a
device, FIFO or folder is refused before a byte is read; a name too long for the file system is
an error, not a traceback).

Cross-source overlap: :func:`shipped_roboarena_episodes` lists the RoboArena episodes (session
uuid + policy letter) whose clips RoboRewardBench ships, from every test row whatever its score;
the builder drops them from the roboarena pool (the paper's rule). Byte hashes cannot do this:
RoboReward's clips are re-encoded 320x192 cuts of RoboArena's 512x288 recordings.

Evidence:

* layout, ``metadata.jsonl`` fields, first component = sub-source: robometer/robometer
  ``dataset_upload/dataset_guides/RoboReward.md`` and ``dataset_loaders/roboreward_loader.py``
  (dossier group 2, section 3) [confirmed];
* clip names, the ``_attempt_1_score_<S>`` suffix and ``robo_arena/<uuid>_<L>_<camera>.mp4``: real
  test URLs at revision d69d5b92 (third-party, find_string id 72536531286) and a format note
  (id 60112308507: 320x192, 10 fps, truncated to 10/30/50/70 % by score) [confirmed]; the
  same real test list shows an original scored 1 (``austin_sirius_..._index_527.mp4``) and a
  third name form ``..._index_<N>_<k>.mp4`` (``..._index_342_1.mp4``, scored 3): nothing here
  reads a score or a form from a name, so both are read as any clip [confirmed; what ``<k>``
  counts is unknown];
* RoboArena's 512x288 originals: pranavatreya/roboarena_evaluator evaluation_client/main.py
  [confirmed];
* the score -> label mapping and the exclusions: the FailBench paper [confirmed];
* the camera role of the non-RoboArena sub-sources: ``data/roboreward_views.json`` [GUESS,
  from the Open X-Embodiment descriptions];
* that the paper's overlap rule means RoboRewardBench's test split (not its train/val): [GUESS,
  "any other dataset represented in FailBench"].
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from . import _values
from .base import (
    Candidate,
    FileMedia,
    SourceFormatError,
    View,
    read_jsonl,
    require_regular_file,
    resolve_inside,
    unrecognised,
)

SUBSET = "roboreward"
SPLIT = "test"
DATA_DIR = Path(__file__).parent / "data"
VIEW_TABLE = DATA_DIR / "roboreward_views.json"
ROBOARENA_SUB_SOURCE = "robo_arena"

# The one label mapping of this source: reward -> label; rewards absent here are not candidates.
REWARD_LABELS: Mapping[int, int] = {5: 1, 3: 0, 2: 0}
EXCLUDED_REWARDS: frozenset[int] = frozenset({1, 4})
RUBRIC: Mapping[int, str] = {
    1: "no success",
    2: "minimal progress",
    3: "partial completion",
    4: "near completion",
    5: "perfect completion",
}

_VERDICT_RE = re.compile(r"ANSWER:\s*(TRUE|FALSE)\s*$", re.IGNORECASE)
_VIEW_NAMES = {"external": ("external", "fixed"), "wrist": ("wrist", "wrist")}
# A RoboArena clip: session uuid, policy letter, camera, optionally a temporal-clip suffix.
_ROBOARENA_CLIP = re.compile(
    r"(?P<session>[0-9a-fA-F]{8}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{12})"
    r"_(?P<letter>[A-Z])_(?P<camera>[A-Za-z0-9]+)(?:_attempt_\d+_score_\d+)?\.mp4"
)
_ROBOARENA_ROLES = {"left": "external", "right": "external", "wrist": "wrist"}


@lru_cache(maxsize=1)
def view_table() -> dict[str, dict[str, str]]:
    """The shipped sub-source -> {role, robot} table (see the module docstring)."""
    table = json.loads(VIEW_TABLE.read_text())["sub_sources"]
    for name, entry in table.items():
        if entry.get("role") not in _VIEW_NAMES:
            raise SourceFormatError(VIEW_TABLE, f"sub-source {name!r}: role must be external/wrist")
    return table


def digest(text: str, n: int = 16) -> str:
    """The first ``n`` hex digits of SHA-256 of ``text``: ids that never spell a file's score."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:n]


@dataclass(frozen=True)
class Row:
    """One checked line of ``test/metadata.jsonl``."""

    line: int
    file_name: str
    task: str
    reward: int
    sub_source: str
    check: str
    roboarena: tuple[str, str, str] | None  # (session uuid, letter, camera) for robo_arena clips


def _reward(path: Path, n: int, row: Mapping[str, Any], file_name: str) -> int | None:
    """The row's integer reward; ints and integral strings ("5") pass. Anything else goes to
    :func:`~.base.unrecognised` (None: skip the row, under ``sources check`` only)."""
    value = row["reward"]
    reward = None
    if isinstance(value, int) and not isinstance(value, bool):
        reward = value
    elif isinstance(value, str) and value.strip().isdigit() and len(value.strip()) == 1:
        reward = int(value)
    if reward not in RUBRIC:
        unrecognised(f"{path}: line {n} ({file_name})", "reward", value, RUBRIC)
        return None
    return reward


def _roboarena_parts(path: Path, n: int, file_name: str) -> tuple[str, str, str] | None:
    """(session uuid, letter, camera) of a RoboArena clip name; None (``sources check`` only)
    for a camera outside left/right/wrist, after reporting it as unrecognised."""
    name = file_name.split("/", 1)[1]
    m = _ROBOARENA_CLIP.fullmatch(name)
    if m is None:
        raise SourceFormatError(
            path,
            f"line {n}: {file_name!r}: expected robo_arena/<session uuid>_<A|B>_<left|right|"
            "wrist>.mp4 (the camera gives the view; the session and letter join RoboArena)",
        )
    if m["camera"] not in _ROBOARENA_ROLES:
        unrecognised(
            f"{path}: line {n} ({file_name})", "RoboArena camera", m["camera"], _ROBOARENA_ROLES
        )
        return None
    return m["session"].lower(), m["letter"], m["camera"]


def rows(source_dir: Path) -> Iterator[Row]:
    """Every line of ``test/metadata.jsonl``, checked (fields, types, paths), in file order."""
    split_dir = Path(source_dir) / SPLIT
    path = split_dir / "metadata.jsonl"
    for n, row in read_jsonl(path, "metadata file (expected test/metadata.jsonl)"):
        missing = [k for k in ("file_name", "task", "reward") if k not in row]
        if missing:
            raise SourceFormatError(path, f"line {n}: missing field(s) {', '.join(missing)}")
        at = f"{path}: line {n}"
        raw_name = _values.text(row["file_name"], "file_name", at, max_len=1024)
        resolved = resolve_inside(split_dir, raw_name, "file_name", at)
        file_name = Path(os.path.relpath(resolved, os.path.normpath(split_dir))).as_posix()
        reward = _reward(path, n, row, file_name)
        task = " ".join(_values.text(row["task"], "task", at).split())
        if "/" not in file_name:
            raise SourceFormatError(
                path, f"line {n}: file_name {file_name!r}: expected <sub_source>/<clip>"
            )
        sub_source = file_name.split("/", 1)[0]
        roboarena = None
        if sub_source == ROBOARENA_SUB_SOURCE:
            roboarena = _roboarena_parts(path, n, file_name)
            if roboarena is None:
                continue  # listed by `sources check`
        if reward is None:
            continue  # listed by `sources check`
        check = row.get("gpt5_mini_check")
        yield Row(
            line=n,
            file_name=file_name,
            task=task,
            reward=reward,
            sub_source=sub_source,
            check=check if isinstance(check, str) else "",
            roboarena=roboarena,
        )


def shipped_roboarena_episodes(source_dir: Path) -> dict[str, str]:
    """``"<session uuid>/<letter>"`` -> the first test clip of it, for every RoboArena episode
    RoboRewardBench ships (any score, any camera): what the roboarena pool must lose."""
    out: dict[str, str] = {}
    for row in rows(source_dir):
        if row.roboarena is not None:
            session, letter, _ = row.roboarena
            out.setdefault(f"{session}/{letter}", f"{SPLIT}/{row.file_name}")
    return out


def _view(row: Row, table: Mapping[str, Mapping[str, str]]) -> tuple[str, str, str]:
    """(view name, role, source camera) of the row's clip."""
    if row.roboarena is not None:
        camera = row.roboarena[2]
        name, role = _VIEW_NAMES[_ROBOARENA_ROLES[camera]]
        return name, role, f"{row.sub_source}:{camera}"
    name, role = _VIEW_NAMES[table[row.sub_source]["role"]]
    return name, role, f"{row.sub_source}:{name}"


def read(source_dir: Path) -> Iterator[Candidate]:
    """The RoboRewardBench rows scored 5, 3 or 2, one candidate per (file_name, task)."""
    split_dir = Path(source_dir) / SPLIT
    metadata = split_dir / "metadata.jsonl"
    table = view_table()
    seen: dict[str, tuple[int, int]] = {}
    for row in rows(source_dir):
        key = f"{row.sub_source}/{digest(row.file_name + chr(10) + row.task)}"
        if key in seen:
            if seen[key][0] != row.reward:
                raise SourceFormatError(
                    metadata,
                    f"line {row.line}: {row.file_name} with task {row.task!r} is scored "
                    f"{row.reward} here and {seen[key][0]} on line {seen[key][1]}",
                )
            continue
        seen[key] = (row.reward, row.line)
        if row.reward in EXCLUDED_REWARDS:
            continue
        if row.sub_source not in table:
            # A new sub-source needs its camera role in data/roboreward_views.json.
            unrecognised(
                f"{metadata}: line {row.line} ({row.file_name})",
                "sub-source",
                row.sub_source,
                table,
            )
            continue
        video = split_dir / row.file_name
        require_regular_file(video, f"clip (metadata line {row.line})")
        view_name, role, camera = _view(row, table)
        verdict = _VERDICT_RE.search(row.check.strip())
        attributes: dict[str, Any] = {
            "score": row.reward,
            "sub_source": row.sub_source,
            "gpt5_mini_check": row.check,
            "gpt5_mini_verdict": verdict.group(1).upper() if verdict else None,
        }
        if row.roboarena is not None:
            attributes["roboarena_episode"] = f"{row.roboarena[0]}/{row.roboarena[1]}"
        yield Candidate(
            subset=SUBSET,
            source_key=key,
            instruction=row.task,
            label=REWARD_LABELS[row.reward],
            raw_label=str(row.reward),
            task=row.task,
            robot=table[row.sub_source]["robot"],
            split=SPLIT,
            episode_id=f"{row.sub_source}/{digest(row.file_name)}",
            failure_type=RUBRIC[row.reward] if REWARD_LABELS[row.reward] == 0 else None,
            views=(View(view_name, role, "video", camera=camera, video=FileMedia(video)),),
            attributes=attributes,
        )

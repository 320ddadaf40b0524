"""PhAIL (phail2026): openpi rollouts of a Franka doing bin-to-bin pick and place.

The release is Positronic's ``LocalDataset`` format. Two layouts of the same "inference split"
(the policy rollouts) are read, one per place it is published::

    phail/                                   S3, s3://positronic-public/phail/v1.0/
      dataset/rollouts/                        the inference split
        000000000000/000000000000/             block of episodes 0-999 / one episode
          static.json  meta.json  image.exterior.mp4  image.wrist.mp4  (+ *.frames.parquet)
      dataset/teleoperation/, dataset/human/, models/            not read

    phail/                                   the Hugging Face mirror (and the earlier S3 prefix
      inference/000000000000/000000000000/   s3://positronic-public/datasets/phail/v1.0/)
      human/, training/                        other splits, not read
      inference_legacy/phail_act_groot/        pre-release act/groot rollouts, not in v1.0: not read
      sample/inference/...                     20 copies of episodes above: not read
      annotations/                             not read

A tree with both ``dataset/rollouts/`` and ``inference/`` is refused (two copies of the split
would double the pool); a tree with neither says which folders it found and where the split
must go.

Evidence (each assumption -> where it rests):

* S3 v1.0 layout ``v1.0/dataset/{rollouts,teleoperation,human}/``: Positronic-Robotics/positronic
  ``utilities/release_phail.py`` at 498ef5e0 (2026-05-25, "update release script for v1.0
  layout"). The ``inference/ human/ training/`` layout: the same file at 89e4e733 (2026-03-31)
  and at 06183c50, and the Hub staging script (third-party find_string id 73891762508) that
  hardlinks the cached ``datasets/phail/v1.0/{inference,human,training}`` and adds
  ``inference_legacy/`` and ``sample/``. Block/episode folders of 12 digits:
  ``positronic/dataset/local_dataset.py``.
* ``meta.json`` has no ``uid`` in v1.0: the writer began stamping one in e370cbf1 (2026-06-12),
  after the release; ``DiskEpisode.meta`` in ``positronic/dataset/local_dataset.py`` (a060cbea)
  derives ``uid = f"ts-{created_ts_ns}"`` when it is missing. Done here the same way; the uid is
  the source key, because it "travels with the episode across copies" (upstream comment) while
  block/episode numbers are assigned per export.
* Edits: ``positronic/dataset/edits.py`` (9e738bda, a060cbea): ``edits.jsonl`` records
  ``set_static`` (merge, last write per key wins), ``drop`` and ``undrop`` (last per episode
  wins), each ``{"op", "v": 1, "ep": <uid>}``; anything else is an error, as upstream.
  ``load_all_datasets`` composes one log per directory level, inner first: read here for the split
  folder and each parent up to the source folder; an episode dropped at any level is out.
* Outcomes ``Success``, ``Fail``, ``Stalled``, ``Ran out of time``, ``Safety``, ``System``:
  ``positronic/gui/eval.py`` (``Stalled`` added in 96e9fac, 2025-12-04, removed in 24507ca,
  2026-06-15, so it spans the v1.0 collection). Every outcome but ``Success`` is a failure; the
  paper's table builder counts "Safety OR Stalled" among failures (third-party id 71280435675).
* ``static.json`` keys. Upstream requires only ``model``, ``eval.object``,
  ``eval.successful_items`` and ``eval.total_items`` (``REQUIRED_FIELDS`` in
  ``utilities/release_phail.py``, 498ef5e0 L43 and 06183c50); ``eval.external_camera`` is written
  only when the camera is known (``positronic/gui/eval.py`` L372), and the release's ledger
  (phail-paper ``build/data_audit/README.md``, third-party id 80059214728) lists it as
  ``"left" | "right" | ""``. This adapter requires ``model`` and ``eval.object`` as upstream does,
  plus the two it cannot do without: ``eval.outcome`` (the label; the ledger's schema has it on
  every inference record, its ``build_index.py`` derives Pass / Fail / Safety from it) and
  ``task`` (the instruction; the ledger lists it among the fields baked at release). The item
  counts are never read (they reveal the label); ``eval.external_camera`` and ``variant`` are
  optional. Filter: the policy is ``inference.policy.server.type`` when the episode has it, else
  ``model``, and must be ``"openpi"``: the ledger's ``build_index.py`` takes its
  ``raw_model_type`` the same way (``static.get('inference.policy.server.type') or
  static.get('model')``), and phail-paper's migration script notes that ``model`` "is derived on
  the dest side (Derive transform) from ``inference.policy.server.type``" (third-party id
  73863648202) [confirmed].
* Video signals ``image.exterior`` / ``image.wrist`` (``image.exterior.mp4`` + ``.frames.parquet``,
  both on every inference episode): the ledger's file table (id 80059214728) [confirmed]. Pool
  size: the ledger counts 129 openpi rollouts in v1.0 (13 Pass, 112 Fail, 4 Safety), where
  "Fail" folds every outcome but Success and Safety (``_status_for`` in its ``build_index.py``).
* Still a guess: the nested ``{"eval": {...}}`` spelling of static keys (accepted, never seen);
  the frame size (hd720 per the rig config, not seen on v1.0 files).

The 67 failures, two readings (the sampling rule, ``builder/rules/phail.py``, follows the
second): "failures are then sampled up to 20 per item category, yielding 67" read as 20
*failures* per category draws 80 of the ledger's 116 openpi failures (about 29 per category);
read as 20 *samples* per category it draws 4 x 20 - 13 = 67, the paper's count and its 80 in
all. "Of these failures, 61 are timeouts" is not checkable against the ledger: it records each
rollout's end as Pass / Fail / Safety (13 / 112 / 4), its Fail folding ``Fail``, ``Ran out of
time``, ``Stalled`` and ``System``. It is consistent with it (the 6 non-timeouts may include
the 4 Safety rollouts, the rest from the folded Fail) and no more; each row keeps the rollout's
own ``eval.outcome`` as its failure type, so a real build's timeouts can be counted (``failbench
breakdown --by failure_type``). The fixture's split of the ledger's Fail into those classes is a
guess (:mod:`failbench_hf.fixtures.phail`).

Label mapping (``OUTCOMES``): ``Success`` is a success; the other five are failures with the raw
class kept as the failure type. (The paper's 524 available, 493 failures + 31 successes, is the
whole inference split, all four policies: the ledger's 129 + 128 + 151 + 116 rollouts and
13 + 10 + 8 + 0 passes. Its text's 13 successes are openpi's; the sampling rule,
``build/rules/phail.py``, refuses a pool with more than 13.) An openpi episode without ``eval.outcome`` or with another value is an
error naming the episode. Views: ``image.exterior.mp4`` (external) and ``image.wrist.mp4``
(wrist). Item category = ``eval.object``; the instruction is ``task``, which names the items and
totes, never the outcome. Partial-progress counts (``eval.successful_items``) reveal the label
and stay out of the candidate.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import _values
from .base import (
    Candidate,
    FileMedia,
    SourceFormatError,
    View,
    read_json_object,
    read_jsonl,
    require_regular_file,
    unrecognised,
)

log = logging.getLogger(__name__)

SUBSET = "phail"
# The inference split's folder in each published layout, with where the layout comes from.
LAYOUTS: tuple[tuple[Path, str], ...] = (
    (Path("dataset") / "rollouts", "S3 v1.0 (phail/v1.0/dataset/rollouts)"),
    (Path("inference"), "Hugging Face mirror (inference/)"),
)
ROLLOUTS = LAYOUTS[0][0]
EDITS_FILE = "edits.jsonl"
POLICY = "openpi"
# The raw policy-server type; v1.0's `model` is derived from it (see the module docstring).
SERVER_TYPE = "inference.policy.server.type"
ROBOT = "Franka"
EXTERNAL_VIDEO = "image.exterior.mp4"
WRIST_VIDEO = "image.wrist.mp4"
# Largest created_ts_ns accepted (year 2286 in nanoseconds): a bigger one is a broken file.
_MAX_TS_NS = 10**19

# The one label mapping of this source: eval.outcome -> (label, failure type).
OUTCOMES: Mapping[str, tuple[int, str | None]] = {
    "Success": (1, None),
    "Fail": (0, "fail"),
    "Stalled": (0, "stalled"),
    "Ran out of time": (0, "timeout"),
    "Safety": (0, "safety"),
    "System": (0, "system"),
}


def _is_block(name: str) -> bool:
    return len(name) == 12 and name.isdigit()


@dataclass
class Edits:
    """The edit log of one directory level: merged static edits and dropped uids."""

    path: Path
    statics: dict[str, dict[str, Any]] = field(default_factory=dict)
    dropped: set[str] = field(default_factory=set)


def load_edits(folder: Path) -> Edits:
    """The ``edits.jsonl`` of ``folder`` (empty when absent), applied in log order."""
    path = folder / EDITS_FILE
    edits = Edits(path)
    if not path.exists():
        return edits
    for line_no, record in read_jsonl(path, "edits file"):
        match record:
            case {"op": "set_static", "v": 1, "ep": str(uid), "data": dict(data)}:
                edits.statics.setdefault(uid, {}).update(data)
            case {"op": "drop", "v": 1, "ep": str(uid)}:
                edits.dropped.add(uid)
            case {"op": "undrop", "v": 1, "ep": str(uid)}:
                edits.dropped.discard(uid)
            case _:
                raise SourceFormatError(
                    f"{path}:{line_no}",
                    'unsupported edit record; expected {"op": "set_static" | "drop" | "undrop", '
                    '"v": 1, "ep": <uid>} (set_static with "data": {...})',
                )
    return edits


def _item(static: Mapping[str, Any], key: str) -> Any:
    """A static item by its dotted name, or through nested objects."""
    if key in static:
        return static[key]
    node: Any = static
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def map_outcome(outcome: Any, where: str) -> tuple[int, str | None] | None:
    """(label, failure type) for an ``eval.outcome`` value.

    An unknown value is reported through :func:`~.base.unrecognised` (an error in a build; under
    ``sources check`` it is listed and None tells the caller to skip the episode).
    """
    if outcome is None:
        raise SourceFormatError(where, "no eval.outcome: the episode carries no outcome label")
    if not isinstance(outcome, str) or outcome not in OUTCOMES:
        unrecognised(where, "eval.outcome", outcome, OUTCOMES)
        return None
    return OUTCOMES[outcome]


def find_split(source_dir: Path) -> Path:
    """The inference split's folder, in whichever published layout the tree has."""
    found = [(source_dir / rel, what) for rel, what in LAYOUTS if (source_dir / rel).is_dir()]
    if len(found) > 1:
        raise SourceFormatError(
            source_dir,
            "holds the inference split twice: "
            + " and ".join(f"{p.relative_to(source_dir)}/ ({what})" for p, what in found)
            + "; keep one",
        )
    if found:
        return found[0][0]
    entries = sorted(p.name + ("/" if p.is_dir() else "") for p in source_dir.iterdir())
    hint = ""
    if (source_dir / "sample" / "inference").is_dir():
        hint = " (sample/inference/ holds only the mirror's 20 sample episodes, not the split)"
    elif (source_dir / "v1.0").is_dir():
        hint = " (the download kept its v1.0/ folder: move its contents up into phail/)"
    raise SourceFormatError(
        source_dir / ROLLOUTS,
        "missing: expected the inference split as dataset/rollouts/ (S3 v1.0 layout) or "
        f"inference/ (Hugging Face mirror), each holding 12-digit block folders; found "
        f"{', '.join(entries[:12]) or 'nothing'}{hint}",
    )


def _uid(ep: Path) -> str:
    """The episode's uid: ``meta.json``'s own, else ``ts-<created_ts_ns>`` as upstream derives it."""
    path = ep / "meta.json"
    meta = read_json_object(path, "meta.json")
    if meta.get("uid") is not None:
        return _values.segment(meta["uid"], "uid", path)
    if "created_ts_ns" not in meta:
        raise SourceFormatError(
            path, "no uid and no created_ts_ns: edits and sample ids address episodes by uid"
        )
    ts = _values.integer(
        meta["created_ts_ns"], "created_ts_ns", path, minimum=1, maximum=_MAX_TS_NS
    )
    return f"ts-{ts}"


def _episodes(split: Path) -> Iterator[tuple[str, Path]]:
    """(``<block>/<episode>``, folder) of every episode of the split, in path order."""
    blocks = sorted(p for p in split.iterdir() if p.is_dir())
    if not blocks or not all(_is_block(b.name) for b in blocks):
        bad = next((b.name for b in blocks if not _is_block(b.name)), None)
        raise SourceFormatError(
            split,
            "expected 12-digit episode block folders (000000000000/)"
            + (f", found {bad!r}" if bad else ", found none"),
        )
    for block in blocks:
        for ep in sorted(p for p in block.iterdir() if p.is_dir()):
            if not _is_block(ep.name):
                raise SourceFormatError(ep, "expected a 12-digit episode folder")
            yield f"{block.name}/{ep.name}", ep


def read(source_dir: Path) -> Iterator[Candidate]:
    """Yield the openpi rollouts of the inference split with external and wrist video."""
    source_dir = Path(source_dir)
    split = find_split(source_dir)
    # Edit logs from the split folder outwards: inner logs apply first, as load_all_datasets.
    levels = [split, *[p for p in split.parents if p == source_dir or source_dir in p.parents]]
    logs = [load_edits(level) for level in levels]
    seen: dict[str, str] = {}
    for episode_id, ep in _episodes(split):
        uid = _uid(ep)
        if uid in seen:
            raise SourceFormatError(
                ep / "meta.json", f"uid {uid!r} is also episode {seen[uid]}'s: uids must be unique"
            )
        seen[uid] = episode_id
        if any(uid in log_.dropped for log_ in logs):
            continue
        static_path = ep / "static.json"
        static = read_json_object(static_path, "static.json")
        for log_ in logs:
            static.update(log_.statics.get(uid, {}))
        where = f"{static_path} (episode {episode_id})"
        # The policy server's type where the episode records it, else the derived `model`.
        server = _values.text(static.get(SERVER_TYPE), SERVER_TYPE, where, required=False)
        model = server or _values.text(static.get("model"), "model", where)
        if model != POLICY:
            continue
        mapped = map_outcome(_item(static, "eval.outcome"), where)
        if mapped is None:
            continue  # listed by `sources check`
        label, failure_type = mapped
        outcome = str(_item(static, "eval.outcome"))
        category = _values.text(
            _item(static, "eval.object"), "eval.object (the item category)", where
        )
        task = _values.text(static.get("task"), "task (the instruction)", where)
        variant = _values.text(static.get("variant"), "variant", where, required=False)
        camera = _values.text(
            _item(static, "eval.external_camera"), "eval.external_camera", where, required=False
        )
        videos = {}
        for name in (EXTERNAL_VIDEO, WRIST_VIDEO):
            path = ep / name
            if not path.exists():
                found = sorted(p.name for p in ep.glob("*.mp4"))
                raise SourceFormatError(path, f"missing; episode {episode_id} has {found}")
            require_regular_file(path, "video")
            videos[name] = path
        yield Candidate(
            subset=SUBSET,
            source_key=uid,
            instruction=" ".join(task.split()),
            label=label,
            raw_label=outcome,
            task=category,
            robot=ROBOT,
            views=(
                View(
                    "external",
                    "fixed",
                    "video",
                    camera="image.exterior",
                    video=FileMedia(videos[EXTERNAL_VIDEO]),
                ),
                View(
                    "wrist",
                    "wrist",
                    "video",
                    camera="image.wrist",
                    video=FileMedia(videos[WRIST_VIDEO]),
                ),
            ),
            split="inference",
            episode_id=episode_id,
            failure_type=failure_type,
            attributes={
                "item_category": category,
                "uid": uid,
                "policy": POLICY,
                "variant": variant or None,
                "external_camera": camera or None,
                "layout": str(split.relative_to(source_dir)),
                "edited": any(uid in log_.statics for log_ in logs),
            },
        )
    for log_ in logs:
        unmatched = sorted((set(log_.statics) | log_.dropped) - set(seen))
        if unmatched:
            log.warning(
                "phail: %d edit(s) in %s address no episode of the split (uids %s)",
                len(unmatched),
                log_.path,
                ", ".join(unmatched),
            )

"""FailBench's row schema as ``datasets.Features``, and the validation of a row against it.

One row is one robot attempt: the instruction, the views the detector is shown (videos, or start
and end frames), the binary label and where the row came from. Videos are ``Video(decode=False)``
so reading a row needs neither torch nor torchcodec; decoding is the package's job (PyAV, in
``failbench_hf.media``). Frames are ``Image()`` so ``ds[0]`` gives PIL images.

Column meanings (DESIGN section 4):

* ``sample_id``: ``<subset>/<source key>``, unique and stable across rebuilds;
* ``views``: what the detector is shown, in order: name, role (fixed/wrist/moving), media;
* ``videos``: one entry per *video* view, in ``views`` order;
* ``frames``: for start/end-frame views, one entry per image with its view name and position;
* ``provenance``: the source's own ids and labels; ``extra`` is a JSON object for the fields
  only one source has (e.g. roboreward's sub-source, reflect's written explanation).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any

import datasets

from .subsets import LABEL_NAMES, SUBSETS, Subset

ROLES = ("fixed", "wrist", "moving")
MEDIA_KINDS = ("video", "frames")
FRAME_POSITIONS = ("start", "end")

PROVENANCE_FIELDS: tuple[str, ...] = (
    "source_dataset",
    "source_split",
    "episode_id",
    "raw_label",
    "task",
    "robot",
    "failure_type",
    "failure_origin",
    "rollout_generation",
    "domain",
    "extra",
)

FEATURES = datasets.Features(
    {
        "sample_id": datasets.Value("string"),
        "subset": datasets.Value("string"),
        "instruction": datasets.Value("string"),
        "label": datasets.ClassLabel(names=list(LABEL_NAMES)),
        "views": datasets.List(
            {
                "name": datasets.Value("string"),
                "role": datasets.Value("string"),
                "media": datasets.Value("string"),
            }
        ),
        "videos": datasets.List(datasets.Video(decode=False)),
        "frames": datasets.List(
            {
                "view": datasets.Value("string"),
                "position": datasets.Value("string"),
                "image": datasets.Image(),
            }
        ),
        "provenance": {name: datasets.Value("string") for name in PROVENANCE_FIELDS},
    }
)


class RowValidationError(ValueError):
    """A row that does not fit the schema; the message names the sample and the column."""


def _media_has_content(value: Any) -> bool:
    if isinstance(value, Mapping):
        return bool(value.get("bytes")) or bool(value.get("path"))
    return value is not None


# Each check reports through ``err(column, message)``; validate_row prefixes the sample.
Report = Callable[[str, str], None]
ViewTriple = tuple[str, str, str]  # (name, role, media)


def validate_row(row: Mapping[str, Any]) -> list[str]:
    """Every problem with ``row``, each naming the sample and the column; [] when it is valid.

    Checks the columns and their types, that the subset is registered, that ``sample_id`` is
    ``<subset>/<key>``, that the views match one of the subset's layouts in the registry, that
    there is exactly one video per video view and a start and an end frame per frame view, and
    that the provenance agrees with the registry. One check per column, in column order.
    """
    sid = row.get("sample_id", "<no sample_id>")
    errors: list[str] = []

    def err(column: str, message: str) -> None:
        errors.append(f"sample {sid!r}, column {column!r}: {message}")

    if not _check_columns(row, err):
        return errors
    subset = _check_identity(row, err)
    _check_label(row["label"], err)
    triples = _check_views(row["views"], subset, err)
    _check_videos(row["videos"], triples, err)
    _check_frames(row["frames"], triples, err)
    _check_provenance(row["provenance"], subset, err)
    return errors


def _check_columns(row: Mapping[str, Any], err: Report) -> bool:
    """Exactly the FailBench columns; False (nothing more can be checked) when one is missing."""
    missing = [c for c in FEATURES if c not in row]
    extra_cols = [c for c in row if c not in FEATURES]
    for c in missing:
        err(c, "missing")
    for c in extra_cols:
        err(c, "not a FailBench column")
    return not missing


def _check_identity(row: Mapping[str, Any], err: Report) -> Subset | None:
    """``sample_id``, ``subset``, ``instruction``; the registered subset, None if it is not."""
    for col in ("sample_id", "subset", "instruction"):
        if not isinstance(row[col], str) or not row[col].strip():
            err(col, f"must be a non-empty string, got {row[col]!r}")
    sid = row["sample_id"]
    subset_name = row["subset"]
    subset = SUBSETS.get(subset_name) if isinstance(subset_name, str) else None
    if subset is None:
        err("subset", f"{subset_name!r} is not a FailBench subset ({', '.join(SUBSETS)})")
    if isinstance(sid, str) and isinstance(subset_name, str):
        prefix, _, key = sid.partition("/")
        if prefix != subset_name or not key:
            err("sample_id", f"must be '<subset>/<source key>' with subset {subset_name!r}")
    return subset


def _check_label(label: Any, err: Report) -> None:
    if label not in (0, 1) or isinstance(label, bool):
        err("label", f"must be 0 (failure) or 1 (success), got {label!r}")


def _check_views(views: Any, subset: Subset | None, err: Report) -> list[ViewTriple]:
    """Each view's keys, role and media, unique names, a layout of the subset; the well-formed
    views as (name, role, media), which the videos and frames checks read."""
    if not isinstance(views, list) or not views:
        err("views", "must be a non-empty list of {name, role, media}")
        views = []
    triples = []
    for i, v in enumerate(views):
        if not isinstance(v, Mapping) or set(v) != {"name", "role", "media"}:
            err("views", f"entry {i} must have exactly the keys name, role, media; got {v!r}")
            continue
        if v["role"] not in ROLES:
            err(
                "views",
                f"entry {i} ({v['name']!r}) has role {v['role']!r}; expected one of {ROLES}",
            )
        if v["media"] not in MEDIA_KINDS:
            err(
                "views",
                f"entry {i} ({v['name']!r}) has media {v['media']!r}; expected {MEDIA_KINDS}",
            )
        triples.append((v["name"], v["role"], v["media"]))
    names = [t[0] for t in triples]
    if len(set(names)) != len(names):
        err("views", f"view names repeat: {names}")
    if subset is not None and triples and not subset.accepts_layout(triples):
        expected = [[(v.name, v.role, v.media) for v in lay] for lay in subset.layouts]
        err(
            "views",
            f"{triples} is not a layout of subset {subset.name!r}; expected one of {expected}",
        )
    return triples


def _check_videos(videos: Any, triples: list[ViewTriple], err: Report) -> None:
    """One non-empty video per video view."""
    video_views = [t[0] for t in triples if t[2] == "video"]
    if not isinstance(videos, list):
        err("videos", "must be a list")
        videos = []
    if len(videos) != len(video_views):
        err("videos", f"{len(videos)} videos for {len(video_views)} video views {video_views}")
    for i, v in enumerate(videos):
        if not _media_has_content(v):
            err("videos", f"video {i} ({video_views[i] if i < len(video_views) else '?'}) is empty")


def _check_frames(frames: Any, triples: list[ViewTriple], err: Report) -> None:
    """A start and an end image per frame view, and nothing else."""
    frame_views = [t[0] for t in triples if t[2] == "frames"]
    if not isinstance(frames, list):
        err("frames", "must be a list")
        frames = []
    seen = []
    for i, f in enumerate(frames):
        if not isinstance(f, Mapping) or set(f) != {"view", "position", "image"}:
            err("frames", f"entry {i} must have exactly the keys view, position, image")
            continue
        if f["view"] not in frame_views:
            err(
                "frames",
                f"entry {i} names view {f['view']!r}, which is not a frame view {frame_views}",
            )
        if f["position"] not in FRAME_POSITIONS:
            err("frames", f"entry {i} has position {f['position']!r}; expected start or end")
        if not _media_has_content(f["image"]):
            err("frames", f"entry {i} ({f['view']}/{f['position']}) has no image")
        seen.append((f["view"], f["position"]))
    expected_frames = [(v, p) for v in frame_views for p in FRAME_POSITIONS]
    if sorted(seen) != sorted(expected_frames):
        err("frames", f"expected a start and an end frame per frame view {frame_views}, got {seen}")


def _check_provenance(prov: Any, subset: Subset | None, err: Report) -> None:
    """Every provenance field a string or null, the registry's domain / failure origin /
    rollout generation, ``extra`` a JSON object."""
    if not isinstance(prov, Mapping):
        err("provenance", "must be a mapping")
        return
    for name in PROVENANCE_FIELDS:
        if name not in prov:
            err("provenance", f"field {name!r} is missing")
        elif prov[name] is not None and not isinstance(prov[name], str):
            err("provenance", f"field {name!r} must be a string or null, got {prov[name]!r}")
    for name in set(prov) - set(PROVENANCE_FIELDS):
        err("provenance", f"field {name!r} is not a provenance field")
    if subset is not None:
        for name, want in (
            ("domain", subset.domain),
            ("failure_origin", subset.failure_origin),
            ("rollout_generation", subset.rollout_generation),
        ):
            if prov.get(name) != want:
                err("provenance", f"{name} is {prov.get(name)!r}; the registry says {want!r}")
    extra = prov.get("extra")
    if isinstance(extra, str):
        try:
            if not isinstance(json.loads(extra), dict):
                err("provenance", "extra must be a JSON object")
        except json.JSONDecodeError as exc:
            err("provenance", f"extra is not valid JSON ({exc})")


def check_row(row: Mapping[str, Any]) -> None:
    """Raise :class:`RowValidationError` listing every problem with ``row``."""
    errors = validate_row(row)
    if errors:
        raise RowValidationError("; ".join(errors))

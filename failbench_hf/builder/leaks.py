"""Label leaks: does a row's id, a media file name or its provenance tell a detector the outcome?

Sources name their files after outcomes (simplerenv's ``success_obj_...mp4``, RoboReward's
``..._attempt_1_score_2.mp4``, Robometer's ``libero_failure_rfm`` repo): a sample id, a media file
name (which API backends may upload as the file name) or a provenance field built from them hands
the label to any detector that sees it. :func:`find_leaks` scans the rows of a build for outcome
words and score patterns.

What counts as a leak: an outcome token (:data:`OUTCOME_TOKENS`) found in a scanned field of rows
of ONE label only, within a two-class subset, so its presence alone predicts the label (a token
every row carries, such as the subset name ``ur5fail`` in its own ids, predicts nothing); in a
one-class subset (reflect) any outcome token is a leak. Not scanned: the fields that are the label
by definition (:data:`LABEL_FIELDS`), the registry's per-subset constants, and the ``extra`` keys
each source documents as carrying its label or score (:data:`LABEL_ATTRIBUTES`): they are the
source's own record of the outcome, kept for provenance, and a task template cannot reach them
(only ``instruction`` and view facts are template fields, ``failbench_hf.eval.tasks``).
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

# Outcome words of the sources' vocabularies and the score / rating patterns of their file names.
OUTCOME_TOKENS = re.compile(
    r"(?i)(?<![a-z])(?:succe[a-z]*|succ(?![a-z])|fail[a-z]*|subopt[a-z]*|stalled"
    r"|(?:score|reward|rating)[_\-=: ]?\d+|attempt_\d+)"
)

# Provenance fields that ARE the label, and registry constants (equal on every row of a subset).
LABEL_FIELDS: frozenset[str] = frozenset({"raw_label", "failure_type"})
CONSTANT_FIELDS: frozenset[str] = frozenset(
    {"source_dataset", "failure_origin", "rollout_generation", "domain"}
)

# Per subset, the ``provenance.extra`` keys that record the outcome by design (the sampling
# rule stratifies on them, or they are the source's own outcome fields).
LABEL_ATTRIBUTES: Mapping[str, frozenset[str]] = {
    "rh20t": frozenset({"rating", "outcome_kind"}),
    "armnetbench": frozenset({"success"}),
    "robometersim": frozenset({"data_source", "repo", "frames", "partial_success"}),
    "simplerenv": frozenset({"episode_stats"}),
    "botfails": frozenset({"n_anomalous_frames", "first_anomalous_frame"}),
    "ur5fail": frozenset({"failure_mode", "failure_reason"}),
    "reassemble": frozenset({"low_level"}),
    "robometer": frozenset({"partial_success"}),
    "bdv2fail": frozenset({"failure_mode", "failure_reason"}),
    "roboarena": frozenset({"partial_success"}),
    "roboreward": frozenset({"score", "gpt5_mini_check", "gpt5_mini_verdict"}),
    "phail": frozenset({"successful_items", "total_items"}),
    "robofac": frozenset(),
    "reflect": frozenset({"explanation", "gt_failure_step"}),
}


def _strings(value: Any, path: str) -> Iterator[tuple[str, str]]:
    if isinstance(value, Mapping):
        for k, v in value.items():
            yield from _strings(v, f"{path}.{k}")
    elif isinstance(value, list | tuple):
        for v in value:
            yield from _strings(v, path)
    elif isinstance(value, str):
        yield path, value


def scanned_fields(row: Mapping[str, Any]) -> Iterator[tuple[str, str]]:
    """(field, text) for every string of ``row`` a detector could be shown or handed."""
    subset = row["subset"]
    yield "sample_id", row["sample_id"].removeprefix(f"{subset}/")
    for v in row.get("videos") or []:
        yield "videos.path", str(v.get("path") or "").removeprefix(f"{subset}--")
    for f in row.get("frames") or []:
        yield (
            "frames.path",
            str((f.get("image") or {}).get("path") or "").removeprefix(f"{subset}--"),
        )
    skip = LABEL_ATTRIBUTES.get(subset, frozenset())
    for name, value in (row.get("provenance") or {}).items():
        if name in LABEL_FIELDS or name in CONSTANT_FIELDS or value is None:
            continue
        if name == "extra":
            extra = json.loads(value) if isinstance(value, str) else value
            for key, v in extra.items():
                if key not in skip:
                    yield from _strings(v, f"extra.{key}")
        else:
            yield from _strings(value, name)


def dataset_rows(dataset_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of a built dataset folder without their media bytes (what :func:`find_leaks` reads)."""
    columns = ["sample_id", "subset", "label", "videos", "frames", "provenance"]
    rows = []
    for shard in sorted(Path(dataset_dir).glob("data/*/*.parquet")):
        for row in pq.read_table(shard, columns=columns).to_pylist():
            for v in row["videos"]:
                v.pop("bytes", None)
            for f in row["frames"]:
                f["image"].pop("bytes", None)
            rows.append(row)
    return rows


def find_leaks(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Human-readable leaks found in ``rows`` (schema rows; media bytes are not needed)."""
    labels: dict[str, set[int]] = defaultdict(set)
    seen: dict[tuple[str, str, str], dict[int, str]] = defaultdict(dict)
    for row in rows:
        subset, label = row["subset"], int(row["label"])
        labels[subset].add(label)
        for field, text in scanned_fields(row):
            for token in {m.group(0).lower() for m in OUTCOME_TOKENS.finditer(text)}:
                seen[(subset, field, token)].setdefault(label, f"{row['sample_id']}: {text[:100]}")
    out = []
    for (subset, field, token), by_label in sorted(seen.items()):
        if len(labels[subset]) == 1 or len(by_label) == 1:
            (label, example), *_ = by_label.items()
            out.append(
                f"{subset}: {field} holds {token!r} only on label-{label} rows (e.g. {example})"
            )
    return out

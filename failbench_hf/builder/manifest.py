"""The frozen manifest of a build, and review exclusion lists.

A manifest says exactly which attempts a FailBench build holds, so that anyone with the same
source releases can rebuild the same dataset (``failbench build --manifest FILE``) without
re-running the sampling rules, and so that a changed release is detected rather than silently
producing a different selection.

Format (JSON Lines, UTF-8, keys sorted, one object per line, written byte-deterministically):

* line 1, the header::

    {"exclude": [...], "failbench_manifest": 1, "n": 2197, "overlap_dropped": {"roboarena": 3},
     "package_version": "0.1.0", "seed": 0, "subsets": ["rh20t", ...], "whole_pool": false}

  ``exclude`` is every sample id the review rejected (already applied to the lines below),
  ``overlap_dropped`` how many candidates of each subset the cross-source check removed from the
  pool, ``whole_pool`` whether the build skipped sampling (every eligible candidate).
* every further line, one selected sample, in registry subset order then ``source_key`` order::

    {"label": 0, "sample_id": "rh20t/task_0001_...", "source_key": "task_0001_...",
     "stratum": "label=0", "subset": "rh20t"}

  ``stratum`` is the sampling rule's stratum for the sample (what a review exclusion is replaced
  within); it is informational on rebuild, the selection is given by (subset, source_key) and
  checked against ``label``.

An exclusion file holds one sample id (``<subset>/<source key>``) per line; blank lines, lines
starting with ``#`` and a ``#`` comment after whitespace are ignored. A ``#`` inside an id is
kept: RoboRewardBench's keys are ``<file_name>#<task>``.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..atomic import write_text_atomic
from ..safe_yaml import not_utf8_message
from ..subsets import SUBSETS
from ..version import __version__

FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.jsonl"


class ManifestError(ValueError):
    """A manifest or exclusion file that cannot be used; the message names the file and line."""


@dataclass(frozen=True)
class ManifestEntry:
    """One selected sample."""

    subset: str
    source_key: str
    label: int
    stratum: str = ""

    @property
    def sample_id(self) -> str:
        return f"{self.subset}/{self.source_key}"

    def to_json(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "sample_id": self.sample_id,
            "source_key": self.source_key,
            "stratum": self.stratum,
            "subset": self.subset,
        }


@dataclass(frozen=True)
class Manifest:
    """A whole build's selection plus what is needed to reproduce and explain it."""

    seed: int
    subsets: tuple[str, ...]
    entries: tuple[ManifestEntry, ...]
    whole_pool: bool = False
    exclude: tuple[str, ...] = ()
    overlap_dropped: Mapping[str, int] = field(default_factory=dict)
    package_version: str = __version__
    # subset -> fixture scale of the subsets built from generated trees (none for a release).
    fixtures: Mapping[str, str] = field(default_factory=dict)

    def header(self) -> dict[str, Any]:
        # "fixtures" only when there are some, so a release build's manifest (and sha) is as before.
        fixtures = {"fixtures": dict(sorted(self.fixtures.items()))} if self.fixtures else {}
        return {
            **fixtures,
            "exclude": sorted(self.exclude),
            "failbench_manifest": FORMAT_VERSION,
            "n": len(self.entries),
            "overlap_dropped": {k: int(v) for k, v in sorted(self.overlap_dropped.items())},
            "package_version": self.package_version,
            "seed": self.seed,
            "subsets": list(self.subsets),
            "whole_pool": self.whole_pool,
        }

    def by_subset(self) -> dict[str, list[ManifestEntry]]:
        out: dict[str, list[ManifestEntry]] = {s: [] for s in self.subsets}
        for e in self.entries:
            out.setdefault(e.subset, []).append(e)
        return out

    def dumps(self) -> str:
        order = {name: i for i, name in enumerate(SUBSETS)}
        entries = sorted(self.entries, key=lambda e: (order.get(e.subset, 99), e.source_key))
        lines = [self.header(), *(e.to_json() for e in entries)]
        return "".join(json.dumps(obj, sort_keys=True, ensure_ascii=False) + "\n" for obj in lines)

    def sha256(self) -> str:
        return hashlib.sha256(self.dumps().encode("utf-8")).hexdigest()

    def write(self, path: str | Path) -> Path:
        """Write atomically (a temporary file in the same folder, then a rename)."""
        return write_text_atomic(path, self.dumps())


def _need(obj: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if key not in obj:
        raise ManifestError(f"{where}: missing field {key!r}")
    value = obj[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ManifestError(f"{where}: field {key!r} has the wrong type ({value!r})")
    return value


def _read_utf8(path: Path, what: str) -> str:
    """The text of ``path``; unreadable or not UTF-8 is a :class:`ManifestError` naming the line."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ManifestError(f"{path}: cannot read {what} ({exc.strerror})") from exc
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ManifestError(not_utf8_message(path, data, exc, what)) from None


def load_manifest(path: str | Path) -> Manifest:
    """Read and check a manifest written by :meth:`Manifest.write`."""
    path = Path(path)
    text = _read_utf8(path, "the manifest")
    lines = text.splitlines()
    if not lines:
        raise ManifestError(f"{path}: the manifest is empty")
    objs = []
    for i, line in enumerate(lines, 1):
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ManifestError(f"{path}:{i}: not a JSON line ({exc.msg})") from exc
        if not isinstance(obj, dict):
            raise ManifestError(f"{path}:{i}: expected a JSON object")
        objs.append(obj)
    head, where = objs[0], f"{path}:1 (header)"
    if head.get("failbench_manifest") != FORMAT_VERSION:
        raise ManifestError(
            f"{where}: not a FailBench manifest of format {FORMAT_VERSION} "
            f"(failbench_manifest={head.get('failbench_manifest')!r})"
        )
    seed = _need(head, "seed", int, where)
    subsets = tuple(_need(head, "subsets", list, where))
    for s in subsets:
        if s not in SUBSETS:
            raise ManifestError(f"{where}: unknown subset {s!r}")
    whole_pool = _need(head, "whole_pool", bool, where)
    exclude = tuple(_need(head, "exclude", list, where))
    dropped = _need(head, "overlap_dropped", dict, where)
    fixtures = head.get("fixtures") or {}
    if not isinstance(fixtures, dict):
        raise ManifestError(f"{where}: 'fixtures' must be an object (subset -> scale)")
    entries: list[ManifestEntry] = []
    seen: set[str] = set()
    for i, obj in enumerate(objs[1:], 2):
        where = f"{path}:{i}"
        subset = _need(obj, "subset", str, where)
        key = _need(obj, "source_key", str, where)
        label = _need(obj, "label", int, where)
        stratum = obj.get("stratum", "")
        if subset not in subsets:
            raise ManifestError(f"{where}: subset {subset!r} is not listed in the header")
        if label not in (0, 1):
            raise ManifestError(f"{where}: label must be 0 or 1, got {label!r}")
        entry = ManifestEntry(subset, key, label, str(stratum))
        if "sample_id" in obj and obj["sample_id"] != entry.sample_id:
            raise ManifestError(
                f"{where}: sample_id {obj['sample_id']!r} does not match subset/source_key "
                f"{entry.sample_id!r}"
            )
        if entry.sample_id in seen:
            raise ManifestError(f"{where}: {entry.sample_id!r} is listed twice")
        seen.add(entry.sample_id)
        entries.append(entry)
    if head.get("n") is not None and head["n"] != len(entries):
        raise ManifestError(
            f"{path}: the header says n={head['n']} but {len(entries)} samples are listed "
            "(truncated file?)"
        )
    return Manifest(
        seed=seed,
        subsets=subsets,
        entries=tuple(entries),
        whole_pool=whole_pool,
        exclude=tuple(str(e) for e in exclude),
        overlap_dropped={str(k): int(v) for k, v in dropped.items()},
        package_version=str(head.get("package_version", "")),
        fixtures={str(k): str(v) for k, v in fixtures.items()},
    )


# A comment is a whole line from ``#``, or ``#`` after whitespace; ``a.mp4#task`` is one id.
_COMMENT = re.compile(r"(?:^|\s)#.*$")


def read_exclude_file(path: str | Path) -> list[str]:
    """Sample ids from a review exclusion file (one per line, ``#`` comments), validated."""
    path = Path(path)
    text = _read_utf8(path, "the exclusion file")
    out: list[str] = []
    for i, raw in enumerate(text.splitlines(), 1):
        line = _COMMENT.sub("", raw).strip()
        if not line:
            continue
        subset, _, key = line.partition("/")
        if subset not in SUBSETS or not key:
            raise ManifestError(
                f"{path}:{i}: {line!r} is not a sample id '<subset>/<source key>' of a FailBench "
                "subset"
            )
        out.append(line)
    return out


def entries_from(subset: str, selection: Iterable[Any], stratum: Any = None) -> list[ManifestEntry]:
    """Manifest entries for a subset's selected candidates (``stratum``: candidate -> str)."""
    return [
        ManifestEntry(subset, c.source_key, int(c.label), str(stratum(c)) if stratum else "")
        for c in selection
    ]

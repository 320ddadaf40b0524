"""Where one episode's clip of one camera lies in a LeRobot v3 dataset: the one reading of the
``meta/episodes`` location columns, for the armnetbench adapter and ``failbench judge``.

LeRobot v3 packs many episodes back to back in ``videos/<key>/chunk-XXX/file-YYY.mp4``; each
episode's row names its file (``videos/<key>/chunk_index``, ``file_index``) and its range
(``from_timestamp``, ``to_timestamp``). The next episode in the same file starts at
``to_timestamp``, so a clip ends half a frame before it.

Evidence: huggingface/lerobot@7427f31 src/lerobot/datasets/utils.py (the path template and its
keys), dataset_writer.py (``to_timestamp = from_timestamp + duration``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

from .base import SourceFormatError, resolve_inside
from .templates import fill_template


class V3Clip(NamedTuple):
    path: Path
    start: int | float  # as the release writes it (provenance keeps it as it is)
    stop: int | float  # the next episode's first timestamp
    end: float  # where this episode's clip is cut: half a frame before ``stop``


def is_index(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 10**9


def is_time(value: Any) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value >= 0
    )


def v3_clip(
    row: dict[str, Any],
    key: str,
    ds: Path,
    video_path: object,
    info_path: Path,
    fps: float,
    where: str | Path,
) -> V3Clip:
    """Camera ``key``'s clip of the episode ``row`` describes; a SourceFormatError naming
    ``where`` for missing or malformed location columns, or a path outside ``ds``."""
    col = f"videos/{key}"
    try:
        chunk, file_ = row[f"{col}/chunk_index"], row[f"{col}/file_index"]
        start, stop = row[f"{col}/from_timestamp"], row[f"{col}/to_timestamp"]
    except KeyError as exc:
        raise SourceFormatError(where, f"no {col}/... location columns ({exc})") from None
    if not all(is_index(v) for v in (chunk, file_)) or not (
        is_time(start) and is_time(stop) and start < stop
    ):
        raise SourceFormatError(
            where,
            f"{col}: chunk_index {chunk!r:.30} / file_index {file_!r:.30} must be "
            f"indices and from_timestamp {start!r:.30} < to_timestamp {stop!r:.30} "
            "seconds",
        )
    filled = fill_template(
        video_path,
        {"video_key": key, "chunk_index": chunk, "file_index": file_},
        "video_path",
        info_path,
    )
    path = resolve_inside(ds, filled, "video_path", where)
    return V3Clip(path, start, stop, stop - 0.5 / fps)

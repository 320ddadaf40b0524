"""Write FailBench rows as a Hub-ready dataset: parquet shards per subset plus a dataset card.

Layout (what ``datasets.load_dataset(DIR)`` and the Hub read)::

    DIR/README.md                              card; YAML declares ``default`` + one config per subset
    DIR/eval.yaml                              registers the repo as a Hub benchmark (dataset_card/)
    DIR/data/<subset>/test-00000-of-0000N.parquet

Why it is written this way:

* **Embedded media.** ``Dataset.to_parquet`` keeps local paths; a dataset must carry its bytes to
  be portable, so rows arrive with every video and image as ``{"bytes", "path"}`` and the writer
  refuses a path-only entry.
* **Streaming.** Rows are encoded and written in small row groups as they arrive, one open writer
  per subset, so memory is bounded by a row group, not by the dataset. Row groups stay small
  because each row carries videos: a reader then never has to hold many of them at once.
* **Atomic and safe.** Everything is written into a temporary sibling folder that replaces ``DIR``
  only once complete: a crash leaves the previous dataset (or none), never half of one that
  loads. ``DIR`` is only ever replaced when it is an earlier build, and what crashed builds left
  beside it is cleaned up first (:mod:`.outdir`).
* **Deterministic.** The same rows in the same order give byte-identical files (no timestamps in
  the files; the card is rendered from the counts).
"""

from __future__ import annotations

import contextlib
import errno
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import datasets
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm.auto import tqdm

from ..resources import bundled_path
from ..schema import FEATURES, RowValidationError, validate_row
from ..subsets import PAPER_ORDER
from .card import render_card
from .outdir import check_out_dir, staged_build
from .summary import EmitSummary, SubsetSummary

ROW_GROUP_ROWS = 16
_DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class EmitError(RuntimeError):
    """A row that cannot be written (not embedded, duplicated); names the sample."""


def _check_embedded(row: Mapping[str, Any]) -> None:
    sid = row["sample_id"]
    for i, video in enumerate(row["videos"]):
        if not isinstance(video, Mapping) or not video.get("bytes"):
            raise EmitError(
                f"sample {sid!r}: video {i} is not embedded (it needs its bytes, not a path)"
            )
    for i, frame in enumerate(row["frames"]):
        image = frame["image"]
        if not isinstance(image, Mapping) or not image.get("bytes"):
            raise EmitError(
                f"sample {sid!r}: frame {i} is not embedded (it needs its bytes, not a path)"
            )


class _SubsetWriter:
    """Parquet shards of one subset, rotated every ``shard_rows`` rows."""

    def __init__(self, directory: Path, shard_rows: int):
        self.directory = directory
        self.shard_rows = shard_rows
        self.schema = FEATURES.arrow_schema
        self.files: list[Path] = []
        self._writer: pq.ParquetWriter | None = None
        self._rows_in_shard = 0
        self._buffer: list[dict] = []
        self.arrow_bytes = 0

    def add(self, encoded: dict) -> None:
        if self._writer is None:
            self.directory.mkdir(parents=True, exist_ok=True)
            path = self.directory / f"part-{len(self.files):05d}.parquet"
            self.files.append(path)
            # A page index and content-defined chunking, as datasets writes parquet: the Hub's
            # viewer pages through video rows, and re-uploads deduplicate unchanged chunks.
            self._writer = pq.ParquetWriter(
                path,
                self.schema,
                compression="zstd",
                write_page_index=True,
                use_content_defined_chunking=datasets.config.DEFAULT_CDC_OPTIONS,
            )
        self._buffer.append(encoded)
        self._rows_in_shard += 1
        if len(self._buffer) >= ROW_GROUP_ROWS:
            self.flush()
        if self._rows_in_shard >= self.shard_rows:
            self._close_shard()

    def flush(self) -> None:
        """Write the buffered rows as a row group."""
        if self._buffer and self._writer is not None:
            self._writer.write_table(pa.Table.from_pylist(self._buffer, schema=self.schema))
            self._buffer = []

    def _close_shard(self) -> None:
        self.flush()
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self._rows_in_shard = 0

    def abort(self) -> None:
        """Close the open shard after a failure; an error while closing is swallowed."""
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
            self._writer = None

    def finish(self) -> list[Path]:
        """Close the last shard and give the shards their final ``test-i-of-n`` names."""
        self._close_shard()
        final = []
        for path in self.files:
            # The card's num_bytes is the Arrow size datasets computes when it loads the shard
            # (validity buffers included), so measure it the same way: read each row group back.
            shard = pq.ParquetFile(path)
            self.arrow_bytes += sum(
                shard.read_row_group(g).nbytes for g in range(shard.num_row_groups)
            )
        for i, path in enumerate(self.files):
            target = path.with_name(f"test-{i:05d}-of-{len(self.files):05d}.parquet")
            path.rename(target)
            final.append(target)
        return final


def write_dataset(
    rows: Iterable[Mapping[str, Any]],
    out_dir: str | Path,
    *,
    card: Mapping[str, Any] | None = None,
    shard_rows: int = 500,
    progress: bool = False,
    extra_files: Mapping[str, bytes] | None = None,
) -> EmitSummary:
    """Validate and write ``rows`` to ``out_dir`` as parquet shards plus ``README.md``.

    Args:
        rows: schema rows (``failbench_hf.schema.FEATURES``) with all media embedded as bytes.
        out_dir: the dataset folder; replaced atomically when complete.
        card: extra values for the dataset card (``seed``, ``manifest_sha256``, ``command``,
            ``notes``, ``whole_pool``), printed in its build section.
        shard_rows: rows per parquet shard.
        progress: show a tqdm bar over rows.
        extra_files: more files for the folder's top level (name -> bytes), written before the
            folder is put in place, so they are part of the same atomic replacement.

    Raises:
        RowValidationError: a row does not fit the schema (names the sample and the column).
        EmitError: a row's media is not embedded, a sample_id repeats, or the disk is full.
        OutDirError: ``out_dir`` exists and is not an earlier build (see :mod:`.outdir`).
    """
    out_dir = check_out_dir(out_dir)
    staging = staged_build(out_dir)
    staging.clean_leftovers()
    writers: dict[str, _SubsetWriter] = {}
    summaries: dict[str, SubsetSummary] = {}
    seen: set[str] = set()
    last_subset: str | None = None
    try:
        with staging:
            tmp = staging.path
            try:
                for row in tqdm(rows, desc="writing rows", unit="row", disable=not progress):
                    errors = validate_row(row)
                    if errors:
                        raise RowValidationError("; ".join(errors))
                    _check_embedded(row)
                    sid = row["sample_id"]
                    if sid in seen:
                        raise EmitError(f"sample {sid!r} appears twice")
                    seen.add(sid)
                    subset = row["subset"]
                    if last_subset is not None and subset != last_subset:
                        # Rows arrive grouped by subset: push the previous subset's buffered row
                        # group to disk now, so at most one row group of media is ever held.
                        writers[last_subset].flush()
                    last_subset = subset
                    if subset not in writers:
                        writers[subset] = _SubsetWriter(tmp / "data" / subset, shard_rows)
                        summaries[subset] = SubsetSummary()
                    writers[subset].add(FEATURES.encode_example(dict(row)))
                    s = summaries[subset]
                    s.n += 1
                    s.n_failure += int(row["label"] == 0)
                    s.n_success += int(row["label"] == 1)
                if not seen:
                    raise EmitError("no rows to write")
                ordered = {name: summaries[name] for name in PAPER_ORDER if name in summaries}
                for name, s in ordered.items():
                    files = writers[name].finish()
                    s.shards = [str(f.relative_to(tmp)) for f in files]
                    s.num_bytes = sum(f.stat().st_size for f in files)
                    s.arrow_bytes = writers[name].arrow_bytes
                summary = EmitSummary(out_dir=out_dir, subsets=ordered)
                (tmp / "README.md").write_text(render_card(summary, card or {}), encoding="utf-8")
                # The Hub reads eval.yaml at the repo root to list the dataset as a benchmark.
                shutil.copyfile(bundled_path("dataset_card") / "eval.yaml", tmp / "eval.yaml")
                for name, data in (extra_files or {}).items():
                    (tmp / name).write_bytes(data)
            except BaseException:
                # On a full disk closing a writer fails too (it flushes a footer): each close may
                # fail on its own without stopping the others or the removal of the folder.
                for w in writers.values():
                    w.abort()
                raise
            staging.commit()
    except OSError as exc:
        if exc.errno in _DISK_FULL or "No space left" in str(exc):
            left = staging.path != staging.target and staging.path.exists()
            raise EmitError(
                f"{out_dir}: the disk is full ({exc}); nothing was replaced, and the partial "
                + (f"build is still at {staging.path}: delete it" if left else "build was removed")
            ) from exc
        raise
    return summary

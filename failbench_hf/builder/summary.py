"""What :func:`.emit.write_dataset` wrote, per subset: the counts the dataset card is rendered from.

Its own module so that :mod:`.card` (which reads a summary) and :mod:`.emit` (which writes one and
renders the card) do not import each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class SubsetSummary:
    """What was written for one subset."""

    n: int = 0
    n_failure: int = 0
    n_success: int = 0
    num_bytes: int = 0  # the parquet files on disk (the card's download_size)
    arrow_bytes: int = 0  # the rows as Arrow tables (the card's num_bytes, as datasets counts)
    shards: list[str] = field(default_factory=list)


@dataclass
class EmitSummary:
    """What :func:`write_dataset` wrote, per subset, and where."""

    out_dir: Path
    subsets: dict[str, SubsetSummary]

    @property
    def n(self) -> int:
        return sum(s.n for s in self.subsets.values())

    @property
    def n_failure(self) -> int:
        return sum(s.n_failure for s in self.subsets.values())

    @property
    def n_success(self) -> int:
        return sum(s.n_success for s in self.subsets.values())

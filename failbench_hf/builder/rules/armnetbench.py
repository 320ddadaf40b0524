"""armnetbench: 150 failures and 150 successes of pi0.5 rollouts, balanced within each task.

Each task contributes about the same number of each label (the 12 tasks give 12-13 each); a
task with fewer rollouts of a label hands its share to the others (``balanced_within``'s
water-filling), so the totals are met whenever the pool holds 150 of each label.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...subsets import SUBSETS
from ..sampling import SamplingRule, balanced_within

SUBSET = "armnetbench"


def stratum(c: Candidate) -> str:
    return f"{c.task}/{c.label}"


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    spec = SUBSETS[SUBSET]
    return balanced_within(
        SUBSET, pool, lambda c: c.task, {0: spec.n_failure, 1: spec.n_success}, seed
    )


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "pi0.5 rollouts without the suboptimal tier or the teleoperated demonstrations: 150 "
        "failures and 150 successes, balancing the labels within each task."
    ),
    select=select,
    stratum=stratum,
)

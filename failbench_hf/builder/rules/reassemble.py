"""reassemble: 8 failures of each of the 8 failure types, 60 successes spread over the actions.

Appendix A samples "toward eight failures from each of 8 annotated types" and freezes 64
failures, so every type met its eight; a type with fewer is a shortfall. Failures whose type is
``unattributed`` (no failing low-level skill among the eight) are never drawn. The paper does not
say how the 60 successes were chosen; this rule spreads them as evenly as the pool allows over
the four high-level actions (Pick, Insert, Remove, Place: 15 each), so no action dominates the
success side.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...sources.reassemble import FAILURE_TYPES
from ..sampling import SamplingRule, ShortfallError, allocate_evenly, draw_quotas, group_by

SUBSET = "reassemble"
PER_TYPE = 8
N_SUCCESS = 60


def stratum(c: Candidate) -> str:
    if c.label == 0:
        return f"failure/{c.failure_type}"
    return f"success/{c.attributes['action']}"


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    groups = group_by(pool, stratum)
    quotas = {f"failure/{t}": PER_TYPE for t in FAILURE_TYPES}
    successes = {g: len(v) for g, v in groups.items() if g.startswith("success/")}
    alloc = allocate_evenly(N_SUCCESS, successes)
    if sum(alloc.values()) < N_SUCCESS:
        raise ShortfallError(
            SUBSET, {"successes (all actions)": (N_SUCCESS, sum(successes.values()))}
        )
    quotas.update({g: q for g, q in alloc.items() if q})
    return draw_quotas(SUBSET, groups, quotas, seed)


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "Action segments of the official test split: 8 failures of each annotated failure type "
        "(Align, Pull, Grasp, Twist, Approach, Lift, Release, Push) and 60 successes spread "
        "evenly over the high-level actions."
    ),
    select=select,
    stratum=stratum,
)

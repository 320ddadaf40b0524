"""rh20t: 20 scenes from each of 15 skill categories, 5 robot faults + 5 task failures + 10 successes.

The paper targets those counts "where the available labels permit" and freezes 147 failures and
153 successes, so some categories fall short of a failure kind. The paper does not say how a
shortfall is filled; this rule fills it, within the category, in a fixed order:

1. a short failure kind is made up from the other failure kind (robot faults <-> task failures),
   so a category keeps 10 failures whenever it has 10;
2. failures still missing are made up from successes;
3. successes missing (never seen in the real pool, kept for completeness) from failures.

A category with fewer than 20 rated scenes, or missing from the pool, is a shortfall.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...sources.rh20t import skill_categories
from ..sampling import SamplingRule, ShortfallError, draw_quotas, group_by

SUBSET = "rh20t"
PER_CATEGORY = 20
TARGETS: dict[str, int] = {"robot_fault": 5, "task_failure": 5, "success": 10}


def _kind(c: Candidate) -> str:
    return c.attributes["outcome_kind"]


def stratum(c: Candidate) -> str:
    return f"{c.attributes['skill_category']}/{_kind(c)}"


def category_quotas(have: dict[str, int]) -> dict[str, int]:
    """Per-kind quotas for one category with ``have`` scenes of each kind (the fill order above)."""
    q = {k: min(t, have.get(k, 0)) for k, t in TARGETS.items()}
    spare = {k: have.get(k, 0) - q[k] for k in TARGETS}
    for short, donor in (("robot_fault", "task_failure"), ("task_failure", "robot_fault")):
        gap = max(0, TARGETS[short] - q[short])
        give = min(gap, spare[donor])
        q[donor] += give
        spare[donor] -= give
    gap = PER_CATEGORY - sum(q.values())
    if q["success"] < TARGETS["success"] or gap:
        # Failures short: successes first; successes short: failures (robot faults first).
        order = (
            ("success", "robot_fault", "task_failure")
            if q["success"] >= TARGETS["success"]
            else ("robot_fault", "task_failure", "success")
        )
        for k in order:
            give = min(gap, spare[k])
            q[k] += give
            spare[k] -= give
            gap -= give
    return q


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    groups = group_by(pool, stratum)
    quotas: dict[str, int] = {}
    short: dict[str, tuple[int, int]] = {}
    for category in sorted(set(skill_categories().values())):
        have = {k: len(groups.get(f"{category}/{k}", ())) for k in TARGETS}
        if sum(have.values()) < PER_CATEGORY:
            short[f"category {category}"] = (PER_CATEGORY, sum(have.values()))
            continue
        for k, q in category_quotas(have).items():
            if q:
                quotas[f"{category}/{k}"] = q
    if short:
        raise ShortfallError(SUBSET, short)
    return draw_quotas(SUBSET, groups, quotas, seed)


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "15 manipulation-skill categories x 20 scenes, targeting 5 robot failures (rating 0), "
        "5 task failures (rating 1) and 10 successes (rating 2-9) per category where the labels "
        "permit; a short failure kind is filled from the other kind, then from successes."
    ),
    select=select,
    stratum=stratum,
)

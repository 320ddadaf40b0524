"""RoboFAC's sampling rule: 10 failures of each of three types, 5 successes per task.

Appendix A: "10 failures from each of three annotated types---grasping error, orientation
deviation, and position deviation---and 30 successes distributed across all six tasks." Each
failure quota is drawn uniformly within its type (the paper does not balance failures by task);
the successes are 5 from each of the six real-world tasks. Failures of the other types (step
omission, wrong object, timing error) are never selected. A review exclusion is replaced within
its failure type, or within its task for a success.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...sources.robofac import TASKS
from ..sampling import SamplingRule, draw_quotas, group_by

SUBSET = "robofac"
FAILURE_QUOTAS: dict[str, int] = {
    "grasping error": 10,
    "orientation deviation": 10,
    "position deviation": 10,
}
SUCCESSES_PER_TASK = 5


def stratum(c: Candidate) -> str:
    """``failure/<type>`` or ``success/<task>``."""
    return f"failure/{c.failure_type}" if c.label == 0 else f"success/{c.task}"


QUOTAS: dict[str, int] = {
    **{f"failure/{t}": n for t, n in FAILURE_QUOTAS.items()},
    **{f"success/{t}": SUCCESSES_PER_TASK for t in TASKS},
}


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    return draw_quotas(SUBSET, group_by(pool, stratum), QUOTAS, seed)


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "10 failures each of grasping error, orientation deviation and position deviation, and "
        "30 successes, 5 from each of the six real-world tasks; each quota drawn uniformly."
    ),
    select=select,
    stratum=stratum,
)

"""REFLECT's sampling rule: every real RoboFail episode (30 failures).

Appendix A: "We include all 30 episodes." The subset has no successes; it is scored by failure
recall and left out of the balanced-accuracy macros. A pool with fewer than 30 failures is a
shortfall, and a review exclusion cannot be replaced (there is nothing left to draw from).
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...subsets import FAILURE, LABEL_NAMES, get
from ..sampling import SamplingRule, draw_quotas, group_by

SUBSET = "reflect"
N_FAILURE = get(SUBSET).n_failure


def stratum(c: Candidate) -> str:
    return LABEL_NAMES[c.label]


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    return draw_quotas(SUBSET, group_by(pool, stratum), {LABEL_NAMES[FAILURE]: N_FAILURE}, seed)


RULE = SamplingRule(
    subset=SUBSET,
    description="All 30 real RoboFail episodes, every one a failure.",
    select=select,
    stratum=stratum,
)

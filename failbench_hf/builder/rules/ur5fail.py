"""UR5-Fail's sampling rule: the whole execution pool, 70 failures and 69 successes.

The paper (appendix A) uses the execution subset and reports a frozen subset of 70 failures and
69 successes against 140 available rows (71 failures). It does not say why one failure was
dropped. The rule takes exactly 70 failures and 69 successes: on the 139-row pool FailBench used
that is every row; on the 140-row release it drops one failure, chosen by the seed, and the
build records which.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...subsets import FAILURE, LABEL_NAMES, SUCCESS, get
from ..sampling import SamplingRule, draw_quotas, group_by

SUBSET = "ur5fail"
_SPEC = get(SUBSET)
QUOTAS: dict[int, int] = {FAILURE: _SPEC.n_failure, SUCCESS: _SPEC.n_success}


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    """Exactly the registry's failures and successes (the whole pool at 70 + 69)."""
    groups = group_by(pool, lambda c: LABEL_NAMES[c.label])
    return draw_quotas(SUBSET, groups, {LABEL_NAMES[label]: n for label, n in QUOTAS.items()}, seed)


def stratum(c: Candidate) -> str:
    return LABEL_NAMES[c.label]


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "The whole execution subset: 70 failures and 69 successes (the paper's 140th row, a "
        "failure, is left out unexplained; on a 140-row pool one failure is dropped by seed)."
    ),
    select=select,
    stratum=stratum,
)

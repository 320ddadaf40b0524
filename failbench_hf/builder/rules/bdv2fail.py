"""BDV2-Fail's sampling rule: 25 + 25 failures of two categories and 50 successes.

Appendix A: "We sample 25 failures labelled 'wrong object manipulated', 25 labelled 'wrong object
state or placement', and 50 successes." Each quota is drawn uniformly from its stratum; the
pool's ``no progress`` failures are never selected. A review exclusion is replaced within its
(label, failure type) stratum.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...sources.bdv2fail import WRONG_OBJECT, WRONG_STATE
from ...subsets import LABEL_NAMES
from ..sampling import SamplingRule, draw_quotas, group_by

SUBSET = "bdv2fail"
# stratum -> how many the frozen subset takes from it
QUOTAS: dict[str, int] = {
    f"failure/{WRONG_OBJECT}": 25,
    f"failure/{WRONG_STATE}": 25,
    "success": 50,
}


def stratum(c: Candidate) -> str:
    """``failure/<failure type>`` or ``success``."""
    return LABEL_NAMES[c.label] if c.label == 1 else f"failure/{c.failure_type}"


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    return draw_quotas(SUBSET, group_by(pool, stratum), QUOTAS, seed)


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "25 failures labelled 'wrong object manipulated', 25 labelled 'wrong object state or "
        "placement' and 50 successes, each drawn uniformly; 'no progress' failures are never "
        "selected."
    ),
    select=select,
    stratum=stratum,
)

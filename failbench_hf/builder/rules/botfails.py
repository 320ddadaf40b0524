"""BotFails' rule: the whole labelled test pool (paper: all 144 episodes, 108 failures, 36 successes).

The rule draws the registry's count of each label, which on the release's pool is every episode;
a pool with fewer labelled episodes of a class fails with a ShortfallError rather than giving a
smaller subset. A review exclusion is replaced within (task, label).
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...subsets import SUBSETS
from ..sampling import SamplingRule, draw_quotas, group_by

SUBSET = "botfails"
_SPEC = SUBSETS[SUBSET]


def _select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    groups = group_by(pool, lambda c: c.label)
    return draw_quotas(SUBSET, groups, {0: _SPEC.n_failure, 1: _SPEC.n_success}, seed)


def _stratum(c: Candidate) -> str:
    return f"{c.task}|label={c.label}"


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "Every labelled test episode: an episode is a failure if any frame is annotated "
        "anomalous; the episode without a label file is left out (144 = 108 failures + 36 "
        "successes). High external camera only."
    ),
    select=_select,
    stratum=_stratum,
)

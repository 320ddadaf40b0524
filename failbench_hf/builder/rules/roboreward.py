"""RoboRewardBench's rule: 50 clips scored 5, 25 scored 3 and 25 scored 2 (paper, appendix A).

Each score is drawn uniformly from its own candidates (the paper states no balance over
sub-sources or tasks); a review exclusion is replaced by another clip of the same score.

The camera is not a stratum: the frozen 100 hold 31 wrist-only clips (the registry's
``views_shown``), but the paper gives no view quota, so a build's wrist-only count follows the
pool's share of wrist sub-sources and need not be 31.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ...sources.base import Candidate
from ..sampling import SamplingRule, draw_quotas, group_by

SUBSET = "roboreward"

# Clips per score in the frozen subset: 50 successes, 25 + 25 failures.
SCORE_QUOTAS: Mapping[int, int] = {5: 50, 3: 25, 2: 25}


def _score(c: Candidate) -> int:
    return int(c.attributes["score"])


def _select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    groups = group_by(pool, _score)
    return draw_quotas(SUBSET, groups, dict(SCORE_QUOTAS), seed)


def _stratum(c: Candidate) -> str:
    return f"score={_score(c)}"


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "Score 5 is a success, scores 2 and 3 are failures, 4 (near completion) and 1 are "
        "excluded; 50 clips scored 5, 25 scored 3 and 25 scored 2, each on its source's one camera."
    ),
    select=_select,
    stratum=_stratum,
)

"""SimplerEnv's rule: 100 rollouts per policy, success and failure balanced within policy and task.

For each of the three checkpoints, 50 successes and 50 failures are drawn, each label spread as
evenly as its pool allows over that policy's tasks (env family x visual-matching /
variant-aggregation), which gives 150 + 150 overall. A review exclusion is replaced within
(policy, task, label).
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...sources.simplerenv import POLICIES
from ..sampling import SamplingRule, ShortfallError, balanced_within

SUBSET = "simplerenv"
PER_POLICY = 100


def _cell(c: Candidate) -> tuple[str, str]:
    return (str(c.attributes["policy"]), c.task)


def _select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    out: list[Candidate] = []
    short: dict[str, tuple[int, int]] = {}
    half = PER_POLICY // 2
    for policy in POLICIES.values():
        mine = [c for c in pool if c.attributes["policy"] == policy]
        try:
            out += balanced_within(SUBSET, mine, _cell, {0: half, 1: half}, seed)
        except ShortfallError as err:
            short.update({f"policy={policy} {k}": v for k, v in err.shortfalls.items()})
    if short:
        raise ShortfallError(SUBSET, short)
    return out


def _stratum(c: Candidate) -> str:
    policy, task = _cell(c)
    return f"{policy}|{task}|label={c.label}"


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "100 rollouts per policy (RT-1 converged, RT-1 15%, RT-2-X), 50 successes and 50 "
        "failures each, balanced within policy and task; outcome from the env's goal predicate."
    ),
    select=_select,
    stratum=_stratum,
)

"""RoboMeterSim's rule: 150 failures and 150 successes from RBM-EVAL's simulated members.

Per label, the draw is split as evenly as the pool allows between the simulators (Meta-World and
LIBERO-90; LIBERO-90 offers failures only, its successes being demonstrations, so every success
is Meta-World's), then within each simulator as evenly as possible over its tasks. A review
exclusion is replaced within (simulator, task, label).
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...subsets import SUBSETS
from ..sampling import SamplingRule, ShortfallError, allocate_evenly, draw_quotas, group_by

SUBSET = "robometersim"
_SPEC = SUBSETS[SUBSET]


def _sim(c: Candidate) -> str:
    return str(c.attributes["simulator"])


def _select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    out: list[Candidate] = []
    short: dict[str, tuple[int, int]] = {}
    for label, n in ((0, _SPEC.n_failure), (1, _SPEC.n_success)):
        of_label = [c for c in pool if c.label == label]
        by_sim = group_by(of_label, _sim)
        per_sim = allocate_evenly(n, {s: len(v) for s, v in by_sim.items()})
        if sum(per_sim.values()) < n:
            short[f"label={label}"] = (n, len(of_label))
            continue
        for sim, k in per_sim.items():
            by_task = group_by(by_sim[sim], lambda c: (_sim(c), c.task, c.label))
            per_task = allocate_evenly(k, {t: len(v) for t, v in by_task.items()})
            out += draw_quotas(SUBSET, by_task, {t: q for t, q in per_task.items() if q}, seed)
    if short:
        raise ShortfallError(SUBSET, short)
    return out


def _stratum(c: Candidate) -> str:
    return f"{_sim(c)}|{c.task}|label={c.label}"


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "150 failures and 150 successes from the RBM-EVAL Meta-World and LIBERO-90 policy "
        "rollouts (demonstrations and the suboptimal tier excluded), each label split evenly "
        "between the simulators as the pool allows and spread over tasks."
    ),
    select=_select,
    stratum=_stratum,
)

"""phail: every success, plus up to 20 failures per item category (``eval.object``).

The paper's inference split holds 13 openpi successes, all included, and failures sampled up to
20 per item category, giving 67 (three categories at the cap, one with 7). The rule itself
cannot run short, so it checks its result against the registry: fewer successes or failures
than the frozen counts is a :class:`ShortfallError` naming the categories below the cap; more
successes than 13 means the pool is not the paper's release and is an error too.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...subsets import SUBSETS
from ..sampling import SamplingRule, ShortfallError, draw_quotas, group_by

SUBSET = "phail"
FAILURES_PER_CATEGORY = 20


def stratum(c: Candidate) -> str:
    return "success" if c.label == 1 else f"failure/{c.attributes['item_category']}"


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    spec = SUBSETS[SUBSET]
    successes = [c for c in pool if c.label == 1]
    failures = group_by((c for c in pool if c.label == 0), stratum)
    quotas = {g: min(FAILURES_PER_CATEGORY, len(v)) for g, v in failures.items()}
    got_f = sum(quotas.values())
    short: dict[str, tuple[int, int]] = {}
    if len(successes) < spec.n_success:
        short["success (all are taken)"] = (spec.n_success, len(successes))
    if got_f < spec.n_failure:
        short.update(
            {
                f"{g} (below the cap of {FAILURES_PER_CATEGORY})": (FAILURES_PER_CATEGORY, q)
                for g, q in quotas.items()
                if q < FAILURES_PER_CATEGORY
            }  # fmt: skip
        )
        short["failures in all"] = (spec.n_failure, got_f)
    if short:
        raise ShortfallError(SUBSET, short)
    if len(successes) > spec.n_success or got_f > spec.n_failure:
        raise ValueError(
            f"{SUBSET}: the pool gives {len(successes)} successes and {got_f} failures under the "
            f"rule, more than the frozen {spec.n_success} / {spec.n_failure}: not the paper's pool"
        )
    return successes + draw_quotas(SUBSET, failures, quotas, seed)


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "All openpi successes of the inference split (13), plus failures sampled up to 20 per "
        "item category (eval.object), yielding 67."
    ),
    select=select,
    stratum=stratum,
)

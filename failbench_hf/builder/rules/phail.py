"""phail: every success, and each item category (``eval.object``) filled to 20 with failures.

The paper: "The inference split contains only 13 successes, all of which are included; failures
are then sampled up to 20 per item category, yielding 67", and its subsets table gives the
slice as 80 = 67 + 13. The release's own ledger (Positronic-Robotics/phail-paper
``build/data_audit/README.md``, third-party id 80059214728) counts 129 openpi rollouts in v1.0's
inference split, 13 Pass + 112 Fail + 4 Safety, "near-uniform" over the four objects: some 29
failures per category. Read as 20 *failures* per category, that pool draws 80 failures, never
67. Read as 20 *samples* per category (the category's successes first, failures after), it
draws 4 x 20 - 13 = 67 failures whatever the successes' spread, which is the paper's count and
its 80. The second reading is the rule here. It is inferred: the ledger's per-object counts
(``summary.json``) were not read, and no text of the paper's own sampling code was found. The
one other fact the paper gives, "61 of the 67 are timeouts", cannot decide between the
readings: the ledger records each rollout's end as Pass / Fail / Safety only, so it neither
confirms nor refutes the 61 (see :mod:`failbench_hf.sources.phail`).

The rule checks its result against the registry: fewer successes or failures than the frozen
counts is a :class:`ShortfallError` naming the categories that cannot be filled; more than 13
successes means the pool is not the paper's release and is an error too.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from ...sources.base import Candidate
from ...subsets import SUBSETS
from ..sampling import SamplingRule, ShortfallError, draw_quotas, group_by

SUBSET = "phail"
SAMPLES_PER_CATEGORY = 20


def stratum(c: Candidate) -> str:
    return "success" if c.label == 1 else f"failure/{c.attributes['item_category']}"


def failure_quotas(pool: Sequence[Candidate]) -> dict[str, int]:
    """Failures wanted per failure stratum: each category's 20 less its successes."""
    successes = Counter(c.attributes["item_category"] for c in pool if c.label == 1)
    categories = sorted({c.attributes["item_category"] for c in pool})
    return {f"failure/{cat}": max(0, SAMPLES_PER_CATEGORY - successes[cat]) for cat in categories}


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    spec = SUBSETS[SUBSET]
    successes = [c for c in pool if c.label == 1]
    failures = group_by((c for c in pool if c.label == 0), stratum)
    wanted = failure_quotas(pool)
    quotas = {g: min(q, len(failures.get(g, ()))) for g, q in wanted.items()}
    got_f = sum(quotas.values())
    short: dict[str, tuple[int, int]] = {}
    if len(successes) < spec.n_success:
        short["success (all are taken)"] = (spec.n_success, len(successes))
    if got_f < spec.n_failure:
        short.update(
            {
                f"{g} (fills its category to {SAMPLES_PER_CATEGORY})": (wanted[g], q)
                for g, q in quotas.items()
                if q < wanted[g]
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
    return successes + draw_quotas(SUBSET, failures, {g: q for g, q in quotas.items() if q}, seed)


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "All openpi successes of the inference split (13), then failures filling each item "
        "category (eval.object) to 20 samples, yielding 67 failures and 80 in all."
    ),
    select=select,
    stratum=stratum,
)

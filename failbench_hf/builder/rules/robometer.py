"""RoboMeter OOD's rule: 60 failure-success pairs matched within rig and task (paper, appendix A).

Each (rig, task) cell can supply as many pairs as its scarcer label has clips; the 60 pairs are
spread as evenly as those capacities allow over the cells (water-filling, ties to the cells in
sorted order), and each cell's failures and successes are then drawn at random. A review
exclusion is replaced within (rig, task, label), which keeps every pair matched.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...sources.base import Candidate
from ...subsets import SUBSETS
from ..sampling import SamplingRule, ShortfallError, allocate_evenly, draw_quotas, group_by

SUBSET = "robometer"
N_PAIRS = SUBSETS[SUBSET].n_success  # 60 pairs: 60 failures + 60 successes


def _cell(c: Candidate) -> tuple[str, str]:
    return (str(c.attributes["rig"]), c.task)


def _select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    by_cell_label = group_by(pool, lambda c: (*_cell(c), c.label))
    cells = sorted({_cell(c) for c in pool})
    capacity = {
        cell: min(len(by_cell_label.get((*cell, 0), ())), len(by_cell_label.get((*cell, 1), ())))
        for cell in cells
    }
    pairs = allocate_evenly(N_PAIRS, capacity)
    if sum(pairs.values()) < N_PAIRS:
        raise ShortfallError(
            SUBSET,
            {
                "failure-success pairs matched within rig and task": (
                    N_PAIRS,
                    sum(capacity.values()),
                )
            },
        )
    quotas = {(*cell, label): q for cell, q in pairs.items() if q for label in (0, 1)}
    return draw_quotas(SUBSET, by_cell_label, quotas, seed)


def _stratum(c: Candidate) -> str:
    rig, task = _cell(c)
    return f"{rig}|{task}|label={c.label}"


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "60 failure-success pairs matched within rig and task, from the OOD clips left after "
        "dropping the suboptimal tier, the MIT Franka wrist copies and the moving-camera rig."
    ),
    select=_select,
    stratum=_stratum,
)

"""Seeded, deterministic sampling primitives and the machinery every subset's rule shares.

A subset's rule (``failbench_hf.builder.rules.<subset>``) says, in the paper's words, how its slice
is drawn from the candidate pool: quotas per failure type, balance within task or policy,
matched pairs. It is built from the primitives here, so that every rule

* sees the pool sorted by ``source_key`` (the filesystem's listing order never matters),
* draws with a ``random.Random`` seeded from (seed, subset, stratum), so one stratum's draw does
  not move when another's pool changes,
* fails with a :class:`ShortfallError` listing every stratum that cannot meet its quota,
* names a *stratum* for each selected sample, so a review exclusion is replaced by another
  candidate of the same stratum without disturbing the rest of the selection.
"""

from __future__ import annotations

import random
from collections import Counter, defaultdict
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass

from ..sources.base import Candidate


class ShortfallError(RuntimeError):
    """A pool that cannot meet its sampling rule; ``shortfalls`` maps stratum -> (wanted, had)."""

    def __init__(self, subset: str, shortfalls: Mapping[str, tuple[int, int]]):
        self.subset = subset
        self.shortfalls = dict(shortfalls)
        lines = [
            f"  {s}: wanted {w}, pool has {h} (short by {w - h})"
            for s, (w, h) in self.shortfalls.items()
        ]
        super().__init__(
            f"subset {subset!r}: the candidate pool cannot meet the sampling rule:\n"
            + "\n".join(lines)
        )


class ExclusionShortfall(ShortfallError):
    """Review exclusions a stratum has too few unselected candidates to replace.

    ``drawn_whole`` maps each stratum the rule took whole (every candidate of the pool already
    selected, so none is spare) to the excluded sample ids in it: a larger draw cannot help
    there, only a fuller release or keeping the sample.
    """

    def __init__(
        self,
        subset: str,
        shortfalls: Mapping[str, tuple[int, int]],
        drawn_whole: Mapping[str, Sequence[str]],
    ):
        super().__init__(subset, shortfalls)
        self.drawn_whole = {s: list(ids) for s, ids in drawn_whole.items()}


def rng_for(seed: int, subset: str, *stratum: Hashable) -> random.Random:
    """A generator seeded from (seed, subset, stratum): independent per stratum, reproducible."""
    return random.Random("/".join([str(seed), subset, *map(str, stratum)]))


def sorted_pool(pool: Iterable[Candidate]) -> list[Candidate]:
    """The pool in ``source_key`` order, with duplicate keys rejected."""
    out = sorted(pool, key=lambda c: c.source_key)
    for a, b in zip(out, out[1:], strict=False):
        if a.source_key == b.source_key:
            raise ValueError(f"{a.subset}: two candidates share the source key {a.source_key!r}")
    return out


def group_by(pool: Iterable[Candidate], key: Callable[[Candidate], Hashable]) -> dict:
    """Candidates grouped by ``key``, groups and members in sorted order."""
    groups: dict = defaultdict(list)
    for c in pool:
        groups[key(c)].append(c)
    return {
        k: sorted(v, key=lambda c: c.source_key)
        for k, v in sorted(groups.items(), key=lambda kv: str(kv[0]))
    }


def draw(candidates: Sequence[Candidate], k: int, rng: random.Random) -> list[Candidate]:
    """``k`` distinct candidates chosen uniformly (all of them when ``k`` equals the pool)."""
    if k > len(candidates):
        raise ValueError(f"cannot draw {k} from {len(candidates)}")
    return rng.sample(list(candidates), k)


def allocate_evenly(total: int, capacities: Mapping[Hashable, int]) -> dict[Hashable, int]:
    """Split ``total`` over groups as evenly as their capacities allow (water-filling).

    Units go one at a time to the open groups holding the fewest so far, so uncapped groups end
    at most one apart whatever the caps; ties go to the groups in sorted order. Returns
    group -> count; the counts sum to ``min(total, sum(capacities))``.
    """
    alloc = {g: 0 for g in capacities}
    groups = sorted((g for g in capacities if capacities[g] > 0), key=str)
    remaining = min(total, sum(capacities[g] for g in groups))
    while remaining > 0:
        open_groups = [g for g in groups if alloc[g] < capacities[g]]
        level = min(alloc[g] for g in open_groups)
        for g in open_groups:
            if remaining == 0:
                break
            if alloc[g] == level:
                alloc[g] += 1
                remaining -= 1
    return alloc


def draw_quotas(
    subset: str,
    groups: Mapping[Hashable, Sequence[Candidate]],
    quotas: Mapping[Hashable, int],
    seed: int,
) -> list[Candidate]:
    """Exactly ``quotas[g]`` candidates from each group ``g``, or a ShortfallError for all short groups."""
    short = {
        str(g): (q, len(groups.get(g, ()))) for g, q in quotas.items() if q > len(groups.get(g, ()))
    }
    if short:
        raise ShortfallError(subset, short)
    out: list[Candidate] = []
    for g, q in quotas.items():
        out += draw(groups.get(g, ()), q, rng_for(seed, subset, g))
    return out


def balanced_within(
    subset: str,
    pool: Sequence[Candidate],
    group: Callable[[Candidate], Hashable],
    n_per_label: Mapping[int, int],
    seed: int,
) -> list[Candidate]:
    """``n_per_label[label]`` candidates of each label, spread as evenly as possible over groups.

    The paper's "balanced within task" (armnetbench) and "within policy and task" (simplerenv):
    each group contributes about the same number of each label, and groups that run short hand
    their share to the others.
    """
    out: list[Candidate] = []
    short: dict[str, tuple[int, int]] = {}
    for label, n in n_per_label.items():
        groups = group_by((c for c in pool if c.label == label), group)
        alloc = allocate_evenly(n, {g: len(v) for g, v in groups.items()})
        got = sum(alloc.values())
        if got < n:
            short[f"label={label}"] = (n, got)
            continue
        out += draw_quotas(
            subset, groups, {g: q for g, q in alloc.items() if q}, seed + 7919 * label
        )
    if short:
        raise ShortfallError(subset, short)
    return out


@dataclass(frozen=True)
class SamplingRule:
    """How one subset is drawn from its pool.

    ``select(pool, seed)`` returns the frozen selection from a ``source_key``-sorted pool;
    ``stratum(candidate)`` names the stratum a review exclusion is replaced within.
    """

    subset: str
    description: str
    select: Callable[[Sequence[Candidate], int], list[Candidate]]
    stratum: Callable[[Candidate], str]


def apply_rule(
    rule: SamplingRule,
    pool: Iterable[Candidate],
    seed: int,
    exclude: Iterable[str] = (),
) -> list[Candidate]:
    """Run ``rule`` on ``pool``, then replace each excluded selection from its own stratum.

    ``exclude`` holds sample ids (``<subset>/<source key>``) or bare source keys. Selections that
    are not excluded never change; each replacement is drawn from the unselected, non-excluded
    candidates of the same stratum. The result is sorted by ``source_key``.
    """
    ordered = sorted_pool(pool)
    excluded = {e.split("/", 1)[1] if e.startswith(rule.subset + "/") else e for e in exclude}
    chosen = rule.select(ordered, seed)
    chosen_keys = {c.source_key for c in chosen}
    if len(chosen_keys) != len(chosen):
        raise ValueError(f"{rule.subset}: the rule selected a candidate twice")
    kept = [c for c in chosen if c.source_key not in excluded]
    rejected = sorted((c for c in chosen if c.source_key in excluded), key=lambda c: c.source_key)
    if rejected:
        spare = group_by(
            (
                c
                for c in ordered
                if c.source_key not in chosen_keys and c.source_key not in excluded
            ),
            rule.stratum,
        )
        need: dict[str, int] = defaultdict(int)
        for c in rejected:
            need[rule.stratum(c)] += 1
        short = {
            s: (n, len(spare.get(s, ()))) for s, n in need.items() if n > len(spare.get(s, ()))
        }
        if short:
            # A stratum the rule took whole: every candidate of it in the pool is selected.
            in_pool = Counter(rule.stratum(c) for c in ordered)
            in_chosen = Counter(rule.stratum(c) for c in chosen)
            whole = {
                s: [f"{rule.subset}/{c.source_key}" for c in rejected if rule.stratum(c) == s]
                for s in short
                if in_pool[s] == in_chosen[s]
            }
            raise ExclusionShortfall(
                rule.subset, {f"replacements in stratum {s}": v for s, v in short.items()}, whole
            )
        for s, n in sorted(need.items()):
            kept += draw(spare[s], n, rng_for(seed, rule.subset, "replace", s))
    return sorted(kept, key=lambda c: c.source_key)

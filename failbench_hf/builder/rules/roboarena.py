"""roboarena: one failure and one success from each of 50 sessions holding both outcomes.

A session's policies share the instruction and the scene's start state, so a session is the
paper's "scene-matched" unit. The paper splits the 50 failures evenly between attempts that
reached about a quarter and about a half of the task; it does not define "about", so this rule
uses two contiguous bands of ``partial_success`` centred on 0.25 and 0.5:

* ``quarter``: 0.125 <= partial < 0.375
* ``half``:    0.375 <= partial <= 0.625

Failures outside both bands (no progress, nearly done) are never chosen. A session is eligible
when it has a success and an in-band failure. 25 sessions are drawn for each band: first from the
sessions whose in-band failures all lie in that band, then from sessions offering both bands
(randomly, without reuse), so the split is met whenever the pool allows it. In each chosen
session one failure of its band and one success are drawn.

Overlap with other sources is removed by the builder before this rule runs. A review exclusion
is replaced within its session (same band for a failure), which keeps every pair scene-matched.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

from ...sources.base import Candidate
from ..sampling import SamplingRule, ShortfallError, draw, group_by, rng_for

SUBSET = "roboarena"
SESSIONS_PER_BAND = 25
BANDS: dict[str, tuple[float, float, bool]] = {
    # band -> (low, high, high inclusive)
    "quarter": (0.125, 0.375, False),
    "half": (0.375, 0.625, True),
}


def band(c: Candidate) -> str | None:
    """The progress band of a failure, or None (successes, out-of-band or unscored failures)."""
    p = c.attributes.get("partial_success")
    if c.label != 0 or p is None:
        return None
    for name, (lo, hi, inclusive) in BANDS.items():
        if lo <= p < hi or (inclusive and p == hi):
            return name
    return None


def stratum(c: Candidate) -> str:
    kind = "success" if c.label == 1 else f"failure/{band(c) or 'out_of_band'}"
    return f"{c.attributes['session']}/{kind}"


def select(pool: Sequence[Candidate], seed: int) -> list[Candidate]:
    sessions = group_by(pool, lambda c: c.attributes["session"])
    options: dict[str, dict[str, list[Candidate]]] = {}
    for sid, members in sessions.items():
        successes = [c for c in members if c.label == 1]
        by_band: dict[str, list[Candidate]] = defaultdict(list)
        for c in members:
            if (b := band(c)) is not None:
                by_band[b].append(c)
        if successes and by_band:
            options[sid] = {"success": successes, **by_band}
    rng = rng_for(seed, SUBSET, "sessions")
    exclusive = {
        b: sorted(s for s, o in options.items() if set(o) - {"success"} == {b}) for b in BANDS
    }
    flexible = sorted(s for s, o in options.items() if all(b in o for b in BANDS))
    rng.shuffle(flexible)
    chosen: dict[str, list[str]] = {}
    short: dict[str, tuple[int, int]] = {}
    for b in BANDS:
        own = exclusive[b]
        take = rng.sample(own, min(SESSIONS_PER_BAND, len(own)))
        need = SESSIONS_PER_BAND - len(take)
        take += flexible[:need]
        flexible = flexible[need:]
        if len(take) < SESSIONS_PER_BAND:
            short[f"sessions with a success and a {b}-progress failure"] = (
                SESSIONS_PER_BAND,
                len(take),
            )
        chosen[b] = sorted(take)
    if short:
        raise ShortfallError(SUBSET, short)
    out: list[Candidate] = []
    for b, sids in chosen.items():
        for sid in sids:
            r = rng_for(seed, SUBSET, sid)
            out += draw(options[sid][b], 1, r) + draw(options[sid]["success"], 1, r)
    return out


RULE = SamplingRule(
    subset=SUBSET,
    description=(
        "Sessions holding both outcomes; one failure and one success from each of 50 "
        "scene-matched sessions, the failures split 25/25 between about a quarter "
        "(partial_success 0.125-0.375) and about a half (0.375-0.625) of the task."
    ),
    select=select,
    stratum=stratum,
)

"""Balanced accuracy and FailBench's aggregation rules: the one implementation.

The package (``failbench score``, the runner, the leaderboard) and the ``failbench_ba`` evaluate
module both call :func:`score`; the evaluate module reaches this file through a link, so the two
cannot drift apart. Depends on numpy and the subset registry only.

Rules (paper section 3, "Results", and the caption of its results table; DESIGN section 5):

* per subset, balanced accuracy = mean of failure recall and success recall;
* a subset whose references hold one class only (reflect) is scored by that class's recall, is
  left out of every macro, and still enters the micro score;
* ``macro_ba`` averages the two-class subsets ("the arithmetic mean of the subset scores");
  ``macro_ba_real`` / ``macro_ba_sim`` average the real / simulated ones (domain from the
  registry); ``micro_ba`` "pools every sample the model answered into a single balanced
  accuracy" (the table's caption: "pools all answered samples");
* an invalid prediction (-1, the parser could not read the answer) is not an answer. Under the
  default policy, ``invalid="wrong"``, each score treats it as the paper defines that score: the
  micro pools the answered samples, so it leaves invalid ones out; a subset's balanced accuracy
  (and so every macro) counts it as wrong. The paper does not say how a subset cell treats an
  unanswered sample; counting it wrong is FailBench's choice, so that a detector cannot raise a
  cell by not answering. ``invalid="exclude"`` drops invalid predictions from every score.
  Either way they are counted in ``n_invalid``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np

from .subsets import PAPER_ORDER, SUBSETS, has_both_classes

INVALID: int = -1
InvalidPolicy = Literal["wrong", "exclude"]
#: The policies for an invalid prediction, and the default (see the module docstring): every
#: reader of a task's ``metric.invalid`` and every ``invalid=`` parameter takes it from here.
INVALID_POLICIES: tuple[InvalidPolicy, ...] = ("wrong", "exclude")
INVALID_DEFAULT: InvalidPolicy = "wrong"
#: The macro averages and the subsets each one averages (two-class subsets only): the one
#: statement of the groups, for scoring and for withholding a macro whose group lacks a subset.
MACRO_GROUPS: dict[str, Callable[[str], bool]] = {
    "macro_ba": lambda subset: True,
    "macro_ba_real": lambda subset: SUBSETS[subset].domain == "real",
    "macro_ba_sim": lambda subset: SUBSETS[subset].domain == "sim",
}
#: The summary scores, in the order results list them.
SUMMARY_KEYS: tuple[str, ...] = ("micro_ba", *MACRO_GROUPS)


class ScoringInputError(ValueError):
    """Predictions, references or subsets that cannot be scored; the message says which."""


def _as_int_array(values: Sequence, name: str) -> np.ndarray:
    try:
        arr = np.asarray(values)
    except Exception as exc:  # ragged or odd input
        raise ScoringInputError(
            f"{name}: cannot be read as a sequence of integers ({exc})"
        ) from exc
    if arr.ndim != 1:
        raise ScoringInputError(f"{name}: expected a flat sequence, got shape {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if arr.dtype == bool or not np.issubdtype(arr.dtype, np.number):
            raise ScoringInputError(f"{name}: expected integers, got values of type {arr.dtype}")
        if not np.all(np.equal(np.mod(arr, 1), 0)):
            bad = int(np.flatnonzero(np.mod(arr, 1) != 0)[0])
            raise ScoringInputError(f"{name}[{bad}] = {arr[bad]!r} is not an integer")
    return arr.astype(np.int64)


def validate_inputs(
    predictions: Sequence[int], references: Sequence[int], subsets: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check lengths and value ranges; return (predictions, references, subsets) as arrays."""
    if not (len(predictions) == len(references) == len(subsets)):
        raise ScoringInputError(
            "length mismatch: "
            f"{len(predictions)} predictions, {len(references)} references, {len(subsets)} subsets"
        )
    if len(references) == 0:
        raise ScoringInputError("empty input: there is nothing to score")
    preds = _as_int_array(predictions, "predictions")
    refs = _as_int_array(references, "references")
    bad_refs = np.flatnonzero((refs != 0) & (refs != 1))
    if bad_refs.size:
        i = int(bad_refs[0])
        raise ScoringInputError(
            f"references[{i}] = {refs[i]}: labels must be 0 (failure) or 1 (success)"
            f" ({bad_refs.size} bad value(s))"
        )
    bad_preds = np.flatnonzero((preds != 0) & (preds != 1) & (preds != INVALID))
    if bad_preds.size:
        i = int(bad_preds[0])
        raise ScoringInputError(
            f"predictions[{i}] = {preds[i]}: predictions must be 0 (failure), 1 (success) or"
            f" -1 (invalid) ({bad_preds.size} bad value(s))"
        )
    subs = np.asarray([str(s) for s in subsets], dtype=object)
    unknown = sorted(set(subs) - set(SUBSETS))
    if unknown:
        raise ScoringInputError(
            f"unknown subset name(s) {unknown}; FailBench subsets are: {', '.join(SUBSETS)}"
        )
    return preds, refs, subs


def _ordered(names: set[str]) -> list[str]:
    return [s for s in PAPER_ORDER if s in names]


def _counts(preds: np.ndarray, refs: np.ndarray) -> tuple[int, int, int, int]:
    """(failures caught, failures, successes cleared, successes); an invalid is never correct."""
    fail = refs == 0
    succ = refs == 1
    return (
        int(np.sum(fail & (preds == 0))),
        int(np.sum(fail)),
        int(np.sum(succ & (preds == 1))),
        int(np.sum(succ)),
    )


def _ba_from_counts(tp_f, n_f, tp_s, n_s):
    """Balanced accuracy from class counts; with one class present, that class's recall."""
    tp_f, n_f, tp_s, n_s = (np.asarray(x, dtype=np.float64) for x in (tp_f, n_f, tp_s, n_s))
    with np.errstate(invalid="ignore", divide="ignore"):
        rec_f = np.where(n_f > 0, tp_f / np.maximum(n_f, 1), np.nan)
        rec_s = np.where(n_s > 0, tp_s / np.maximum(n_s, 1), np.nan)
    return np.where(np.isnan(rec_f), rec_s, np.where(np.isnan(rec_s), rec_f, (rec_f + rec_s) / 2))


def score(
    predictions: Sequence[int],
    references: Sequence[int],
    subsets: Sequence[str],
    *,
    invalid: InvalidPolicy = INVALID_DEFAULT,
    bootstrap: int = 0,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict[str, float | int]:
    """Score binary failure-detection predictions under FailBench's rules.

    Args:
        predictions: 0 failure, 1 success, -1 invalid (unparseable answer).
        references: 0 failure, 1 success.
        subsets: the subset name of each sample.
        invalid: ``"wrong"`` (default, FailBench's choice; the paper does not say how a subset
            score treats an unanswered sample): an invalid prediction is an error in each
            subset's score and the macros, and ``micro_ba`` pools only the answered samples (the
            paper's definition); ``"exclude"`` drops invalid predictions before every score and
            reports how many in ``n_excluded``.
        bootstrap: number of bootstrap resamples for confidence intervals (0 = off). Samples are
            resampled with replacement within each (subset, class) stratum, so every resample has
            the class counts of the data and balanced accuracy stays defined; each score gets
            ``<key>_ci_low`` / ``<key>_ci_high``.
        seed: seed of the bootstrap's random generator.
        confidence: width of the percentile interval.

    Returns:
        A flat dict: ``macro_ba``, ``micro_ba``, ``macro_ba_real``, ``macro_ba_sim``,
        ``ba_<subset>`` for each two-class subset, ``failure_recall_<subset>`` (or
        ``success_recall_<subset>``) for a one-class subset, ``n_samples``, ``n_invalid`` and, with
        ``invalid="exclude"``, ``n_excluded``. A key whose group is empty is left out.
    """
    if invalid not in INVALID_POLICIES:
        raise ScoringInputError(
            f"invalid={invalid!r}: choose {' or '.join(repr(p) for p in INVALID_POLICIES)}"
        )
    if bootstrap < 0:
        raise ScoringInputError(f"bootstrap={bootstrap}: must be 0 (off) or a number of resamples")
    if not 0.0 < confidence < 1.0:
        raise ScoringInputError(f"confidence={confidence}: must lie strictly between 0 and 1")
    preds, refs, subs = validate_inputs(predictions, references, subsets)

    is_invalid = preds == INVALID
    n_invalid = int(np.sum(is_invalid))
    out: dict[str, float | int] = {}
    if invalid == "exclude":
        keep = ~is_invalid
        preds, refs, subs = preds[keep], refs[keep], subs[keep]
        if preds.size == 0:
            raise ScoringInputError("every prediction is invalid: nothing is left to score")

    names = _ordered(set(subs))
    per_subset = {name: _counts(preds[subs == name], refs[subs == name]) for name in names}
    # The micro pools answered samples only (under "exclude" every sample left is answered).
    answered = {name: _answered_counts(preds[subs == name], refs[subs == name]) for name in names}
    point = _aggregate(
        per_subset,
        {k: np.asarray(v) for k, v in per_subset.items()},
        {k: np.asarray(v) for k, v in answered.items()},
    )
    out.update({k: float(v) for k, v in point.items()})
    out["n_samples"] = int(preds.size)
    out["n_invalid"] = n_invalid
    if invalid == "exclude":
        out["n_excluded"] = n_invalid

    if bootstrap:
        rng = np.random.default_rng(seed)
        boot = {
            name: _bootstrap_counts(preds[subs == name], refs[subs == name], bootstrap, rng)
            for name in names
        }
        dist = _aggregate(
            per_subset, {k: v[0] for k, v in boot.items()}, {k: v[1] for k, v in boot.items()}
        )
        alpha = (1.0 - confidence) / 2.0
        for key, values in dist.items():
            lo, hi = np.nanquantile(values, [alpha, 1.0 - alpha])
            out[f"{key}_ci_low"] = float(lo)
            out[f"{key}_ci_high"] = float(hi)
    return out


def _answered_counts(preds: np.ndarray, refs: np.ndarray) -> tuple[int, int, int, int]:
    """(failures caught, answered failures, successes cleared, answered successes)."""
    caught, _, cleared, _ = _counts(preds, refs)
    answered = preds != INVALID
    return caught, int(np.sum(answered & (refs == 0))), cleared, int(np.sum(answered & (refs == 1)))


def _bootstrap_counts(preds: np.ndarray, refs: np.ndarray, b: int, rng: np.random.Generator):
    """Per-resample counts for one subset, from one set of draws: (caught, failures, cleared,
    successes) and the same with only the answered samples counted (for the micro)."""
    all_counts, answered_counts = [], []
    for cls in (0, 1):
        members = preds[refs == cls]
        n = members.size
        if n == 0:
            zeros = np.zeros(b, dtype=np.int64)
            all_counts += [zeros, zeros]
            answered_counts += [zeros, zeros]
            continue
        draws = rng.integers(0, n, size=(b, n))
        correct = (members == cls).astype(np.int64)[draws].sum(axis=1)
        all_counts += [correct, np.full(b, n, dtype=np.int64)]
        answered_counts += [correct, (members != INVALID).astype(np.int64)[draws].sum(axis=1)]
    return tuple(all_counts), tuple(answered_counts)


def _aggregate(
    observed: dict[str, tuple[int, int, int, int]], counts: dict, answered: dict
) -> dict[str, np.ndarray]:
    """Every FailBench score from per-subset counts (scalars or per-resample arrays).

    ``counts`` score the subsets and macros (an invalid is wrong), ``answered`` the micro (only
    answered samples pooled). ``observed`` decides which subsets are two-class (from the data,
    not the resample), so a subset never changes group between the point estimate and its
    bootstrap. With no answered sample at all the micro is left out, as an empty group is.
    """
    out: dict[str, np.ndarray] = {}
    two_class = [s for s, (_, nf, _, ns) in observed.items() if has_both_classes(nf, ns)]
    for name, (_, nf, _, ns) in observed.items():
        value = _ba_from_counts(*counts[name])
        if has_both_classes(nf, ns):
            out[f"ba_{name}"] = value
        elif nf > 0:
            out[f"failure_recall_{name}"] = value
        else:
            out[f"success_recall_{name}"] = value
    out.update(macro_averages({s: out[f"ba_{s}"] for s in two_class}))
    pooled = [sum(np.asarray(answered[s][i]) for s in observed) for i in range(4)]
    if int(np.max(pooled[1] + pooled[3])) > 0:
        out["micro_ba"] = _ba_from_counts(*pooled)  # NaN for a resample with none answered
    return dict(sorted(out.items(), key=lambda kv: _key_order(kv[0])))


def macro_averages(two_class_scores: Mapping[str, Any]) -> dict[str, Any]:
    """``macro_ba``, ``macro_ba_real`` and ``macro_ba_sim`` from two-class subsets' scores.

    Every subset weighs the same whatever its size; the domain of each comes from the registry.
    Values may be floats or per-resample arrays. Keys whose group is empty are left out.
    """
    groups = {
        key: [s for s in two_class_scores if member(s)] for key, member in MACRO_GROUPS.items()
    }
    return {
        key: mean_over_subsets([two_class_scores[s] for s in members])
        for key, members in groups.items()
        if members
    }


def mean_over_subsets(values: Sequence[Any]) -> Any:
    """The unweighted mean of per-subset scores (floats or per-resample arrays), in the order
    given: every macro score is this mean. Harness groups (lmms-eval, lm-eval) call it too, so
    their group score is the same float as ``macro_ba``."""
    return np.mean(values, axis=0)


def _key_order(key: str) -> tuple[int, int]:
    if key in SUMMARY_KEYS:
        return (0, SUMMARY_KEYS.index(key))
    name = key.split("_", 1)[1] if key.startswith("ba_") else key.split("recall_", 1)[-1]
    return (1, PAPER_ORDER.index(name) if name in PAPER_ORDER else len(PAPER_ORDER))


def subset_score_key(result: dict, subset: str) -> str | None:
    """The key under which ``result`` holds ``subset``'s score (BA or a one-class recall)."""
    for prefix in ("ba_", "failure_recall_", "success_recall_"):
        if f"{prefix}{subset}" in result:
            return f"{prefix}{subset}"
    return None

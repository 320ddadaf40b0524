"""The paper's analyses (section 5 and appendices), one public function each.

Every function takes runs already joined to the dataset (:class:`failbench_hf.eval.join.Joined`:
the labels are the dataset's) or plain numbers, and returns plain data; the ``failbench
compare | agreement | ensemble | reweight | rank | reasoning`` commands are thin layers that
print it. Scores go through :func:`failbench_hf.eval.join.score_joined` (and so
``scoring.score``), never a second implementation of balanced accuracy.

* :func:`mcnemar_exact` -- exact two-sided McNemar test on discordant counts (the crop table:
  223 fixes, 160 breaks -> p = 0.0015).
* :func:`compare` -- two runs on the samples both answered validly (optionally the crop
  table's set, :func:`crop_samples`): per subset and overall, A, B, delta, fixes, breaks, p.
* :func:`agreement` -- error-set intersection over union for every pair of runs, the mean over
  pairs, and the samples every run gets wrong (the overlap table).
* :func:`majority_vote` -- the ensemble's answers, by the rule stated there.
* :func:`reweight` -- accuracy of fixed class recalls under another class prior (RoboFAC: 30/30
  and 2/30 under 960:244 -> 0.811).
* :func:`spearman` / :func:`rank_correlation` -- real-vs-sim macro rank correlation of a panel
  (0.95 from the paper's table).
* :func:`reasoning_lengths` -- length of the reasoning traces of right vs wrong answers.
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from ..eval.join import Joined, JoinError, Reference, score_joined
from ..scoring import INVALID, score, subset_score_key
from ..subsets import PAPER_ORDER, SUBSETS

# --- McNemar -----------------------------------------------------------------------------------


def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value for ``b`` and ``c`` discordant pairs.

    Under the null each discordant pair goes either way with probability 1/2, so the smaller
    count is Binomial(b + c, 1/2); the two-sided p doubles its lower tail (capped at 1). Computed
    in exact rational arithmetic, so large counts lose no precision.
    """
    for name, v in (("b", b), ("c", c)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
            raise ValueError(f"mcnemar_exact: {name}={v!r} must be a count (integer >= 0)")
    n, k = int(b) + int(c), min(int(b), int(c))
    if n == 0:
        return 1.0
    tail = Fraction(sum(math.comb(n, i) for i in range(k + 1)), 2**n)
    return float(min(Fraction(1), 2 * tail))


# --- pairing two runs --------------------------------------------------------------------------


def _same_dataset(runs: Mapping[str, Joined]) -> None:
    prints = {name: j.reference.fingerprint for name, j in runs.items()}
    if len(set(prints.values())) > 1:
        shown = ", ".join(f"{n}: {f}" for n, f in prints.items())
        raise JoinError(f"the runs were scored against different datasets ({shown})")


def _answers(j: Joined) -> dict[str, tuple[str, int, int]]:
    return {
        sid: (sub, lab, pred)
        for sid, sub, lab, pred in zip(
            j.sample_ids, j.subsets, j.labels, j.predictions, strict=True
        )
    }


@dataclass
class Paired:
    """Samples two runs both answered validly, in dataset order."""

    sample_ids: list[str]
    subsets: list[str]
    labels: list[int]
    a: list[int]
    b: list[int]
    n_only_one: int  # answered (validly) by one run only
    n_invalid: int  # answered by both, invalid in at least one

    def discordant(
        self,
        subset: str | None = None,
        domain: str | None = None,
        scored_only: bool = False,
    ) -> tuple[int, int]:
        """(fixes, breaks) over the paired samples (of ``subset`` / of ``domain`` / of the
        two-class subsets a macro averages, if given): a fix is a sample A gets wrong and B
        right, a break the reverse; McNemar's b and c."""
        fixes = breaks = 0
        for sub, lab, x, y in zip(self.subsets, self.labels, self.a, self.b, strict=True):
            if (
                (subset is None or sub == subset)
                and (domain is None or SUBSETS[sub].domain == domain)
                and (not scored_only or SUBSETS[sub].is_two_class)
            ):
                fixes += x != lab and y == lab
                breaks += x == lab and y != lab
        return fixes, breaks


def crop_samples(j: Joined) -> set[str]:
    """The samples the paper's crop table covers: every sample with a view other than a wrist
    camera. A wrist-only sample has nothing to crop (moving cameras are sent whole), so the
    table leaves its 31 out (micro n = 2,166 of 2,197; L488, L494)."""
    return {sid for sid, roles in j.reference.roles_of.items() if any(r != "wrist" for r in roles)}


def pair(a: Joined, b: Joined, among: set[str] | None = None) -> Paired:
    """The samples both ``a`` and ``b`` answered with a valid (0/1) prediction (of ``among``
    only, when given)."""
    _same_dataset({"A": a, "B": b})
    aa, bb = _answers(a), _answers(b)
    if among is not None:
        aa = {s: v for s, v in aa.items() if s in among}
        bb = {s: v for s, v in bb.items() if s in among}
    both = [s for s in a.sample_ids if s in aa and s in bb]
    valid = [s for s in both if aa[s][2] != INVALID and bb[s][2] != INVALID]
    return Paired(
        sample_ids=valid,
        subsets=[aa[s][0] for s in valid],
        labels=[aa[s][1] for s in valid],
        a=[aa[s][2] for s in valid],
        b=[bb[s][2] for s in valid],
        n_only_one=len(set(aa) ^ set(bb)),
        n_invalid=len(both) - len(valid),
    )


def compare(a: Joined, b: Joined, crop: bool = False) -> dict[str, Any]:
    """Run ``a`` against run ``b`` on the samples both answered validly.

    Per subset and overall: A and B (the subset's balanced accuracy, or its one-class recall;
    overall the macro and micro), delta = B - A, fixes (A wrong, B right), breaks (A right,
    B wrong) and the exact McNemar p of fixes vs breaks. A macro row's counts are over the
    subsets it averages, the two-class ones (the paper's "thirteen scored subsets", L500: 223
    fixes, 160 breaks); ``unscored`` gives each one-class subset's counts beside (reflect's).
    The micro row's are over every paired sample, and the Real / Sim rows over that domain's
    scored subsets. ``crop`` pairs only :func:`crop_samples` (the crop table's sample set).
    ``n_paired`` says how many samples entered; ``n_unpaired`` how many answered by one run
    only or invalid in either; ``n_left_out`` how many the crop set left out.
    """
    among = crop_samples(a) if crop else None
    p = pair(a, b, among)
    if not p.sample_ids:
        raise JoinError("the two runs have no sample both answered validly")
    sa = score(p.a, p.labels, p.subsets)
    sb = score(p.b, p.labels, p.subsets)
    rows = []
    for name in [s for s in PAPER_ORDER if s in set(p.subsets)]:
        key = subset_score_key(sa, name)
        fixes, breaks = p.discordant(name)
        rows.append(
            {
                "subset": name,
                "metric": key.rsplit("_" + name, 1)[0] if key else None,
                "n": p.subsets.count(name),
                "a": sa[key],
                "b": sb[key],
                "delta": sb[key] - sa[key],
                "fixes": fixes,
                "breaks": breaks,
                "p": mcnemar_exact(fixes, breaks),
            }
        )
    fixes, breaks = p.discordant()
    overall = {}
    # The Real / Sim rows pair only their domain's samples: their fixes, breaks and p are that
    # domain's, not the whole run's.
    for key, domain in (
        ("macro_ba", None),
        ("micro_ba", None),
        ("macro_ba_real", "real"),
        ("macro_ba_sim", "sim"),
    ):
        if key not in sa:
            continue
        scored = key != "micro_ba"
        f, b_ = p.discordant(domain=domain, scored_only=scored)
        overall[key] = {
            "a": sa.get(key),
            "b": sb.get(key),
            "delta": _delta(sa.get(key), sb.get(key)),
            "n": sum(
                1
                for s in p.subsets
                if (domain is None or SUBSETS[s].domain == domain)
                and (not scored or SUBSETS[s].is_two_class)
            ),
            "fixes": f,
            "breaks": b_,
            "p": mcnemar_exact(f, b_),
        }
    unscored = [
        {"subset": r["subset"], "fixes": r["fixes"], "breaks": r["breaks"]}
        for r in rows
        if not SUBSETS[r["subset"]].is_two_class
    ]
    return {
        "n_paired": len(p.sample_ids),
        "n_unpaired": p.n_only_one + p.n_invalid,
        "n_left_out": 0 if among is None else len(set(a.sample_ids) - among),
        "unscored": unscored,
        "subsets": rows,
        "overall": overall,
        "fixes": fixes,
        "breaks": breaks,
        "p": mcnemar_exact(fixes, breaks),
    }


def _delta(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else b - a


# --- agreement ---------------------------------------------------------------------------------


def error_set(j: Joined, among: set[str] | None = None) -> set[str]:
    """Samples ``j`` gets wrong (an invalid answer is wrong), among ``among`` if given."""
    return {
        sid
        for sid, lab, pred in zip(j.sample_ids, j.labels, j.predictions, strict=True)
        if pred != lab and (among is None or sid in among)
    }


def iou(x: set[str], y: set[str]) -> float | None:
    """|x ∩ y| / |x ∪ y|; None when both are empty (no error to agree on)."""
    union = x | y
    return None if not union else len(x & y) / len(union)


def error_sets(runs: Mapping[str, Joined]) -> tuple[set[str], dict[str, set[str]]]:
    """The samples every run answered, and each run's errors among them (what
    :func:`agreement` compares; a report draws its IoU matrix from the same sets)."""
    _same_dataset(runs)
    common = set.intersection(*(set(j.sample_ids) for j in runs.values()))
    if not common:
        raise JoinError("the runs have no sample in common")
    return common, {n: error_set(j, common) for n, j in runs.items()}


def agreement(runs: Mapping[str, Joined]) -> dict[str, Any]:
    """Error-set IoU of every pair of runs, the mean over pairs, the samples all get wrong.

    Only samples every run answered are compared (``n_common``), so a run cut short does not
    look like one that errs less. A pair whose error sets are both empty has no IoU (None)
    and is left out of the mean.
    """
    if len(runs) < 2:
        raise JoinError("agreement needs at least two runs")
    names = list(runs)
    common, errors = error_sets(runs)
    pairs = []
    for x, y in itertools.combinations(names, 2):
        pairs.append(
            {
                "a": x,
                "b": y,
                "iou": iou(errors[x], errors[y]),
                "both_wrong": len(errors[x] & errors[y]),
            }
        )
    defined = [p["iou"] for p in pairs if p["iou"] is not None]
    all_wrong = set.intersection(*errors.values())
    order = [s for s in next(iter(runs.values())).sample_ids if s in all_wrong]
    return {
        "runs": names,
        "n_common": len(common),
        "n_errors": {n: len(errors[n]) for n in names},
        "pairs": pairs,
        "mean_iou": float(np.mean(defined)) if defined else None,
        "n_pairs": len(pairs),
        "all_wrong": order,
    }


# --- ensemble ----------------------------------------------------------------------------------

VOTE_RULE = (
    "majority of the valid answers: an invalid answer (-1) abstains; the answer more runs give"
    " wins; a tie, or no valid answer at all, is invalid (-1), which scores as wrong"
)


def majority_vote(votes: Sequence[int]) -> int:
    """One sample's ensemble answer under :data:`VOTE_RULE`."""
    valid = [v for v in votes if v != INVALID]
    ones = sum(1 for v in valid if v == 1)
    zeros = len(valid) - ones
    if ones == zeros:
        return INVALID
    return 1 if ones > zeros else 0


def ensemble(runs: Mapping[str, Joined]) -> tuple[list[str], list[int], int]:
    """The majority vote of ``runs`` on the samples every run answered, in dataset order.

    Returns (sample_ids, predictions, number of samples left out because some run lacks them).
    """
    if len(runs) < 2:
        raise JoinError("an ensemble needs at least two runs")
    _same_dataset(runs)
    answers = [_answers(j) for j in runs.values()]
    first = next(iter(runs.values()))
    ids = [s for s in first.sample_ids if all(s in a for a in answers)]
    union = set().union(*answers)
    preds = [majority_vote([a[s][2] for a in answers]) for s in ids]
    return ids, preds, len(union) - len(ids)


# --- prior reweighting -------------------------------------------------------------------------


def reweight(
    failure_recall: float, success_recall: float, n_failure: float, n_success: float
) -> float:
    """Plain accuracy of a detector with these class recalls on a split of ``n_failure``
    failures and ``n_success`` successes: the prior-weighted mean of the two recalls."""
    for name, v in (("failure_recall", failure_recall), ("success_recall", success_recall)):
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"reweight: {name}={v} must lie in [0, 1]")
    if n_failure < 0 or n_success < 0 or n_failure + n_success <= 0:
        raise ValueError(f"reweight: class counts {n_failure}:{n_success} must be >= 0, not both 0")
    total = n_failure + n_success
    return (n_failure * failure_recall + n_success * success_recall) / total


def class_recalls(j: Joined, subset: str) -> dict[str, Any]:
    """Failures caught / failures and successes cleared / successes of ``subset`` in ``j``."""
    rows = [
        (lab, pred)
        for sub, lab, pred in zip(j.subsets, j.labels, j.predictions, strict=True)
        if sub == subset
    ]
    if not rows:
        raise JoinError(f"the run has no answered sample of subset {subset!r}")
    n_f = sum(1 for lab, _ in rows if lab == 0)
    n_s = len(rows) - n_f
    caught = sum(1 for lab, pred in rows if lab == 0 and pred == 0)
    cleared = sum(1 for lab, pred in rows if lab == 1 and pred == 1)
    return {
        "n_failure": n_f,
        "n_success": n_s,
        "caught": caught,
        "cleared": cleared,
        "failure_recall": caught / n_f if n_f else None,
        "success_recall": cleared / n_s if n_s else None,
    }


# --- rank correlation --------------------------------------------------------------------------


def _average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties sharing the mean of the ranks they span."""
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x), dtype=np.float64)
    sx = x[order]
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and sx[j + 1] == sx[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return ranks


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation: Pearson's r of the average ranks (ties share a rank)."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"spearman: x and y must be flat and equally long ({a.shape}, {b.shape})")
    if a.size < 3:
        raise ValueError(f"spearman: needs at least 3 pairs, got {a.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("spearman: values must be finite numbers")
    ra, rb = _average_ranks(a), _average_ranks(b)
    if np.all(ra == ra[0]) or np.all(rb == rb[0]):
        raise ValueError("spearman: one side is constant, so no rank correlation is defined")
    return float(np.corrcoef(ra, rb)[0, 1])


def panel_macros(runs: Mapping[str, Joined]) -> dict[str, dict[str, float]]:
    """Each run's real and sim macro (from :func:`score_joined`, the dataset's labels)."""
    out = {}
    for name, j in runs.items():
        s = score_joined(j)
        missing = [k for k in ("macro_ba_real", "macro_ba_sim") if k not in s]
        if missing:
            raise JoinError(f"run {name!r} has no {' / '.join(missing)} (it lacks a subset)")
        out[name] = {"macro_ba_real": s["macro_ba_real"], "macro_ba_sim": s["macro_ba_sim"]}
    return out


def rank_correlation(macros: Mapping[str, Mapping[str, float]]) -> dict[str, Any]:
    """Spearman's rho between the real and the sim macros of a panel, and both rankings."""
    names = list(macros)
    real = [macros[n]["macro_ba_real"] for n in names]
    sim = [macros[n]["macro_ba_sim"] for n in names]
    return {
        "rho": spearman(real, sim),
        "n_runs": len(names),
        "rows": [
            {"run": n, "macro_ba_real": r, "macro_ba_sim": s}
            for n, r, s in zip(names, real, sim, strict=True)
        ],
    }


def macros_from_subsets(subset_scores: Mapping[str, float]) -> dict[str, float]:
    """Real and sim macros from per-subset balanced accuracies (e.g. the paper's table)."""
    from ..scoring import macro_averages

    two = {s: v for s, v in subset_scores.items() if SUBSETS[s].n_failure and SUBSETS[s].n_success}
    return {k: float(v) for k, v in macro_averages(two).items()}


# --- reasoning length --------------------------------------------------------------------------


def reasoning_lengths(j: Joined) -> dict[str, Any]:
    """Characters of the reasoning trace of right and of wrong answers (mean, median, n).

    The trace is what the runner kept in ``reasoning`` (a model's thinking); an answer with no
    trace is counted in ``n_without_trace`` and not measured (an empty trace is not a length).
    """
    right: list[int] = []
    wrong: list[int] = []
    without = 0
    for a, lab in zip(j.answers, j.labels, strict=True):
        if not a.reasoning:
            without += 1
            continue
        (right if a.prediction == lab else wrong).append(len(a.reasoning))

    def summary(values: list[int]) -> dict[str, Any]:
        return {
            "n": len(values),
            "mean": float(statistics.fmean(values)) if values else None,
            "median": float(statistics.median(values)) if values else None,
        }

    return {"right": summary(right), "wrong": summary(wrong), "n_without_trace": without}


# --- breakdowns by failure origin and by failure type (L507, the abstract's 75%) ----------------

#: The registry's failure origins, grouped as the paper contrasts them: failures that occurred
#: naturally versus ones deliberately constructed (planned by a teleoperator or synthesised).
ORIGIN_GROUPS = {
    "organic": "organic",
    "planned": "induced",
    "synthetic": "induced",
    "undocumented": "undocumented",
}
BREAKDOWNS = ("origin", "failure_type")


def _group_key(ref: Reference, sid: str, by: str) -> tuple[str, str] | None:
    sub = ref.subset_of[sid]
    if by == "origin":
        return (ORIGIN_GROUPS[SUBSETS[sub].failure_origin], "")
    if ref.label_of[sid] == 1:
        return None  # a failure type describes failures only
    return (sub, ref.failure_type_of.get(sid) or "(none given)")


def breakdown(
    ref: Reference, runs: Mapping[str, Joined] | None = None, by: str = "origin"
) -> dict[str, Any]:
    """The task's samples grouped by failure origin (the registry's, organic vs induced) or by
    failure type (each failure's ``provenance.failure_type``, within its subset), with each
    run's score on each group.

    Per group: samples, failures, successes and the share of all failures / samples; per run,
    for an origin group its macro and micro over the group's subsets, for a failure-type group
    the failure recall (the share of those failures the run called failures). Every score is
    ``scoring.score`` on the group's answers (invalid answers count as wrong).
    """
    if by not in BREAKDOWNS:
        raise ValueError(f"breakdown by {by!r}: use one of {BREAKDOWNS}")
    groups: dict[tuple[str, str], list[str]] = {}
    for sid in ref.expected:
        key = _group_key(ref, sid, by)
        if key is not None:
            groups.setdefault(key, []).append(sid)
    n_fail = sum(1 for s in ref.expected if ref.label_of[s] == 0)
    n_all = len(ref.expected)
    answers = {name: _answers(j) for name, j in (runs or {}).items()}
    rows = []
    for (group, ftype), ids in sorted(groups.items()):
        fails = sum(1 for s in ids if ref.label_of[s] == 0)
        row: dict[str, Any] = {
            "group": group,
            "failure_type": ftype or None,
            "n": len(ids),
            "failures": fails,
            "successes": len(ids) - fails,
            "share_of_failures": fails / n_fail if n_fail else None,
            "share_of_samples": len(ids) / n_all if n_all else None,
            "runs": {},
        }
        for name, ans in answers.items():
            got = [ans[s] for s in ids if s in ans]
            if not got:
                row["runs"][name] = None
                continue
            subs, labs, preds = (list(x) for x in zip(*got, strict=True))
            s = score(preds, labs, subs)
            if by == "origin":
                row["runs"][name] = {
                    "n": len(got),
                    "macro_ba": s.get("macro_ba"),
                    "micro_ba": s.get("micro_ba"),
                }
            else:
                row["runs"][name] = {"n": len(got), "failure_recall": s[f"failure_recall_{group}"]}
        rows.append(row)
    return {"by": by, "n_samples": n_all, "n_failures": n_fail, "rows": rows}


# --- the real / sim spread (L371) --------------------------------------------------------------


def domain_spread(cells: Mapping[str, Mapping[str, float]]) -> dict[str, Any]:
    """How the real and the simulated subsets' scores spread over a panel, and the gap.

    ``cells`` is ``{run: {subset: score}}`` over two-class subsets. Returned at both levels the
    paper mixes (docs/paper_inconsistencies.md, 4): the population variance over the (subset x
    run) cells of each domain, and the sample variance over the runs' per-domain macros; and
    ``gap``, the mean over runs of macro sim - macro real, each macro the unweighted mean of
    that run's cells (``scoring.macro_averages``; the paper's 1.3 points, from 1.26).
    """
    from ..scoring import macro_averages

    if len(cells) < 2:
        raise ValueError("domain_spread needs at least two runs (a sample variance over runs)")
    by_domain: dict[str, list[float]] = {"real": [], "sim": []}
    macros: dict[str, list[float]] = {"real": [], "sim": []}
    for name, row in cells.items():
        two = {s: float(v) for s, v in row.items() if SUBSETS[s].is_two_class}
        for s, v in two.items():
            by_domain[SUBSETS[s].domain].append(v)
        m = macro_averages(two)
        if "macro_ba_real" not in m or "macro_ba_sim" not in m:
            raise ValueError(f"{name}: needs scores of both real and sim subsets")
        macros["real"].append(float(m["macro_ba_real"]))
        macros["sim"].append(float(m["macro_ba_sim"]))
    return {
        "n_runs": len(cells),
        "var_cells_real": statistics.pvariance(by_domain["real"]),
        "var_cells_sim": statistics.pvariance(by_domain["sim"]),
        "var_macros_real": statistics.variance(macros["real"]),
        "var_macros_sim": statistics.variance(macros["sim"]),
        "gap": statistics.fmean(s - r for s, r in zip(macros["sim"], macros["real"], strict=True)),
    }


def subset_cells(j: Joined) -> dict[str, float]:
    """A run's balanced accuracy on each two-class subset (:func:`score_joined`)."""
    s = score_joined(j)
    return {sub: float(s[f"ba_{sub}"]) for sub in PAPER_ORDER if f"ba_{sub}" in s}

"""Success rates corrected for the detector's measured error (Rogan-Gladen), with bootstrap CIs.

A detector that calls a success "success" with probability ``sens`` (sensitivity) and a failure
"failure" with probability ``spec`` (specificity) calls a fraction

    q = p * sens + (1 - p) * (1 - spec)

of a population with true success rate ``p`` successes; solved for ``p``, the Rogan-Gladen
estimator ``p = (q + spec - 1) / (sens + spec - 1)``. ``sens`` and ``spec`` are measured on the
detector's own FailBench run, on the subsets the user names as closest to their data, with the
dataset's labels (through :func:`failbench_hf.eval.join.join_path`, the join every score uses).

The verdict rule is the same on both sides: an episode is judged a success when the detector
answered success; an invalid answer (unparseable) is not a success. Only a rule applied alike to
the calibration run and to the user's episodes keeps the correction unbiased.

The observed rate's CI is Wilson's score interval, which always holds the rate it is drawn
around (a percentile of Jeffreys draws gave "0.000 [0.002, 0.917]" for 0 of 1).

The CI covers the uncertainty of all three counts (the group's success verdicts, the
calibration's successes called success and failures called failure): each bootstrap replicate
redraws the three rates and computes the estimate again; the percentile interval of the
replicates, clipped to [0, 1], is the CI. Each rate is redrawn from its Jeffreys posterior,
``Beta(k + 1/2, n - k + 1/2)``, a smoothed bootstrap: plain resampling redraws 0 successes of 3,
or a calibration's 6 of 6, every time and gives a zero-width interval, which claims a certainty
no such count holds; away from 0 and n the two agree. A replicate whose ``sens + spec - 1`` is
not positive (the redrawn detector is no better than chance) gives no estimate: it is counted
at 0 for the lower bound and at 1 for the upper, so such a detector widens the CI instead of
being dropped from it. A point estimate clipped to 0 or 1 lies on its interval's end (the CI
is widened to hold it, never the point moved).

A calibration belongs to one detector protocol: the detector (its model, backend options that
change answers, decoding, prompt and parser) and the task's frame protocol (views, frames per
view, frame size, transforms, prompt and parser). A run made under any other protocol measures
another detector, and is refused naming both (:func:`check_same_protocol`). A calibration is
either a FailBench run (the dataset's labels, on the subsets named) or a judged run whose
episodes carry the user's own labels (their sim evals, hand-checked rollouts); several are
pooled. Below :data:`MIN_PER_CLASS` samples of a class the correction is printed with a warning
(:meth:`Calibration.warnings`); a detector not shown better than chance is never ranked on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from statistics import NormalDist
from typing import TYPE_CHECKING, Any

import numpy as np

from ..usage import UsageError

if TYPE_CHECKING:
    from ..eval.runconfig import RunConfig

DEFAULT_BOOTSTRAP = 2000
CONFIDENCE = 0.95
#: Samples of each class below which a calibration is warned of and never ranked on. At 25 a
#: class each recall is known to +-0.20 at worst (the 95% half-width of a rate of 0.5); the
#: correction divides by ``sens + spec - 1``, which for a 0.85/0.75 detector (0.6) then moves
#: by about a sixth of itself; at 8 a class by a third, enough to turn a true 0.0 into 1.0,
#: and a random guesser scores 7 of 8 often enough to pass for a detector (the judge's own
#: test calibrates the random baseline on 4 a class and it comes out 1.00 / 0.75).
MIN_PER_CLASS = 25
#: Backend options that say how to reach the model, not what it answers: a calibration made
#: through another server address, key or worker count is the same detector.
TRANSPORT_OPTIONS = frozenset(
    {
        "api_key",
        "api_key_env",
        "base_url",
        "batch_size",
        "concurrency",
        "delay_s",
        "device",
        "log_requests",
        "max_retries",
        "request_timeout",
        "timeout",
    }
)
#: Detector keys that describe it for people (tables, cards) and change no answer.
_DESCRIPTIVE = frozenset(
    {"description", "paper_name", "family", "notes", "prompt_provenance", "metadata"}
)
#: The task's keys that make the frame protocol and the question asked; the dataset, its
#: subsets and the metric are what a calibration is free to differ in.
_PROTOCOL_TASK_KEYS = (
    "views",
    "frames_per_view",
    "max_side",
    "prompt",
    "parser",
    "transforms",
    "generation",
)


class CalibrationError(ValueError):
    """A calibration run or subset list that cannot give sensitivity and specificity."""


class CalibrationUsageError(CalibrationError, UsageError):
    """Calibration options that contradict each other (``--subsets`` without
    ``--calibrate-on``): a usage error."""


@dataclass(frozen=True)
class Calibration:
    """The detector's measured error on labelled samples: counts of success verdicts among the
    true successes (``tp`` of ``n_pos``) and of failure verdicts among the true failures (``tn``
    of ``n_neg``). ``run`` names the run(s) it was measured on, ``subsets`` the FailBench
    subsets (a judged run's labelled episodes are the subset ``user``)."""

    tp: int
    n_pos: int
    tn: int
    n_neg: int
    run: str = ""
    subsets: tuple[str, ...] = ()
    detector: str = ""

    @property
    def sensitivity(self) -> float:
        return self.tp / self.n_pos

    @property
    def specificity(self) -> float:
        return self.tn / self.n_neg

    def better_than_chance(self, confidence: float = CONFIDENCE, draws: int = 20000) -> bool:
        """Whether ``sens + spec > 1`` at one-sided ``(1 + confidence) / 2`` under the counts'
        Jeffreys posteriors (seeded): only then is the verdict rate an increasing map of the
        true rate, which a ranking on verdicts needs."""
        rng = np.random.default_rng(0)
        denom = redraw(rng, self.tp, self.n_pos, draws) + redraw(rng, self.tn, self.n_neg, draws)
        return float(np.mean(denom <= 1.0)) < (1.0 - confidence) / 2.0

    def warnings(self) -> list[str]:
        """What the output must say of this calibration: too few samples of a class for the
        correction to be trusted, a detector not shown better than chance."""
        out = []
        if min(self.n_pos, self.n_neg) < MIN_PER_CLASS:
            out.append(
                f"the calibration has {self.n_pos} success and {self.n_neg} failure sample(s),"
                f" below {MIN_PER_CLASS} a class: its sensitivity and specificity are too loose"
                " for the corrected rates to be read as more than a rough guide (at 25 a class"
                " each is known to +-0.20); calibrate or label more"
            )
        if not self.better_than_chance():
            out.append(
                f"sensitivity {self.sensitivity:.3f} + specificity {self.specificity:.3f} is not"
                " above 1 with 97.5% confidence: the detector is not shown better than chance,"
                " so its verdict rates need not order the true rates (no ranking)"
            )
        return out

    def unrankable(self) -> str:
        """Why no ranking may rest on this calibration ("" when one may): too few samples of
        a class, or a detector not shown better than chance."""
        if min(self.n_pos, self.n_neg) < MIN_PER_CLASS:
            return (
                f"{self.n_pos} success and {self.n_neg} failure sample(s), below"
                f" {MIN_PER_CLASS} a class"
            )
        if not self.better_than_chance():
            return (
                f"sensitivity {self.sensitivity:.3f} + specificity {self.specificity:.3f}, not"
                " shown above 1: the detector is not shown better than chance, so its verdict"
                " rates need not order the true rates"
            )
        return ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "detector": self.detector,
            "subsets": list(self.subsets),
            "sensitivity": self.sensitivity,
            "specificity": self.specificity,
            "n_success": self.n_pos,
            "n_failure": self.n_neg,
            "success_called_success": self.tp,
            "failure_called_failure": self.tn,
            "min_per_class": MIN_PER_CLASS,
            "better_than_chance": self.better_than_chance(),
            "warnings": self.warnings(),
        }


def calibration_from_verdicts(
    labels: Sequence[int], predictions: Sequence[int], **meta: Any
) -> Calibration:
    """Counts from aligned labels (0/1) and predictions (1 success, 0 failure, -1 invalid)."""
    lab = np.asarray(labels, dtype=int)
    said_success = np.asarray(predictions, dtype=int) == 1
    n_pos, n_neg = int(np.sum(lab == 1)), int(np.sum(lab == 0))
    where = f"{meta.get('run') or 'the calibration'}" + (
        f" on {', '.join(meta['subsets'])}" if meta.get("subsets") else ""
    )
    if n_pos == 0 or n_neg == 0:
        raise CalibrationError(
            f"{where}: {n_pos} success and {n_neg} failure sample(s); sensitivity and specificity"
            " need both classes (name subsets that hold both, e.g. --subsets phail,roboarena)"
        )
    tp = int(np.sum(said_success & (lab == 1)))
    tn = int(np.sum(~said_success & (lab == 0)))
    return Calibration(tp, n_pos, tn, n_neg, **meta)


def _parts(config: RunConfig | Mapping[str, Any]) -> tuple[Mapping, Mapping, list[Any]]:
    """A run config's task, detector and localizers: a :class:`RunConfig` (a run's
    ``config.json`` as :func:`~failbench_hf.eval.runconfig.read_run_config` reads it), or the
    same parts as a mapping (:func:`judged_protocol`: a judge's, before its run folder is
    written)."""
    from ..eval.runconfig import RunConfig

    if isinstance(config, RunConfig):
        return config.task, config.detector, list(config.localizers or [])
    return (
        config.get("task") or {},
        config.get("detector") or {},
        list(config.get("localizers") or []),
    )


def detector_protocol(config: RunConfig | Mapping[str, Any]) -> dict[str, Any]:
    """What makes a run's verdicts one detector's (read from its :class:`RunConfig`): the
    detector's config less its descriptions and transport options, the task's frame protocol
    and question, and the localizers of its transforms."""
    task_part, det_part, localizers = _parts(config)
    det = dict(det_part.get("config") or {})
    for key in _DESCRIPTIVE:
        det.pop(key, None)
    options = {
        k: v for k, v in (det.pop("backend_options", None) or {}).items()
        if k not in TRANSPORT_OPTIONS
    }  # fmt: skip
    task = task_part.get("config") or {}
    return {
        "detector": {**det, "backend_options": options},
        "task": {k: task.get(k) for k in _PROTOCOL_TASK_KEYS},
        "localizers": localizers,
    }


def judged_protocol(task: Any, detector: Any, model_args: dict[str, Any]) -> dict[str, Any]:
    """This judge's task, detector and localizers as ``config.json`` records them (secrets
    dropped), for the calibration's protocol check before any request."""
    from ..eval.secrets import drop_secrets
    from ..eval.tasks import DetectorConfig, load_detector

    det = detector if isinstance(detector, DetectorConfig) else load_detector(detector, model_args)
    config: dict[str, Any] = {
        "task": {"name": task.name, "config": drop_secrets(task.raw)},
        "detector": {"name": det.name, "config": drop_secrets(det.raw)},
    }
    if task.transforms:
        config["localizers"] = [
            drop_secrets(load_detector(t.localizer, t.model_args).raw) for t in task.transforms
        ]
    return config


def check_same_protocol(
    calibration: RunConfig | Mapping[str, Any], judged: RunConfig | Mapping[str, Any], where: str
) -> None:
    """Refuse a calibration run (config ``calibration``, folder ``where``) whose detector
    protocol differs from the judged run's, naming both detectors and every difference."""
    from ..eval.runconfig import config_differences

    diffs = config_differences(detector_protocol(calibration), detector_protocol(judged))
    if not diffs:
        return

    def name(config: RunConfig | Mapping[str, Any]) -> str:
        task_part, det, _ = _parts(config)
        model = (det.get("config") or {}).get("model")
        task = task_part.get("name")
        return f"{det.get('name')}" + (f" ({model})" if model else "") + f", task {task}"

    raise CalibrationError(
        f"--calibrate-on {where}: made by {name(calibration)}, another protocol than this"
        f" judge's {name(judged)}; its error says nothing of this detector. Differences"
        " (calibration -> judge):\n  " + "\n  ".join(diffs[:12])
    )


def calibration_from_run(
    run: str | Path,
    subsets: Sequence[str] | None,
    judged: RunConfig | Mapping[str, Any] | None = None,
) -> Calibration:
    """The detector's sensitivity and specificity on a finished run: a ``failbench eval`` run
    on ``subsets`` (all of the run's when None) with its dataset's labels, or a judged run's
    labelled episodes. With ``judged`` (the judging run's config), a run of another protocol is
    refused (:func:`check_same_protocol`)."""
    from ..eval.dataset import RunError
    from ..eval.runconfig import read_run_config
    from .task import is_judged_run

    try:
        config = read_run_config(run)
    except (OSError, ValueError, RunError) as exc:
        raise CalibrationError(f"--calibrate-on {run}: {exc}") from exc
    if judged is not None:
        check_same_protocol(config, judged, str(run))
    detector = config.detector_name
    if is_judged_run(config):
        return _from_judged_run(run, detector)
    from ..eval.join import JoinError, check_joined, join_path
    from ..subsets import parse_subset_list

    try:
        names = parse_subset_list(list(subsets)) if subsets else None
    except KeyError as exc:
        raise CalibrationError(f"--subsets: {exc.args[0]}") from None
    try:
        joined = join_path(run)
        check_joined(joined)
    except (JoinError, FileNotFoundError) as exc:
        raise CalibrationError(f"--calibrate-on {run}: {exc}") from exc
    keep = [i for i, s in enumerate(joined.subsets) if names is None or s in names]
    if names:
        held = sorted(set(joined.subsets))
        absent = [s for s in names if s not in held]
        if absent:
            raise CalibrationError(
                f"--calibrate-on {run}: the run has no answer on {absent} (it covers {held})"
            )
    return calibration_from_verdicts(
        [joined.labels[i] for i in keep],
        [joined.predictions[i] for i in keep],
        run=str(run),
        subsets=tuple(names or sorted(set(joined.subsets))),
        detector=detector,
    )


def _from_judged_run(run: str | Path, detector: str) -> Calibration:
    """A judged run's labelled episodes as a calibration: the labels its input carried (the
    user's sim evals' success, or hand-checked episodes), recorded by the runner."""
    from ..eval.predictions import read_predictions
    from .inputs import USER_SUBSET

    records = [r for r in read_predictions(run) if r.label in (0, 1)]
    if not records:
        raise CalibrationError(
            f"--calibrate-on {run}: a judged run with no labelled episode; a judged run"
            " calibrates only through the labels of its episodes (a label column, or the"
            " successes of a lerobot-eval folder)"
        )
    return calibration_from_verdicts(
        [r.label for r in records],
        [r.prediction for r in records],
        run=str(run),
        subsets=(USER_SUBSET,),
        detector=detector,
    )


def calibration_from_runs(
    runs: Sequence[str | Path],
    subsets: Sequence[str] | None,
    judged: RunConfig | Mapping[str, Any] | None = None,
) -> Calibration:
    """Several calibration runs pooled (each checked as :func:`calibration_from_run` does):
    e.g. the detector's FailBench run on the closest subsets beside the user's own labelled
    sim evals judged by the same detector."""
    if not runs:
        raise CalibrationError("--calibrate-on: give a run")
    if isinstance(runs, (str, Path)):
        runs = [runs]
    seen: dict[Path, str | Path] = {}
    for r in runs:
        if Path(r).resolve() in seen:
            raise CalibrationError(
                f"--calibrate-on {r}: given twice (as {seen[Path(r).resolve()]}); each run's"
                " samples count once"
            )
        seen[Path(r).resolve()] = r
    parts = [calibration_from_run(r, subsets, judged) for r in runs]
    from .inputs import USER_SUBSET

    if subsets and all(c.subsets == (USER_SUBSET,) for c in parts):
        raise CalibrationError(
            f"--subsets {','.join(subsets)}: names FailBench subsets, and every --calibrate-on run"
            " is a judged run (its labelled episodes are the calibration); drop --subsets"
        )
    if len(parts) == 1:
        return parts[0]
    subs: list[str] = []
    for c in parts:
        subs += [s for s in c.subsets if s not in subs]
    return Calibration(
        sum(c.tp for c in parts),
        sum(c.n_pos for c in parts),
        sum(c.tn for c in parts),
        sum(c.n_neg for c in parts),
        run=", ".join(c.run for c in parts),
        subsets=tuple(subs),
        detector=parts[0].detector,
    )


def rogan_gladen(q: float, sens: float, spec: float) -> float | None:
    """``(q + spec - 1) / (sens + spec - 1)`` clipped to [0, 1]; None when the detector is no
    better than chance (``sens + spec <= 1``), where the observed rate says nothing of ``p``."""
    denom = sens + spec - 1.0
    if denom <= 0:
        return None
    return float(min(1.0, max(0.0, (q + spec - 1.0) / denom)))


@dataclass
class Rate:
    """A success rate with its CI."""

    estimate: float | None
    ci_low: float | None
    ci_high: float | None
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        out = {"estimate": self.estimate, "ci_low": self.ci_low, "ci_high": self.ci_high}
        if self.note:
            out["note"] = self.note
        return out


@dataclass
class Rates:
    n: int
    n_success_verdicts: int
    n_invalid: int
    observed: Rate
    corrected: Rate | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def redraw(rng: np.random.Generator, k: Any, n: Any, size: Any) -> np.ndarray:
    """``size`` draws of a rate seen as ``k`` of ``n``, from its Jeffreys posterior (``k`` and
    ``n`` may be arrays shaped to broadcast against ``size``)."""
    return rng.beta(np.add(k, 0.5), np.subtract(n, k) + 0.5, size=size)


def wilson(k: Any, n: Any, confidence: float = CONFIDENCE) -> tuple[np.ndarray, np.ndarray]:
    """Wilson's score interval of ``k`` successes of ``n`` (arrays allowed; ``n > 0``): it
    holds ``k / n`` always and covers close to its level down to a few trials."""
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    phat = k / n
    scale = 1.0 + z * z / n
    centre = (phat + z * z / (2 * n)) / scale
    half = z * np.sqrt(phat * (1 - phat) / n + z * z / (4 * n * n)) / scale
    return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)


def corrected_intervals(
    k: Any,
    n: Any,
    calibration: Calibration,
    rng: np.random.Generator,
    bootstrap: int,
    confidence: float = CONFIDENCE,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Point, CI low and high of the corrected rate of ``k`` success verdicts of ``n`` (arrays
    of groups, one bootstrap each, vectorised: the coverage test runs thousands at once), and
    how many draws of the detector were no better than chance. See the module docstring."""
    k, n = np.atleast_1d(k), np.atleast_1d(n)
    shape = (k.size, bootstrap)
    q_star = redraw(rng, k[:, None], n[:, None], shape)
    sens_star = redraw(rng, calibration.tp, calibration.n_pos, shape)
    spec_star = redraw(rng, calibration.tn, calibration.n_neg, shape)
    denom = sens_star + spec_star - 1.0
    undefined = denom <= 0
    p_star = np.clip((q_star + spec_star - 1.0) / np.where(undefined, 1.0, denom), 0.0, 1.0)
    alpha = (1.0 - confidence) / 2.0
    lo = np.quantile(np.where(undefined, 0.0, p_star), alpha, axis=1)
    hi = np.quantile(np.where(undefined, 1.0, p_star), 1.0 - alpha, axis=1)
    sens, spec = calibration.sensitivity, calibration.specificity
    if sens + spec - 1.0 <= 0:
        point = np.full(k.shape, np.nan)
        return point, np.zeros(k.shape), np.ones(k.shape), undefined.sum(axis=1)
    point = np.clip((k / n + spec - 1.0) / (sens + spec - 1.0), 0.0, 1.0)
    return point, np.minimum(lo, point), np.maximum(hi, point), undefined.sum(axis=1)


def success_rates(
    predictions: Sequence[int],
    calibration: Calibration | None,
    *,
    bootstrap: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> Rates:
    """The observed success-verdict rate of a group of episodes with its Wilson CI and, with
    a calibration, the Rogan-Gladen corrected rate with a CI over both the episodes and the
    calibration counts (see the module docstring)."""
    preds = np.asarray(predictions, dtype=int)
    n = int(preds.size)
    k = int(np.sum(preds == 1))
    n_invalid = int(np.sum(preds == -1))
    if n == 0:
        empty = Rate(None, None, None, "no episode")
        return Rates(0, 0, 0, empty, empty if calibration else None)
    lo_q, hi_q = wilson(k, n, confidence)
    observed = Rate(k / n, float(lo_q), float(hi_q))
    if calibration is None:
        return Rates(n, k, n_invalid, observed)
    rng = np.random.default_rng(seed)
    point, lo, hi, undefined = corrected_intervals(k, n, calibration, rng, bootstrap, confidence)
    sens, spec = calibration.sensitivity, calibration.specificity
    estimate = None if np.isnan(point[0]) else float(point[0])
    note = ""
    if estimate is None:
        note = (
            f"not corrected: sensitivity {sens:.3f} + specificity {spec:.3f} <= 1 on the"
            " calibration subsets (the detector is no better than chance there)"
        )
    elif not 0.0 <= (k / n + spec - 1.0) / (sens + spec - 1.0) <= 1.0:
        edge = "0" if estimate == 0.0 else "1"
        note = (
            f"clipped to {edge}: a verdict rate of {k / n:.3f} lies beyond what this detector"
            f" gives at a true rate of {edge} ({1 - spec if edge == '0' else sens:.3f})"
        )
    elif int(undefined[0]):
        note = (
            f"{int(undefined[0])} of {bootstrap} bootstrap draws of the detector were no"
            " better than chance; the CI counts them at its ends"
        )
    return Rates(n, k, n_invalid, observed, Rate(estimate, float(lo[0]), float(hi[0]), note))

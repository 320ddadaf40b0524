"""failbench_ba: FailBench's balanced accuracy, per subset and aggregated, as an evaluate metric.

The scoring rules live in ``scoring.py`` and the subset registry in ``subsets.py`` beside this
file; both are the ``failbench_hf`` package's own modules (linked in the repository, copied when
the metric is pushed to the Hub), so ``evaluate.load`` and ``failbench_hf.scoring.score`` give the
same numbers. Needs only evaluate and numpy.

Answers and labels are given as numbers (0 failure, 1 success, -1 invalid) or as the words
(``"failure"``, ``"success"``, ``"invalid"``); anything else is refused with what is expected.
"""

import datasets
import evaluate

from .scoring import INVALID_DEFAULT, score, validate_inputs
from .subsets import SUBSETS

_CITATION = """\
@inproceedings{navasardyan2027failbench,
  title     = {FailBench: How Reliable are VLMs at Judging Robot Task Success?},
  author    = {Navasardyan, Zaruhi and Danielyan, Tatul and Davtyan, Hrant},
  booktitle = {International Conference on Learning Representations (ICLR)},
  year      = {2027},
  url       = {https://metric-ai-lab.github.io/failbench/}
}
"""

_DESCRIPTION = f"""\
Balanced accuracy for binary robot failure detection on FailBench's {len(SUBSETS)} subsets.
Per subset: the mean of failure recall and success recall, so chance is 0.5 whatever the class
balance. A subset whose references hold one class only (reflect: failures only) is scored by that
class's recall and is left out of every macro average, but its samples enter the micro average.
macro_ba averages the two-class subsets with equal weight; macro_ba_real and macro_ba_sim average
the real and simulated ones; micro_ba pools every answered sample into one balanced accuracy (the
paper's definition). A prediction of -1 (the answer could not be parsed) is invalid: by default it
counts as wrong in each subset score and the macros and is left out of micro_ba;
invalid="exclude" drops it from every score.
"""

_KWARGS_DESCRIPTION = """
Args:
    predictions (list of int or str): 0 = failure, 1 = success, -1 = invalid (unparseable
        answer); or the words "failure", "success", "invalid".
    references (list of int or str): 0 = failure, 1 = success; or "failure", "success".
    subsets (list of str): the FailBench subset of each sample, e.g. "phail".
    invalid (str, optional): "wrong" (default) counts an invalid prediction as an error;
        "exclude" drops it first (the paper's "samples the model answered") and reports
        n_excluded.
    bootstrap (int, optional): number of bootstrap resamples for confidence intervals; 0 (the
        default) turns them off. Resampling is within each (subset, class) stratum.
    seed (int, optional): seed of the bootstrap. Default 0.
    confidence (float, optional): interval width. Default 0.95.
Returns:
    A flat dict. macro_ba, micro_ba, macro_ba_real, macro_ba_sim; ba_<subset> for each two-class
    subset; failure_recall_<subset> (or success_recall_<subset>) for a one-class subset;
    n_samples, n_invalid (and n_excluded with invalid="exclude"); with bootstrap, <key>_ci_low and
    <key>_ci_high for every score. Keys whose group is empty are left out.
Examples:
    >>> import evaluate
    >>> ba = evaluate.load("metrics/failbench_ba")
    >>> r = ba.compute(predictions=[0, 0, 1, 0], references=[0, 1, 1, 0],
    ...                subsets=["robofac", "robofac", "robofac", "reflect"])
    >>> round(r["ba_robofac"], 3), r["failure_recall_reflect"], round(r["micro_ba"], 3)
    (0.75, 1.0, 0.75)
"""


#: The words a prediction or a label may be given as, and the number each one is scored as.
WORDS = {"failure": 0, "success": 1, "invalid": -1}
_EXPECTED = {
    "predictions": "0 / 'failure', 1 / 'success' or -1 / 'invalid'",
    "references": "0 / 'failure' or 1 / 'success'",
}


def as_numbers(values, name: str) -> list:
    """Numbers as given; the words (and digit strings such as "1") as their numbers; anything
    else a ValueError that names the position and what is expected."""
    out = []
    for i, value in enumerate(values):
        if isinstance(value, str):
            text = value.strip().lower()
            if text in WORDS and not (name == "references" and text == "invalid"):
                value = WORDS[text]
            elif text.lstrip("-").isdigit() and len(text) < 4:
                value = int(text)
            else:
                raise ValueError(f"{name}[{i}] = {value[:40]!r}: expected {_EXPECTED[name]}")
        out.append(value)
    return out


def _refuse_empty(predictions, references, kwargs) -> None:
    """Empty lists (of any length mismatch too) checked by the scorer's own input rule."""
    subsets = kwargs.get("subsets")
    given = [v for v in (predictions, references, subsets) if v is not None]
    if given and any(len(v) == 0 for v in given):
        validate_inputs(predictions or [], references or [], subsets or [])


def _features(kind: str) -> datasets.Features:
    return datasets.Features(
        {
            "predictions": datasets.Value(kind),
            "references": datasets.Value(kind),
            "subsets": datasets.Value("string"),
        }
    )


@evaluate.utils.file_utils.add_start_docstrings(_DESCRIPTION, _KWARGS_DESCRIPTION)
class FailbenchBA(evaluate.Metric):
    """FailBench balanced accuracy (per subset, macro, micro, real and sim macros)."""

    def _info(self):
        return evaluate.MetricInfo(
            module_type="metric",
            description=_DESCRIPTION,
            citation=_CITATION,
            inputs_description=_KWARGS_DESCRIPTION,
            # Numbers first; words ("success") are the second format evaluate tries.
            features=[_features("int32"), _features("string")],
            homepage="https://metric-ai-lab.github.io/failbench/",
            reference_urls=["https://metric-ai-lab.github.io/failbench/"],
        )

    def compute(self, *, predictions=None, references=None, **kwargs):
        """evaluate's ``compute``; empty lists are the scorer's clear ValueError ("empty
        input"), not the IndexError evaluate gives while guessing the features from them."""
        _refuse_empty(predictions, references, kwargs)
        return super().compute(predictions=predictions, references=references, **kwargs)

    def add_batch(self, *, predictions=None, references=None, **kwargs):
        """evaluate's ``add_batch``, with the same check of empty lists as :meth:`compute`."""
        _refuse_empty(predictions, references, kwargs)
        return super().add_batch(predictions=predictions, references=references, **kwargs)

    def _compute(
        self,
        predictions,
        references,
        subsets,
        invalid=INVALID_DEFAULT,
        bootstrap=0,
        seed=0,
        confidence=0.95,
    ):
        return score(
            as_numbers(predictions, "predictions"),
            as_numbers(references, "references"),
            subsets,
            invalid=invalid,
            bootstrap=bootstrap,
            seed=seed,
            confidence=confidence,
        )

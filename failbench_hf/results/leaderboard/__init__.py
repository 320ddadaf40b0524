"""The leaderboard: submissions made, validated, scored against one reference, ranked, published.

* :mod:`.submission`: the submission format, ``failbench submit`` (:func:`make_submission`) and
  ``failbench validate`` (:func:`validate_submission`);
* :mod:`.reference`: the one dataset every score is computed on (:func:`leaderboard_reference`)
  and how it is named;
* :mod:`.board`: ``failbench leaderboard`` (:func:`build_leaderboard`), each submission scored
  with bootstrap CIs beside the paper's published panel;
* :mod:`.files`: the board's json/csv/md/html files and ``eval_results/``;
* :mod:`.hub_forms`: the Hub's ``eval.yaml`` and ``.eval_results`` forms of a score;
"""

from .board import build_leaderboard, reported_panel, score_submission
from .files import Leaderboard, write_eval_results, write_leaderboard
from .reference import leaderboard_reference
from .submission import SubmissionError, Validation, make_submission, validate_submission

__all__ = [
    "Leaderboard",
    "SubmissionError",
    "Validation",
    "build_leaderboard",
    "leaderboard_reference",
    "make_submission",
    "reported_panel",
    "score_submission",
    "validate_submission",
    "write_eval_results",
    "write_leaderboard",
]

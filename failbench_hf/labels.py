"""Kept for one release: ``failbench_hf.labels`` is :mod:`failbench_hf.eval.join` under its old name.

The join of answers to the dataset's labels moved to ``eval/join.py`` (and reading answers to
``eval/predictions.py``). This module replaces itself with that one, so ``labels.Reference``,
private names and ``monkeypatch.setattr(labels, ...)`` act on the real module (tests,
``upload_scripts/push_submission.py``).
"""

import sys

from .eval import join

sys.modules[__name__] = join

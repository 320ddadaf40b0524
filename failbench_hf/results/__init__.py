"""Readers of finished runs: scores, analyses, reports, the leaderboard and the browser.

Everything here reads a run folder (or a submission) and the dataset's labels, and never calls a
model: nothing under ``results/`` imports the eval loop (``eval/runner.py``) or the backends
(``tests/test_import_graph.py`` holds it to that).

* :mod:`.analysis`: agreement, paired comparisons, ensembles, reweighting, rank correlation;
* :mod:`.report`: ``failbench report``, the HTML/Markdown report of one or more runs;
* :mod:`.submission`: the submission format, ``failbench submit`` and ``failbench validate``;
* :mod:`.reference`: the one dataset every leaderboard score is computed on, and its name;
* :mod:`.leaderboard`: ``failbench leaderboard``, submissions scored and ranked;
* :mod:`.board_files`: the board's json/csv/md/html files and ``eval_results/``;
* :mod:`.hub_forms`: the Hub's ``eval.yaml`` and ``.eval_results`` forms of a score;
* :mod:`.browse`: ``failbench browse``, the static sample browser.
"""

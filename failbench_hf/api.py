"""The package's entry points, importable from ``failbench_hf``: evaluate, score, judge, load a task.

Each is one call with the command line's options as keyword arguments (as
``lm_eval.simple_evaluate`` and ``inspect_ai.eval`` take theirs), and does what its command does:

* :func:`evaluate` is ``failbench eval``: a detector over a task's samples into a resumable run
  folder (:func:`failbench_hf.eval.runner.run_eval`; ``**options`` are the fields of
  :class:`~failbench_hf.eval.runner.RunOptions`);
* :func:`score` is ``failbench score --json``: a run folder or predictions file scored against
  the dataset's labels (:func:`failbench_hf.eval.join.score_path`), with what it covers;
* :func:`judge_episodes` is ``failbench judge``: a detector on your own episodes, success rates
  corrected by its measured error (:func:`failbench_hf.judge.judge`; ``**options`` are the
  fields of :class:`~failbench_hf.judge.JudgeOptions`);
* :func:`load_task` reads a task by name or YAML path (:func:`failbench_hf.eval.tasks.load_task`).

``import failbench_hf`` stays cheap: each function imports what it runs when it is called.
Each lets ``dataset="mini"`` name the embedded dataset (:mod:`failbench_hf.named_datasets`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .eval.runner import RunSummary
    from .eval.tasks import TaskConfig
    from .judge import JudgeResult


def evaluate(task: Any, detector: Any, out: str | Path, **options: Any) -> RunSummary:
    """Run ``detector`` (a name, a YAML path or a loaded config) on ``task``'s samples into the
    run folder ``out``; rerun the same call to resume. ``options``: ``dataset``, ``model_args``,
    ``limit``, ``shard``, ``concurrency``, ... (:class:`~failbench_hf.eval.runner.RunOptions`).
    ``summary.results`` is the run's ``results.json``; ``summary.exit_code`` is 1 while any
    sample is pending."""
    from .eval.runner import RunOptions, run_eval
    from .named_datasets import register

    register()
    return run_eval(RunOptions(task=task, detector=detector, out=Path(out), **options))


def score(predictions: str | Path, **options: Any) -> dict[str, Any]:
    """The scores of a run folder or predictions file against the dataset's labels, with their
    ``coverage`` (n scored of n expected, per subset): what ``failbench score --json`` prints.
    ``options``: ``dataset`` and ``task`` (default: the run's own), ``invalid``, ``bootstrap``,
    ``seed`` (:func:`failbench_hf.eval.join.score_path`)."""
    from .eval.join import results_with_coverage, score_path
    from .named_datasets import register

    register()
    results, joined = score_path(predictions, **options)
    return results_with_coverage(results, joined)


def judge_episodes(
    inputs: str | Path | list[str | Path], detector: Any, out: str | Path, **options: Any
) -> JudgeResult:
    """Run ``detector`` on your episodes (LeRobot datasets or tables) into ``out`` and estimate
    each policy's success rate, corrected by the detector's error measured on FailBench
    (``calibrate_on``). ``options``: the fields of :class:`~failbench_hf.judge.JudgeOptions`
    and of the run's :class:`~failbench_hf.eval.runner.RunOptions` (``task``, default
    ``failbench``; ``model_args``, ``limit``, ``shard``, ``progress``, ...), each to its own."""
    import dataclasses

    from .eval.runner import RunOptions
    from .judge import JudgeOptions, judge
    from .named_datasets import register

    register()
    paths = [inputs] if isinstance(inputs, str | Path) else list(inputs)
    run_fields = {f.name for f in dataclasses.fields(RunOptions)}
    run = {k: options.pop(k) for k in list(options) if k in run_fields}
    run.setdefault("task", "failbench")
    return judge(
        JudgeOptions(
            inputs=[str(p) for p in paths],
            run=RunOptions(detector=detector, out=Path(out), **run),
            **options,
        )
    )


def load_task(name_or_path: str | Path) -> TaskConfig:
    """A task by name (``failbench``, ``failbench_phail``, ...) or YAML path, validated."""
    from .eval.tasks import load_task as load

    return load(name_or_path)

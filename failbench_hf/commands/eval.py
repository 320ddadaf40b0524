"""``failbench eval``: run (or resume) one detector on one task into a run directory.

TASK and DETECTOR are names of bundled YAMLs (``failbench``, ``failbench_rh20t``, ...;
``gemini-3-flash``, ``always-failure``, ``openai-generic``, ...) or paths to YAML files.
``--model-args k=v,...`` overrides detector fields (lm-eval convention). A rerun of the same
command skips finished samples and retries failed requests; the exit status is 1 while any
sample is pending. The runner's flags and the way it is run are shared with ``failbench judge``
(:mod:`._runner`).
"""

from __future__ import annotations

import argparse

from ._runner import add_run_arguments, report_run, run_guarded, run_options

HELP = "evaluate a detector on a task (resumable; writes predictions, results and a table)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", required=True, help="task name (bundled) or path to a task YAML")
    parser.add_argument(
        "--detector", required=True, help="detector name (bundled) or path to a detector YAML"
    )
    parser.add_argument(
        "--dataset",
        default=None,
        metavar="DIR|REPO|mini",
        help="dataset folder, Hub id, or 'mini' (the embedded default); default: the task's",
    )
    parser.add_argument("--out", required=True, metavar="RUN", help="run directory")
    add_run_arguments(parser)


def resume_command(args: argparse.Namespace) -> str:
    """The command that resumes this run, credentials in ``--model-args`` left out."""
    import shlex

    from ..eval.secrets import is_secret_key

    words = ["failbench", "eval", "--task", args.task, "--detector", args.detector]
    if args.model_args:
        parts = []
        for part in str(args.model_args).split(","):
            key, sep, _ = part.partition("=")
            parts.append(f"{key}=..." if sep and is_secret_key(key.strip()) else part)
        words += ["--model-args", ",".join(parts)]
    for flag, value in (
        ("--dataset", args.dataset),
        ("--limit", args.limit),
        ("--shard", args.shard),
        ("--concurrency", args.concurrency),
        ("--prefetch", args.prefetch),
    ):
        if value is not None:
            words += [flag, str(value)]
    words += ["--out", str(args.out)]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    from ..eval.runner import run_eval

    code, summary = run_guarded(
        "eval",
        lambda: run_eval(run_options(args, dataset=args.dataset)),
        lambda _s: f"Resume with:\n  {resume_command(args)}",
    )
    return code if code is not None else report_run("eval", summary)

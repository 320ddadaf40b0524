"""What ``failbench eval`` and ``failbench judge`` share: the run's options, and one way to run.

Both run :func:`failbench_hf.eval.runner.run_eval` (the judge with the user's episodes as its
dataset), so both take its options by the same flags with the same defaults
(:func:`add_run_arguments`, :func:`run_options`: the defaults are
:class:`~failbench_hf.eval.runner.RunOptions`' own), and both run it the same way
(:func:`run_guarded`): Python's SIGINT handler restored for the run when the process was
started with SIGINT ignored, an interrupted run told how to resume, every expected error one
line with its credentials masked, and the samples left pending named.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import MISSING, fields
from typing import Any


def _defaults() -> dict[str, Any]:
    from ..eval.runner import RunOptions

    return {f.name: f.default for f in fields(RunOptions) if f.default is not MISSING}


def add_run_arguments(parser: argparse.ArgumentParser, items: str = "samples") -> None:
    """The runner's flags: --model-args, --limit, --shard, --concurrency and the prefetch."""
    defaults = _defaults()
    parser.add_argument(
        "--model-args",
        default=None,
        metavar="K=V,...",
        help="override detector fields: model, base_url, generation.<key>, backend options",
    )
    parser.add_argument("--limit", type=int, default=None, metavar="N", help=f"first N {items}")
    parser.add_argument(
        "--shard",
        default=None,
        metavar="I/N",
        help=f"run shard I of N of the {items} (0-based, split by id hash) into --out itself;"
        " default RANK/WORLD_SIZE, each rank into --out/shard-I-of-N",
    )
    parser.add_argument(
        "--concurrency",
        type=int,
        default=None,
        metavar="N",
        help="parallel model calls (API backends' concurrency; else batches in flight)",
    )
    parser.add_argument(
        "--prefetch", type=int, default=None, metavar="N", help=f"{items} decoded ahead (at most)"
    )
    mb = defaults["prefetch_mb"]
    parser.add_argument(
        "--prefetch-mb",
        type=float,
        default=mb,
        metavar="MB",
        help=f"decoded media held ahead of the model, in MiB (default {mb:g}; 0: no byte bound)",
    )
    workers = defaults["prefetch_workers"]
    parser.add_argument(
        "--prefetch-workers",
        type=int,
        default=workers,
        metavar="N",
        help=f"threads decoding media ahead of the model (default {workers})",
    )
    parser.add_argument(
        "--prepare-processes",
        type=int,
        default=None,
        metavar="N",
        help="worker processes preparing the samples (decode and image encoding) of an API"
        " backend that sends frames as images; 0: on threads (default: one a core for a run"
        " of 64 samples or more, where the platform can fork)",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def run_options(args: argparse.Namespace, **given: Any) -> Any:
    """The :class:`~failbench_hf.eval.runner.RunOptions` of the parsed flags (and ``given``)."""
    from ..eval.dataset import parse_shard
    from ..eval.runner import RunOptions
    from ..eval.tasks import parse_model_args

    return RunOptions(
        task=args.task,
        detector=args.detector,
        out=args.out,
        model_args=parse_model_args(args.model_args),
        limit=args.limit,
        shard=parse_shard(args.shard),
        concurrency=args.concurrency,
        prefetch_depth=args.prefetch,
        prefetch_workers=max(1, args.prefetch_workers),
        prefetch_mb=args.prefetch_mb if args.prefetch_mb and args.prefetch_mb > 0 else None,
        prepare_processes=args.prepare_processes,
        progress=not args.no_progress,
        **given,
    )


def run_guarded(
    command: str,
    start: Callable[[], Any],
    resume: Callable[[Any], str],
    items: str = "samples",
) -> tuple[int | None, Any]:
    """Call ``start()`` (which runs the runner) as ``failbench <command>``; returns ``(None,
    its result)``, or ``(130, None)`` once an interruption is told with how to resume.

    ``resume(summary)`` says how to continue an interrupted run. Any other error goes up to the
    command line's one exit rule (:func:`failbench_hf.cli.exit_code`), which prints it in one
    line with its credentials masked.
    """
    from ..eval.runner import RunInterrupted

    # Started with SIGINT ignored (a background job of a non-interactive shell, `nohup cmd &`,
    # CI), Ctrl-C / `kill -INT` would do nothing and the run could only be killed, without its
    # resume message. Restore Python's handler for this run, and put the inherited one back.
    inherited = signal.getsignal(signal.SIGINT)
    restore = inherited is signal.SIG_IGN and threading.current_thread() is threading.main_thread()
    if restore:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return None, start()
    except RunInterrupted as stop:
        s = stop.summary
        print(
            f"\nfailbench {command}: interrupted; {s.n_done_before + s.n_new} of {s.n_selected}"
            f" {items} done ({s.n_new} this run), saved in {s.out / 'predictions.jsonl'}."
            f" {resume(s)}",
            file=sys.stderr,
        )
        return 130, None
    except KeyboardInterrupt:
        print(
            f"\nfailbench {command}: interrupted before any {items[:-1]} was asked", file=sys.stderr
        )
        return 130, None
    finally:
        if restore:
            signal.signal(signal.SIGINT, inherited)


def report_run(command: str, summary: Any, items: str = "samples", verb: str = "done") -> int:
    """Print what a finished run did and what it left pending; returns its exit code."""
    from ..eval.rundir import FAILURES_FILE

    print(
        f"{summary.out}: {summary.n_done_before + summary.n_new} of {summary.n_selected} {items}"
        f" {verb} ({summary.n_new} new this run)"
    )
    if summary.pending:
        print(
            f"failbench {command}: {summary.pending} {items[:-1]}(s) pending ({summary.n_failed}"
            f" failed this run, see {summary.out / FAILURES_FILE}); rerun the same command to"
            " retry them",
            file=sys.stderr,
        )
        for f in summary.failures[:5]:
            print(f"  {f['sample_id']} [{f['stage']}]: {f['error'][:200]}", file=sys.stderr)
    return summary.exit_code

"""``failbench judge``: a FailBench-tested detector run on the user's own robot episodes.

The user's episodes (a LeRobot dataset, a Hub id of one, or a table of videos; :mod:`.inputs`)
are written as a dataset folder in FailBench's row schema whose videos are references to the
user's files (:mod:`.episodes`), and run through the runner of
``failbench eval`` (:func:`failbench_hf.eval.runner.run_eval`) under the task's exact protocol:
its frames per view, the detector's own prompt, decoding and parser, its transforms. The runner
gives the rest unchanged: resume, the run lock, failed requests never recorded as answers,
``--concurrency``, ``--shard`` and accelerate ranks. The only difference from an eval is the
end: instead of FailBench's score (the episodes are in no FailBench subset, and may have no
label) the runner hands its records to :func:`.summary.summarize`, which writes the episode
table and the per-policy and per-task success rates, corrected for the detector's error
measured on FailBench (:mod:`.correction`).

From Python::

    from failbench_hf.eval.runner import RunOptions
    from failbench_hf.judge import JudgeOptions, judge
    result = judge(JudgeOptions(inputs=["path/to/lerobot_dataset"],
                                run=RunOptions(task="failbench", detector="gpt-4o",
                                               out="runs/judged"),
                                calibrate_on="runs/gpt-4o-failbench",
                                subsets=["phail", "roboarena"]))
    result.summary["by_policy"]
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..eval.rundir import JUDGE_SUMMARY, read_run_json, refuse_foreign_out
from .correction import (
    DEFAULT_BOOTSTRAP,
    Calibration,
    CalibrationError,
    CalibrationUsageError,
    calibration_from_runs,
    judged_protocol,
)
from .inputs import USER_SUBSET, Episode, JudgeInputError, parse_camera_map
from .summary import summarize
from .task import is_judged_run, judged_task

if TYPE_CHECKING:  # the loop is imported when a run starts, not by readers of finished runs
    from ..eval.runner import RunOptions

__all__ = [
    "USER_SUBSET",
    "CalibrationError",
    "JudgeInputError",
    "JudgeOptions",
    "JudgeResult",
    "judge",
    "is_judged_run",
    "judged_task",
    "read_episodes",
]


@dataclass
class JudgeOptions:
    """One ``failbench judge`` invocation: the run's options as ``failbench eval`` takes them
    (:class:`~failbench_hf.eval.runner.RunOptions`: task, detector, out, model_args, limit,
    shard, concurrency, prefetch, progress; its ``dataset`` and ``finish`` are the judge's
    own), and the judge's (the CLI's options, by the same names)."""

    inputs: Sequence[str]
    run: RunOptions
    cameras: Sequence[str] = ()
    policy: str | None = None
    policy_column: str | None = None
    label_column: str | None = None
    label_rule: str | None = None  # "any" (LeRobot's, the default) or "last"; frame features
    instructions: Sequence[str] = ()  # --instruction TASK=TEXT
    instructions_file: str | None = None  # --instructions FILE
    revision: str | None = None
    # A run, or several pooled (FailBench runs and judged runs with labels).
    calibrate_on: str | Sequence[str] | None = None
    subsets: Sequence[str] | None = None
    bootstrap: int = DEFAULT_BOOTSTRAP


@dataclass
class JudgeResult:
    run: Any  # the runner's RunSummary
    calibration: Calibration | None
    dataset: Path
    text: str = ""

    @property
    def summary(self) -> dict[str, Any]:
        return read_run_json(Path(self.run.out), JUDGE_SUMMARY) or {}


def read_episodes(
    inputs: Sequence[str],
    *,
    policy: str | None = None,
    policy_column: str | None = None,
    label_column: str | None = None,
    label_rule: str | None = None,
    revision: str | None = None,
    instructions: Mapping[str, str] | None = None,
) -> list[Episode]:
    """Every episode of ``inputs``: LeRobot dataset folders, ``lerobot-eval`` output folders,
    Hub ids of LeRobot datasets, or tables (.csv, .json, .jsonl, .parquet) of episodes; each
    task's instruction from ``instructions`` where given (:mod:`.instructions`)."""
    from ..sources.lerobot import file_kind
    from .instructions import apply_instructions
    from .lerobot import is_lerobot_folder, read_lerobot, resolve_hub
    from .lerobot_eval import is_lerobot_eval_folder, read_lerobot_eval
    from .tables import read_table_episodes

    if not inputs:
        raise JudgeInputError("give at least one LeRobot dataset (folder or Hub id) or table")
    episodes: list[Episode] = []
    for spec in inputs:
        path = Path(spec).expanduser()
        kind = file_kind(path)
        if kind == "a folder":
            if is_lerobot_folder(path):
                got = read_lerobot(
                    path,
                    policy=policy,
                    policy_column=policy_column,
                    label_column=label_column,
                    label_rule=label_rule,
                )
                root = path
            elif is_lerobot_eval_folder(path):
                # Its labels are its successes: --label-column/--label-rule are for the
                # LeRobot datasets and tables judged beside it.
                got = read_lerobot_eval(path, policy=policy, note=note)
                root = path
            else:
                raise JudgeInputError(
                    f"{path}: neither a LeRobot dataset (meta/info.json) nor a lerobot-eval"
                    " output (eval_info.json); give one of those, a Hub id or a"
                    " .csv/.json/.jsonl/.parquet table of episodes"
                )
        elif kind is None:
            got = read_table_episodes(
                path,
                policy_column=policy_column or "policy",
                label_column=label_column or "label",
            )
            if policy:
                for e in got:
                    e.policy = e.policy or policy
            root = path.parent
        elif kind != "missing":
            raise JudgeInputError(f"{path}: is {kind}, not a dataset folder or a table")
        else:
            folder, source = resolve_hub(spec, revision)
            got = read_lerobot(
                folder,
                source=source,
                policy=policy or spec.rsplit("/", 1)[-1],
                policy_column=policy_column,
                label_column=label_column,
                label_rule=label_rule,
                name=spec.rsplit("/", 1)[-1],
            )
            root = folder
        for e in got:  # where the runner may read the episode's videos
            e.root = e.root or root
        episodes += got
    apply_instructions(episodes, instructions or {})
    return episodes


def judge(opts: JudgeOptions) -> JudgeResult:
    """Judge the episodes of ``opts.inputs`` with ``opts.run.detector`` into ``opts.run.out``.

    Everything that can refuse the run is settled before a request: the task, the calibration
    run and subsets, every episode's cameras and videos; the runner then checks the run folder
    (its lock, config and saved records) before it writes.
    """
    from tqdm.auto import tqdm

    from ..eval.dataset import in_shard, shard_from_env
    from ..eval.runner import run_eval
    from ..eval.tasks import TaskConfig, load_task
    from ..resources import cache_root
    from .episodes import episode_rows, folder_key, origin_key, reference_roots, write_dataset

    run = opts.run
    if run.dataset is not None or run.finish is not None:
        raise JudgeInputError(
            "the judge sets the run's dataset and finish step itself; leave them unset"
        )
    # Before anything is read: a run folder holds the run's own files only (not the user's
    # table, not a LeRobot dataset, not a judge.txt of their own).
    refuse_foreign_out(run.out, opts.inputs)
    task = run.task if isinstance(run.task, TaskConfig) else load_task(run.task)
    calibration = None
    if opts.calibrate_on:
        calibration = calibration_from_runs(
            opts.calibrate_on, opts.subsets, judged_protocol(task, run.detector, run.model_args)
        )
    elif opts.subsets:
        raise CalibrationUsageError(
            "--subsets names the calibration subsets: give --calibrate-on RUN"
        )
    cameras = parse_camera_map(opts.cameras)
    from .instructions import parse_instructions

    episodes = read_episodes(
        opts.inputs,
        policy=opts.policy,
        policy_column=opts.policy_column,
        label_column=opts.label_column,
        label_rule=opts.label_rule,
        revision=opts.revision,
        instructions=parse_instructions(opts.instructions, opts.instructions_file),
    )
    from .inputs import check_unique

    check_unique(episodes)
    # Each shard (or rank) writes its own episodes only; the runner selects the same ones.
    shard = run.shard or shard_from_env()
    if not any(in_shard(e.episode_id, shard) for e in episodes):
        raise JudgeInputError(f"shard {shard}: none of the {len(episodes)} episodes falls in it")

    def bar(items):
        return tqdm(
            items,
            total=len(episodes),
            unit="episode",
            desc="index episodes",
            disable=not run.progress,
        )

    # Every episode's row (its references' frame counts and digests, demuxed, not decoded):
    # the whole input's key is what the shards of one run share.
    rows = episode_rows(episodes, cameras, bar if run.progress else None)
    mine = [r for r in rows if in_shard(r["sample_id"], shard)]
    folder = write_dataset(
        mine,
        task.split,
        cache_root() / "judge",
        input_key=folder_key(rows, task.split),
        origin=origin_key(episodes, cameras, task.split),
        roots=reference_roots(episodes),
    )
    title = f"failbench judge: {len(episodes)} episode(s) of {', '.join(map(str, opts.inputs))}"
    texts: list[str] = []

    def finish(out: Path, records: list, data: Any) -> str:
        n = len(data.sample_ids)
        expected = n if run.limit is None else min(n, max(0, run.limit))
        head = title
        if len(records) < expected:
            # As `failbench eval` heads a run short of its selection: the rates cover only
            # the episodes answered so far.
            head = f"INCOMPLETE ({len(records)} of {expected} episodes judged): {title}"
        text = summarize(
            out,
            records,
            data,
            calibration,
            bootstrap=opts.bootstrap,
            title=f"{head}\nrun: {out}",
            n_expected=expected,
        )
        texts.append(text)
        return text

    summary = run_eval(
        replace(
            run,
            task=judged_task(task),
            model_args=dict(run.model_args),
            dataset=str(folder),
            finish=finish,
            merge_command="failbench judge --merge",
            reference_roots=reference_roots(episodes),
        )
    )
    return JudgeResult(summary, calibration, folder, texts[-1] if texts else "")


def note(message: str) -> None:
    print(f"note: {message}", file=sys.stderr)

"""``failbench judge``: run a FailBench-tested detector on your own robot episodes.

INPUT is a LeRobot dataset (a folder, or a Hub id downloaded at a resolved commit), a
``lerobot-eval`` output folder (``eval_info.json`` and ``videos/``), or a table (.csv, .json,
.jsonl, .parquet) with ``episode_id``, ``video.<camera>`` columns and optional ``instruction``,
``policy``, ``task``, ``label``; ``--instruction TASK=TEXT`` says what a task asks where the
input names tasks only. The detector runs under the task's protocol through the
same runner as ``failbench eval`` (resumable; a rerun of the same command finishes what is
pending). With ``--calibrate-on RUN --subsets a,b`` the per-policy success rates are corrected
for the detector's error measured on those FailBench subsets of RUN (Rogan-Gladen).
"""

from __future__ import annotations

import argparse

from ._runner import add_run_arguments, report_run, run_guarded, run_options

HELP = "judge your own robot episodes (LeRobot or a table) with a FailBench-tested detector"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help="LeRobot folder, lerobot-eval output folder, Hub id or episode table",
    )
    parser.add_argument(
        "--detector", default=None, help="detector name (bundled) or YAML path (required to judge)"
    )
    parser.add_argument("--out", required=True, metavar="RUN", help="run directory")
    parser.add_argument(
        "--task", default="failbench", help="task whose protocol is used (default: failbench)"
    )
    parser.add_argument(
        "--camera",
        action="append",
        default=[],
        metavar="KEY=ROLE",
        help="map a camera to a view role (fixed, wrist or skip); repeat per camera. Default:"
        " by the camera's name (wrist/hand/gripper -> wrist, else fixed)",
    )
    parser.add_argument("--policy", default=None, help="policy name for inputs that give none")
    parser.add_argument(
        "--policy-column", default=None, help="episode column naming the policy (LeRobot)"
    )
    parser.add_argument(
        "--label-column",
        default=None,
        help="episode column or frame feature holding the outcome (e.g. next.success)",
    )
    parser.add_argument(
        "--label-rule",
        choices=("any", "last"),
        default=None,
        help="a frame feature's episode label: true on any frame (default, as lerobot-eval"
        " counts success) or on the last frame",
    )
    parser.add_argument(
        "--instruction",
        action="append",
        default=[],
        metavar="TASK=TEXT",
        help="what TASK asks the robot, for inputs that name tasks only (lerobot-eval, a table"
        " with a task column); repeat per task",
    )
    parser.add_argument(
        "--instructions",
        default=None,
        metavar="FILE",
        help="task -> instruction: a JSON object, or a CSV with columns task,instruction",
    )
    parser.add_argument("--revision", default=None, help="Hub revision of a Hub id INPUT")
    parser.add_argument(
        "--calibrate-on",
        action="append",
        default=None,
        metavar="RUN",
        help="the same detector's FailBench run, or a judged run with labels (your sim evals);"
        " repeat to pool. A run of another detector, model, prompt, parser or frame protocol is"
        " refused",
    )
    parser.add_argument(
        "--subsets",
        default=None,
        metavar="A,B",
        help="FailBench subsets closest to your data, for the calibration (default: all in RUN)",
    )
    from ..judge.correction import DEFAULT_BOOTSTRAP

    parser.add_argument(
        "--bootstrap",
        type=int,
        default=DEFAULT_BOOTSTRAP,
        metavar="B",
        help=f"bootstrap resamples (default {DEFAULT_BOOTSTRAP})",
    )
    add_run_arguments(parser, items="episodes")
    parser.add_argument(
        "--merge",
        action="store_true",
        help="merge the judged shard folders INPUT... into --out instead of judging",
    )


def run(args: argparse.Namespace) -> int:
    from ..judge import JudgeOptions, judge
    from ..judge.merge import merge_judged
    from ..usage import UsageError

    subsets = [s for s in (args.subsets or "").split(",") if s.strip()] or None
    if args.merge:
        code, text = run_guarded(
            "judge",
            lambda: merge_judged(args.inputs, args.out, args.calibrate_on, subsets, args.bootstrap),
            lambda _s: "",
            items="episodes",
        )
        if code is None:
            print(text)
        return code or 0
    if not args.detector:
        raise UsageError("--detector is required (except with --merge)")
    code, result = run_guarded(
        "judge",
        lambda: judge(
            JudgeOptions(
                inputs=args.inputs,
                run=run_options(args),
                cameras=args.camera,
                policy=args.policy,
                policy_column=args.policy_column,
                label_column=args.label_column,
                label_rule=args.label_rule,
                instructions=args.instruction,
                instructions_file=args.instructions,
                revision=args.revision,
                calibrate_on=args.calibrate_on,
                subsets=subsets,
                bootstrap=max(1, args.bootstrap),
            )
        ),
        lambda _s: "Rerun the same command to continue.",
        items="episodes",
    )
    return code if code is not None else report_run("judge", result.run, "episodes", "judged")

"""``failbench submit RUN --out DIR --model ORG/NAME``: a leaderboard submission from a run.

Writes ``DIR/predictions.jsonl`` (sample_id, prediction, the raw answer; no labels) and
``DIR/metadata.yaml`` (model and revision, type, weights, params, the detector YAML as run, the
task, the dataset id, revision and fingerprint, the package version, the date). The run must
cover every sample of its dataset, with no problem: ``failbench validate`` checks the same.
"""

from __future__ import annotations

import argparse
import shlex

HELP = "write a leaderboard submission (predictions without labels + metadata) from a run"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..results.leaderboard.submission import MODEL_TYPES, WEIGHTS

    parser.add_argument("run", metavar="RUN", help="a finished run directory")
    parser.add_argument("--out", required=True, metavar="DIR", help="the submission folder")
    parser.add_argument("--model", required=True, metavar="ORG/NAME", help="the model's Hub id")
    parser.add_argument("--revision", default=None, help="the model's commit or tag")
    parser.add_argument("--type", dest="model_type", choices=MODEL_TYPES, default="general")
    parser.add_argument("--weights", choices=WEIGHTS, default="open")
    parser.add_argument("--params", default=None, metavar="N", help="parameter count, e.g. 8B")
    parser.add_argument(
        "--dataset", default=None, metavar="D", help="the dataset (default: the run's own)"
    )


def run(args: argparse.Namespace) -> int:
    from ..results.leaderboard.submission import make_submission

    out = make_submission(
        args.run,
        args.out,
        model=args.model,
        revision=args.revision,
        model_type=args.model_type,
        weights=args.weights,
        params=args.params,
        dataset=args.dataset,
    )
    print(f"submission written to {out} (check it with: {_validate_command(args, out)})")
    return 0


def _validate_command(args: argparse.Namespace, out: object) -> str:
    """The ``failbench validate`` that passes on this submission: validate opens only ``mini``
    or a Hub id from the metadata (never a path written in it), so a local build is named."""
    from pathlib import Path

    from ..eval.join import run_context
    from ..results.leaderboard.reference import is_hub_dataset

    folder = Path(args.run) if Path(args.run).is_dir() else Path(args.run).parent
    context = run_context(folder)
    dataset = args.dataset or (context.dataset if context else None)
    words = ["failbench", "validate", str(out)]
    if dataset and dataset != "mini" and not is_hub_dataset(dataset):
        words += ["--dataset", str(dataset)]
    return shlex.join(words)

"""What the analysis commands share: runs given on the command line, joined to their dataset.

Each run is joined by :func:`failbench_hf.eval.join.join_path` (the dataset's labels; a run whose
answers have problems is refused), named as the report and browser name it (folder: detector / task), and said to be
incomplete on stderr when it is, since an analysis of a partial run covers less than it seems.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..eval.join import Joined, check_joined, join_path


def add_dataset_argument(
    parser: argparse.ArgumentParser, default: str = "each run's own (config.json)"
) -> None:
    """``--dataset D``: the dataset whose labels every command that scores joins to."""
    parser.add_argument(
        "--dataset",
        default=None,
        metavar="D",
        help=f"the dataset whose labels are used (mini, a directory or a Hub id); default: {default}",
    )


def add_bootstrap_arguments(parser: argparse.ArgumentParser, default: int, what: str = "") -> None:
    """``--bootstrap N`` and ``--seed S``: the resamples of ``scoring.score``'s 95% CIs."""
    parser.add_argument(
        "--bootstrap",
        type=int,
        default=default,
        metavar="N",
        help=f"bootstrap resamples for the 95%% CIs{what} (0 = none; default {default})",
    )
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed")


def run_name(path: Path) -> str:
    """The run's name as the report and the browser give it (``folder: detector / task``, or
    the folder alone without a run config), so one run has one name in every command."""
    from ..eval.dataset import RunError
    from ..eval.predictions import resolve_predictions_path
    from ..eval.runconfig import read_run_config, run_label

    try:
        file = resolve_predictions_path(path)
        config = read_run_config(file.parent, missing_ok=True)
    except (FileNotFoundError, RunError):
        # The join that follows names the problem; the name is only a label.
        return path.name
    return run_label(file, config)


def load_runs(paths: list[str], dataset: str | None) -> dict[str, Joined]:
    """``{name: Joined}`` in the order given; a JoinError on a run that cannot be trusted."""
    runs: dict[str, Joined] = {}
    for raw in paths:
        path = Path(raw)
        name = run_name(path)
        if name in runs:
            name = f"{name} [{raw}]"
        joined = join_path(path, dataset=dataset)
        check_joined(joined)  # raises, listing every problem
        if not joined.complete:
            print(f"note: {name}: incomplete; {joined.describe()}", file=sys.stderr)
        runs[name] = joined
    return runs


def dump(data: object) -> None:
    print(json.dumps(data, indent=2))


def fmt(value: float | None, digits: int = 3, signed: bool = False) -> str:
    if value is None:
        return "—"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"

"""``failbench score``: the paper's tables from a run's answers, scored on the dataset's labels.

The answers are joined to the dataset (the run's, from its ``config.json``, or ``--dataset``)
by :func:`failbench_hf.eval.join.join_path`: the labels scored are the dataset's, a label in the
file that disagrees is an error naming the samples, and so is an id the dataset does not hold.
The output says what it covers (n scored of N expected, subsets present); an incomplete run is
headed as such, gives no macro for a group that lacks a subset, and exits 1 unless
``--allow-partial``. Exit 2 is an input that cannot be scored at all.
"""

from __future__ import annotations

import argparse
import json
import sys

from ._runs import add_bootstrap_arguments, add_dataset_argument

HELP = "score a run directory or predictions.jsonl against the dataset's labels"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..scoring import INVALID_POLICIES

    parser.add_argument(
        "predictions",
        metavar="PREDICTIONS_OR_RUN",
        help="a run directory or a predictions .jsonl file",
    )
    add_dataset_argument(parser, "the run's own (config.json)")
    parser.add_argument(
        "--task",
        default=None,
        help="the task whose selection is expected (name or YAML); default: the run's own,"
        " else failbench (all subsets)",
    )
    parser.add_argument(
        "--subsets",
        default=None,
        metavar="A,B,...",
        help="score only these subsets of the task (comma-separated); the macros are over them"
        " (the paper's Guardian vs InternVL3-8B on eleven subsets)",
    )
    parser.add_argument(
        "--allow-partial",
        action="store_true",
        help="exit 0 on an incomplete run (the table is still headed as incomplete)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print the result dict as JSON instead of tables"
    )
    parser.add_argument(
        "--invalid",
        choices=INVALID_POLICIES,
        default=None,
        help="count unparseable answers as wrong, or drop them ('samples the model answered');"
        " default: the run's own task setting (metric.invalid in config.json), else wrong",
    )
    add_bootstrap_arguments(parser, 0)


def run(args: argparse.Namespace) -> int:
    from ..eval.join import counts_of, results_with_coverage, score_path
    from ..eval.predictions import resolve_predictions_path
    from ..tables import format_results_table

    path = resolve_predictions_path(args.predictions)
    results, joined = score_path(
        path,
        dataset=args.dataset,
        task=args.task,
        subsets=[x.strip() for x in args.subsets.split(",")] if args.subsets else None,
        invalid=args.invalid,
        bootstrap=args.bootstrap,
        seed=args.seed,
    )
    if args.json:
        print(json.dumps(results_with_coverage(results, joined), indent=2))
    else:
        state = "" if joined.complete else "INCOMPLETE: "
        title = f"{state}FailBench — {path}"
        print(format_results_table(results, title=title, counts=counts_of(joined)))
        print(joined.describe())
    if not joined.complete:
        if joined.torn_line is not None:
            print(
                f"failbench score: {path}:{joined.torn_line}: last line is incomplete"
                " (a write cut short); that sample is not scored",
                file=sys.stderr,
            )
        print(
            f"failbench score: incomplete: {joined.n_scored} of {joined.n_expected} expected"
            f" samples, subsets lacking: {', '.join(joined.subsets_lacking) or 'none'}"
            + ("" if args.allow_partial else " (exit 1; --allow-partial to accept)"),
            file=sys.stderr,
        )
        return 0 if args.allow_partial else 1
    return 0

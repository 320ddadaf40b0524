"""``failbench ensemble RUN... --vote majority --out RUN_OUT``: a run made of the runs' vote.

The new run directory holds ``predictions.jsonl`` (the vote per sample, each record listing the
members' answers), a ``config.json`` naming the members and the rule, and its score, made like
any run's (joined to the dataset's labels) and written as every run's results are
(:func:`failbench_hf.eval.rundir.write_results`): a vote that does not cover the task's
selection is headed INCOMPLETE and records its coverage. The rule is
:data:`failbench_hf.results.analysis.VOTE_RULE`. Only samples every member answered are voted on; how
many were left out is printed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._runs import add_dataset_argument, load_runs

HELP = "majority vote of several runs, written as a new run and scored"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN")
    parser.add_argument("--vote", choices=("majority",), default="majority", help="the rule")
    parser.add_argument("--out", required=True, metavar="RUN_OUT", help="the new run directory")
    add_dataset_argument(parser)


def run(args: argparse.Namespace) -> int:
    from ..eval.join import JoinError, join_path, run_context, score_joined
    from ..eval.predictions import PREDICTIONS_FILE, PredictionRecord, write_predictions
    from ..eval.runconfig import ensemble_config, write_config
    from ..eval.rundir import RunFolder, refuse_foreign_out, write_results
    from ..results.analysis import VOTE_RULE, ensemble

    out = Path(args.out)
    # Before anything is read: a new run folder, holding none of the runs voted on.
    refuse_foreign_out(out, args.runs)
    if (out / PREDICTIONS_FILE).exists():
        raise JoinError(f"{out}: already holds {PREDICTIONS_FILE}; choose a new --out")
    runs = load_runs(args.runs, args.dataset)
    ids, preds, left_out = ensemble(runs)
    if not ids:
        raise JoinError("the runs have no sample in common to vote on")
    first = next(iter(runs.values()))
    answers = [{a.sample_id: a.prediction for a in j.answers} for j in runs.values()]
    ref = first.reference
    records = [
        PredictionRecord(
            sample_id=sid,
            subset=ref.subset_of[sid],
            label=ref.label_of[sid],  # the dataset's
            prediction=pred,
            raw_output=f"majority vote: {pred}",
            extra={"votes": dict(zip(runs, (a[sid] for a in answers), strict=True))},
        )
        for sid, pred in zip(ids, preds, strict=True)
    ]
    first_path = Path(args.runs[0])
    context = run_context(first_path if first_path.is_dir() else first_path.parent)
    config = ensemble_config(
        task=context.config.task if context else {"name": ref.task_name, "config": None},
        detector={
            "name": f"{args.vote}-vote",
            "source": "failbench ensemble",
            "config": None,
            "members": list(runs),
            "member_paths": [str(Path(p).resolve()) for p in args.runs],
            "rule": VOTE_RULE,
        },
        dataset={"spec": ref.spec, "location": ref.location, "fingerprint": ref.fingerprint},
        shard=context.config.shard if context else None,
    )
    # The run lock, as eval and merge take it: no second writer while the vote is written.
    with RunFolder(out) as folder:
        if (out / PREDICTIONS_FILE).exists():
            raise JoinError(f"{out}: already holds {PREDICTIONS_FILE}; choose a new --out")
        folder.started = True
        write_config(out, config)
        write_predictions(out / PREDICTIONS_FILE, records)
        joined = join_path(out, dataset=args.dataset)
        results = score_joined(joined)
        title = f"{args.vote} vote of {', '.join(runs)} ({out})"
        # The table of an incomplete vote carries the coverage paragraph already.
        table = write_results(out, results, records, title, joined)
    print(table)
    if joined.complete:
        print(joined.describe())
    print(f"rule: {VOTE_RULE}")
    print(f"voted on {len(ids)} samples every run answered; {left_out} left out")
    return 0

"""Runs made in the test's own process: :func:`run`, the real runner on any dataset, and runs on
the embedded mini dataset with the baseline detectors, for tests of what is scored.

The mini runs are made by the real runner (``failbench_hf.eval.runner.run_eval``) on ``--dataset
mini`` with the bundled ``always-failure`` / ``always-success`` / ``random`` detectors, so the
answers, ids and labels are what a user's run would hold; tests then tamper with copies.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from failbench_hf.eval.runner import RunOptions, RunSummary, run_eval


def run(
    dataset: str | Path,
    out: Path,
    detector: str = "always-failure",
    task: str = "failbench",
    **options,
) -> RunSummary:
    """The real runner in this process, quiet: ``detector`` on ``task``'s samples of
    ``dataset`` into ``out`` (``options``: any other RunOptions field)."""
    options.setdefault("progress", False)
    options.setdefault("print_table", False)
    return run_eval(
        RunOptions(task=task, detector=detector, out=out, dataset=str(dataset), **options)
    )


def make_run(out: Path, detector: str = "random", task: str = "failbench_mini", **model_args):
    """Evaluate ``detector`` on mini into ``out``; returns ``out``."""
    summary = run("mini", out, detector, task, model_args=model_args)
    assert summary.exit_code == 0
    return out


def copy_run(run: Path, dest: Path) -> Path:
    shutil.copytree(run, dest)
    return dest


def read_lines(run: Path) -> list[dict]:
    return [json.loads(x) for x in (run / "predictions.jsonl").read_text().splitlines()]


def write_lines(run: Path, records: list[dict], tail: str = "") -> None:
    text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in records)
    (run / "predictions.jsonl").write_text(text + tail)


#: An answer the generic parser (``verdict``) reads as each prediction: every reader checks a
#: prediction against its raw_output.
ANSWER_OF = {1: "success", 0: "failure", -1: "cannot tell"}


def constructed_run(dest: Path, template: Path, predict, reasoning=None) -> Path:
    """A run directory with ``template``'s config and answers chosen by the test.

    ``predict(sample_id, subset, label) -> int | None`` gives each answer of the template's
    dataset (None: no answer), ``reasoning(...) -> str | None`` its trace; labels and subsets
    are the dataset's, so the expected scores are known exactly.
    """
    from failbench_hf.eval.join import reference_for

    ref = reference_for("mini", "failbench_mini")
    dest.mkdir(parents=True)
    shutil.copy(template / "config.json", dest / "config.json")
    records = []
    for sid in ref.expected:
        sub, lab = ref.subset_of[sid], ref.label_of[sid]
        pred = predict(sid, sub, lab)
        if pred is None:
            continue
        rec = {"sample_id": sid, "subset": sub, "label": lab, "prediction": pred,
               "raw_output": ANSWER_OF[pred]}  # fmt: skip
        if reasoning is not None:
            rec["reasoning"] = reasoning(sid, sub, lab)
        records.append(rec)
    write_lines(dest, records)
    return dest

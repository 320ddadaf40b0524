"""A record's prediction must follow from its own answer, and the store refuses what its readers
would: an edited or ill-typed prediction is named by resume and score alike."""

from __future__ import annotations

import pytest
from minirun import run

from failbench_hf.eval.dataset import RunError
from failbench_hf.eval.predictions import (
    PredictionRecord,
    PredictionsFormatError,
    PredictionStore,
)

from .test_resume_checks import lines, rewrite


def test_predictions_flipped_to_the_labels_are_named_as_edited(tiny_dataset, done_run):
    records = lines(done_run)
    flipped = [r for r in records if r["label"] != r["prediction"]]
    assert flipped, "the baseline must be wrong somewhere for this test to mean anything"
    for r in records:
        r["prediction"] = r["label"]  # raw_output still says "failure"
    rewrite(done_run, records)
    with pytest.raises(RunError) as err:
        run(tiny_dataset, done_run)
    message = str(err.value)
    assert "reads as 0 by the task's parser" in message
    assert repr(flipped[0]["sample_id"]) in message
    assert "nothing was requested" in message


def test_an_untouched_run_resumes(tiny_dataset, done_run):
    assert run(tiny_dataset, done_run).exit_code == 0


@pytest.mark.parametrize(
    "field,value",
    [("prediction", 0.0), ("prediction", True), ("label", 1.0), ("input_tokens", "lots"),
     ("input_tokens", 1e308), ("output_tokens", -1), ("latency_s", float("inf"))],
)  # fmt: skip
def test_the_store_refuses_a_record_its_readers_would_refuse(tmp_path, field, value):
    record = PredictionRecord("s/1", "s", 1, 1, raw_output="success")
    setattr(record, field, value)
    with PredictionStore(tmp_path / "predictions.jsonl") as store:
        with pytest.raises(PredictionsFormatError, match=field):
            store.append(record)
    assert (tmp_path / "predictions.jsonl").read_text() == ""


def test_a_float_prediction_is_refused_by_resume_and_score_alike(tiny_dataset, done_run, capsys):
    from failbench_hf.cli import main

    records = lines(done_run)
    records[0]["prediction"] = float(records[0]["prediction"])
    rewrite(done_run, records)
    with pytest.raises(PredictionsFormatError, match="got 0.0"):
        run(tiny_dataset, done_run)
    assert main(["score", str(done_run), "--dataset", str(tiny_dataset)]) == 1
    assert "got 0.0" in capsys.readouterr().err

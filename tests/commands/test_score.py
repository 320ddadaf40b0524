"""`failbench score` scores on the dataset's labels and says what it covers.

Runs are real runs of the baseline detectors on the embedded mini dataset; each test tampers
with a copy the way the issue describes (labels set to the predictions, invented or typo'd ids,
a run cut short, a torn last line, a dataset that lacks subsets) and checks it is refused or
flagged.
"""

from __future__ import annotations

import json

import pytest
from minirun import copy_run, make_run, read_lines, write_lines

from failbench_hf.cli import main
from failbench_hf.eval.join import reference_for
from failbench_hf.scoring import score


@pytest.fixture(scope="module")
def random_run(tmp_path_factory):
    return make_run(tmp_path_factory.mktemp("score") / "random", "random")


@pytest.fixture()
def run_copy(random_run, tmp_path):
    return copy_run(random_run, tmp_path / "run")


def dataset_score(run):
    """The score from the dataset's own labels, computed independently of the command."""
    ref = reference_for("mini", "failbench_mini")
    by_id = {r["sample_id"]: r["prediction"] for r in read_lines(run)}
    ids = [s for s in ref.expected if s in by_id]
    return score(
        [by_id[s] for s in ids], [ref.label_of[s] for s in ids], [ref.subset_of[s] for s in ids]
    )


def test_a_complete_run_scores_the_dataset_labels_and_states_coverage(random_run, capsys):
    assert main(["score", str(random_run), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    coverage = out.pop("coverage")
    assert out == pytest.approx(dataset_score(random_run))
    assert coverage["complete"] and coverage["n_scored"] == coverage["n_expected"] == 55
    assert len(coverage["subsets_present"]) == 14
    assert main(["score", str(random_run)]) == 0
    text = capsys.readouterr().out
    assert "coverage: 55 of 55 expected samples scored" in text and "INCOMPLETE" not in text


def test_labels_set_to_the_predictions_are_refused(run_copy, capsys):
    records = read_lines(run_copy)
    changed = [r["sample_id"] for r in records if r["label"] != r["prediction"]]
    for r in records:
        r["label"] = r["prediction"]  # what scores 1.000 when the file's labels are trusted
    write_lines(run_copy, records)
    assert main(["score", str(run_copy)]) == 1
    err = capsys.readouterr().err
    assert f"{len(changed)} label(s) disagree with the dataset's" in err
    assert repr(changed[0]) in err


def test_a_file_without_labels_is_scored_from_the_dataset(random_run, tmp_path, capsys):
    stripped = tmp_path / "answers.jsonl"
    stripped.write_text(
        "".join(
            json.dumps({"sample_id": r["sample_id"], "prediction": r["prediction"]}) + "\n"
            for r in read_lines(random_run)
        )
    )
    assert main(["score", str(stripped), "--dataset", "mini", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["coverage"]["complete"] and out["coverage"]["task"] == "failbench"
    del out["coverage"]
    assert out == pytest.approx(dataset_score(random_run))
    # Without a dataset there are no labels: an error, not a score.
    assert main(["score", str(stripped)]) == 1
    assert "give --dataset" in capsys.readouterr().err


def test_invented_ids_are_an_error_naming_them(run_copy, capsys):
    records = read_lines(run_copy)
    fake = [
        {
            "sample_id": f"phail/invented_{i}",
            "subset": "phail",
            "label": 0,
            "prediction": 0,
            "raw_output": "failure",
        }
        for i in range(40)
    ]
    write_lines(run_copy, records + fake)
    assert main(["score", str(run_copy)]) == 1
    err = capsys.readouterr().err
    assert "40 sample id(s) not in dataset" in err and "'phail/invented_0'" in err


def test_a_typo_in_one_id_is_named(run_copy, capsys):
    records = read_lines(run_copy)
    original = records[3]["sample_id"]
    records[3]["sample_id"] = original + "x"
    write_lines(run_copy, records)
    assert main(["score", str(run_copy)]) == 1
    err = capsys.readouterr().err
    assert f"{original + 'x'!r} (line 4)" in err


def test_a_partial_run_is_headed_incomplete_and_exits_1(run_copy, capsys):
    records = read_lines(run_copy)
    kept = [r for r in records if r["subset"] not in ("simplerenv", "robometersim")][:30]
    write_lines(run_copy, kept)
    assert main(["score", str(run_copy)]) == 1
    captured = capsys.readouterr()
    assert captured.out.startswith("INCOMPLETE: ")
    assert "coverage: 30 of 55 expected samples scored" in captured.out
    assert "incomplete: 30 of 55" in captured.err
    assert main(["score", str(run_copy), "--allow-partial", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # Sim subsets are lacking: no macro over them, nor over everything; micro is still there.
    assert "macro_ba" not in out and "macro_ba_sim" not in out and "micro_ba" in out
    assert out["coverage"]["n_scored"] == 30 and not out["coverage"]["complete"]
    assert "simplerenv" not in out["coverage"]["subsets_present"]


def test_a_torn_last_line_is_reported(run_copy, capsys):
    records = read_lines(run_copy)
    write_lines(run_copy, records[:-1], tail=json.dumps(records[-1])[:25])
    assert main(["score", str(run_copy)]) == 1
    err = capsys.readouterr().err
    assert f"predictions.jsonl:{len(records)}: last line is incomplete" in err


def test_a_dataset_lacking_subsets_gives_no_macro(tmp_path, capsys):
    from failbench_hf.builder.mini import ensure_mini_dataset

    only_phail = ensure_mini_dataset(subsets=["phail"])
    run = tmp_path / "run"
    args = ["eval", "--task", "failbench", "--detector", "always-failure", "--dataset",
            str(only_phail), "--out", str(run), "--no-progress"]  # fmt: skip
    assert main(args) == 0
    capsys.readouterr()
    assert main(["score", str(run)]) == 1
    captured = capsys.readouterr()
    assert "the dataset has no sample of 13 subset(s)" in captured.out
    summary = captured.out.split("Micro overall")[1].splitlines()[2].split()
    assert summary[1:] == ["—", "—", "—"]  # macro, macro real, macro sim all withheld


def test_bad_lines_are_named(tmp_path, capsys):
    assert main(["score", str(tmp_path)]) == 1
    assert "no predictions file" in capsys.readouterr().err
    bad = tmp_path / "p.jsonl"
    bad.write_text('{"sample_id": "phail/a", "prediction": 0}\n{"sample_id": "phail/b"}\n')
    assert main(["score", str(bad), "--dataset", "mini"]) == 1
    err = capsys.readouterr().err
    assert "p.jsonl:2: sample 'phail/b' has no prediction" in err
    bad.write_text('{"sample_id": "phail/a", "prediction": 3}\n')
    assert main(["score", str(bad), "--dataset", "mini"]) == 1
    assert "prediction must be 0 (failure), 1 (success) or -1" in capsys.readouterr().err


def test_a_run_is_scored_under_its_own_invalid_policy(run_copy, capsys):
    config = json.loads((run_copy / "config.json").read_text())
    config["task"]["config"]["metric"] = {"name": "failbench_ba", "invalid": "exclude"}
    (run_copy / "config.json").write_text(json.dumps(config))
    assert main(["score", str(run_copy), "--json"]) == 0
    assert "n_excluded" in json.loads(capsys.readouterr().out)
    assert main(["score", str(run_copy), "--json", "--invalid", "wrong"]) == 0
    assert "n_excluded" not in json.loads(capsys.readouterr().out)


def test_eval_with_limit_heads_its_own_table_incomplete(tmp_path, capsys):
    # The runner's own table and results.json follow the same rule as `failbench score`: a run
    # cut short by --limit covers 10 of the task's 55 samples, so it gives no macro over the
    # groups it lacks subsets of and its table says it is incomplete.
    out = tmp_path / "limit10"
    assert (
        main(["eval", "--task", "failbench_mini", "--detector", "always-failure",
              "--dataset", "mini", "--limit", "10", "--out", str(out), "--no-progress"])
        == 0
    )  # fmt: skip
    printed = capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert "macro_ba" not in results and "macro_ba_sim" not in results
    assert results["coverage"]["n_scored"] == 10 and results["coverage"]["n_expected"] == 55
    table = (out / "results.txt").read_text()
    for text in (printed, table):
        assert "INCOMPLETE" in text and "coverage: 10 of 55 expected samples" in text

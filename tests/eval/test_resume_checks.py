"""Resume trusts the dataset, not the file; run folders, configs and shards that were tampered
with; a refused run leaves nothing; a full disk stops cleanly."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import pytest
from minirun import run
from rowfactory import make_row, standard_rows, write_rows

from failbench_hf.cli import main
from failbench_hf.eval.dataset import RunError
from failbench_hf.eval.merge import merge_runs
from failbench_hf.eval.predictions import PredictionsFormatError, read_predictions
from failbench_hf.eval.runlock import LOCK_FILE, RunLock


def lines(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "predictions.jsonl").read_text().splitlines()]


def rewrite(out: Path, records: list[dict]) -> None:
    text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in records)
    (out / "predictions.jsonl").write_text(text)


@pytest.fixture
def done_run(tiny_dataset, tmp_path):
    """A finished 7-sample run, and the file where the baseline logs what it is asked."""
    out, log = tmp_path / "run", tmp_path / "asked.txt"
    run(tiny_dataset, out, model_args={"log_requests": str(log)}, limit=5)
    log.write_text("")
    return out, log


# --- resume checks every record against the dataset ------------------------------------------


def test_a_flipped_label_is_refused_naming_the_line_before_any_request(tiny_dataset, done_run):
    out, log = done_run
    records = lines(out)
    records[2]["label"] = 1 - records[2]["label"]
    rewrite(out, records)
    with pytest.raises(RunError) as err:
        run(tiny_dataset, out, model_args={"log_requests": str(log)})
    message = str(err.value)
    assert f"predictions.jsonl:3: sample {records[2]['sample_id']!r} has label" in message
    assert "nothing was requested" in message
    assert log.read_text() == ""  # no sample was asked


def test_an_extra_record_and_a_duplicate_are_refused(tiny_dataset, done_run, tmp_path):
    out, log = done_run
    records = lines(out)
    extra = {**records[0], "sample_id": "rh20t/not-in-the-dataset"}
    rewrite(out, [*records, extra, records[1]])
    with pytest.raises(RunError) as err:
        run(tiny_dataset, out, model_args={"log_requests": str(log)})
    message = str(err.value)
    assert "predictions.jsonl:6: sample 'rh20t/not-in-the-dataset' is not in the dataset" in message
    assert f"predictions.jsonl:7: sample {records[1]['sample_id']!r} is recorded again" in message
    assert "(first at line 2)" in message and log.read_text() == ""


def test_a_subset_the_dataset_does_not_give_is_refused(tiny_dataset, done_run):
    out, log = done_run
    records = lines(out)
    records[0]["subset"] = "atlantis"
    rewrite(out, records)
    with pytest.raises(RunError, match=r"predictions\.jsonl:1: .* has subset 'atlantis'; the"):
        run(tiny_dataset, out, model_args={"log_requests": str(log)})
    assert log.read_text() == ""


def test_a_record_outside_the_runs_shard_is_refused(tiny_dataset, tmp_path):
    from failbench_hf.eval.dataset import in_shard

    out = tmp_path / "s0"
    run(tiny_dataset, out, shard=(0, 2), limit=1)
    other = next(r for r in standard_rows() if not in_shard(r["sample_id"], (0, 2)))
    rec = {**lines(out)[0], "sample_id": other["sample_id"], "subset": other["subset"]}
    rec["label"] = other["label"]
    rewrite(out, [*lines(out), rec])
    with pytest.raises(
        RunError, match=r"is not among this run's samples \(task 'failbench', shard"
    ):
        run(tiny_dataset, out, shard=(0, 2))


def test_a_smaller_limit_on_resume_is_not_an_error(tiny_dataset, done_run):
    out, log = done_run
    s = run(tiny_dataset, out, model_args={"log_requests": str(log)}, limit=2)
    assert (s.n_selected, s.n_new) == (2, 0)


def test_the_fingerprint_covers_instructions_and_media(tmp_path):
    rows = standard_rows()
    ds = write_rows(tmp_path / "ds", rows)
    out = tmp_path / "run"
    run(ds, out, limit=2)
    # Same ids, subsets and labels; another instruction: not the dataset the run was made on.
    changed = [dict(r) for r in rows]
    changed[5] = {**changed[5], "instruction": "stack the cups instead"}
    write_rows(tmp_path / "ds2", changed)
    with pytest.raises(RunError, match=r"different configuration(?s:.*)dataset"):
        run(tmp_path / "ds2", out)
    # Same again, but one frame of one clip differs.
    other = [dict(r) for r in rows]
    video = dict(other[0]["videos"][0])
    video["bytes"] = make_row("rh20t", "ep0", 0, n_frames=31)["videos"][0]["bytes"]
    other[0] = {**other[0], "videos": [video, *other[0]["videos"][1:]]}
    write_rows(tmp_path / "ds3", other)
    with pytest.raises(RunError, match=r"different configuration(?s:.*)dataset"):
        run(tmp_path / "ds3", out)
    assert run(ds, out).pending == 0  # the original still resumes


# --- one writer per run folder (in process; the two-process case is in test_run_lock) ---------


def test_a_held_lock_refuses_a_second_writer_naming_the_holder(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    with RunLock(out):
        with pytest.raises(
            RunError,
            match=rf"being written by another failbench eval or merge \(pid {os.getpid()} ",
        ):
            run(tiny_dataset, out)
        assert not (out / "predictions.jsonl").exists()
    s = run(tiny_dataset, out)
    assert s.pending == 0 and not (out / LOCK_FILE).exists()


# --- tampered or odd run folders -----------------------------------------------------------


def test_config_json_that_is_a_folder(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "run"
    (out / "config.json").mkdir(parents=True)
    with pytest.raises(RunError, match=r"config\.json: is a folder"):
        run(tiny_dataset, out)
    with pytest.raises(RunError, match=r"config\.json: is a folder"):
        merge_runs([out], tmp_path / "merged")


def test_merge_refuses_a_tampered_shard_and_an_existing_out_file(tiny_dataset, tmp_path):
    run(tiny_dataset, tmp_path / "s0", shard=(0, 2))
    run(tiny_dataset, tmp_path / "s1", shard=(1, 2))
    target = tmp_path / "merged.txt"
    target.write_text("my notes")
    with pytest.raises(RunError, match=r"merged\.txt: is an existing file"):
        merge_runs([tmp_path / "s0", tmp_path / "s1"], target)
    assert target.read_text() == "my notes"
    config = json.loads((tmp_path / "s1" / "config.json").read_text())
    for bad in ([5, 2], [1, 0], ["1", 2], [True, 2], [1, 2, 3], "1/2"):
        (tmp_path / "s1" / "config.json").write_text(json.dumps({**config, "shard": bad}))
        with pytest.raises(RunError, match=r"s1/config\.json: shard .* is not \[i, n\]"):
            merge_runs([tmp_path / "s0", tmp_path / "s1"], tmp_path / "m")
    assert not (tmp_path / "m").exists()


def test_merge_refuses_records_outside_their_shard(tiny_dataset, tmp_path):
    run(tiny_dataset, tmp_path / "s0", shard=(0, 2))
    run(tiny_dataset, tmp_path / "s1", shard=(1, 2))
    # A record moved from one shard's file into the other's.
    moved = lines(tmp_path / "s1")[0]
    rewrite(tmp_path / "s0", [*lines(tmp_path / "s0"), moved])
    with pytest.raises(RunError, match=r"s0/predictions\.jsonl:\d+: .* is not in shard 0/2"):
        merge_runs([tmp_path / "s0", tmp_path / "s1"], tmp_path / "m")


def test_merge_takes_labels_from_the_dataset_not_the_shard_files(tiny_dataset, tmp_path):
    run(tiny_dataset, tmp_path / "s0", shard=(0, 2))
    run(tiny_dataset, tmp_path / "s1", shard=(1, 2))
    records = lines(tmp_path / "s1")
    records[0]["label"] = 1 - records[0]["label"]  # set equal to the always-failure answer
    rewrite(tmp_path / "s1", records)
    with pytest.raises(RunError) as err:
        merge_runs([tmp_path / "s0", tmp_path / "s1"], tmp_path / "m")
    assert records[0]["sample_id"] in str(err.value)
    assert not (tmp_path / "m").exists()  # refused before anything was written


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("extra", ["a", "list"], r"extra must be a mapping \(a JSON object\), got list"),
        ("extra", "text", r"extra must be a mapping"),
        ("latency_s", "fast", r"latency_s must be a number of seconds"),
        ("latency_s", -1, r"latency_s must be a number of seconds"),
        ("input_tokens", 1.5, r"input_tokens must be a whole number"),
        ("raw_output", 7, r"raw_output must be a string"),
        ("subset", 3, r"subset must be a string"),
    ],
)
def test_the_predictions_reader_names_the_line_of_a_bad_field(tmp_path, field, value, message):
    good = {"sample_id": "rh20t/a", "subset": "rh20t", "label": 0, "prediction": 1}
    bad = {**good, "sample_id": "rh20t/b", field: value}
    path = tmp_path / "predictions.jsonl"
    path.write_text(json.dumps(good) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(PredictionsFormatError, match=rf"predictions\.jsonl:2: {message}"):
        read_predictions(path)


# --- disk full -------------------------------------------------------------------------------


def test_a_full_disk_stops_cleanly_keeping_what_finished(
    tiny_dataset, tmp_path, monkeypatch, capsys
):
    import failbench_hf.eval.predictions as predictions

    out = tmp_path / "run"
    real_fsync = os.fsync

    def fsync(fd):
        # The kernel reports a full disk at fsync (delayed allocation), once the file holds more
        # than three records: the group commit's fsync that covers a fourth line fails.
        if os.readlink(f"/proc/self/fd/{fd}").endswith("predictions.jsonl"):
            if (out / "predictions.jsonl").read_bytes().count(b"\n") > 3:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    monkeypatch.setattr(predictions.os, "fsync", fsync)
    args = ["eval", "--task", "failbench", "--detector", "always-failure",
            "--dataset", str(tiny_dataset), "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(args) == 1
    err = capsys.readouterr().err
    # Whole, durable records only: the lines the failed fsync did not cover were taken back,
    # and the count said is the file's.
    saved = read_predictions(out)
    assert len(saved) <= 3
    assert "No space left on device" in err and f"{len(saved)} of 7 samples are saved" in err
    assert "Traceback" not in err and "rerun the same command" in err
    monkeypatch.setattr(predictions.os, "fsync", real_fsync)
    assert main(args) == 0
    assert len(read_predictions(out)) == 7


def test_merge_takes_the_run_locks_of_its_shards_and_of_its_out(tiny_dataset, tmp_path):
    """A shard still being written is not merged half-done, and a merge's --out has one writer
    (an eval or a second merge into it waits its turn); a refused merge leaves no --out."""
    run(tiny_dataset, tmp_path / "s0", shard=(0, 2))
    run(tiny_dataset, tmp_path / "s1", shard=(1, 2))
    shards = [tmp_path / "s0", tmp_path / "s1"]
    with RunLock(tmp_path / "s1"):
        with pytest.raises(RunError, match=rf"s1 is being written by another .*pid {os.getpid()}"):
            merge_runs(shards, tmp_path / "m")
    assert not (tmp_path / "m").exists()
    (tmp_path / "m").mkdir()
    with RunLock(tmp_path / "m"):
        with pytest.raises(RunError, match=rf"m is being written by another .*pid {os.getpid()}"):
            merge_runs(shards, tmp_path / "m")
        assert not (tmp_path / "m" / "predictions.jsonl").exists()
    merged = merge_runs(shards, tmp_path / "m")
    assert merged.n_records == 7
    assert not any(p.name == LOCK_FILE for p in tmp_path.rglob("*"))


def test_score_and_report_name_a_tampered_shard(tiny_dataset, tmp_path, capsys):
    """The readers that score a run take its shard through the runner's one check: ``[5, 2]``
    is named as what is wrong, not reported as every record falling outside the selection
    (browse shows the dataset with the run's answers and does not use the shard)."""
    out = tmp_path / "run"
    run(tiny_dataset, out, shard=(0, 2))
    config = json.loads((out / "config.json").read_text())
    config["shard"] = [5, 2]
    (out / "config.json").write_text(json.dumps(config))
    capsys.readouterr()
    for argv in (
        ["score", str(out)],
        ["report", str(out), "--out", str(tmp_path / "r.html")],
    ):
        assert main(argv) == 1, argv
        err = capsys.readouterr().err
        assert "shard [5, 2] is not [i, n] with 0 <= i < n" in err, (argv, err)
        assert "Traceback" not in err

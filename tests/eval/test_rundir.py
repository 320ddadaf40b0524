"""The run folder's one reader and one writer, the one line check, the one redaction (issue 15).

Each rule has one implementation; these tests hold the callers to it: every command that reads a
run's ``config.json`` names a damaged one the same way, a predictions line is refused with the
same words by the run's reader and by the scorer's, and the run files and the backends redact
with one list of credential names (each with its own marker).
"""

from __future__ import annotations

import json

import pytest
from minirun import run

from failbench_hf.cli import main
from failbench_hf.eval.backends import common
from failbench_hf.eval.dataset import RunError
from failbench_hf.eval.predictions import (
    PredictionRecord,
    PredictionsFormatError,
    read_answers,
    read_predictions,
)
from failbench_hf.eval.runconfig import CONFIG_FILE, read_run_config
from failbench_hf.eval.secrets import (
    drop_secrets,
    is_secret_key,
    mask_url_credentials,
    redact,
    secret_values,
)


def _run(dataset, out):
    run(dataset, out)
    return out


def test_read_run_config_has_one_error_contract(tmp_path):
    assert read_run_config(tmp_path, missing_ok=True) is None
    with pytest.raises(RunError, match=r"not a run directory \(no config\.json\)"):
        read_run_config(tmp_path)
    (tmp_path / CONFIG_FILE).write_text('{"task": {"name": "t", "config": {}}}')
    with pytest.raises(RunError, match=rf"{tmp_path / CONFIG_FILE}: not a run config \(missing"):
        read_run_config(tmp_path, missing_ok=True)  # present but damaged: never None
    (tmp_path / CONFIG_FILE).write_bytes(b"\xff{")
    with pytest.raises(RunError, match=r"config\.json: not a run config \(not valid JSON"):
        read_run_config(tmp_path)


def test_every_reader_names_a_damaged_config_alike(tiny_dataset, tmp_path, capsys):
    run = _run(tiny_dataset, tmp_path / "r")
    (run / CONFIG_FILE).write_text(json.dumps({"task": {"name": "t"}}))
    expected = f"{run / CONFIG_FILE}: not a run config"
    for argv in (
        ["score", str(run)],
        ["report", str(run), "--out", str(tmp_path / "r.html")],
        ["merge", str(run), "--out", str(tmp_path / "m")],
        ["ensemble", str(run), str(run), "--out", str(tmp_path / "e")],
    ):
        assert main(argv) == 1, argv
        assert expected in capsys.readouterr().err, argv


def test_one_line_check_for_records_and_answers(tmp_path):
    path = tmp_path / "predictions.jsonl"
    line = {"sample_id": "s/1", "subset": "reflect", "label": 1, "prediction": 2}
    path.write_text(json.dumps(line) + "\n")
    with pytest.raises(PredictionsFormatError) as record_error:
        read_predictions(path)
    assert read_answers(path).problems == [str(record_error.value)]
    assert "sample 's/1': prediction must be 0 (failure), 1 (success) or -1" in str(
        record_error.value
    )
    # A record also needs the fields a run writes; an answer (a submission) does not.
    with pytest.raises(PredictionsFormatError, match="sample 's/1' has no label"):
        PredictionRecord.from_dict({"sample_id": "s/1", "subset": "reflect", "prediction": 1}, "x")


def test_a_repeated_id_is_named_with_both_lines_by_both_readers(tmp_path):
    path = tmp_path / "predictions.jsonl"
    line = json.dumps({"sample_id": "s/1", "subset": "reflect", "label": 1, "prediction": 1})
    path.write_text(f"{line}\n{line}\n")
    message = f"{path}:2: sample 's/1' appears twice (lines 1 and 2)"
    assert read_answers(path).problems == [message]
    with pytest.raises(PredictionsFormatError) as exc:
        read_predictions(path)
    assert str(exc.value) == message


def test_one_list_of_credential_names_for_keys_and_urls():
    # The key list and the URL query names are one list: what config.json drops is what a
    # URL quoted in an error message has masked.
    for name in ("api_key", "hf_token", "passwd", "authorization", "x-signature"):
        assert is_secret_key(name)
        assert mask_url_credentials(f"?{name}=s3cr3t&n=1") == f"?{name}=***&n=1"
    assert not is_secret_key("max_new_tokens")
    assert drop_secrets({"model": "m", "passwd": "x"}) == {"model": "m"}


@pytest.mark.parametrize("name", ["auth", "pass", "code", "sv", "X-Custom"])
def test_every_query_value_of_a_url_is_masked_but_the_harmless_ones(name):
    # Issue 17 item 11: servers take keys under any name (Azure Functions' ?code=).
    url = f"https://fn.example.net/api?api-version=2024-10-01&{name}=S3CR3T-VAL&alt=sse"
    masked = f"https://fn.example.net/api?api-version=2024-10-01&{name}=***&alt=sse"
    assert mask_url_credentials(f"POST {url} failed") == f"POST {masked} failed"
    assert drop_secrets({"base_url": url}) == {"base_url": masked}
    assert "S3CR3T-VAL" in secret_values({"base_url": url})
    assert redact(f"sent S3CR3T-VAL to {url}", secret_values({"base_url": url})) == (
        f"sent *** to {masked}"
    )


def test_a_url_that_does_not_parse_has_no_credentials_and_no_traceback():
    assert secret_values({"base_url": "http://[::1"}) == []
    assert mask_url_credentials("http://[::1?code=abc") == "http://[::1?code=***"


def test_one_redaction_with_each_callers_marker():
    text = "key abcdef at https://u:pw1234@host/v1?key=abcdef"
    assert redact(text, ["abcdef"]) == "key *** at https://u:***@host/v1?key=***"
    assert common.redact(text, ["abcdef", None]) == (
        "key [REDACTED] at https://u:[REDACTED]@host/v1?key=[REDACTED]"
    )


def test_every_run_file_is_one_of_the_owners_and_links_are_refused(tmp_path):
    """The judge's files and the localizer's boxes are run files like the rest: a link at any of
    their names is refused before anything is written, and the box file is never appended
    through a link (before, ``LocalizationStore`` opened it with a plain ``open("ab")``)."""
    from failbench_hf.atomic import NotOwnFile
    from failbench_hf.eval.rundir import (
        WRITTEN_FILES,
        LocalizationStore,
        refuse_foreign_files,
        write_run_file,
    )

    for name in ("episodes.parquet", "episodes.jsonl", "judge.json", "judge.txt"):
        assert name in WRITTEN_FILES
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    run = tmp_path / "run"
    run.mkdir()
    for name in ("judge.txt", "localizations-2.jsonl"):
        (run / name).symlink_to(victim)
        with pytest.raises(RunError, match=f"{name}: is a symbolic link"):
            refuse_foreign_files(run)
        (run / name).unlink()
    (run / "localizations.jsonl").symlink_to(victim)
    with pytest.raises(NotOwnFile):
        LocalizationStore(run / "localizations.jsonl")
    (run / "localizations.jsonl").unlink()
    store = LocalizationStore(run / "localizations.jsonl")
    (run / "localizations.jsonl").symlink_to(victim)
    with pytest.raises(NotOwnFile):
        store.put({"sample_id": "s", "view": "v", "box": None})
    assert victim.read_text() == "precious\n"
    with pytest.raises(ValueError, match="not a file of a run folder"):
        write_run_file(run, "notes.txt", b"x")

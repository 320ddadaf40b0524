"""An unparseable ``base_url`` or a non-UTF-8 ``config.json`` is one line naming it in every
command, never a traceback."""

from __future__ import annotations

import pytest


def test_an_unclosed_ipv6_base_url_is_one_line(tiny_dataset, tmp_path, capsys):
    from failbench_hf.cli import main

    code = main(
        ["eval", "--task", "failbench", "--detector", "openai-generic", "--dataset",
         str(tiny_dataset), "--out", str(tmp_path / "run"), "--no-progress",
         "--model-args", "model=x,base_url=http://[::1"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("failbench eval: openai backend: base_url")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "command",
    [["score"], ["compare", "OTHER"], ["agreement", "OTHER"], ["reasoning"],
     ["submit", "--model", "org/name", "--out", "SUB"], ["ensemble", "OTHER", "--out", "ENS"]],
)  # fmt: skip
def test_a_non_utf8_config_is_one_line_in_every_reader(done_run, tmp_path, capsys, command):
    from failbench_hf.cli import main

    other = tmp_path / "other"
    other.mkdir()
    for name in ("config.json", "predictions.jsonl"):
        (other / name).write_bytes((done_run / name).read_bytes())
    (done_run / "config.json").write_bytes(b"\xff\xfe{\x00")
    args = [str(other) if a == "OTHER" else str(tmp_path / a) if a in ("SUB", "ENS") else a
            for a in command]  # fmt: skip
    assert main([args[0], str(done_run), *args[1:]]) == 1
    err = capsys.readouterr().err
    assert "config.json: not a run config" in err and "Traceback" not in err

"""An operating-system error the commands do not name themselves (a path component longer than
the file system allows, a full disk) ends the command with its message, never a traceback."""

from __future__ import annotations

import pytest

from failbench_hf.cli import main

LONG = "a" * 300  # over NAME_MAX (255) on every common file system: ENAMETOOLONG


@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "--task", "failbench", "--detector", "random", "--dataset", "mini", "--out", LONG],
        ["score", LONG],
    ],
    ids=["eval --out", "score RUN"],
)
def test_a_file_name_too_long_is_a_message_naming_it(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"failbench {argv[0]}: ") and "File name too long" in err
    assert LONG in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing was created

"""Atomic writes leave the old file or the new one, and no temporary file, whatever happens."""

from __future__ import annotations

import json
import os

import pytest

from failbench_hf.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic


def test_writes_and_replaces(tmp_path):
    p = tmp_path / "sub" / "config.json"
    write_json_atomic(p, {"b": 1, "a": [1, 2]})
    assert json.loads(p.read_text()) == {"a": [1, 2], "b": 1}
    write_text_atomic(p, "new\n")
    assert p.read_text() == "new\n"
    assert oct(p.stat().st_mode & 0o777) == oct(0o644)
    assert sorted(x.name for x in p.parent.iterdir()) == ["config.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    p = tmp_path / "results.json"
    write_bytes_atomic(p, b"old")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        write_bytes_atomic(p, b"new")
    assert p.read_bytes() == b"old"
    assert [x.name for x in tmp_path.iterdir()] == ["results.json"]


def test_swap_folder_replaces_and_puts_the_old_folder_back_on_failure(tmp_path, monkeypatch):
    from pathlib import Path

    from failbench_hf.atomic import swap_folder, swap_folder_and_drop_old

    target, staged = tmp_path / "out", tmp_path / ".out.tmp"
    staged.mkdir()
    (staged / "new.txt").write_text("new")
    assert swap_folder(staged, target, ".out.old-") is None  # nothing to move aside
    assert (target / "new.txt").read_text() == "new" and not staged.exists()

    staged.mkdir()
    (staged / "newer.txt").write_text("newer")
    swap_folder_and_drop_old(staged, target, ".out.old-")
    assert [p.name for p in target.iterdir()] == ["newer.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # the old one is gone

    # Where the folders cannot trade names in one step, two renames; a failed second one puts
    # the old folder back.
    from failbench_hf import atomic

    monkeypatch.setattr(atomic, "exchange_paths", lambda a, b: False)
    staged.mkdir()
    real_rename = Path.rename

    def failing(self, dest):
        if self == staged:
            raise OSError(28, "No space left on device")
        return real_rename(self, dest)

    monkeypatch.setattr(Path, "rename", failing)
    with pytest.raises(OSError, match="No space left"):
        swap_folder(staged, target, ".out.old-")
    assert [p.name for p in target.iterdir()] == ["newer.txt"]  # the old folder is back


def test_swap_folder_trades_names_in_one_step_where_it_can(tmp_path):
    """With renameat2(RENAME_EXCHANGE) there is no moment without the target folder."""
    from failbench_hf.atomic import exchange_paths, swap_folder

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "from_a").write_text("a")
    (b / "from_b").write_text("b")
    if not exchange_paths(a, b):
        pytest.skip("this system or file system cannot exchange two paths atomically")
    assert [p.name for p in a.iterdir()] == ["from_b"]
    assert [p.name for p in b.iterdir()] == ["from_a"]
    old = swap_folder(a, b, ".b.old-")  # a holds from_b: it goes back to b
    assert [p.name for p in b.iterdir()] == ["from_b"]
    assert old is not None and old.name.startswith(".b.old-") and not a.exists()
    assert [p.name for p in old.iterdir()] == ["from_a"]
    with pytest.raises(FileNotFoundError):
        exchange_paths(tmp_path / "missing", b)  # a real error is raised, not a fallback

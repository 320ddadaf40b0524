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


def test_only_durable_writes_fsync(tmp_path, monkeypatch):
    """Run files are fsynced; a cache entry (durable=False: its reader checks it) is not, as
    an fsync on a busy disk costs more than the entry saves."""
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    write_json_atomic(tmp_path / "run.json", {"a": 1})
    assert len(synced) == 1
    write_json_atomic(tmp_path / "cache.json", {"a": 1}, durable=False)
    assert len(synced) == 1 and json.loads((tmp_path / "cache.json").read_text()) == {"a": 1}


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
    import shutil
    from pathlib import Path

    from failbench_hf.atomic import swap_folder

    target, staged = tmp_path / "out", tmp_path / ".out.tmp"
    staged.mkdir()
    (staged / "new.txt").write_text("new")
    assert swap_folder(staged, target, ".out.old-") is None  # nothing to move aside
    assert (target / "new.txt").read_text() == "new" and not staged.exists()

    staged.mkdir()
    (staged / "newer.txt").write_text("newer")
    shutil.rmtree(swap_folder(staged, target, ".out.old-"))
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


# --- StagedFolder: the one owner of folders written whole ----------------------------------------


def _staged(target, kind="demo"):
    from failbench_hf.atomic import StagedFolder

    return StagedFolder(target, kind, command="failbench demo")


def _write(target, files, kind="demo"):
    staged = _staged(target, kind)
    staged.check_target()
    with staged:
        for name, text in files.items():
            (staged.path / name).parent.mkdir(parents=True, exist_ok=True)
            (staged.path / name).write_text(text)
        staged.commit()
    return staged


def test_a_staged_folder_replaces_only_its_own_files(tmp_path):
    from failbench_hf.atomic import FolderRefused

    out = tmp_path / "out"
    _write(out, {"a.txt": "1", "sub/b.txt": "2"})
    marker = json.loads((out / ".failbench-demo").read_text())
    assert marker == {"failbench": "demo", "files": {"a.txt": 1, "sub/b.txt": 1}}
    _write(out, {"c.txt": "3"})  # its own files: replaced whole
    assert sorted(p.name for p in out.iterdir()) == [".failbench-demo", "c.txt"]
    (out / "sub").mkdir()
    (out / "sub" / "mine.txt").write_text("mine")
    with pytest.raises(FolderRefused, match=r"did not write \(sub/mine.txt\)"):
        _write(out, {"d.txt": "4"})
    assert (out / "sub" / "mine.txt").read_text() == "mine" and (out / "c.txt").is_file()
    # Another kind's folder, a folder of someone's work, a file, a link: refused.
    other = tmp_path / "other"
    _write(other, {"x": "1"}, kind="else")
    for target, why in (
        (other, "no .failbench-demo marker"),
        (tmp_path / "a.txt", "not a folder"),
    ):
        if not target.exists():
            target.write_text("x")
        with pytest.raises(FolderRefused, match=why):
            _staged(target).check_target()
    (tmp_path / "link").symlink_to(out)
    with pytest.raises(FolderRefused, match="symlink"):
        _staged(tmp_path / "link").check_target()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_the_current_directory_is_refused(tmp_path, monkeypatch):
    from failbench_hf.atomic import FolderRefused

    monkeypatch.chdir(tmp_path)
    with pytest.raises(FolderRefused, match="is the current directory"):
        _staged(".").check_target()
    with pytest.raises(FolderRefused, match="contains the current directory"):
        _staged("..").check_target()


def test_leftovers_go_by_marker_and_lock_never_by_process_id(tmp_path):
    import fcntl

    out = tmp_path / "out"
    header = '{"failbench": "demo"}\n'
    crashed = tmp_path / f".out.tmp-{os.getpid()}-00000000"  # a live pid: still removed
    (crashed / "half").mkdir(parents=True)
    (crashed / ".failbench-demo").write_text(header)
    bare = tmp_path / ".out.old-11111111"  # killed while its marker was written
    bare.mkdir()
    (bare / ".failbench-demo").write_text(header[:5])
    unmarked = tmp_path / ".out.tmp-1-22222222"  # no marker: never ours
    unmarked.mkdir()
    (unmarked / "draft.txt").write_text("x")
    running = tmp_path / ".out.tmp-1-33333333"  # a writer holds its lock
    running.mkdir()
    (running / ".failbench-demo").write_text(header)
    committed = tmp_path / ".out.old-44444444"  # a replaced folder someone added a file to
    committed.mkdir()
    (committed / "ours.txt").write_text("1")
    (committed / "theirs.txt").write_text("2")
    marker = {"failbench": "demo", "files": {"ours.txt": 1}}
    (committed / ".failbench-demo").write_text(json.dumps(marker))
    fd = os.open(running, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        removed = _staged(out).clean_leftovers()
    finally:
        os.close(fd)
    assert sorted(removed) == sorted([crashed, bare])
    assert (unmarked / "draft.txt").is_file() and running.is_dir()
    assert sorted(p.name for p in committed.iterdir()) == [".failbench-demo", "theirs.txt"]
    assert _staged(out).clean_leftovers() == [running]


def test_a_failed_write_leaves_nothing_and_keep_existing_keeps_the_first(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="boom"), _staged(out) as staged:
        (staged.path / "a").write_text("1")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    _write(out, {"first": "1"})
    staged = _staged(out)
    with staged:
        (staged.path / "second").write_text("2")
        staged.commit(keep_existing=True)
    assert sorted(p.name for p in out.iterdir()) == [".failbench-demo", "first"]
    assert staged.is_complete() and sorted(p.name for p in tmp_path.iterdir()) == ["out"]

"""A build never destroys a user's files: what --out may be, and cleanup after crashed builds.

Each case here destroyed or leaked files before :mod:`failbench_hf.builder.outdir` existed:
``--out`` pointed at a thesis folder, at ``.`` or at the sources root was moved aside and deleted;
a SIGKILLed build left ``.DIR.tmp-*`` behind for ever; on a full disk the cleanup itself raised
(closing a parquet writer flushes a footer), so the temporary folder stayed and kept the disk full.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from rowfactory import make_row, small_benchmark

from failbench_hf.builder import outdir
from failbench_hf.builder.emit import EmitError, write_dataset
from failbench_hf.builder.outdir import MARKER_NAME, OutDirError
from failbench_hf.cli import main

REPO = Path(__file__).resolve().parents[2]


def _leftovers(parent: Path, name: str = "ds") -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


def _build(capsys, *args: str) -> tuple[int, str]:
    code = main(["build", "--no-progress", *args])
    return code, capsys.readouterr().err


# --- what --out may be ----------------------------------------------------------------------------


def test_refuses_an_out_folder_that_is_not_a_build(tmp_path, capsys):
    sources = tmp_path / "sources"
    sources.mkdir()
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("years of work")
    code, err = _build(capsys, "--sources-root", str(sources), "--out", str(thesis))
    assert code == 1
    assert "is not a FailBench build" in err and "chapter1.tex" in err
    assert "Traceback" not in err
    assert (thesis / "chapter1.tex").read_text() == "years of work"


def test_refuses_a_file_a_symlink_and_a_build_without_marker(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("x")
    with pytest.raises(OutDirError, match="not a folder"):
        write_dataset(small_benchmark(1), f)
    real = tmp_path / "real"
    write_dataset(small_benchmark(1), real)
    link = tmp_path / "link"
    link.symlink_to(real)
    with pytest.raises(OutDirError, match="symlink"):
        write_dataset(small_benchmark(1), link)
    # A build made before the marker existed is not recognised: refused, not deleted.
    (real / MARKER_NAME).unlink()
    with pytest.raises(OutDirError, match="not a FailBench build"):
        write_dataset(small_benchmark(1), real)
    assert (real / "README.md").is_file()


def test_refuses_out_equal_to_or_inside_the_sources_root(tmp_path, capsys):
    sources = tmp_path / "sources"
    (sources / "rh20t").mkdir(parents=True)
    (sources / "rh20t" / "metadata.json").write_text("{}")
    for out in (sources, sources / "ds", sources / "rh20t"):
        code, err = _build(capsys, "--sources-root", str(sources), "--out", str(out))
        assert code == 1, out
        assert "sources root" in err and "Traceback" not in err
    assert (sources / "rh20t" / "metadata.json").read_text() == "{}"
    assert not (sources / "ds").exists()


def test_refuses_a_sources_root_inside_out(tmp_path, capsys):
    work = tmp_path / "work"
    (work / "sources").mkdir(parents=True)
    (work / MARKER_NAME).write_text('{"failbench_build": 1}\n')  # even if it looks like a build
    code, err = _build(capsys, "--sources-root", str(work / "sources"), "--out", str(work))
    assert code == 1
    assert "inside --out" in err
    assert (work / "sources").is_dir()


def test_refuses_the_current_directory(tmp_path, monkeypatch, capsys):
    here = tmp_path / "here"
    here.mkdir()
    (here / "keep.txt").write_text("x")
    (tmp_path / "sources").mkdir()
    monkeypatch.chdir(here)
    code, err = _build(capsys, "--sources-root", "../sources", "--out", ".")
    assert code == 1 and "is the current directory" in err
    code, err = _build(capsys, "--sources-root", "../sources", "--out", "..")
    assert code == 1 and "contains the current directory" in err
    assert (here / "keep.txt").is_file()


def test_an_empty_folder_and_an_earlier_build_are_replaced(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    write_dataset(small_benchmark(1), out)
    marker = json.loads((out / MARKER_NAME).read_text())
    assert marker["failbench"] == "build" and "README.md" in marker["files"]
    write_dataset([make_row("phail", "only", 0)], out)
    assert sorted(p.name for p in (out / "data").iterdir()) == ["phail"]
    assert _leftovers(tmp_path) == []


def test_a_file_added_to_a_build_is_never_deleted(tmp_path, capsys):
    """Before, a rebuild moved the old build aside and deleted it whole, the user's file too."""
    out = tmp_path / "ds"
    write_dataset(small_benchmark(1), out)
    (out / "data" / "my_notes.md").write_text("mine")
    with pytest.raises(OutDirError, match=r"did not write \(data/my_notes.md\)"):
        write_dataset(small_benchmark(1), out)
    assert (out / "data" / "my_notes.md").read_text() == "mine" and _leftovers(tmp_path) == []


# --- crashed builds -------------------------------------------------------------------------------

_CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from rowfactory import small_benchmark
    from failbench_hf.builder.emit import write_dataset

    out, ready = Path(sys.argv[1]), Path(sys.argv[2])

    def rows():
        yield from small_benchmark(1)[:20]
        ready.write_text("writing")
        time.sleep(120)  # killed here, mid-build
        yield from small_benchmark(1)[20:]

    write_dataset(rows(), out)
    """
)


def _start_child(out: Path, ready: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "tests")]))
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(out), str(ready)], env=env)
    deadline = time.monotonic() + 60
    while not ready.exists():
        assert proc.poll() is None, "the child build died before writing"
        assert time.monotonic() < deadline, "the child build never started writing"
        time.sleep(0.05)
    return proc


def test_the_next_build_removes_what_a_sigkilled_build_left(tmp_path):
    out = tmp_path / "ds"
    write_dataset(small_benchmark(1), out)
    killed = _start_child(out, tmp_path / "ready1")
    killed.send_signal(signal.SIGKILL)
    killed.wait(timeout=30)
    left = _leftovers(tmp_path)
    assert len(left) == 1 and left[0].startswith(".ds.tmp-")

    running = _start_child(out, tmp_path / "ready2")  # a build still running: never touched
    stranger = tmp_path / ".ds.tmp-mine"  # matches the pattern, but no marker: never touched
    stranger.mkdir()
    (stranger / "draft.txt").write_text("x")
    try:
        write_dataset([make_row("phail", "after", 1)], out)
        remaining = _leftovers(tmp_path)
        assert left[0] not in remaining
        assert ".ds.tmp-mine" in remaining and (stranger / "draft.txt").is_file()
        assert any(n.startswith(f".ds.tmp-{running.pid}-") for n in remaining)
    finally:
        running.kill()
        running.wait(timeout=30)
    assert sorted(p.name for p in (out / "data").iterdir()) == ["phail"]


def _disk_full(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


# The patched close also runs from the abandoned writer's __del__; that noise is the test's own.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_full_disk_is_a_clear_error_and_leaves_no_temporary_folder(tmp_path, monkeypatch):
    out = tmp_path / "ds"
    write_dataset(small_benchmark(1), out)
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    monkeypatch.setattr(pq.ParquetWriter, "write_table", _disk_full)
    monkeypatch.setattr(pq.ParquetWriter, "close", _disk_full)  # the cleanup's close fails too
    with pytest.raises(EmitError, match=r"disk is full.*partial build was removed"):
        write_dataset(small_benchmark(1), out)
    assert _leftovers(tmp_path) == []
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_cleanup_that_fails_does_not_hide_the_error_and_is_finished_later(tmp_path, monkeypatch):
    out = tmp_path / "ds"
    real_unlink = os.unlink

    def unlink_fails_for_the_marker(path, *args, **kwargs):
        if Path(path).name == MARKER_NAME:
            raise OSError(errno.EIO, "I/O error")
        return real_unlink(path, *args, **kwargs)

    monkeypatch.setattr(pq.ParquetWriter, "write_table", _disk_full)
    monkeypatch.setattr(os, "unlink", unlink_fails_for_the_marker)
    with pytest.raises(EmitError, match=r"disk is full.*still at .*\.ds\.tmp-"):
        write_dataset(small_benchmark(1), out)
    assert len(_leftovers(tmp_path)) == 1
    monkeypatch.undo()
    write_dataset(small_benchmark(1), out)  # the disk has room again: the leftover goes
    assert _leftovers(tmp_path) == []


def test_a_replaced_build_left_behind_is_removed_too(tmp_path):
    """A kill between moving the old build aside and deleting it leaves ``.DIR.old-*``."""
    out = tmp_path / "ds"
    write_dataset(small_benchmark(1), out)
    shutil.copytree(out, tmp_path / ".ds.old-0123abcd")
    write_dataset(small_benchmark(1), out)
    assert _leftovers(tmp_path) == []


# --- a kill at every step of a swap ---------------------------------------------------------------

_OLD = {".failbench-build", "README.md", "data", "data/a", "data/a/old-0.parquet", "data/old.txt"}
_NEW = {".failbench-build", "README.md", "data", "data/new.parquet"}


def _tree(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")}


def _old_build(out: Path) -> None:
    if out.exists():
        shutil.rmtree(out)
    (out / "data" / "a").mkdir(parents=True)
    (out / "README.md").write_text("old")
    (out / "data" / "a" / "old-0.parquet").write_bytes(b"old")
    (out / "data" / "old.txt").write_text("old")
    files = {"README.md": 3, "data/a/old-0.parquet": 3, "data/old.txt": 3}
    (out / MARKER_NAME).write_text(json.dumps({"failbench": "build", "files": files}))


def _build_killed_at(out: Path, step: int) -> bool:
    """Stage a new build and swap it in for ``out`` in a forked child that SIGKILLs itself just
    before its ``step``-th file system call (mkdir, flock, rename, exchange, unlink, rmdir);
    returns whether it was killed (False: it got to the end)."""
    import fcntl

    from failbench_hf import atomic

    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:
            count = [0]

            def counted(fn):
                def call(*args, **kwargs):
                    count[0] += 1
                    if count[0] == step:
                        os.kill(os.getpid(), signal.SIGKILL)
                    return fn(*args, **kwargs)

                return call

            for name in ("mkdir", "rename", "replace", "unlink", "rmdir"):
                setattr(os, name, counted(getattr(os, name)))
            fcntl.flock = counted(fcntl.flock)
            if atomic._renameat2 is not None:
                atomic._renameat2 = counted(atomic._renameat2)
            with outdir.staged_build(out) as staging:
                (staging.path / "data").mkdir()
                (staging.path / "data" / "new.parquet").write_bytes(b"new")
                (staging.path / "README.md").write_text("new")
                staging.commit()
        finally:
            os._exit(0)
    _, status = os.waitpid(pid, 0)
    return os.WIFSIGNALED(status)


@pytest.mark.parametrize("exchange", [True, False], ids=["one-step-swap", "two-renames"])
def test_a_kill_at_any_moment_of_a_swap_leaves_only_what_the_next_build_removes(
    tmp_path, monkeypatch, exchange
):
    """Before, a SIGKILL while the old build was being deleted could leave ``.DIR.old-*`` without
    its marker (rmtree had already removed it), which every later build left alone for ever."""
    from failbench_hf import atomic

    if not exchange:
        monkeypatch.setattr(atomic, "exchange_paths", lambda a, b: False)
    elif atomic._renameat2 is None:
        pytest.skip("no renameat2 on this system")
    out = tmp_path / "ds"
    step, no_target = 0, 0
    while True:
        step += 1
        assert step < 200, "the swap never finished"
        _old_build(out)
        killed = _build_killed_at(out, step)
        if out.exists():
            assert _tree(out) in (_OLD, _NEW), f"step {step}: half a build at --out"
        else:
            no_target += 1  # only between the two renames of the fallback
        outdir.staged_build(out).clean_leftovers()
        assert _leftovers(tmp_path) == [], f"step {step}: a leftover the next build leaves alone"
        if not killed:
            break
    assert step > 10  # every call of the staging, the swap and the removal was a kill point
    assert no_target == (0 if exchange else 1)


def test_an_out_that_is_not_utf8_is_refused_before_any_source_is_read(tmp_path, capsys):
    """Before, the build ran to the end and pyarrow raised UnicodeEncodeError (a traceback)."""
    from failbench_hf import fixtures

    sources = fixtures.write(tmp_path / "sources", "mini", ["phail"], progress=False)
    out = os.fsdecode(os.fsencode(tmp_path) + b"/ds\xff")
    code, err = _build(capsys, "--sources-root", str(sources), "--out", out, "--whole-pool")
    assert code == 1
    assert "is not a UTF-8 path" in err and "ds\\xff" in err
    assert "Traceback" not in err and not os.path.lexists(out)

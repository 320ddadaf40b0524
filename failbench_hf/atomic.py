"""Atomic file writes: readers see the old file or the new one, never half of one.

Every file the package writes that someone may read while it is being written (a run's
``config.json`` and ``results.json``, a merged ``predictions.jsonl``, a manifest, a cached
video) goes through :func:`write_bytes_atomic`: a temporary sibling, fsync, rename. Every
folder the package replaces (a dataset build, a browser, a staged Space) goes through
:func:`swap_folder`.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import shutil
import stat
import sys
import tempfile
import uuid
from pathlib import Path
from typing import Any


def write_bytes_atomic(path: str | Path, data: bytes, *, mode: int = 0o644) -> Path:
    """Write ``data`` to ``path`` through a fsynced temporary sibling and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)  # mkstemp makes 0600; these files are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """UTF-8 text, ``\\n`` line ends, written atomically."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Indented, key-sorted JSON written atomically (non-JSON values become strings)."""
    text = json.dumps(data, indent=2, sort_keys=True, ensure_ascii=False, default=str) + "\n"
    return write_text_atomic(path, text)


class NotOwnFile(OSError):
    """A file a command would write in place (append, truncate, lock) is not a plain file of
    its own folder: a symbolic link, a hard link shared with another file, a FIFO. The message
    names the file."""

    def __str__(self) -> str:
        return str(self.args[0])


def open_own_file(path: str | Path, flags: int, mode: int = 0o644) -> int:
    """``os.open`` for a file written in place inside a folder the package owns (a run's lock,
    ``failures.jsonl``, ``predictions.jsonl``), never writing through to anything outside it.

    A run folder may come from someone's archive: a ``predictions.jsonl`` linked into another
    run, or a lock file linked to ``~/.bashrc``, must not be appended to or truncated. So the
    file is opened with ``O_NOFOLLOW`` (a link is refused, not followed) and ``O_NONBLOCK``
    (a FIFO cannot hang the open), then must be a regular file with no other hard link.
    Raises :class:`NotOwnFile` naming the file; other OSErrors pass through.
    """
    path = Path(path)
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP or (exc.errno == errno.ENXIO and _is_fifo(path)):
            raise _not_own(path) from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:
            raise _not_own(path, st)
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _is_fifo(path: Path) -> bool:
    try:
        return stat.S_ISFIFO(os.lstat(path).st_mode)
    except OSError:
        return False


def _not_own(path: Path, st: os.stat_result | None = None) -> NotOwnFile:
    if st is None:
        st = os.lstat(path)
    if stat.S_ISLNK(st.st_mode):
        what = f"is a symbolic link (to {os.readlink(path)!r})"
    elif stat.S_ISREG(st.st_mode):
        what = f"has {st.st_nlink} hard links (it is shared with another file)"
    elif stat.S_ISDIR(st.st_mode):
        what = "is a folder, not a file"
    elif stat.S_ISFIFO(st.st_mode):
        what = "is a FIFO, not a file"
    else:
        what = "is not a regular file"
    exc = NotOwnFile(
        f"{path}: {what}; refusing to write through it (a folder's files must be its own:"
        " remove it, or use a new folder)"
    )
    exc.filename = str(path)
    return exc


def refuse_not_own(path: str | Path) -> None:
    """Raise :class:`NotOwnFile` if ``path`` exists and is not a plain file of its own (a link,
    a shared hard link, a FIFO, a folder); nothing is opened. For checks made before a command
    writes anything."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:
        raise _not_own(path, st)


_RENAME_EXCHANGE = 2  # linux/fs.h
_AT_FDCWD = -100


def _load_renameat2():
    """glibc's ``renameat2`` (Linux 3.15+, glibc 2.28+), or None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_renameat2 = _load_renameat2()


def exchange_paths(a: Path, b: Path) -> bool:
    """Swap what ``a`` and ``b`` name in one atomic step (``renameat2(RENAME_EXCHANGE)``).

    Returns False, having changed nothing, where the system or the file system cannot do it
    (not Linux, an old kernel or libc, a file system without the flag); the caller then falls
    back to two renames. Raises OSError for any other failure.
    """
    if _renameat2 is None:
        return False
    rc = _renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(a), None, str(b))


def swap_folder(staged: Path, target: Path, old_prefix: str) -> Path | None:
    """Put the finished folder ``staged`` at ``target``, replacing what is there.

    Where the system allows it (Linux), the two folders trade names in one atomic step
    (:func:`exchange_paths`): at no moment is there no ``target``, and a SIGKILL at any point
    leaves either the old folder at ``target`` and the new one at ``staged``, or the other way
    round. The old folder is then renamed to ``<old_prefix><hex>`` beside it. Elsewhere an
    existing ``target`` is first renamed aside to ``<old_prefix><hex>``; if putting ``staged``
    in place then fails, the old folder is put back, so a failure never leaves no ``target``
    (a kill between the two renames does, for that instant). The caller has already decided
    that ``target`` may be replaced (each caller recognises its own folders by a marker), and
    recognises both ``staged``'s name and ``old_prefix`` as its own leftovers.

    Returns the moved-aside folder for the caller to remove (``None`` when there was none): a
    caller whose leftovers carry a marker removes it with a cleanup that never raises, so a
    failure leaves a folder the next run recognises.
    """
    if not target.exists():
        staged.rename(target)
        return None
    old = target.parent / f"{old_prefix}{uuid.uuid4().hex[:8]}"
    if exchange_paths(staged, target):
        try:
            staged.rename(old)  # ``staged`` now holds the old folder
        except OSError:
            return staged  # still recognisable by the caller under the staged name
        return old
    target.rename(old)
    try:
        staged.rename(target)
    except BaseException:
        old.rename(target)
        raise
    return old


def swap_folder_and_drop_old(staged: Path, target: Path, old_prefix: str) -> None:
    """:func:`swap_folder`, then the old folder removed best-effort."""
    old = swap_folder(staged, target, old_prefix)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)

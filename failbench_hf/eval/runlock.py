"""One writer per run folder: an exclusive ``fcntl.flock`` on ``RUN/.failbench-eval.lock``.

Two ``failbench eval`` processes on one ``--out`` would each ask every pending sample (paying
twice) and append every line twice, after which resume, score, merge and report all refuse the
folder. So a run takes an exclusive, non-blocking lock on a file in its folder before it reads
or writes anything there; a second process is told which process holds it and stops.

``flock`` locks belong to the open file and are released by the kernel when the holder exits,
however it exits: a SIGKILLed run leaves the file behind but never a stale lock. The file holds
the holder's pid, host and start time, for the message only; it is unlinked on release (while
still locked), and a process that locked a file that was unlinked under it retries on the new
one, so the unlink cannot let two writers in. The file is opened without following a link
(:func:`failbench_hf.atomic.open_own_file`): a lock file in an unpacked archive that links to
another file is refused, never truncated.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import time
from pathlib import Path

from ..atomic import open_own_file

LOCK_FILE = ".failbench-eval.lock"


class RunFolderBusy(RuntimeError):
    """Another process holds the run folder's lock; the message names it."""


class RunLock:
    """The exclusive lock on one run folder (which must exist)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        """Take the lock, or raise :class:`RunFolderBusy` naming the holder
        (:class:`failbench_hf.atomic.NotOwnFile` if the lock file is a link)."""
        while True:
            fd = open_own_file(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                raise RunFolderBusy(
                    f"{self.folder} is being written by another failbench eval or merge ({holder});"
                    " two writers would ask every sample twice. Wait for it to finish (or stop"
                    " it), or use another --out"
                ) from None
            except BaseException:
                os.close(fd)
                raise
            # The previous holder unlinks the file on release: if it did so between our open
            # and our lock, we hold a lock on a file nobody else will ever open. Start over.
            mine = os.fstat(fd)
            try:
                current = os.lstat(self.path)
            except FileNotFoundError:
                current = None
            if current is None or (current.st_ino, current.st_dev) != (mine.st_ino, mine.st_dev):
                os.close(fd)
                continue
            note = f"pid {os.getpid()} on {socket.gethostname()}, since {time.strftime('%Y-%m-%d %H:%M:%S')}"
            os.ftruncate(fd, 0)
            os.pwrite(fd, note.encode("utf-8") + b"\n", 0)
            self._fd = fd
            return self

    def release(self) -> None:
        """Unlink the file (still holding the lock), then release it. Idempotent."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    return text or "a process that has not written its pid yet"

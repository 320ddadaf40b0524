"""Atomic file writes and folders: readers see the old file or folder or the new one, never half.

Every file the package writes that someone may read while it is being written (a run's
``config.json`` and ``results.json``, a merged ``predictions.jsonl``, a manifest, a cached
video) goes through :func:`write_bytes_atomic`: a temporary sibling, fsync, rename. Every
folder the package writes whole and replaces (a dataset build, the cached mini dataset, a
browser, a harness task folder, the judge's episode folder) is a :class:`StagedFolder`: written
beside its target, marked, locked, swapped in, its crashed leftovers cleared by one rule, and
no file in it that the package did not write is ever deleted or replaced.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import json
import logging
import os
import shutil
import stat
import sys
import tempfile
import uuid
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def write_bytes_atomic(
    path: str | Path, data: bytes, *, mode: int = 0o644, durable: bool = True
) -> Path:
    """Write ``data`` to ``path`` through a fsynced temporary sibling and a rename.

    ``durable=False`` skips the fsync, for a cache entry whose reader checks what it reads
    (a crash may leave the entry empty or cut short: a miss, never a wrong answer). On a busy
    disk one fsync can take a tenth of a second; a cold ``failbench judge`` made one per
    episode view for its frame memo alone (issue 24's benchmark)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.chmod(tmp, mode)  # mkstemp makes 0600; these files are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def write_text_atomic(path: str | Path, text: str, *, durable: bool = True) -> Path:
    """UTF-8 text, ``\\n`` line ends, written atomically."""
    return write_bytes_atomic(path, text.encode("utf-8"), durable=durable)


def write_json_atomic(path: str | Path, data: Any, *, durable: bool = True) -> Path:
    """Indented, key-sorted JSON written atomically (non-JSON values become strings)."""
    text = json.dumps(data, indent=2, sort_keys=True, ensure_ascii=False, default=str) + "\n"
    return write_text_atomic(path, text, durable=durable)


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


def read_own_file(path: str | Path) -> bytes:
    """The bytes of a file of a folder the package owns, read without following a link at its
    name (a ``config.json`` linked to ``~/.ssh/id_rsa`` is refused, not read and quoted) and
    without hanging on a FIFO. Raises :class:`NotOwnFile` naming the file, FileNotFoundError
    when there is none; other OSErrors pass through."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise _not_own(path) from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _not_own(path, st)
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb") as fh:
            fd = -1
            return fh.read()
    finally:
        if fd >= 0:
            os.close(fd)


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


# --- a folder written whole: StagedFolder ------------------------------------------------------


class FolderRefused(RuntimeError):
    """A target folder a :class:`StagedFolder` will not replace; the message says why and what
    to do, in one line."""


def remove_tree(path: Path) -> bool:
    """Delete ``path`` as far as possible without raising; returns whether it is gone.

    Errors are logged (the first one, with a count), never raised: this runs while another error
    is on its way out, or before a command that must not fail for a stale folder.
    """
    errors: list[str] = []

    def onerror(_func, failed, exc_info) -> None:
        errors.append(f"{failed}: {exc_info[1]}")

    try:
        shutil.rmtree(path, onerror=onerror)
    except Exception as exc:  # rmtree itself (not a member) failing, e.g. a vanished parent
        errors.append(f"{path}: {exc}")
    gone = not os.path.lexists(path)
    if errors and not gone:
        log.warning(
            "could not fully remove %s (%d error(s), first: %s); delete it by hand",
            path,
            len(errors),
            errors[0],
        )
    return gone


def _inside(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def _lock_folder(folder: Path, *, wait: bool) -> int | None:
    """An open descriptor of ``folder`` holding its exclusive ``flock``, or None when another
    live process holds it (``wait=False``) or the folder is gone. The OS releases the lock when
    the holder dies, however it dies."""
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        # The folder may have been removed (by a cleaner holding it) while we waited.
        if not os.path.samestat(os.fstat(fd), os.stat(folder, follow_symlinks=False)):
            raise FileNotFoundError(folder)
    except OSError:
        os.close(fd)
        return None
    except BaseException:
        os.close(fd)
        raise
    return fd


def _unlock(fd: int | None) -> None:
    if fd is not None:
        with contextlib.suppress(OSError):
            os.close(fd)  # releases the flock


def _files_of(folder: Path, skip: str) -> dict[str, int]:
    """Every file (and link) under ``folder`` but its top-level ``skip``, as ``{relative posix
    path: size}``; links are listed, never followed."""
    out: dict[str, int] = {}
    for root, dirs, files in os.walk(folder):
        base = Path(root)
        for name in files + [d for d in dirs if (base / d).is_symlink()]:
            rel = (base / name).relative_to(folder).as_posix()
            if rel != skip:
                out[rel] = os.lstat(base / name).st_size
    return out


class StagedFolder:
    """A folder written whole: beside its target, marked, locked, swapped in.

    The one owner of every folder the package writes as a unit (a dataset build, the cached
    mini dataset, ``failbench browse``'s pages, ``harness-tasks``' task folder, the judge's
    episode folder). Use::

        staged = StagedFolder(out, "build", command="failbench build", what="a FailBench build")
        staged.check_target()        # before anything is read: refused in one line, or fine
        with staged:                 # .OUT.tmp-<pid>-<hex> beside OUT, marked and locked
            ... write into staged.path ...
            staged.commit()          # the marker lists what was written; swapped in for OUT

    The rules, one for every kind:

    * **The target** may be missing, an empty folder, or a folder this kind wrote: it holds the
      marker ``.failbench-<kind>``, and every file in it is one the marker lists (the files the
      commit found in the folder it swapped in). Anything else (a file, a link, a folder of
      someone's work, a file the user added to an earlier output) is refused, naming the
      files, and never deleted or replaced. Nor may the target be the current directory or
      contain it (``--out .``): the shell would be left in a deleted folder.
    * **Marked and locked at every moment.** The staging folder is created empty, locked
      (``flock`` on the folder itself, held until the ``with`` block ends; the OS releases it
      however the process dies) and gets its marker before anything else. A folder is removed
      marker last. So a SIGKILL at any point leaves a folder that is marked, empty, or holds
      nothing but a half-written marker.
    * **One leftover rule.** A sibling ``.OUT.tmp-*`` or ``.OUT.old-*`` in one of those states
      whose lock nobody holds is a crashed writer's and is removed (:meth:`clean_leftovers`): a
      running writer's folder is never touched, nor is a folder with anything in it but no
      marker. Only the files its marker lists are removed from a committed folder; a staging
      folder that never committed holds only what its writer wrote. No process ids are read.
    * **The swap** trades the two folders' names in one step where the system allows it
      (:func:`swap_folder`); the replaced folder is removed by the same rule.
    """

    def __init__(
        self,
        target: str | Path,
        kind: str,
        *,
        command: str = "failbench",
        what: str | None = None,
        flag: str = "--out",
    ) -> None:
        self.target = Path(os.path.abspath(target))
        self.given = Path(target)
        self.kind = kind
        self.marker_name = f".failbench-{kind}"
        self.command = command
        self.what = what or f"a folder {command} wrote"
        self.flag = flag
        self.path = self._new_path()
        self._lock: int | None = None
        self.committed = False

    # -- the marker -------------------------------------------------------------------------

    @property
    def header(self) -> str:
        """The marker's content until the folder is committed (fixed, so a half-written one is
        recognised as a prefix of it)."""
        return json.dumps({"failbench": self.kind}, sort_keys=True) + "\n"

    def read_marker(self, folder: Path) -> dict[str, Any] | None:
        """The marker of ``folder`` if it is this kind's (a regular file, JSON, right kind)."""
        marker = folder / self.marker_name
        try:
            if marker.is_symlink() or not marker.is_file() or marker.stat().st_size > 2**26:
                return None
            data = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("failbench") != self.kind:
            return None
        files = data.get("files")
        if files is not None and not isinstance(files, dict):
            return None
        return data

    def is_complete(self, folder: Path | None = None) -> bool:
        """Whether ``folder`` (default the target) is a committed folder of this kind with every
        file its marker lists present at the recorded size."""
        folder = self.target if folder is None else folder
        info = self.read_marker(folder)
        if info is None or info.get("files") is None:
            return False
        for rel, size in info["files"].items():
            try:
                if os.lstat(folder / rel).st_size != size:
                    return False
            except OSError:
                return False
        return True

    # -- the target ------------------------------------------------------------------------

    def _refuse(self, why: str) -> FolderRefused:
        return FolderRefused(f"{self.flag} {self.given} {why}")

    def check_target(self) -> None:
        """Refuse (:class:`FolderRefused`) a target whose replacement could destroy a file this
        kind did not write; checked before anything is read, and again before the swap."""
        self.check_place()
        self._check_contents()

    def check_place(self) -> None:
        """Refuse a target that is (or contains) the current directory."""
        cwd = Path.cwd().resolve()
        real = self.target.resolve()
        if real == cwd:
            raise self._refuse(
                f"is the current directory; {self.command} replaces its output folder as a"
                " whole, so name a folder of its own"
            )
        if _inside(cwd, real):
            raise self._refuse(
                f"contains the current directory ({cwd}); {self.command} replaces its output"
                " folder as a whole, so name a folder that does not hold your working directory"
            )

    def _check_contents(self) -> None:
        target = self.target
        if target.is_symlink():
            raise self._refuse(
                f"is a symlink (to {os.readlink(target)}); give the folder itself,"
                f" {self.command} replaces its output folder and would not follow the link"
            )
        if not target.exists():
            return
        if not target.is_dir():
            raise self._refuse("exists and is not a folder; refusing to replace it")
        try:
            found = _files_of(target, self.marker_name)
            empty = not any(target.iterdir())
        except OSError as exc:
            raise self._refuse(f"cannot be listed ({exc.strerror or exc})") from exc
        if empty:
            return
        info = self.read_marker(target)
        if info is None:
            entries = sorted(p.name for p in target.iterdir())
            shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
            raise self._refuse(
                f"exists and is not {self.what} (no {self.marker_name} marker; it holds"
                f" {shown}); {self.command} only ever replaces a folder it wrote. Choose a new"
                " or empty folder, or remove this one yourself"
            )
        foreign = sorted(set(found) - set(info.get("files") or {}))
        if foreign:
            shown = ", ".join(foreign[:3]) + (
                f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
            )
            raise self._refuse(
                f"holds {len(foreign)} file(s) {self.command} did not write ({shown}); it never"
                " deletes or replaces those: move them out of the folder, or choose another one"
            )

    # -- leftovers -------------------------------------------------------------------------

    def _prefixes(self) -> tuple[str, str]:
        return f".{self.target.name}.tmp-", f".{self.target.name}.old-"

    def _new_path(self) -> Path:
        tmp = self._prefixes()[0]
        return self.target.parent / f"{tmp}{os.getpid()}-{uuid.uuid4().hex[:8]}"

    def is_leftover(self, folder: Path) -> bool:
        """Whether ``folder`` is in a state a writer of this kind leaves it in: marked, empty,
        or holding nothing but a (possibly half-written) marker."""
        if self.read_marker(folder) is not None:
            return True
        try:
            entries = os.listdir(folder)
        except OSError:
            return False
        if not entries:
            return True
        if entries != [self.marker_name]:
            return False
        marker = folder / self.marker_name
        try:
            if marker.is_symlink() or not marker.is_file() or marker.stat().st_size > 4096:
                return False
            return self.header.startswith(marker.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError):
            return False

    def clean_leftovers(self, *, prefix: str | None = None) -> list[Path]:
        """Remove what crashed writers of the target left beside it (with ``prefix``: of every
        target in its folder whose name starts so, e.g. a cache of many keys); returns the
        folders removed. Never raises."""
        removed: list[Path] = []
        parent = self.target.parent
        try:
            siblings = sorted(parent.iterdir()) if parent.is_dir() else []
        except OSError:
            return removed
        for p in siblings:
            name = p.name
            if prefix is not None:
                ours = name.startswith(f".{prefix}") and (".tmp-" in name or ".old-" in name)
            else:
                ours = name.startswith(self._prefixes())
            if not ours or p.is_symlink() or not p.is_dir():
                continue
            if not self.is_leftover(p):
                if prefix is None:
                    log.warning("%s looks like a temporary folder but has no marker: left alone", p)
                continue
            if self.remove(p):
                log.info("removed %s, left by an interrupted %s", p, self.command)
                removed.append(p)
        return removed

    def remove(self, folder: Path, *, locked: bool = False) -> bool:
        """Delete one of this kind's folders so that it stays recognisable until it is gone;
        never raises. A committed folder loses only the files its marker lists (a file someone
        added stays, and so do the marker and the folder); everything but the marker goes
        first, then the marker, then the folder, under the folder's lock (``locked``: the
        caller holds it; False is returned when another live process does)."""
        fd = None
        if not locked:
            fd = _lock_folder(folder, wait=False)
            if fd is None:
                return not os.path.lexists(folder)
        try:
            info = self.read_marker(folder)
            listed = None if info is None else info.get("files")
            try:
                if listed is None:
                    members = [folder / e for e in os.listdir(folder) if e != self.marker_name]
                else:
                    members = [folder / rel for rel in listed]
            except FileNotFoundError:
                return True
            except OSError as exc:
                log.warning("could not list %s (%s); delete it by hand", folder, exc)
                return False
            for member in members:
                try:
                    if member.is_dir() and not member.is_symlink():
                        remove_tree(member)
                    else:
                        os.unlink(member)
                except FileNotFoundError:
                    pass
                except OSError as exc:
                    log.warning("could not remove %s (%s); delete it by hand", member, exc)
            if listed is not None:  # the folders the listed files were in, deepest first
                for root, _dirs, _files in sorted(os.walk(folder), key=lambda t: -len(t[0])):
                    if Path(root) != folder:
                        with contextlib.suppress(OSError):
                            os.rmdir(root)
            try:
                left = [e for e in os.listdir(folder) if e != self.marker_name]
                if left:
                    if listed is not None:
                        log.warning(
                            "%s: kept %s, not written by %s", folder, left[:3], self.command
                        )
                    return False
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(folder / self.marker_name)
                os.rmdir(folder)
            except FileNotFoundError:
                pass
            except OSError as exc:
                log.warning("could not fully remove %s (%s); delete it by hand", folder, exc)
            return not os.path.lexists(folder)
        finally:
            _unlock(fd)

    # -- writing ---------------------------------------------------------------------------

    def __enter__(self) -> StagedFolder:
        self.target.parent.mkdir(parents=True, exist_ok=True)
        for _attempt in range(5):
            self.path.mkdir()
            # Between the mkdir and the lock the folder is empty, which a concurrent writer's
            # cleanup may remove as a crashed writer's: then start again under a new name.
            fd = _lock_folder(self.path, wait=True)
            if fd is None:
                self.path = self._new_path()
                continue
            try:
                with open(
                    open_own_file(
                        self.path / self.marker_name, os.O_WRONLY | os.O_CREAT | os.O_EXCL
                    ),
                    "w",
                    encoding="utf-8",
                ) as fh:
                    fh.write(self.header)
            except BaseException:
                self.remove(self.path, locked=True)
                _unlock(fd)
                raise
            self._lock = fd
            return self
        raise FolderRefused(f"{self.target}: could not create a temporary folder beside it")

    def commit(self, *, keep_existing: bool = False, info: dict[str, Any] | None = None) -> None:
        """Record in the marker every file written (and ``info``), then put the folder at the
        target; a folder of this kind there is moved aside and removed. ``keep_existing``: a
        complete folder already at the target (another process's, made from the same input)
        wins, and this one is dropped."""
        marker = {
            **(info or {}),
            "failbench": self.kind,
            "files": _files_of(self.path, self.marker_name),
        }
        write_bytes_atomic(
            self.path / self.marker_name,
            (json.dumps(marker, sort_keys=True, ensure_ascii=False) + "\n").encode("utf-8"),
        )
        if keep_existing and self.is_complete():
            self.remove(self.path, locked=True)
            self.path = self.target
            self.committed = True
            return
        self.check_target()  # the folder may have changed while this one was written
        if self.target.is_dir() and not any(self.target.iterdir()):
            with contextlib.suppress(OSError):
                self.target.rmdir()  # empty, checked: the swap then is a plain rename
        old = swap_folder(self.path, self.target, self._prefixes()[1])
        self.path = self.target
        self.committed = True
        if old is not None:
            self.remove(old)  # a failure leaves a marked .old-* folder the next writer removes

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.committed:
            self.remove(self.path, locked=self._lock is not None)
        _unlock(self._lock)
        self._lock = None

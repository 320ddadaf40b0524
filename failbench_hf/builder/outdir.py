"""Where a build may write, what it may replace, and how it cleans up after a crashed build.

``failbench build --out DIR`` replaces ``DIR`` as a whole (the new dataset is written into a
temporary sibling, then renamed into place), so ``DIR`` is deleted when a build finishes. That is
only safe when ``DIR`` holds nothing but an earlier build. The rules, checked before any source
is read and again just before the replacement:

* ``DIR`` may be missing, an empty folder, or a previous FailBench build: a folder holding the
  marker file :data:`MARKER_NAME` that every build writes first. Anything else (a file, a symlink,
  a folder of someone's work, a build made before the marker existed) is refused, never deleted.
* ``DIR`` may not be the current directory (``--out .``) nor contain it: the shell would be left
  in a deleted folder, and ``.`` is almost always a typo for a folder name.
* ``DIR`` may not be the sources root or lie inside it, and the sources root may not lie inside
  ``DIR``: replacing ``DIR`` would delete the source releases.

Crashed builds. A build writes into ``.DIR.tmp-<pid>-<hex>`` and moves the build it replaces
to ``.DIR.old-<hex>`` before deleting it. A SIGKILL, a power cut or a full disk can leave either
behind, at any moment, so a build's folder is kept recognisable at every moment: it is created
empty, then gets the marker, and is deleted marker last (:func:`remove_build`), so a leftover is a
marked build, an empty folder or one holding nothing but a marker (:func:`is_own_leftover`). A
running build holds an exclusive ``flock`` on its marker for as long as it writes (the OS releases
it when the process dies, however it dies), so the next build into the same ``DIR`` removes
exactly the leftovers whose marker nobody holds: a concurrent build's folder is never touched, and
a folder with anything in it but no marker is never touched either. The swap itself trades the
two folders' names in one step where the system allows it (:func:`~failbench_hf.atomic.swap_folder`).

Cleanup never raises: on a full disk even closing a file can fail, and an error while cleaning up
must neither hide the error that caused it nor leave the temporary folder filling the disk.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import shutil
import uuid
from pathlib import Path
from typing import IO

from ..atomic import swap_folder

log = logging.getLogger(__name__)

MARKER_NAME = ".failbench-build"
# Fixed content: the output folder stays byte-identical from one build to the next.
MARKER_TEXT = json.dumps({"failbench_build": 1}, sort_keys=True) + "\n"


class OutDirError(RuntimeError):
    """An ``--out`` folder the build refuses to write to; the message says why and what to do."""


def is_build(folder: Path) -> bool:
    """Whether ``folder`` holds the marker of a FailBench build (a regular file, right content)."""
    marker = folder / MARKER_NAME
    try:
        if marker.is_symlink() or not marker.is_file():
            return False
        data = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("failbench_build") == 1


def _inside(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def check_out_dir(out: str | Path, *, sources_root: str | Path | None = None) -> Path:
    """Refuse an output folder whose replacement could destroy files; returns it as a Path."""
    out = Path(out)
    real_out = out.resolve()
    try:
        # A name that is not UTF-8 reaches Python as lone surrogates, which pyarrow (the parquet
        # writer) and the card's text cannot encode: refused before any source is read.
        str(real_out).encode("utf-8")
    except UnicodeEncodeError:
        shown = os.fsencode(real_out).decode("utf-8", "backslashreplace")
        raise OutDirError(
            f"--out {shown} is not a UTF-8 path; the dataset's files are named in UTF-8, so "
            "give a folder whose name (and whose parents' names) are UTF-8"
        ) from None
    cwd = Path.cwd().resolve()
    if real_out == cwd:
        raise OutDirError(
            f"--out {out} is the current directory; a build replaces its output folder as a "
            "whole, so name a folder of its own (e.g. --out failbench_ds)"
        )
    if _inside(cwd, real_out):
        raise OutDirError(
            f"--out {out} contains the current directory ({cwd}); a build replaces its output "
            "folder as a whole, so name a folder that does not hold your working directory"
        )
    if sources_root is not None:
        real_src = Path(sources_root).resolve()
        if _inside(real_out, real_src):
            where = "the sources root" if real_out == real_src else "inside the sources root"
            raise OutDirError(
                f"--out {out} is {where} ({real_src}); write the dataset outside it "
                "(e.g. next to it)"
            )
        if _inside(real_src, real_out):
            raise OutDirError(
                f"the sources root {sources_root} is inside --out {out}; replacing --out would "
                "delete the source releases, so write the dataset elsewhere"
            )
    if out.is_symlink():
        raise OutDirError(
            f"--out {out} is a symlink (to {os.readlink(out)}); give the folder itself, a build "
            "replaces its output folder and would not follow the link"
        )
    if out.exists():
        if not out.is_dir():
            raise OutDirError(f"--out {out} exists and is not a folder; refusing to replace it")
        if not is_build(out):
            try:
                entries = sorted(p.name for p in out.iterdir())
            except OSError as exc:
                raise OutDirError(f"--out {out}: cannot list the folder ({exc.strerror})") from exc
            if entries:
                shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
                raise OutDirError(
                    f"--out {out} exists and is not a FailBench build (no {MARKER_NAME} marker; "
                    f"it holds {shown}); a build replaces its output folder as a whole, so it "
                    "only ever replaces an earlier build. Choose a new or empty folder, or "
                    "remove this one yourself"
                )
    return out


def leftover_prefixes(out: Path) -> tuple[str, str]:
    """The name prefixes of ``out``'s temporary siblings: being written, and being replaced."""
    return f".{out.name}.tmp-", f".{out.name}.old-"


def remove_tree(path: Path) -> bool:
    """Delete ``path`` as far as possible without raising; returns whether it is gone.

    Errors are logged (the first one, with a count), never raised: this runs while another error
    is on its way out, or before a build that must not fail for a stale folder.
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


def _lock_nb(marker: Path) -> IO[bytes] | None:
    """The marker opened and locked without waiting, or None when a live build holds it."""
    try:
        fh = open(marker, "rb")  # noqa: SIM115 - the caller closes it; flock needs the descriptor
    except OSError:
        return None
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        return None
    return fh


def _unlocked(marker: Path) -> bool:
    """Whether no live process holds the marker's lock (so its build is over, however it ended)."""
    fh = _lock_nb(marker)
    if fh is None:
        return False
    fh.close()
    return True


def is_own_leftover(folder: Path) -> bool:
    """Whether ``folder`` (named like a temporary sibling) is in a state a build leaves it in.

    A build's folder holds the marker from the moment it is more than empty until the moment it
    is empty again: :class:`Staging` creates the folder and then the marker (in between it is
    empty, then it holds a marker being written), and :func:`remove_build` deletes everything
    but the marker, then the marker, then the folder. So at every moment of a build, a swap and
    a removal the folder is a marked build, an empty folder, or a folder holding nothing but a
    (possibly half-written) marker; a SIGKILL at any point leaves one of those. Anything else
    is not a build's and is never touched.
    """
    if is_build(folder):
        return True
    try:
        entries = os.listdir(folder)
    except OSError:
        return False
    if not entries:
        return True
    if entries != [MARKER_NAME]:
        return False
    marker = folder / MARKER_NAME
    try:
        if marker.is_symlink() or not marker.is_file() or marker.stat().st_size > 4096:
            return False
        return MARKER_TEXT.startswith(marker.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        return False


def remove_build(folder: Path, *, locked: bool = False) -> bool:
    """Delete a build's folder so that it stays recognisable until it is gone; never raises.

    Everything but the marker goes first, then the marker, then the (empty) folder, while this
    process holds the marker's lock (so a build running into the folder, or a second cleaner,
    is never raced; ``locked``: the caller holds it). Returns whether the folder is gone; False
    also when another live process holds the marker. Errors are logged, never raised.
    """
    marker = folder / MARKER_NAME
    lock = None
    if not locked and os.path.lexists(marker):
        lock = _lock_nb(marker)
        if lock is None:
            return False  # a live build holds it (or is removing it)
    try:
        try:
            entries = [e for e in os.listdir(folder) if e != MARKER_NAME]
        except FileNotFoundError:
            return True
        except OSError as exc:
            log.warning("could not list %s (%s); delete it by hand", folder, exc)
            return False
        for name in entries:
            member = folder / name
            if member.is_dir() and not member.is_symlink():
                remove_tree(member)
            else:
                try:
                    os.unlink(member)
                except FileNotFoundError:
                    pass
                except OSError as exc:
                    log.warning("could not remove %s (%s); delete it by hand", member, exc)
        try:
            if any(e != MARKER_NAME for e in os.listdir(folder)):
                return False  # remove_tree said what is in the way; the marker stays
            with contextlib.suppress(FileNotFoundError):
                os.unlink(marker)
            os.rmdir(folder)
        except FileNotFoundError:
            pass
        except OSError as exc:
            log.warning("could not fully remove %s (%s); delete it by hand", folder, exc)
        return not os.path.lexists(folder)
    finally:
        if lock is not None:
            with contextlib.suppress(OSError):
                lock.close()


def clean_leftovers(out: str | Path) -> list[Path]:
    """Remove what crashed builds into ``out`` left beside it; returns the folders removed.

    Only siblings named ``.<out>.tmp-*`` / ``.<out>.old-*`` in a state a build leaves them in
    (:func:`is_own_leftover`) and whose marker no running build holds. Never raises.
    """
    out = Path(out)
    prefixes = leftover_prefixes(out)
    removed: list[Path] = []
    try:
        siblings = sorted(out.parent.iterdir()) if out.parent.is_dir() else []
    except OSError:
        return removed
    for p in siblings:
        if not p.name.startswith(prefixes) or p.is_symlink() or not p.is_dir():
            continue
        if not is_own_leftover(p):
            log.warning("%s looks like a build's temporary folder but has no marker: left alone", p)
            continue
        if remove_build(p):
            log.info("removed %s, left by an interrupted build", p)
            removed.append(p)
    return removed


class Staging:
    """The temporary sibling a build writes into, marked and locked for as long as it is open."""

    def __init__(self, out: Path):
        self.out = out
        self.path = self._new_path()
        self._lock: IO[str] | None = None

    def _new_path(self) -> Path:
        return (
            self.out.parent
            / f"{leftover_prefixes(self.out)[0]}{os.getpid()}-{uuid.uuid4().hex[:8]}"
        )

    def __enter__(self) -> Staging:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        for _attempt in range(5):
            self.path.mkdir()
            # Between the mkdir and the lock the folder is empty or holds a bare marker, which a
            # concurrent build's cleanup may remove as a crashed build's: then start again.
            marker = self.path / MARKER_NAME
            try:
                fh = open(marker, "w", encoding="utf-8")  # noqa: SIM115 - held open
            except FileNotFoundError:
                self.path = self._new_path()
                continue
            try:
                fcntl.flock(fh, fcntl.LOCK_EX)
                if not os.path.samestat(os.fstat(fh.fileno()), os.stat(marker)):
                    raise FileNotFoundError(marker)
            except FileNotFoundError:
                fh.close()
                self.path = self._new_path()
                continue
            except BaseException:
                remove_build(self.path, locked=True)
                fh.close()
                raise
            try:
                fh.write(MARKER_TEXT)
                fh.flush()
                os.chmod(fh.name, 0o644)
            except BaseException:
                remove_build(self.path, locked=True)
                fh.close()
                raise
            self._lock = fh
            return self
        raise OutDirError(f"{self.out}: could not create a temporary folder beside it")

    def replace_target(self) -> None:
        """Put the staged folder at ``out``; an earlier build there is moved aside, then removed."""
        check_out_dir(self.out)  # the folder may have changed while the build ran
        old = swap_folder(self.path, self.out, leftover_prefixes(self.out)[1])
        self.path = self.out
        if old is not None:
            remove_build(old)  # a failure leaves a marked .old-* folder the next build removes

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and self.path != self.out:
            remove_build(self.path, locked=self._lock is not None)
        if self._lock is not None:
            with contextlib.suppress(OSError):
                self._lock.close()  # releases the flock
            self._lock = None

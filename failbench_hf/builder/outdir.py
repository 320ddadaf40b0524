"""Where a build may write and what it may replace: a build's output folder is an
:class:`~failbench_hf.atomic.StagedFolder` of kind ``build``.

``failbench build --out DIR`` replaces ``DIR`` as a whole (the new dataset is written into a
temporary sibling, then swapped into place), so ``DIR`` is deleted when a build finishes. That is
only safe when ``DIR`` holds nothing but an earlier build. The rules, checked before any source
is read and again just before the replacement:

* ``DIR`` may be missing, an empty folder, or a previous FailBench build: a folder holding the
  marker file :data:`MARKER_NAME` that every build writes first, and no file but the ones that
  marker lists. Anything else (a file, a symlink, a folder of someone's work, a build made before
  the marker existed, a file added to a build) is refused, never deleted.
* ``DIR`` may not be the current directory (``--out .``) nor contain it: the shell would be left
  in a deleted folder, and ``.`` is almost always a typo for a folder name.
* ``DIR`` may not be the sources root or lie inside it, and the sources root may not lie inside
  ``DIR``: replacing ``DIR`` would delete the source releases.

Crashed builds leave ``.DIR.tmp-*`` or ``.DIR.old-*`` beside ``DIR``; the next build removes
those nobody holds the lock of, by the one leftover rule of
:class:`~failbench_hf.atomic.StagedFolder` (marker and lock; a concurrent build's folder and any
folder without the marker are left alone). Cleanup never raises: on a full disk even closing a
file can fail, and an error while cleaning up must neither hide the error that caused it nor
leave the temporary folder filling the disk.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..atomic import FolderRefused, StagedFolder

KIND = "build"
MARKER_NAME = f".failbench-{KIND}"


class OutDirError(FolderRefused):
    """An ``--out`` folder the build refuses to write to; the message says why and what to do."""


def staged_build(out: str | Path) -> StagedFolder:
    """The staged folder of a build into ``out`` (not yet created)."""
    return StagedFolder(out, KIND, command="a build", what="a FailBench build")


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
    staged = staged_build(out)
    try:
        staged.check_place()
    except FolderRefused as exc:
        raise OutDirError(str(exc)) from None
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
    try:
        staged.check_target()
    except FolderRefused as exc:
        raise OutDirError(str(exc)) from None
    return out

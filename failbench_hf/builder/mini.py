"""The embedded default dataset (``--dataset mini``, ``failbench demo``), built once and cached.

It is made by the real pipeline, not shipped: ``failbench fixtures --scale mini`` trees for all 14
sources, then a whole-pool build (every eligible candidate, no sampling: 2 failures + 2 successes
per source, reflect 3 failures). Building takes seconds and needs no network, so the package
carries no binary data and the mini dataset always matches the code that reads it.

Cache: ``$FAILBENCH_CACHE`` or ``~/.cache/failbench``, one folder per key
``mini-<package version>-<code fingerprint>``. The fingerprint hashes the modules that decide the
dataset's content (fixtures, adapters, builder, schema, registry, media), so a development
checkout whose code changed under an unchanged version number does not read a stale cache. A
folder counts as complete only when its ``COMPLETE`` record exists and every file it lists has
the recorded size; otherwise it is rebuilt. The build is a :class:`~failbench_hf.atomic.StagedFolder`
(kind ``mini``: written beside the key's folder, marked, locked, swapped in), under a per-key
file lock so concurrent callers build it once and never see half. A build killed mid-way
(SIGKILL, a full disk) leaves its ``.<key>.tmp-*`` folder behind, fixture trees and all; every
call removes those of any key that nobody holds, by the staged folder's one leftover rule.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
from collections.abc import Iterable, Iterator
from pathlib import Path

from ..atomic import StagedFolder, remove_tree
from ..resources import cache_root
from ..subsets import SUBSETS, parse_subset_list
from ..version import __version__

COMPLETE_NAME = "COMPLETE"
_PACKAGE = Path(__file__).resolve().parent.parent
# What decides the mini dataset's bytes; hashed into the cache key.
_FINGERPRINTED = (
    "fixtures",
    "sources",
    "builder",
    "subsets.py",
    "schema.py",
    "media",
)


def code_fingerprint() -> str:
    """A short hash of the package code that determines the mini dataset's content."""
    h = hashlib.sha256()
    for name in _FINGERPRINTED:
        base = _PACKAGE / name
        files = sorted(base.rglob("*")) if base.is_dir() else [base]
        for f in files:
            if f.is_file() and f.suffix in (".py", ".json") and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(_PACKAGE)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:12]


def _key(names: list[str]) -> str:
    key = f"mini-{__version__}-{code_fingerprint()}"
    if names != list(SUBSETS):
        key += "-" + hashlib.sha256(",".join(names).encode()).hexdigest()[:8]
    return key


def _is_complete(target: Path) -> bool:
    record = target / COMPLETE_NAME
    try:
        info = json.loads(record.read_text(encoding="utf-8"))
        files = info["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    for rel, size in files.items():
        p = target / rel
        if not p.is_file() or p.stat().st_size != size:
            return False
    return bool(files)


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _staged(target: Path) -> StagedFolder:
    return StagedFolder(target, "mini", command="the mini dataset's build", flag="cache folder")


def clean_leftovers(root: Path) -> list[Path]:
    """Remove the temporary folders of crashed mini builds in ``root`` (of any key); never
    raises. Only those nobody holds, by :class:`~failbench_hf.atomic.StagedFolder`'s rule."""
    return _staged(root / "mini").clean_leftovers(prefix="mini-")


def ensure_mini_dataset(
    cache_dir: Path | None = None,
    *,
    subsets: Iterable[str] | str | None = None,
    progress: bool = False,
) -> Path:
    """The folder of the cached mini dataset (loadable with ``datasets.load_dataset``).

    Builds it first when missing or incomplete. ``subsets`` restricts it to some sources (tests
    use that; the default is all 14 and is what ``--dataset mini`` means).
    """
    from .. import fixtures
    from .pipeline import build

    names = parse_subset_list(subsets)
    root = cache_root(cache_dir)
    key = _key(names)
    target = root / key
    clean_leftovers(root)
    if _is_complete(target):
        return target / "dataset"
    with _locked(root / f".{key}.lock"):
        if _is_complete(target):  # another process built it while we waited
            return target / "dataset"
        staged = _staged(target)
        with staged:
            tmp = staged.path
            fixtures.write(tmp / "sources", "mini", subsets=names, progress=progress)
            result = build(
                tmp / "sources", tmp / "dataset", subsets=names, whole_pool=True, progress=progress
            )
            # The fixture trees served their purpose; the dataset alone is the cache.
            remove_tree(tmp / "sources")
            files = {
                str(p.relative_to(tmp)): p.stat().st_size
                for p in sorted((tmp / "dataset").rglob("*"))
                if p.is_file()
            }
            record = {
                "package_version": __version__,
                "code_fingerprint": code_fingerprint(),
                "subsets": names,
                "n": result.emitted.n,
                "manifest_sha256": result.manifest_sha256,
                "files": files,
            }
            (tmp / COMPLETE_NAME).write_text(
                json.dumps(record, indent=1, sort_keys=True) + "\n", encoding="utf-8"
            )
            staged.commit()  # an incomplete earlier attempt (ours, marked) is replaced
    return target / "dataset"

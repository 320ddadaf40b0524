"""Old module paths, kept for one release: ``failbench_hf.leaderboard`` still imports.

The readers of finished runs moved into :mod:`failbench_hf.results` and ``build/`` became
``builder/`` (0.1 -> 0.2). Their old paths keep working (tests, ``upload_scripts/``, anyone's
scripts, code written against the old layout on other branches) without a file or folder left
at the old path: a file there would make git see the move as "rewritten + added" instead of a
rename, so edits made to the old file on another branch would not follow it; a ``build/``
folder is what the rename is for (the standard Python ``.gitignore`` ignores it).

Instead :class:`MovedFinder`, put first on ``sys.meta_path`` by ``failbench_hf/__init__.py``,
answers for the old names only (:func:`new_name`; every other name it passes on at the cost of
a dict lookup): it imports the module at its new path and hands that very module out under the
old name. So ``from failbench_hf.leaderboard import X``, ``import failbench_hf.build.mini`` and
``monkeypatch.setattr`` on either name all act on one module (one class ``BuildError``, so an
``except`` written either way catches it), and nothing is imported until an old name is used.
It comes before the path finder because a submodule of an aliased package (``build.mini``)
would otherwise be found in the package's folder and loaded a second time under the old name.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import sys
from types import ModuleType

#: Old dotted name -> where the module lives now. Remove in 0.2.
MOVED: dict[str, str] = {
    "failbench_hf.analysis": "failbench_hf.results.analysis",
    "failbench_hf.browse": "failbench_hf.results.browse",
    "failbench_hf.leaderboard": "failbench_hf.results.leaderboard",
    "failbench_hf.eval.report": "failbench_hf.results.report",
    "failbench_hf.build.builder": "failbench_hf.builder.pipeline",
    # `from failbench_hf.build import builder` looks the submodule up under the package's real
    # name, failbench_hf.builder.builder.
    "failbench_hf.builder.builder": "failbench_hf.builder.pipeline",
}
#: Old package -> new package, for the package and every module in it. Remove in 0.2.
MOVED_PACKAGES: dict[str, str] = {"failbench_hf.build": "failbench_hf.builder"}


def new_name(name: str) -> str | None:
    """Where the module once called ``name`` lives now; None when it did not move."""
    if name in MOVED:
        return MOVED[name]
    for old, new in MOVED_PACKAGES.items():
        if name == old or name.startswith(old + "."):
            return new + name[len(old) :]
    return None


class _AliasLoader:
    """Loads an old name as the module at its new path (the same object, not a copy)."""

    def __init__(self, target: str):
        self.target = target
        self._spec: importlib.machinery.ModuleSpec | None = None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(self.target)
        self._spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        # The import system stamped the alias's spec on the module; it keeps its own, so
        # module.__name__ / __spec__ still say where the code is (tracebacks, pickling, reload).
        module.__spec__ = self._spec


class MovedFinder:
    """A ``sys.meta_path`` finder for the old names (:func:`new_name`)."""

    def find_spec(
        self, name: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        new = new_name(name)
        # A name whose new home does not exist either is not found (so importlib.util.find_spec
        # answers None for it, as it did before the move).
        if new is None or importlib.util.find_spec(new) is None:
            return None
        return importlib.machinery.ModuleSpec(name, _AliasLoader(new))


def install() -> None:
    """Put the finder first, once (a reload of the package adds no second one)."""
    if not any(type(f).__qualname__ == "MovedFinder" for f in sys.meta_path):
        sys.meta_path.insert(0, MovedFinder())

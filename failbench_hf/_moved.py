"""Old module paths, kept for one release: ``failbench_hf.leaderboard`` still imports.

The readers of finished runs moved into :mod:`failbench_hf.results` (0.1 -> 0.2). Their old
paths keep working (tests, ``upload_scripts/push_submission.py``, anyone's scripts) without a
file left at the old path: such a file would make git see the move as "rewritten + added"
instead of a rename, so edits made to the old file on another branch would not follow it.

Instead :class:`MovedFinder`, appended to ``sys.meta_path`` by ``failbench_hf/__init__.py``,
answers for the names in :data:`MOVED` only (real files are found first, by the ordinary path
finder): it imports the module at its new path and hands that very module out under the old
name. So ``from failbench_hf.leaderboard import X``, ``import failbench_hf.eval.report`` and
``monkeypatch.setattr`` on either name all act on one module, and nothing is imported until an
old name is used.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import sys
from types import ModuleType

#: Old dotted name -> where the module lives now. Remove in 0.2.
MOVED: dict[str, str] = {
    "failbench_hf.analysis": "failbench_hf.results.analysis",
    "failbench_hf.browse": "failbench_hf.results.browse",
    "failbench_hf.leaderboard": "failbench_hf.results.leaderboard",
    "failbench_hf.eval.report": "failbench_hf.results.report",
}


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
    """A ``sys.meta_path`` finder for the old names in :data:`MOVED`."""

    def find_spec(
        self, name: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(name)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(name, _AliasLoader(new))


def install() -> None:
    """Append the finder once (idempotent, so a reload of the package adds no second one)."""
    if not any(type(f).__qualname__ == "MovedFinder" for f in sys.meta_path):
        sys.meta_path.append(MovedFinder())

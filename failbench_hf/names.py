"""The "did you mean" of every registry name a user types: subsets, tasks, detectors.

One rule (``difflib.get_close_matches`` against the registry's names) so that an unknown
name is answered the same way by every command that takes one.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the registry names close to ``name``, else ``""``."""
    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.6)
    if not close:
        return ""
    return " (did you mean " + " or ".join(repr(c) for c in close) + "?)"

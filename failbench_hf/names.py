"""The "did you mean" of every registry name a user types: subsets, tasks, detectors.

One rule (``difflib.get_close_matches`` against the registry's names) so that an unknown
name is answered the same way by every command that takes one.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

from .usage import UsageError


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the registry names close to ``name``, else ``""``."""
    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.6)
    if not close:
        return ""
    return " (did you mean " + " or ".join(repr(c) for c in close) + "?)"


class UnknownName(UsageError):
    """A name the user typed that the registry does not hold: a usage error (exit 2, as
    argparse's unknown choice), its message with :func:`did_you_mean`'s close names."""


class UnknownSubset(UnknownName, KeyError):
    """A subset name that is not FailBench's; a KeyError too, as a lookup in ``SUBSETS`` is."""

    def __str__(self) -> str:
        # KeyError's str() is the repr of its argument; this one is a message.
        return str(self.args[0]) if self.args else ""

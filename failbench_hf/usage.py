"""Usage errors: what the user asked for is wrong, not the data it points at.

The command line's exit rule (:func:`failbench_hf.cli.exit_code`) gives these 2, as argparse gives
its own (an unknown option or choice), and every other input error 1. They are raised where the
mistake is seen, which may be below the command line: an unknown subset name is known to be
unknown only by the registry that holds the names.
"""

from __future__ import annotations


class UsageError(ValueError):
    """Options that contradict each other, one required unless another is given, or a value
    spelled wrong. A ValueError, so that a library caller catching bad arguments catches it."""

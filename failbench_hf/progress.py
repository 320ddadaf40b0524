"""The libraries' own progress bars (``datasets``, ``huggingface_hub``), switched in one place.

The package's commands draw their own tqdm bars; ``datasets`` and ``huggingface_hub`` draw
theirs too ("Generating test split", downloads). Under ``--no-progress`` none may show, and while
one of ours is on the screen a library's bar would nest inside it: :func:`library_bars` turns
theirs off for a block and restores what the caller had.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def library_bars(enabled: bool) -> Iterator[None]:
    """Within the block, ``datasets``' and ``huggingface_hub``'s bars are off unless
    ``enabled``; afterwards each is as it was."""
    if enabled:
        yield
        return
    import datasets
    from huggingface_hub.utils import (
        are_progress_bars_disabled,
        disable_progress_bars,
        enable_progress_bars,
    )

    ds_was_on = datasets.is_progress_bar_enabled()
    hub_was_on = not are_progress_bars_disabled()
    datasets.disable_progress_bars()
    disable_progress_bars()
    try:
        yield
    finally:
        if ds_was_on:
            datasets.enable_progress_bars()
        if hub_was_on:
            enable_progress_bars()

"""The mini dataset (all 14 subsets, built by the real builder) once for the harness tests."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def mini_dataset(tmp_path_factory) -> Path:
    from failbench_hf.builder.mini import ensure_mini_dataset

    return ensure_mini_dataset(tmp_path_factory.mktemp("mini-cache"))


@pytest.fixture(scope="module")
def harness_cache(tmp_path_factory, mini_dataset):
    """One FAILBENCH_CACHE for a module's harness runs (media files are reused across its
    tests); the previous value comes back when the module is done."""
    import os

    cache = tmp_path_factory.mktemp("harness-cache")
    before = os.environ.get("FAILBENCH_CACHE")
    os.environ["FAILBENCH_CACHE"] = str(cache)
    yield cache
    if before is None:
        os.environ.pop("FAILBENCH_CACHE", None)
    else:
        os.environ["FAILBENCH_CACHE"] = before

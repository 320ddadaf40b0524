"""One sampling rule per subset: ``failbench_hf.builder.rules.<subset>.RULE`` (appendix A's rules)."""

from __future__ import annotations

import importlib

from ...subsets import get
from ..sampling import SamplingRule


def rule_for(subset: str) -> SamplingRule:
    """The sampling rule of ``subset``."""
    get(subset)
    module = importlib.import_module(f"{__name__}.{subset}")
    return module.RULE

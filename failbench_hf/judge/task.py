"""What makes a run a judged one, for readers of finished runs (``failbench browse``).

Kept apart from :mod:`failbench_hf.judge`'s entry point, which drives the eval loop, so that a
reader of a finished run can recognise a judged run without importing the loop.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from .episodes import is_user_dataset
from .inputs import USER_SUBSET

if TYPE_CHECKING:
    from ..eval.runconfig import RunConfig


def judged_task(task: Any) -> Any:
    """The task's protocol on the user subset: the same TaskConfig with ``subsets`` replaced in
    memory (its YAML, which is what ``config.json`` records and a rerun is compared on, is the
    task's own)."""
    return dataclasses.replace(task, subsets=[USER_SUBSET])


def is_judged_run(config: RunConfig | None) -> bool:
    """Whether a run config is a judged run's (its dataset is a folder of user episodes)."""
    location = config.dataset.get("location") if config is not None else None
    return bool(location) and is_user_dataset(location)


def episode_of(row: Mapping[str, Any]) -> tuple[str, str]:
    """A judged episode's policy and task, read from its dataset row as the judge wrote them
    (the policy in ``provenance.extra``, the task in ``provenance.task``; the instruction when
    the input named no task): the episode table and the browser read them here."""
    prov = row.get("provenance") or {}
    try:
        extra = json.loads(prov.get("extra") or "{}")
    except ValueError:
        extra = {}
    policy = extra.get("policy") if isinstance(extra, Mapping) else None
    return str(policy or ""), str(prov.get("task") or row.get("instruction") or "")

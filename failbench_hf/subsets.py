"""The registry of FailBench's 14 subsets: the one place their facts live.

Every number and label here is taken from the paper's source table (``tab:sources``) and subset
ledger (``tab:subsets``). The builder checks its output against these counts, the dataset card
prints them, the metric reads each subset's domain from here to form the real and sim macros,
and the runner reads the views a detector is shown.

This module depends on the standard library only: the ``failbench_ba`` evaluate module imports
it (through a link in ``metrics/failbench_ba/``) so that the metric and the package agree on the
domains without the metric needing the package installed.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

Domain = Literal["real", "sim"]
Role = Literal["fixed", "wrist", "moving"]
MediaKind = Literal["video", "frames"]

LABEL_NAMES: tuple[str, str] = ("failure", "success")
FAILURE: int = 0
SUCCESS: int = 1


def has_both_classes(n_failure: int, n_success: int) -> bool:
    """The two-class test: a subset with both failures and successes has a balanced accuracy
    and enters the macros; one with a single class (reflect) is scored by that class's recall.
    The registry's subsets (:attr:`Subset.is_two_class`) and the scored data
    (:func:`failbench_hf.scoring.score`) are both tested by it."""
    return n_failure > 0 and n_success > 0


@dataclass(frozen=True)
class ViewSpec:
    """One camera view a detector is shown: its name, how the camera moves, and its media."""

    name: str
    role: Role
    media: MediaKind


@dataclass(frozen=True)
class Subset:
    """One FailBench subset, as the paper's tables describe it."""

    name: str
    source: str
    citation: str
    domain: Domain
    failure_origin: Literal["organic", "planned", "synthetic", "undocumented"]
    rollout_generation: str
    media: MediaKind
    views_shown: str
    # The accepted view layouts, in the order rows list them. Most subsets have one; a source
    # whose camera set depends on the rig (armnetbench's bimanual cells, roboreward's per-source
    # camera) lists each.
    layouts: tuple[tuple[ViewSpec, ...], ...]
    n: int
    n_failure: int
    n_success: int
    # The eligible pool the paper reports before sampling (None where the paper gives none).
    available_n: int | None
    available_failure: int | None
    available_success: int | None
    short_name: str

    @property
    def views(self) -> tuple[ViewSpec, ...]:
        """The canonical layout (the first one)."""
        return self.layouts[0]

    @property
    def is_two_class(self) -> bool:
        """Whether the frozen subset holds both classes (reflect holds failures only)."""
        return has_both_classes(self.n_failure, self.n_success)

    @property
    def frames_per_view(self) -> int | None:
        """Images per view for a start/end-frame subset (2), None for video subsets."""
        return 2 if self.media == "frames" else None

    def accepts_layout(self, views: Iterable[tuple[str, str, str]]) -> bool:
        """True when (name, role, media) triples match one of this subset's layouts exactly."""
        got = tuple(tuple(v) for v in views)
        return any(got == tuple((v.name, v.role, v.media) for v in lay) for lay in self.layouts)


def _v(name: str, role: Role, media: MediaKind = "video") -> ViewSpec:
    return ViewSpec(name, role, media)


# Ordered as DESIGN section 3 and the paper's ledger: by the size of the slice.
# fmt: off
_ALL: tuple[Subset, ...] = (
    Subset("rh20t", "RH20T", "rh20t2024", "real", "organic", "teleoperation", "video",
           "external + wrist", ((_v("external", "fixed"), _v("wrist", "wrist")),),
           300, 147, 153, 12625, 838, 11633, "rh20t"),
    Subset("armnetbench", "ArmNetBench", "armnetbench2026", "real", "organic", "policy", "video",
           "overhead + front + wrist",
           ((_v("overhead", "fixed"), _v("front", "fixed"), _v("wrist", "wrist")),
            (_v("overhead", "fixed"), _v("left_wrist", "wrist"), _v("right_wrist", "wrist"))),
           300, 150, 150, 345, 174, 171, "armnet"),
    Subset("robometersim", "RoboMeterSim (RBM-EVAL)", "robometer2026", "sim", "organic",
           "policy (simulation)", "video", "third-person", ((_v("third_person", "fixed"),),),
           300, 150, 150, None, None, None, "rbmsim"),
    Subset("simplerenv", "SimplerEnv", "simplerenv2024", "sim", "organic", "policy (simulation)",
           "video", "third-person", ((_v("third_person", "fixed"),),),
           300, 150, 150, 2710, 1041, 1669, "simpler"),
    Subset("botfails", "BotFails", "botfails2026", "real", "planned", "teleoperation", "video",
           "high external", ((_v("high_external", "fixed"),),),
           144, 108, 36, 145, 108, 36, "botfail"),
    Subset("ur5fail", "UR5-Fail", "guardian2025", "real", "organic", "policy", "frames",
           "3 external (6 frames)",
           ((_v("viewpoint_0", "fixed", "frames"), _v("viewpoint_1", "fixed", "frames"),
             _v("viewpoint_2", "fixed", "frames")),
            # rows whose files name the views left/right/wrist (a wrist camera among them)
            (_v("left", "fixed", "frames"), _v("right", "fixed", "frames"),
             _v("wrist", "wrist", "frames"))),
           139, 70, 69, 140, 71, 69, "ur5"),
    Subset("reassemble", "REASSEMBLE", "reassemble2025", "real", "organic", "teleoperation",
           "video", "2 external + wrist",
           ((_v("external_1", "fixed"), _v("external_2", "fixed"), _v("wrist", "wrist")),),
           124, 64, 60, 4551, 516, 4035, "reasm."),
    Subset("robometer", "RoboMeter (RBM-1M-OOD)", "robometer2026", "real", "undocumented",
           "policy", "video", "fixed external", ((_v("external", "fixed"),),),
           120, 60, 60, 257, 111, 146, "rbmtr"),
    Subset("bdv2fail", "BridgeDataV2-Fail", "guardian2025", "real", "synthetic", "teleoperation",
           "frames", "1 external (2 frames)", ((_v("viewpoint_0", "fixed", "frames"),),),
           100, 50, 50, 1000, 500, 500, "bdv2"),
    Subset("roboarena", "RoboArena", "roboarena2025", "real", "organic", "policy", "video",
           "external + wrist", ((_v("external", "fixed"), _v("wrist", "wrist")),),
           100, 50, 50, 10783, None, None, "arena"),
    Subset("roboreward", "RoboRewardBench", "roboreward2026", "real", "synthetic", "mixed",
           "video", "1, source-dependent (31 are wrist-only)",
           ((_v("external", "fixed"),), (_v("wrist", "wrist"),)),
           100, 50, 50, 2831, 689, 2142, "reward"),
    Subset("phail", "PhAIL", "phail2026", "real", "organic", "policy", "video",
           "external + wrist", ((_v("external", "fixed"), _v("wrist", "wrist")),),
           80, 67, 13, 524, 493, 31, "phail"),
    Subset("robofac", "RoboFAC (real)", "robofac2025", "real", "planned", "teleoperation",
           "video", "external", ((_v("external", "fixed"),),),
           60, 30, 30, 1204, 960, 244, "robofac"),
    Subset("reflect", "REFLECT / RoboFail (real)", "reflect2023", "real", "planned",
           "scripted execution", "video", "external", ((_v("external", "fixed"),),),
           30, 30, 0, 30, 30, 0, "reflect"),
)
# fmt: on

SUBSETS: Mapping[str, Subset] = {s.name: s for s in _ALL}

# Column order of the paper's per-subset results table: FailBench-real (reflect last among the
# real subsets), then FailBench-sim.
PAPER_ORDER: tuple[str, ...] = (
    "rh20t", "armnetbench", "botfails", "ur5fail", "reassemble", "robometer", "bdv2fail",
    "roboarena", "roboreward", "phail", "robofac", "reflect", "robometersim", "simplerenv",
)  # fmt: skip

TOTAL_N: int = sum(s.n for s in _ALL)
TOTAL_FAILURE: int = sum(s.n_failure for s in _ALL)
TOTAL_SUCCESS: int = sum(s.n_success for s in _ALL)


def get(name: str) -> Subset:
    """The subset called ``name``, with an error that lists the valid names."""
    try:
        return SUBSETS[name]
    except KeyError:
        from .names import UnknownSubset, did_you_mean

        raise UnknownSubset(
            f"unknown subset {name!r}{did_you_mean(name, SUBSETS)}; FailBench subsets are:"
            f" {', '.join(SUBSETS)}"
        ) from None


def parse_subset_list(spec: str | Iterable[str] | None) -> list[str]:
    """Subset names from ``"a,b"`` or a list, validated, in registry order; None means all."""
    if spec is None:
        return list(SUBSETS)
    names = [p.strip() for p in spec.split(",")] if isinstance(spec, str) else list(spec)
    names = [n for n in names if n]
    for n in names:
        get(n)
    return [n for n in SUBSETS if n in set(names)]

"""The FailBench build: candidate pools -> sampled (or frozen) selection -> checked rows -> dataset.

Steps, in order, each failing loudly with the file, the sample or the stratum at fault:

1. **Pools.** ``sources.read(name, root)`` for each subset built (plus the pools the overlap check
   needs); every candidate's views are checked against the registry's layouts up front, before
   any media is read.
2. **Cross-source overlap.** RoboRewardBench re-ships RoboArena episodes (one camera per clip,
   re-encoded 320x192 cuts of the 512x288 originals, so bytes never match); the paper drops them
   from ``roboarena``. The join is on session uuid + policy letter: RoboReward names the clips
   ``robo_arena/<uuid>_<letter>_<camera>.mp4`` (``sources.roboreward.shipped_roboarena_episodes``
   reads every test row, whatever its score) and every roboarena candidate records its
   ``session`` and ``letter``. When the rule cannot be applied (no roboreward release, a
   roboarena session that is not a uuid, a RoboReward release with no RoboArena clips) the
   build fails rather than quietly keeping episodes the paper drops.
3. **Selection**, one of three modes:

   * *seeded* (default): ``apply_rule(rule_for(name), pool, seed, exclude)``, the paper's rule;
   * *manifest*: exactly the samples a frozen manifest lists, each checked to still be in the
     pool with the same label; review exclusions are then replaced within their stratum by the
     same ``apply_rule`` machinery;
   * *whole pool*: every eligible candidate, no sampling (small trees: the embedded ``mini``
     dataset); the registry count check is skipped and the card says so. Exclusions are simply
     left out (there is nothing to replace them with).

4. **Registry check**: each subset's n / failures / successes must equal ``subsets.py``;
   otherwise a :class:`RegistryCountError` lists the gap per subset and per stratum.
5. **Rows and emit**: media is read and decoded (:mod:`.rows`) on a bounded pool of threads,
   rows stream into :func:`.emit.write_dataset` in registry order, and the manifest
   (:mod:`.manifest`) is written beside the parquet as ``DIR/manifest.jsonl``. ``DIR`` is only
   ever replaced when it is an earlier build, never the sources root (:mod:`.outdir`).

The same pools and the same seed (or manifest) give a byte-identical output folder: the card
records the canonical build command with placeholder paths, never the machine's.
"""

from __future__ import annotations

import logging
import sys
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from tqdm.auto import tqdm

from .. import sources
from ..sources.base import Candidate, SourceFormatError
from ..subsets import SUBSETS, get, parse_subset_list
from .manifest import MANIFEST_NAME, Manifest, ManifestEntry, ManifestError, entries_from
from .outdir import check_out_dir
from .rows import rows_for
from .sampling import SamplingRule, ShortfallError, apply_rule, sorted_pool

log = logging.getLogger(__name__)

# The subset whose pool loses the episodes another source ships, and that source.
OVERLAP_TARGET = "roboarena"
OVERLAP_SOURCE = "roboreward"


class BuildError(RuntimeError):
    """A build that cannot go ahead; the message says which subset, sample or file, and why."""


class RegistryCountError(BuildError):
    """A selection whose counts differ from the registry's; ``gaps`` maps subset -> details."""

    def __init__(self, gaps: dict[str, str]):
        self.gaps = gaps
        super().__init__(
            "the selection does not match the registry's counts (failbench_hf/subsets.py):\n"
            + "\n".join(f"  {name}: {text}" for name, text in gaps.items())
        )


@dataclass
class SubsetSelection:
    """One subset's selection and how it came about."""

    name: str
    pool_size: int
    selected: list[Candidate]
    strata: dict[str, str]
    overlap_dropped: int = 0
    pool_strata: Counter = field(default_factory=Counter)

    @property
    def n(self) -> int:
        return len(self.selected)

    @property
    def n_failure(self) -> int:
        return sum(1 for c in self.selected if c.label == 0)

    @property
    def n_success(self) -> int:
        return self.n - self.n_failure


@dataclass
class BuildPlan:
    """Everything that decides the dataset's content, before any media is read."""

    seed: int
    whole_pool: bool
    exclude: tuple[str, ...]
    subsets: list[SubsetSelection]
    from_manifest: bool = False
    # repo id -> commit of the Hub releases read, from the sources root's fetch record
    # (``failbench sources fetch`` writes ``ROOT/sources.lock.json``); empty without one.
    source_revisions: dict[str, str] = field(default_factory=dict)
    # subset -> fixture scale, for the source trees `failbench fixtures` generated (its marker).
    fixtures: dict[str, str] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return sum(s.n for s in self.subsets)

    def manifest(self) -> Manifest:
        entries: list[ManifestEntry] = []
        for s in self.subsets:
            entries += entries_from(s.name, s.selected, lambda c, s=s: s.strata[c.source_key])
        return Manifest(
            seed=self.seed,
            subsets=tuple(s.name for s in self.subsets),
            entries=tuple(entries),
            whole_pool=self.whole_pool,
            exclude=self.exclude,
            overlap_dropped={s.name: s.overlap_dropped for s in self.subsets if s.overlap_dropped},
            fixtures=dict(self.fixtures),
        )


@dataclass
class BuildResult:
    """What :func:`build` wrote."""

    out_dir: Path
    plan: BuildPlan
    manifest_path: Path
    manifest_sha256: str
    emitted: Any  # emit.EmitSummary


# --- pools ----------------------------------------------------------------------------------------


def _stratum_fn(name: str, *, required: bool) -> Callable[[Candidate], str]:
    """The rule's stratum function; without a rule (whole-pool mode only), the label."""
    try:
        rule = sampling_rule(name)
    except ModuleNotFoundError:
        if required:
            raise
        return lambda c: f"label={c.label}"
    return rule.stratum


def sampling_rule(name: str) -> SamplingRule:
    from .rules import rule_for

    try:
        return rule_for(name)
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.endswith(f"rules.{name}"):
            raise ModuleNotFoundError(
                f"subset {name!r} has no sampling rule (failbench_hf/builder/rules/{name}.py)",
                name=exc.name,
            ) from exc
        raise


def read_pool(name: str, root: Path) -> list[Candidate]:
    """Subset ``name``'s candidates from ``root``, sorted by key, layout-checked."""
    return check_pool(name, root, sources.read(name, root))


def check_pool(name: str, root: Path, candidates: Iterable[Candidate]) -> list[Candidate]:
    """``candidates`` of subset ``name`` (read from ``root``) sorted by key and layout-checked."""
    try:
        pool = sorted_pool(candidates)
    except ValueError as exc:
        if isinstance(exc, SourceFormatError):
            raise
        # duplicate source keys, or a Candidate the adapter built with invalid fields
        raise BuildError(f"{root / name}: {exc}") from exc
    subset = get(name)
    for c in pool:
        if c.subset != name:
            raise BuildError(
                f"{root / name}: the {name!r} adapter yielded {c.sample_id!r}, of subset {c.subset!r}"
            )
        triples = [(v.name, v.role, v.media) for v in c.views]
        if not subset.accepts_layout(triples):
            expected = [[(v.name, v.role, v.media) for v in lay] for lay in subset.layouts]
            raise BuildError(
                f"sample {c.sample_id!r}: views {triples} are not a layout of subset {name!r}; "
                f"the registry expects one of {expected}"
            )
    return pool


def _episode_key(c: Candidate) -> str:
    """``"<session uuid>/<letter>"`` of a roboarena candidate, the join key with RoboReward."""
    session, letter = c.attributes.get("session"), c.attributes.get("letter")
    try:
        sid = str(uuid.UUID(str(session)))
    except ValueError:
        sid = ""
    if not sid or not isinstance(letter, str) or not letter:
        raise BuildError(
            f"sample {c.sample_id!r}: the paper's overlap rule joins RoboArena and RoboReward on "
            f"session uuid + policy letter, but this candidate has session {session!r} and "
            f"letter {letter!r}; the rule cannot be applied"
        )
    return f"{sid}/{letter}"


def drop_overlap(
    pools: dict[str, list[Candidate]], root: Path, *, progress: bool = False
) -> dict[str, int]:
    """Remove from roboarena's pool the episodes RoboRewardBench also ships (the paper's rule).

    Reads RoboReward's test metadata under ``root`` whether or not roboreward is built. Edits
    ``pools`` in place; returns subset -> number dropped. Raises :class:`BuildError` when the
    rule cannot be applied (see the module docstring).
    """
    if OVERLAP_TARGET not in pools:
        return {}
    from ..sources import roboreward

    source_dir = root / OVERLAP_SOURCE
    if not source_dir.is_dir():
        raise BuildError(
            f"the {OVERLAP_TARGET!r} cross-source overlap rule needs the {OVERLAP_SOURCE!r} "
            f"release under the sources root: {source_dir}: no folder for source "
            f"{OVERLAP_SOURCE!r} (the paper drops the RoboArena episodes RoboRewardBench ships)"
        )
    try:
        shipped = roboreward.shipped_roboarena_episodes(source_dir)
    except SourceFormatError as exc:
        raise BuildError(
            f"the {OVERLAP_TARGET!r} cross-source overlap rule cannot read the {OVERLAP_SOURCE!r} "
            f"release: {exc}"
        ) from exc
    if not shipped:
        raise BuildError(
            f"{source_dir / roboreward.SPLIT / 'metadata.jsonl'}: no {roboreward.ROBOARENA_SUB_SOURCE}/ "
            "clip at all; RoboRewardBench ships RoboArena episodes and the paper drops them from "
            f"{OVERLAP_TARGET!r}, so this is not the release the rule was written for"
        )
    kept = [c for c in pools[OVERLAP_TARGET] if _episode_key(c) not in shipped]
    dropped = len(pools[OVERLAP_TARGET]) - len(kept)
    pools[OVERLAP_TARGET] = kept
    if progress:
        tqdm.write(
            f"{OVERLAP_TARGET}: dropped {dropped} episode(s) that {OVERLAP_SOURCE} also ships "
            f"({len(shipped)} RoboArena episodes in its test split)"
        )
    return {OVERLAP_TARGET: dropped}


# --- selection ------------------------------------------------------------------------------------


def _check_exclusions(exclude: Sequence[str], keys: dict[str, set[str]]) -> list[str]:
    """The exclusions that concern the subsets built (``keys``: subset -> the source keys its
    adapter yielded, before the overlap drop); unknown sample ids are an error, and so is an id
    that names no FailBench subset (a typo would otherwise pass as "another subset's review")."""
    relevant: list[str] = []
    unknown: list[str] = []
    for sid in exclude:
        subset, _, key = sid.partition("/")
        if subset not in SUBSETS or not key:
            raise BuildError(
                f"excluded sample {sid!r} is not a sample id '<subset>/<source key>' of a "
                "FailBench subset"
            )
        if subset not in keys:
            continue  # another subset's review: not part of this build
        if key not in keys[subset]:
            unknown.append(sid)
        relevant.append(sid)
    if unknown:
        raise BuildError(
            "excluded sample(s) not in the candidate pool (typo, or a changed release?): "
            + ", ".join(sorted(unknown))
        )
    return sorted(set(relevant))


def _frozen_rule(name: str, selection: list[Candidate], stratum: Callable) -> SamplingRule:
    """A rule that 'selects' a manifest's samples, so exclusions reuse apply_rule's replacement."""
    return SamplingRule(
        subset=name,
        description="the selection frozen in a manifest",
        select=lambda pool, seed: list(selection),
        stratum=stratum,
    )


def _from_manifest(
    name: str, entries: list[ManifestEntry], pool: list[Candidate], dropped_keys: set[str]
) -> list[Candidate]:
    by_key = {c.source_key: c for c in pool}
    problems: list[str] = []
    out: list[Candidate] = []
    for e in entries:
        c = by_key.get(e.source_key)
        if c is None:
            why = (
                "dropped by the cross-source overlap check"
                if e.source_key in dropped_keys
                else "missing from the pool"
            )
            problems.append(f"{e.sample_id}: {why}")
        elif c.label != e.label:
            problems.append(
                f"{e.sample_id}: label changed (manifest {e.label}, source now {c.label}, "
                f"raw label {c.raw_label!r})"
            )
        else:
            out.append(c)
    if problems:
        shown = problems[:25] + (
            [f"... and {len(problems) - 25} more"] if len(problems) > 25 else []
        )
        raise ManifestError(
            f"subset {name!r}: {len(problems)} manifest entr{'y' if len(problems) == 1 else 'ies'} "
            "cannot be rebuilt from the pool:\n  " + "\n  ".join(shown)
        )
    return out


def plan_build(
    sources_root: str | Path,
    subsets: str | Iterable[str] | None = None,
    *,
    seed: int = 0,
    manifest: Manifest | None = None,
    exclude: Sequence[str] = (),
    whole_pool: bool = False,
    progress: bool = True,
) -> BuildPlan:
    """Read the pools and decide the selection of every subset (no media is read)."""
    root = Path(sources_root)
    if not root.is_dir():
        raise BuildError(f"{root}: the sources root is not a folder")
    if manifest is not None:
        names = list(manifest.subsets)
        if subsets is not None:
            wanted = parse_subset_list(subsets)
            missing = [s for s in wanted if s not in names]
            if missing:
                raise ManifestError(f"the manifest does not cover subset(s) {', '.join(missing)}")
            names = wanted
        seed, whole_pool = manifest.seed, manifest.whole_pool
        exclude = sorted(set(exclude) | set(manifest.exclude))
    else:
        names = parse_subset_list(subsets)
    if not names:
        raise BuildError("no subsets to build")

    pools: dict[str, list[Candidate]] = {}
    for name in tqdm(names, desc="reading pools", unit="source", disable=not progress):
        pools[name] = read_pool(name, root)
    before = {name: {c.source_key for c in pool} for name, pool in pools.items()}
    dropped = drop_overlap(pools, root, progress=progress)
    exclude_used = _check_exclusions(exclude, before)
    manifest_entries = manifest.by_subset() if manifest is not None else {}

    selections: list[SubsetSelection] = []
    for name in names:
        pool = pools[name]
        stratum = _stratum_fn(name, required=not whole_pool)
        own_excl = [sid for sid in exclude_used if sid.startswith(name + "/")]
        if manifest is not None:
            dropped_keys = before[name] - {c.source_key for c in pool}
            frozen = _from_manifest(name, manifest_entries.get(name, []), pool, dropped_keys)
            if whole_pool:
                excluded = {sid.split("/", 1)[1] for sid in own_excl}
                chosen = [c for c in frozen if c.source_key not in excluded]
            else:
                chosen = apply_rule(_frozen_rule(name, frozen, stratum), pool, seed, own_excl)
        elif whole_pool:
            excluded = {sid.split("/", 1)[1] for sid in own_excl}
            chosen = [c for c in pool if c.source_key not in excluded]
        else:
            try:
                chosen = apply_rule(sampling_rule(name), pool, seed, own_excl)
            except (ShortfallError, ValueError) as exc:
                # ValueError: a rule refusing a pool that does not fit it (phail's "more
                # successes than the paper's pool"), reported like a shortfall, not a traceback.
                raise BuildError(
                    f"{exc}\n(pool: {len(pool)} eligible candidates under {root / name}"
                    + (
                        f", {dropped[name]} dropped for cross-source overlap"
                        if name in dropped
                        else ""
                    )
                    + ")"
                ) from exc
        selections.append(
            SubsetSelection(
                name=name,
                pool_size=len(pool),
                selected=sorted(chosen, key=lambda c: c.source_key),
                strata={c.source_key: stratum(c) for c in chosen},
                overlap_dropped=dropped.get(name, 0),
                pool_strata=Counter(stratum(c) for c in pool),
            )
        )
    plan = BuildPlan(
        seed=seed,
        whole_pool=whole_pool,
        exclude=tuple(exclude_used),
        subsets=selections,
        from_manifest=manifest is not None,
        source_revisions=source_revisions(root, names),
        fixtures=_fixture_sources(root, names),
    )
    if not whole_pool:
        check_registry(plan)
    return plan


def _fixture_sources(root: Path, names: Sequence[str]) -> dict[str, str]:
    """The subsets built from generated fixture trees, from the fixture writer's marker."""
    from ..fixtures.marker import MarkerError, read_marker

    try:
        marked = read_marker(root)
    except MarkerError as exc:
        raise BuildError(str(exc)) from exc
    return {name: marked[name] for name in names if name in marked}


def source_revisions(root: Path, names: Sequence[str]) -> dict[str, str]:
    """The fetched commit of each Hub repo of the subsets built, from ``ROOT/sources.lock.json``."""
    from ..sources.fetch import FetchError, read_lock

    try:
        repos = read_lock(root)["repos"]
    except FetchError as exc:
        raise BuildError(str(exc)) from exc
    return {
        repo: str(entry["revision"])
        for repo, entry in sorted(repos.items())
        if isinstance(entry, dict) and entry.get("subset") in names and "revision" in entry
    }


def check_registry(plan: BuildPlan) -> None:
    """Raise :class:`RegistryCountError` unless every subset has the registry's exact counts."""
    gaps: dict[str, str] = {}
    for s in plan.subsets:
        reg = SUBSETS[s.name]
        got = (s.n, s.n_failure, s.n_success)
        want = (reg.n, reg.n_failure, reg.n_success)
        if got == want:
            continue
        parts = [
            f"{what} {g} (registry {w}, {'short by ' + str(w - g) if g < w else 'over by ' + str(g - w)})"
            for what, g, w in zip(("n", "failures", "successes"), got, want, strict=True)
            if g != w
        ]
        chosen = Counter(s.strata.values())
        strata = ", ".join(
            f"{k}: {chosen.get(k, 0)} selected of {s.pool_strata.get(k, 0)} in pool"
            for k in sorted(set(chosen) | set(s.pool_strata))
        )
        gaps[s.name] = "; ".join(parts) + f"\n    per stratum: {strata}"
    if gaps:
        raise RegistryCountError(gaps)


# --- emit -----------------------------------------------------------------------------------------


def canonical_command(plan: BuildPlan) -> str:
    """The command that makes this selection, with placeholder paths (no machine paths leak)."""
    parts = ["failbench build --sources-root SOURCES_ROOT --out DIR"]
    if len(plan.subsets) != len(SUBSETS):
        parts.append("--subsets " + ",".join(s.name for s in plan.subsets))
    parts.append(f"--seed {plan.seed}")
    if plan.exclude:
        parts.append("--exclude EXCLUDE_FILE")
    if plan.whole_pool:
        parts.append("--whole-pool")
    return " ".join(parts)


def card_values(plan: BuildPlan, manifest_sha256: str) -> dict[str, Any]:
    notes = [
        f"rebuild exactly this selection: failbench build --sources-root SOURCES_ROOT --out DIR "
        f"--manifest {MANIFEST_NAME} (the manifest beside the data, sha256 {manifest_sha256})",
    ]
    if plan.whole_pool:
        notes.append(
            "whole-pool build: every eligible candidate of the source trees, no sampling; the "
            "counts are NOT the paper's and the registry count check was skipped"
        )
    for s in plan.subsets:
        if s.overlap_dropped:
            notes.append(
                f"{s.name}: {s.overlap_dropped} candidate(s) dropped before sampling because "
                f"{OVERLAP_SOURCE} ships the same episode (joined on session uuid + policy letter)"
            )
    if plan.fixtures:
        notes.append(
            "fixture build: generated by `failbench fixtures`, not read from the source releases ("
            + ", ".join(f"{k} ({v})" for k, v in plan.fixtures.items())
            + "); its videos and labels are synthetic"
        )
    if plan.exclude:
        notes.append(f"{len(plan.exclude)} sample(s) excluded by review and replaced in-stratum")
    if plan.source_revisions:
        notes.append(
            "Hub source releases read (repo@commit, from `failbench sources fetch`): "
            + ", ".join(f"{repo}@{sha}" for repo, sha in plan.source_revisions.items())
        )
    return {
        "seed": plan.seed,
        "manifest_sha256": manifest_sha256,
        "command": canonical_command(plan),
        "whole_pool": plan.whole_pool,
        **({"fixtures": ", ".join(plan.fixtures)} if plan.fixtures else {}),
        "notes": notes,
    }


def _rows(plan: BuildPlan, workers: int, progress: bool) -> Iterable[dict]:
    for s in plan.subsets:
        bar = tqdm(total=s.n, desc=f"{s.name:>12}", unit="row", disable=not progress, leave=True)
        try:
            for row in rows_for(s.selected, workers=workers):
                bar.update(1)
                yield row
        finally:
            bar.close()


def emit_plan(
    plan: BuildPlan,
    out_dir: str | Path,
    *,
    workers: int = 1,
    progress: bool = True,
    shard_rows: int = 500,
) -> BuildResult:
    """Read, check and write every selected sample of ``plan`` to ``out_dir`` (+ manifest)."""
    from .emit import write_dataset

    out_dir = Path(out_dir)
    manifest = plan.manifest()
    sha = manifest.sha256()
    # The manifest goes into the same atomic replacement as the data and the card.
    emitted = write_dataset(
        _rows(plan, workers, progress),
        out_dir,
        card=card_values(plan, sha),
        shard_rows=shard_rows,
        progress=False,
        extra_files={MANIFEST_NAME: manifest.dumps().encode("utf-8")},
    )
    path = out_dir / MANIFEST_NAME
    return BuildResult(
        out_dir=out_dir, plan=plan, manifest_path=path, manifest_sha256=sha, emitted=emitted
    )


def build(
    sources_root: str | Path,
    out_dir: str | Path,
    *,
    subsets: str | Iterable[str] | None = None,
    seed: int = 0,
    manifest: Manifest | str | Path | None = None,
    exclude: Sequence[str] = (),
    whole_pool: bool = False,
    workers: int = 1,
    progress: bool = True,
    shard_rows: int = 500,
) -> BuildResult:
    """Build FailBench from the source releases under ``sources_root`` into ``out_dir``.

    ``manifest`` (a :class:`Manifest` or a path) rebuilds a frozen selection instead of sampling
    with ``seed``; ``exclude`` holds review-rejected sample ids, replaced within their stratum.
    """
    # Before any source is read: a refused --out should not cost a pass over the releases.
    check_out_dir(out_dir, sources_root=sources_root)
    if isinstance(manifest, str | Path):
        from .manifest import load_manifest

        manifest = load_manifest(manifest)
    if manifest is not None and whole_pool and not manifest.whole_pool:
        raise BuildError("--whole-pool conflicts with a manifest of a sampled build")
    plan = plan_build(
        sources_root,
        subsets,
        seed=seed,
        manifest=manifest,
        exclude=exclude,
        whole_pool=whole_pool,
        progress=progress,
    )
    return emit_plan(plan, out_dir, workers=workers, progress=progress, shard_rows=shard_rows)


def summary_table(plan: BuildPlan) -> str:
    """Per subset: pool, overlap drops, n / failures / successes against the registry."""
    head = f"{'subset':<13}{'pool':>6}{'dropped':>8}{'n':>6}{'fail':>6}{'succ':>6}   registry n/fail/succ"
    lines = [head, "-" * len(head)]
    tot = [0, 0, 0]
    reg_tot = [0, 0, 0]
    for s in plan.subsets:
        reg = SUBSETS[s.name]
        ok = (s.n, s.n_failure, s.n_success) == (reg.n, reg.n_failure, reg.n_success)
        mark = "ok" if ok else ("whole pool" if plan.whole_pool else "MISMATCH")
        lines.append(
            f"{s.name:<13}{s.pool_size:>6}{s.overlap_dropped:>8}{s.n:>6}{s.n_failure:>6}"
            f"{s.n_success:>6}   {reg.n}/{reg.n_failure}/{reg.n_success} {mark}"
        )
        for i, v in enumerate((s.n, s.n_failure, s.n_success)):
            tot[i] += v
        for i, v in enumerate((reg.n, reg.n_failure, reg.n_success)):
            reg_tot[i] += v
    lines.append("-" * len(head))
    lines.append(
        f"{'total':<13}{'':>6}{'':>8}{tot[0]:>6}{tot[1]:>6}{tot[2]:>6}   "
        f"{reg_tot[0]}/{reg_tot[1]}/{reg_tot[2]}"
    )
    return "\n".join(lines)


def print_summary(plan: BuildPlan, stream: TextIO | None = None) -> None:
    print(summary_table(plan), file=stream or sys.stdout)

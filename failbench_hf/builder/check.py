"""``failbench sources check``: read each source release without building, and say what was found.

A researcher who has just downloaded tens of GB wants to know, before a build, whether each
release is laid out as the adapter expects and whether the paper's selection can be drawn from
it. For each source this reads the release through the same adapter and the same checks as the
builder (:func:`.pipeline.check_pool`, the cross-source overlap drop, the paper's sampling rule
and the registry counts), but stops before any media is read or decoded, and reports:

* the files under ``ROOT/<subset>/`` (count, bytes, the commonest suffixes): a walk of the
  folder's metadata only;
* the candidates, by label, by raw label value, and by view (name / role / media / the source's
  own camera name);
* per stratum of the paper's sampling rule, the pool and what the rule draws from it (or, when
  the pool is short, what the rule wanted and had);
* every metadata value the adapter did not recognise, with a count and an example location
  (every adapter reports a value outside its fixed vocabulary, such as a label spelling, a
  camera or view name, a failure type, through :func:`failbench_hf.sources.base.unrecognised`
  and reads on, so one pass lists them all);
* what the adapter skipped with a warning (a missing camera, an unlabelled episode ...);
* whether the paper's counts can be drawn.

A source "cannot be built" when reading it fails, when it holds an unrecognised value (the
builder would stop there), or when the paper's counts cannot be drawn; the command then exits
non-zero.
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from .. import sources
from ..sources.base import Candidate, SourceFormatError, Unrecognised, collecting_unrecognised
from ..subsets import SUBSETS, parse_subset_list
from .pipeline import (
    OVERLAP_TARGET,
    BuildError,
    BuildPlan,
    RegistryCountError,
    SubsetSelection,
    check_pool,
    check_registry,
    drop_overlap,
    sampling_rule,
    source_revisions,
)
from .sampling import ShortfallError, apply_rule

# How many distinct unrecognised values / skip messages a report lists per source.
SHOW = 20


@dataclass
class FileStats:
    """What a metadata-only walk of a source folder found."""

    files: int = 0
    bytes: int = 0
    suffixes: Counter = field(default_factory=Counter)


@dataclass
class SourceReport:
    """What ``sources check`` found for one source."""

    name: str
    folder: Path
    files: FileStats = field(default_factory=FileStats)
    candidates: int = 0
    labels: Counter = field(default_factory=Counter)
    raw_labels: Counter = field(default_factory=Counter)
    views: Counter = field(default_factory=Counter)
    pool_strata: Counter = field(default_factory=Counter)
    drawn_strata: Counter = field(default_factory=Counter)
    shortfalls: dict[str, tuple[int, int]] = field(default_factory=dict)
    unrecognised: list[Unrecognised] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    overlap_dropped: int = 0
    fetched: dict[str, str] = field(default_factory=dict)  # repo -> commit (sources.lock.json)
    error: str | None = None  # the release could not be read
    not_drawable: str | None = None  # read, but the paper's selection cannot be drawn
    drawn: tuple[int, int, int] | None = None  # n, failures, successes of the paper's draw

    @property
    def buildable(self) -> bool:
        return self.error is None and self.not_drawable is None and not self.unrecognised


class _Collect(logging.Handler):
    """Keeps the warnings adapters and the overlap check log while one source is read."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def walk_files(folder: Path, progress: bool = False) -> FileStats:
    """Count the files under ``folder`` (following symlinks, as Hub snapshots use them)."""
    stats = FileStats()
    seen: set[tuple[int, int]] = set()  # folders already walked: a symlink loop ends here
    bar = tqdm(desc=f"{folder.name:>12} files", unit="file", disable=not progress, leave=False)
    try:
        for dirpath, dirs, names in os.walk(folder, followlinks=True):
            try:
                st = os.stat(dirpath)
            except OSError:
                dirs[:] = []
                continue
            if (st.st_dev, st.st_ino) in seen:
                dirs[:] = []
                continue
            seen.add((st.st_dev, st.st_ino))
            for n in names:
                p = os.path.join(dirpath, n)
                try:
                    stats.bytes += os.stat(p).st_size
                except OSError:
                    pass  # a dangling link: counted, with no size
                stats.files += 1
                stats.suffixes[Path(n).suffix.lower() or "(none)"] += 1
                bar.update(1)
    finally:
        bar.close()
    return stats


def _counted(name: str, candidates: Iterable[Candidate], progress: bool) -> Iterator[Candidate]:
    bar = tqdm(desc=f"{name:>12} read", unit="candidate", disable=not progress, leave=False)
    try:
        for c in candidates:
            bar.update(1)
            yield c
    finally:
        bar.close()


def _read(name: str, root: Path, report: SourceReport, progress: bool) -> list[Candidate] | None:
    """The checked pool of one source, or None (with ``report.error``) when it cannot be read."""
    try:
        with collecting_unrecognised() as found:
            try:
                pool = check_pool(name, root, _counted(name, sources.read(name, root), progress))
            finally:
                report.unrecognised = list(found)
    except (SourceFormatError, BuildError) as exc:
        report.error = str(exc)
        return None
    except (ValueError, OSError) as exc:  # a Candidate the adapter could not build, an I/O error
        report.error = f"{root / name}: {type(exc).__name__}: {exc}"
        return None
    report.candidates = len(pool)
    for c in pool:
        report.labels[c.label] += 1
        report.raw_labels[c.raw_label] += 1
        for v in c.views:
            report.views[(v.name, v.role, v.media, v.camera)] += 1
    return pool


def _draw(name: str, pool: list[Candidate], report: SourceReport) -> None:
    """Run the paper's rule (seed 0, no exclusions) and compare the draw with the registry."""
    try:
        rule = sampling_rule(name)
    except ModuleNotFoundError as exc:
        report.not_drawable = str(exc)
        return
    report.pool_strata = Counter(rule.stratum(c) for c in pool)
    try:
        chosen = apply_rule(rule, pool, 0, ())
    except ShortfallError as exc:
        report.shortfalls = exc.shortfalls
        report.not_drawable = "the pool cannot meet the paper's sampling rule"
        return
    except ValueError as exc:  # a rule refusing a pool that does not fit it (phail)
        report.not_drawable = str(exc)
        return
    report.drawn_strata = Counter(rule.stratum(c) for c in chosen)
    selection = SubsetSelection(
        name=name,
        pool_size=len(pool),
        selected=chosen,
        strata={c.source_key: rule.stratum(c) for c in chosen},
        pool_strata=report.pool_strata,
    )
    report.drawn = (selection.n, selection.n_failure, selection.n_success)
    try:
        check_registry(BuildPlan(seed=0, whole_pool=False, exclude=(), subsets=[selection]))
    except RegistryCountError as exc:
        report.not_drawable = exc.gaps[name].split("\n")[0]


def check_sources(
    sources_root: str | Path, subsets: Iterable[str] | str | None = None, *, progress: bool = True
) -> list[SourceReport]:
    """Read each source of ``subsets`` (default: all 14) under ``sources_root`` and report."""
    root = Path(sources_root)
    if not root.is_dir():
        raise BuildError(f"{root}: the sources root is not a folder")
    names = parse_subset_list(subsets)
    reports = {n: SourceReport(n, root / n) for n in names}
    pools: dict[str, list[Candidate]] = {}
    collect = _Collect()
    loggers = [logging.getLogger("failbench_hf.sources"), logging.getLogger("failbench_hf.builder")]
    for lg in loggers:
        lg.addHandler(collect)
    try:
        for name in tqdm(names, desc="checking sources", unit="source", disable=not progress):
            report = reports[name]
            collect.messages = []
            if report.folder.is_dir():
                report.files = walk_files(report.folder, progress)
            pool = _read(name, root, report, progress)
            if pool is not None:
                pools[name] = pool
            report.skipped = collect.messages
        if OVERLAP_TARGET in pools:
            collect.messages = []
            try:
                # The builder's own rule: it reads RoboReward's test metadata under the root.
                target = {OVERLAP_TARGET: pools[OVERLAP_TARGET]}
                # RoboReward's unrecognised values were listed when it was read; its rows are
                # read again here and must not stop the overlap check.
                with collecting_unrecognised():
                    dropped = drop_overlap(target, root)
                pools[OVERLAP_TARGET] = target[OVERLAP_TARGET]
                reports[OVERLAP_TARGET].overlap_dropped = dropped.get(OVERLAP_TARGET, 0)
            except (BuildError, SourceFormatError) as exc:
                reports[OVERLAP_TARGET].not_drawable = str(exc)
                del pools[OVERLAP_TARGET]
            reports[OVERLAP_TARGET].skipped += collect.messages
    finally:
        for lg in loggers:
            lg.removeHandler(collect)
    for name, pool in pools.items():
        _draw(name, pool, reports[name])
    for name in names:
        reports[name].fetched = source_revisions(root, [name])
    return [reports[n] for n in names]


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError  # unreachable


def format_report(report: SourceReport) -> str:
    """The human-readable block ``sources check`` prints for one source."""
    reg = SUBSETS[report.name]
    lines = [f"== {report.name}  ({report.folder})"]
    f = report.files
    top = ", ".join(f"{s} {k}" for s, k in f.suffixes.most_common(5))
    lines.append(f"  files: {f.files} ({_size(f.bytes)})" + (f": {top}" if top else ""))
    for repo, sha in report.fetched.items():
        lines.append(f"  fetched: datasets/{repo}@{sha}")
    if report.error is None:
        lines.append(
            f"  candidates: {report.candidates} ({report.labels[0]} failures, "
            f"{report.labels[1]} successes)"
        )
        raw = ", ".join(f"{v!r} {k}" for v, k in sorted(report.raw_labels.items()))
        lines.append(f"  raw label values: {raw or '-'}")
        lines.append("  views:")
        for (name, role, media, camera), k in sorted(report.views.items()):
            cam = f" (camera {camera})" if camera else ""
            lines.append(f"    {name} / {role} / {media}{cam}: {k}")
        if report.overlap_dropped:
            lines.append(
                f"  dropped for cross-source overlap: {report.overlap_dropped} (another source "
                "ships the same clip)"
            )
    if report.unrecognised:
        groups: dict[tuple[str, str], list[Unrecognised]] = {}
        for u in report.unrecognised:
            groups.setdefault((u.field, u.value), []).append(u)
        lines.append(f"  NOT RECOGNISED ({len(groups)} distinct value(s); a build stops here):")
        for (fld, value), items in list(groups.items())[:SHOW]:
            known = f"; known: {', '.join(items[0].expected)}" if items[0].expected else ""
            lines.append(f"    {fld} {value} x{len(items)}, e.g. {items[0].where}{known}")
        if len(groups) > SHOW:
            lines.append(f"    ... and {len(groups) - SHOW} more")
    if report.skipped:
        lines.append("  skipped by the adapter:")
        lines += [f"    {m}" for m in report.skipped[:SHOW]]
    if report.error is not None:
        lines.append(f"  CANNOT BE READ: {report.error}")
    if report.pool_strata:
        drawn = "drawn by the rule" if report.drawn else "not drawn"
        lines.append(f"  pool per stratum of the paper's rule (pool -> {drawn}):")
        for s in sorted(report.pool_strata):
            took = report.drawn_strata.get(s, 0) if report.drawn else "-"
            lines.append(f"    {s}: {report.pool_strata[s]} -> {took}")
    if report.shortfalls:
        lines.append("  the paper's rule is short:")
        for s, (wanted, had) in report.shortfalls.items():
            lines.append(f"    {s}: needs {wanted}, the pool has {had} (short by {wanted - had})")
    want = f"{reg.n} = {reg.n_failure} failures + {reg.n_success} successes"
    if report.buildable:
        lines.append(f"  paper's counts: can be drawn ({want})")
    elif report.error is None:
        why = report.not_drawable or "unrecognised values (see above)"
        lines.append(f"  paper's counts: CANNOT be drawn ({want} needed): {why}")
    return "\n".join(lines)


def format_summary(reports: list[SourceReport]) -> str:
    ok = [r.name for r in reports if r.buildable]
    bad = [r.name for r in reports if not r.buildable]
    text = f"{len(ok)} of {len(reports)} source(s) can be built"
    return text + (f"; cannot: {', '.join(bad)}" if bad else "")

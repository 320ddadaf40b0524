"""``failbench browse``: a folder of static pages to look at samples and at what detectors answered.

The paper's most telling findings came from looking at samples (an apple dropped on the way to the
bowl while the trace says it is in the bowl). This module writes what a researcher opens first:

* ``index.html``: every selected sample as one table row (id, subset, label, instruction, one
  thumbnail, each run's answer and whether it was right), with counts at the top ("59 samples
  wrong for all 3 runs") and client-side filters and sorting in a small hand-written script;
* ``samples/<name>.html``: one page per sample with its instruction, label, the source's raw
  label and provenance, a strip of evenly spaced frames per view (the protocol's sampling,
  :func:`failbench_hf.media.sample_video`; start and end images for frame views), and per run the
  answer, right or wrong, the raw answer and the reasoning trace (collapsed), the localizer's
  box, and for a run that used localize-then-crop the frames it saw with the box drawn on the
  full frame;
* ``thumbs/``: JPEG thumbnails with a bounded longest side, one file per (sample, view, frame),
  written once and shared by every run and page that shows that frame.

The folder opens from disk: no server, no network, no external script, style or font.

On judged runs (``failbench judge``: the user's own episodes) the index has a policy and a task
column, each with a filter, and each episode's page plays its video (an HTML5 ``<video>`` of
the clip written under ``clips/``, :func:`.thumbs.episode_clip`). Judged runs given beside
FailBench runs (``failbench browse runs/*``) are on another dataset: they are named on the page
and left out, and the FailBench runs are shown (:func:`_one_kind`).

Right and wrong are always computed against the dataset's labels (a label written in a run's
predictions file is never trusted): each run's answers are joined to the dataset by
:func:`failbench_hf.eval.join.join`, the join every score uses; a run holding a sample id the
dataset lacks is an error naming it, a disagreeing label is a note on the page. Building streams
over the dataset one row at a time: the only per-sample state kept in
memory is each run's answer (an int), while raw answers and traces wait in a temporary SQLite
file until their sample's page is written, so memory does not grow with the traces' length or the
media. The output is a :class:`~failbench_hf.atomic.StagedFolder` (kind ``browse``): built in a
temporary sibling and swapped into place; an existing ``--out`` is only replaced when this
command wrote it and holds no file it did not write.

This module is the command's entry (:func:`build_browser`) and the output folder; the runs and
the ``--filter`` selection are :mod:`.runs`, the thumbnails :mod:`.thumbs`, the HTML
:mod:`.pages`.
"""

from __future__ import annotations

import shlex
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ...atomic import FolderRefused, StagedFolder
from ...eval.join import reference_of
from .pages import count_samples, index_foot, index_head, index_row, page_open, sample_page
from .runs import (
    BrowseError,
    BrowseRun,
    BrowseUsageError,
    Details,
    Filter,
    dataset_spec,
    join_runs,
    open_runs,
    parse_filter,
    select_samples,
)
from .thumbs import Thumbs, safe_name, sample_media

DEFAULT_FRAMES = 8
DEFAULT_THUMB_SIDE = 160


# --- output folder -----------------------------------------------------------------------------


def _staged(out: Path) -> StagedFolder:
    return StagedFolder(out, "browse", command="failbench browse", what="a browser folder")


@dataclass
class BrowseResult:
    out: Path
    n_samples: int
    n_thumbnails: int
    runs: list[BrowseRun]


def _browse_alone(run: BrowseRun) -> str:
    """The command that browses ``run`` by itself, into a new folder beside it."""
    folder = run.predictions.parent
    return shlex.join(["failbench", "browse", str(folder), "--out", f"{folder}-browser"])


def _one_kind(runs: Sequence[BrowseRun]) -> tuple[list[BrowseRun], list[str]]:
    """The runs one browser shows: FailBench runs and judged runs are on different datasets
    (``failbench browse runs/*`` over both), so beside any FailBench run the judged ones are
    named and left out (each is browsed on its own), and the rest go on."""
    from ...judge.task import is_judged_run

    judged = [r for r in runs if is_judged_run(r.config)]
    if not judged or len(judged) == len(runs):
        return list(runs), []
    notes = [
        f"run {r.index + 1} ({r.label}) is a judged run (your own episodes, not FailBench"
        f" samples): left out here; browse it on its own with: {_browse_alone(r)}"
        for r in judged
    ]
    kept = [r for r in runs if not is_judged_run(r.config)]
    for i, r in enumerate(kept):
        r.index = i
    return kept, notes


def build_browser(
    runs: Sequence[str | Path],
    out: str | Path,
    *,
    dataset: str | None = None,
    filters: Sequence[str | Filter] = (),
    limit: int | None = None,
    frames: int = DEFAULT_FRAMES,
    thumb_side: int = DEFAULT_THUMB_SIDE,
    progress: bool = True,
) -> BrowseResult:
    """Write the browser for ``runs`` (run folders or predictions files) on ``dataset`` to ``out``."""
    from tqdm.auto import tqdm

    from ...eval.dataset import RunError, open_dataset
    from ...eval.tasks import load_task
    from ...judge.episodes import recorded_roots
    from ...judge.task import episode_of, is_judged_run, judged_task

    if frames < 1:
        raise BrowseUsageError(f"--frames must be at least 1, got {frames}")
    if thumb_side < 16:
        raise BrowseUsageError(f"--thumb-size must be at least 16 pixels, got {thumb_side}")
    out = Path(out)
    staged = _staged(out)
    try:
        staged.check_target()
    except FolderRefused as exc:
        raise BrowseError(str(exc)) from None
    parsed = [f if isinstance(f, Filter) else parse_filter(f) for f in filters]
    with tempfile.TemporaryDirectory(prefix="failbench-browse-") as scratch:
        details = Details(Path(scratch) / "details.sqlite")
        try:
            loaded = open_runs(runs)
            loaded, left_out = _one_kind(loaded)
            spec = dataset_spec(dataset, loaded)
            task = load_task("failbench")
            judged = bool(loaded) and all(is_judged_run(r.config) for r in loaded)
            if judged:
                # The user's episodes are in no FailBench subset: the judge's own selection.
                task = judged_task(task)
            try:
                data = open_dataset(spec, task)
            except RunError as exc:
                if dataset:
                    raise
                raise BrowseError(
                    f"{exc} (the runs' own dataset; pass another with --dataset)"
                ) from exc
            # The reference is built from the handle opened here (the pages need its rows),
            # so the dataset is opened once.
            # The hint to give --dataset only when it was not given.
            hint = "" if dataset else "\n(pass the run's dataset with --dataset)"
            reference = reference_of(data, task, spec)
            join_runs(loaded, reference, details, hint)
            notes = list(left_out)
            for r in loaded:
                fp = r.config.fingerprint if r.config else None
                if fp and fp != data.fingerprint:
                    notes.append(
                        f"run {r.index + 1} ({r.label}) was made on a dataset with another"
                        f" fingerprint ({fp}; this one is {data.fingerprint})"
                    )
                notes += [f"run {r.index + 1} ({r.label}): {n}" for n in r.notes]
            for n in notes:
                print(f"note: {n}", file=sys.stderr)
            types = [reference.failure_type_of.get(s) for s in data.sample_ids]
            selected = select_samples(
                data.sample_ids, data.subsets, data.labels, loaded, parsed, limit, types
            )
            counts = count_samples(selected, data.sample_ids, data.subsets, data.labels, loaded)
            episodes = None
            # The judge's own episode folder records the inputs its references lie in.
            roots = recorded_roots(spec) if judged else []
            if judged:
                prov = data.dataset.select_columns(["instruction", "provenance"])
                shown = [episode_of(prov[i]) for i in selected]
                episodes = tuple(sorted({e[k] for e in shown}) for k in (0, 1))
            staged.clean_leftovers()
            with staged:
                tmp = staged.path
                thumbs = Thumbs(tmp, thumb_side)
                (tmp / "samples").mkdir()
                with (tmp / "index.html").open("w", encoding="utf-8") as index:
                    index.write(page_open("FailBench browser"))
                    index.write(index_head(spec, loaded, counts, parsed, notes, episodes))
                    bar = tqdm(selected, unit="sample", desc="browse", disable=not progress)
                    for order, i in enumerate(bar):
                        row = data.dataset[i]
                        sid = row["sample_id"]
                        name = safe_name(sid)
                        sm = sample_media(row, name, thumbs, frames, clips=judged, roots=roots)
                        page = sample_page(row, sm, name, thumbs, loaded, details.of(sid), frames)
                        (tmp / "samples" / f"{name}.html").write_text(page, encoding="utf-8")
                        index.write(
                            index_row(
                                order,
                                sid,
                                row["subset"],
                                int(row["label"]),
                                str(row["instruction"]),
                                f"samples/{name}.html",
                                sm.first,
                                loaded,
                                episode_of(row) if judged else None,
                            )
                        )
                    bar.close()
                    index.write(index_foot())
                n_thumbs = thumbs.written
                try:
                    staged.commit()
                except FolderRefused as exc:
                    raise BrowseError(str(exc)) from None
        finally:
            details.close()
    return BrowseResult(out, len(selected), n_thumbs, loaded)

"""The eval runner: a task's samples through a detector into a resumable run directory.

A run reads top to bottom as plan, then execute (:func:`run_eval`):

1. Plan (:func:`_plan`): the task and detector YAMLs are loaded and validated;
   ``--model-args`` override detector fields. The dataset is opened (``mini``, a directory or a
   Hub id: :mod:`.dataset`) and its index columns only (ids, subsets, labels, views) are read to
   select the task's samples: the subsets, rows with a view left under the task's view filter,
   the shard (a hash of the sample_id, so shards never depend on order), then ``--limit``. The
   run's ``config.json`` is made (secrets dropped: :mod:`.secrets`). Nothing is written yet.
2. Execute (:func:`_execute`): the run folder (:mod:`.rundir`) is locked and checked: a rerun
   must match its config and its records must match the dataset; finished samples (already in
   ``predictions.jsonl``) are skipped and never requested again. Only then are the backends
   started and files written.
3. Media is prepared ahead of the model in a bounded prefetch (on threads, or for a backend
   that sends its images in one encoding, in forked worker processes that encode them too:
   :mod:`.prepare_pool`) and requests go to the backend in batches, ``concurrency`` batches in
   flight (:mod:`.schedule`). Each answer is parsed and
   appended as one record; a :class:`RequestFailure` goes to ``failures.jsonl`` instead
   (:func:`_evaluate`).
4. ``results.json`` and a table are written from every finished sample
   (:func:`.rundir.write_results`). If any sample is still pending (a failed request or
   unreadable media), the run says how many and returns 1.

The run folder's files and their owners are listed in :mod:`.rundir`.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..media import MediaError
from .backend_factory import localizer_backend, make_backend
from .backends.base import Backend, ModelResponse, RequestFailure
from .backends.registry import backend_class, backend_takes
from .dataset import DatasetHandle, RunError, open_dataset, select_samples, shard_from_env
from .join import join, reference_of
from .predictions import (
    PREDICTIONS_FILE,
    PredictionRecord,
    PredictionStore,
    iter_predictions,
    read_answers,
    read_predictions,
)
from .prepare_pool import ProcessPreparer, broken, worker_count
from .runconfig import RunConfig, record_backend, run_config, write_config
from .rundir import (
    FailureLog,
    LocalizationStore,
    RunFolder,
    check_config,
    check_records,
    localizations_file,
    refuse_foreign_out,
    score_records,
    write_results,
)
from .schedule import drive, start_prefetch
from .secrets import run_secrets
from .solver import PreparedSample, Solver
from .tasks import (
    DetectorConfig,
    TaskConfig,
    TransformConfig,
    load_detector,
    load_task,
)
from .transforms import LocalizeCrop

# --- what a run is asked and what it did -------------------------------------------------------


@dataclass
class RunSummary:
    """What a run did. ``exit_code`` is 0 when nothing is pending."""

    out: Path
    n_selected: int
    n_done_before: int
    n_new: int
    n_failed: int
    results: dict[str, Any] | None
    failures: list[dict[str, Any]] = field(default_factory=list)

    @property
    def pending(self) -> int:
        return self.n_selected - self.n_done_before - self.n_new

    @property
    def exit_code(self) -> int:
        return 1 if self.pending else 0


@dataclass
class RunOptions:
    """One ``failbench eval`` invocation. ``task``/``detector`` are names, YAML paths or loaded
    configs; ``backend_factory`` replaces backend construction (tests, embedding programs)."""

    task: str | Path | TaskConfig
    detector: str | Path | DetectorConfig
    out: Path
    model_args: dict[str, Any] = field(default_factory=dict)
    dataset: str | None = None
    limit: int | None = None
    shard: tuple[int, int] | None = None
    concurrency: int | None = None
    prefetch_depth: int | None = None
    prefetch_workers: int = 2
    #: Decoded media the prefetch window may hold, in MiB (None: bounded by count only).
    prefetch_mb: float | None = 1024
    #: Worker processes preparing the samples of a backend that encodes its images itself
    #: (:mod:`.prepare_pool`); 0: threads; None: one a core for a run of many samples.
    prepare_processes: int | None = None
    progress: bool = True
    print_table: bool = True
    backend_factory: Callable[[DetectorConfig, int | None], Backend] | None = None
    #: Replaces FailBench's score at the end of the run (``failbench judge``: episodes in no
    #: FailBench subset, maybe unlabelled): called with the run folder, every record and the
    #: dataset, under the run lock; returns the text to print.
    finish: Callable[[Path, list[PredictionRecord], DatasetHandle], str] | None = None
    #: The command that merges the shards of this run (the hint printed under ranks).
    merge_command: str = "failbench merge"
    #: The folders the dataset's rows may reference video files in (``failbench judge``: the
    #: inputs the user named). Empty for ``failbench eval``: a dataset's media are its bytes,
    #: and a dataset whose rows reference files is refused.
    reference_roots: Sequence[Path] = ()


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; ``summary`` says how far it got (everything finished is saved)."""

    def __init__(self, summary: RunSummary) -> None:
        super().__init__(f"{summary.n_done_before + summary.n_new} of {summary.n_selected} done")
        self.summary = summary


# --- plan: everything that can refuse the run, before any file is written ----------------------


@dataclass
class RunPlan:
    """A run settled and not started: its configs, dataset, samples and ``config.json``."""

    opts: RunOptions
    task: TaskConfig
    detector: DetectorConfig
    localizers: list[tuple[TransformConfig, DetectorConfig]]
    out: Path
    shard: tuple[int, int] | None
    data: DatasetHandle
    solver: Solver
    #: The run's samples before ``--limit`` (what existing records may hold) and after it.
    allowed: list[int]
    selected: list[int]
    config: RunConfig
    #: Values scrubbed from every message and failure (:func:`.secrets.run_secrets`).
    secrets: list[str]
    #: The run as error messages name it ("task 'x', shard 0/2").
    what: str


def run_eval(opts: RunOptions) -> RunSummary:
    """Run (or resume) one task x detector evaluation into ``opts.out``.

    Everything that can refuse the run (configs, the dataset, the selection, the run folder's
    lock, its config and existing records, the backends) is settled before the first file is
    written, so a refused run leaves the folder as it was. Once writing, an error writing (a
    full disk) stops the run with what is saved; Ctrl-C raises :class:`RunInterrupted`.
    """
    return _execute(_plan(opts))


def _load_configs(
    opts: RunOptions,
) -> tuple[TaskConfig, DetectorConfig, list[tuple[TransformConfig, DetectorConfig]]]:
    task = opts.task if isinstance(opts.task, TaskConfig) else load_task(opts.task)
    if isinstance(opts.detector, DetectorConfig):
        detector = opts.detector
    else:
        detector = load_detector(opts.detector, opts.model_args)
    localizers = [(t, load_detector(t.localizer, t.model_args)) for t in task.transforms]
    return task, detector, localizers


def _plan(opts: RunOptions) -> RunPlan:
    """Load the configs, place the run (its shard and folder), open the dataset, select the
    samples and make the run's config; reads only."""
    out = Path(opts.out)
    # Before anything is read: a run folder holds the run's files only, never its input.
    refuse_foreign_out(out, [opts.dataset] if opts.dataset else [])
    task, detector, localizers = _load_configs(opts)
    shard = opts.shard
    ranks = shard_from_env()
    if shard is not None and ranks is not None:
        # Every rank would evaluate the same shard into the same files.
        raise RunError(
            f"--shard {shard[0]}/{shard[1]} under a multi-process launch (RANK={ranks[0]},"
            f" WORLD_SIZE={ranks[1]}): drop --shard, the ranks are the shards"
        )
    if shard is None and ranks is not None:
        shard = ranks
        print(_shard_note(out, shard, opts.merge_command), file=sys.stderr)
        out = out / f"shard-{shard[0]}-of-{shard[1]}"
    data = open_dataset(opts.dataset or task.dataset_path, task)
    if data.references and not opts.reference_roots:
        raise RunError(
            f"dataset {data.spec!r} ({data.location}): its rows reference video files instead"
            " of holding their bytes; only bytes the dataset holds are media (failbench judge"
            " reads its own episodes' references, inside the inputs it is given)"
        )
    solver = Solver(task, detector, _media_cache(), reference_roots=opts.reference_roots)
    allowed = select_samples(data, task, solver, shard, None)
    selected = allowed[: max(0, opts.limit)] if opts.limit is not None else allowed
    if not selected:
        raise RunError(
            f"task {task.name!r}: no sample selected (shard {shard}, limit {opts.limit})"
        )
    config = _run_config(task, detector, localizers, data, shard, opts.model_args)
    secrets = run_secrets(
        {
            **detector.backend_options,
            "model_args": dict(opts.model_args),
            "localizers": [loc.backend_options for _, loc in localizers],
        }
    )
    what = f"task {task.name!r}" + (f", shard {shard[0]}/{shard[1]}" if shard else "")
    return RunPlan(
        opts, task, detector, localizers, out, shard, data, solver, allowed, selected, config,
        secrets, what,
    )  # fmt: skip


def _run_config(
    task: TaskConfig,
    detector: DetectorConfig,
    localizers: list[tuple[TransformConfig, DetectorConfig]],
    data: DatasetHandle,
    shard: tuple[int, int] | None,
    model_args: dict[str, Any],
    threads: dict[str, Any] | None = None,
) -> RunConfig:
    return run_config(
        task, detector, data, shard, model_args, threads, [loc.raw for _, loc in localizers]
    )


def _media_cache() -> Path:
    """Where decoded media is cached between runs."""
    from ..resources import cache_root

    return cache_root() / "media"


def _shard_note(out: Path, shard: tuple[int, int], merge_command: str) -> str:
    i, n = shard
    return (
        f"note: RANK={i}, WORLD_SIZE={n}: this process evaluates shard {i} of {n} and writes it"
        f" to {out / f'shard-{i}-of-{n}'} (each rank has its own folder under --out); merge the"
        f" shards afterwards with: {merge_command} {out}/shard-*-of-{n} --out MERGED"
    )


# --- execute: the run folder, locked, checked, then written ------------------------------------


def _execute(plan: RunPlan) -> RunSummary:
    """Lock and check the run folder, start the backends, then evaluate the pending samples and
    write the results. A refusal before ``folder.started`` leaves the folder as it was."""
    opts, out = plan.opts, plan.out
    backend: Backend | None = None
    helper_backends: list[Backend] = []
    summary = RunSummary(out, len(plan.selected), 0, 0, 0, None, [])
    store: PredictionStore | None = None
    started: Any = None
    window = _Window(plan.opts)
    workers: ProcessPreparer | None = None
    try:
        # Forked first: before the folder is locked and before any thread of the run starts.
        workers = _fork_workers(plan)
        with RunFolder(out) as folder:
            # -- checks: nothing is written until they all pass ---------------------------
            new_config = check_config(out, plan.config)
            done = check_records(out, plan.data, plan.allowed, plan.what, plan.solver.parser)
            pending = [i for i in plan.selected if plan.data.sample_ids[i] not in done]
            summary.n_done_before = len(plan.selected) - len(pending)
            if pending:
                _start_localizers(plan, helper_backends)
                # The first samples are prepared while the model loads (imports, weights): the
                # checks above have passed, and nothing prepared is reported before _evaluate.
                started = None if workers else _start_early(plan, pending, window)
                backend = (opts.backend_factory or make_backend)(plan.detector, opts.concurrency)
                # Duck-typed backends (a backend_factory's) need not have the hook.
                size_threads = getattr(backend, "size_threads", None)
                threads = size_threads(max(1, opts.prefetch_workers)) if size_threads else None
                if threads is not None:
                    plan.config = _run_config(
                        plan.task, plan.detector, plan.localizers, plan.data, plan.shard,
                        opts.model_args, threads,
                    )  # fmt: skip
            # -- the run: from here on, files are written --------------------------------
            folder.started = True
            try:
                if new_config:
                    write_config(out, plan.config)
                if backend is not None:
                    record_backend(out, backend)
                store = PredictionStore(out / PREDICTIONS_FILE)
                _evaluate(plan, backend, store, pending, summary, window, started, workers)
                started = None
                store.close()
                _write_results(plan, summary)
            except KeyboardInterrupt:
                # Counted from the file: Ctrl-C may land between an append and its count.
                _count_saved(plan, out, summary)
                raise RunInterrupted(summary) from None
            except OSError as exc:
                # A full disk or a vanished folder: stop cleanly; what was made durable is kept
                # (a failed group commit takes back the lines it did not cover, so the count
                # comes from the file), and the same command resumes.
                _count_saved(plan, out, summary)
                where = f" {exc.filename}" if exc.filename else ""
                raise RunError(
                    f"{out}: stopped: cannot write{where} ({exc.strerror or exc});"
                    f" {summary.n_done_before + summary.n_new} of {summary.n_selected} samples are"
                    f" saved in {out / PREDICTIONS_FILE}. Free space (or fix the folder) and rerun"
                    " the same command to continue"
                ) from exc
    finally:
        if started is not None:
            with contextlib.suppress(Exception):
                started.close()
        if workers is not None:
            workers.shutdown()
        if store is not None:
            with contextlib.suppress(OSError):
                store.close()
        for b in [*helper_backends, *([backend] if backend is not None else [])]:
            with contextlib.suppress(Exception):
                b.close()
    return summary


def _fork_workers(plan: RunPlan) -> ProcessPreparer | None:
    """The worker processes that prepare this run's samples (:mod:`.prepare_pool`), or None
    for threads: for a backend that may encode its images itself, with no input transform (its
    localizer is a model call of this process), and many samples (or as many as asked)."""
    opts = plan.opts
    if plan.solver.transforms or plan.localizers or opts.backend_factory is not None:
        return None
    if not getattr(backend_class(plan.detector.backend), "encodes_images", False):
        return None
    n = worker_count(opts.prepare_processes, len(plan.selected))
    return ProcessPreparer(plan.solver, plan.data.dataset, n) if n else None


def _count_saved(plan: RunPlan, out: Path, summary: RunSummary) -> None:
    """``summary.n_new`` from the records the file holds (best effort: the folder may be gone)."""
    with contextlib.suppress(Exception):
        ids = {plan.data.sample_ids[i] for i in plan.selected}
        saved = {r.sample_id for r in iter_predictions(out / PREDICTIONS_FILE)}
        summary.n_new = len(saved & ids) - summary.n_done_before


def _start_localizers(plan: RunPlan, started: list[Backend]) -> None:
    """Start each localize_crop transform's localizer and put the transform in the solver;
    each backend is added to ``started`` at once, so it is closed whatever fails next."""
    for n, (transform, loc) in enumerate(plan.localizers):
        loc_backend = localizer_backend(plan.task, n, loc)
        started.append(loc_backend)
        # One box file per transform, so chained transforms never share entries.
        store = LocalizationStore(plan.out / localizations_file(n))
        plan.solver.transforms.append(
            LocalizeCrop(transform, loc, loc_backend, store, _media_cache())
        )


def _write_results(plan: RunPlan, summary: RunSummary) -> None:
    """Score every finished sample into ``summary.results`` and write results.json and the
    table (:func:`.rundir.write_results`: a run short of its task's selection is headed
    incomplete and withholds the macros it cannot give, as ``failbench score`` does)."""
    out, task, detector = plan.out, plan.task, plan.detector
    records = read_predictions(out / PREDICTIONS_FILE)
    if not records:
        return
    if plan.opts.finish is not None:
        text = plan.opts.finish(out, records, plan.data)
        if plan.opts.print_table:
            print(text)
        return
    summary.results = score_records(records, task.metric["invalid"])
    spec = plan.opts.dataset or task.dataset_path
    reference = reference_of(plan.data, task, spec, detector=detector, shard=plan.shard)
    joined = join(read_answers(out / PREDICTIONS_FILE), reference)
    title = f"{detector.name} on {task.name} ({out})"
    table = write_results(out, summary.results, records, title, joined)
    if plan.opts.print_table:
        print(table)


# --- the loop ------------------------------------------------------------------------------------


class _Window:
    """The prefetch window: how many samples are prepared ahead, and of how many bytes.

    It holds the next batch, so it is ready when a slot frees (a window smaller than a batch
    left the API idle while the rest of the batch decoded: the throughput benchmark measured
    0.15 of C/L at C=8). Its memory is bounded by decoded bytes, not by this count (a 4K sample
    is ~1 GB of frames). The batch is the backend's, known once it is built; a prefetch begun
    before (:func:`_start_early`) reads the depth at each step and widens then.
    """

    def __init__(self, opts: RunOptions) -> None:
        self.opts, self.batch_size = opts, 1
        self.max_bytes = int(opts.prefetch_mb * 2**20) if opts.prefetch_mb else None

    def depth(self) -> int:
        opts = self.opts
        return opts.prefetch_depth or max(4, 2 * opts.prefetch_workers, self.batch_size)


def _preparer(plan: RunPlan, pixels: bool) -> Callable[[int], PreparedSample]:
    def prepare(i: int) -> PreparedSample:
        return plan.solver.prepare(plan.data.dataset[i], pixels=pixels)

    return prepare


def _start_early(plan: RunPlan, pending: list[int], window: _Window) -> Any:
    """The prefetch, begun before the backend is built (:func:`.schedule.start_prefetch`), or
    None where it must wait for it: input transforms call their localizer while preparing (a
    model call before the detector is known to start), and a ``backend_factory``'s backend is
    not known to read pixels or not until it exists."""
    if plan.solver.transforms or plan.opts.backend_factory is not None:
        return None
    pixels = bool(getattr(backend_class(plan.detector.backend), "reads_pixels", True))
    return start_prefetch(
        pending,
        _preparer(plan, pixels),
        workers=plan.opts.prefetch_workers,
        depth=window.depth,
        max_bytes=window.max_bytes,
    )


def _evaluate(
    plan: RunPlan,
    backend: Backend | None,
    store: PredictionStore,
    pending: list[int],
    summary: RunSummary,
    window: _Window,
    started: Any = None,
    workers: ProcessPreparer | None = None,
) -> None:
    """Ask ``backend`` for every pending sample; answers go to ``store``, failures to the
    failure log (:class:`.rundir.FailureLog`) and ``summary``. ``started``: the prefetch of
    ``pending`` begun while the backend loaded (:func:`_start_early`); ``workers``: the
    processes that prepare the samples instead, if the backend sends images in one encoding
    (:attr:`.backends.base.Backend.wire_image`)."""
    opts = plan.opts
    # Opened (and so emptied) even with nothing to ask: the old failures are retried now.
    with FailureLog(summary.out, plan.secrets) as log:
        if not pending or backend is None:
            return
        batch_size = max(1, int(getattr(backend, "batch_size", 1) or 1))
        window.batch_size = batch_size
        bar = _progress(
            opts.progress, summary.n_selected, summary.n_done_before, plan.task, plan.detector
        )
        outcomes = _Outcomes(plan, store, log, summary, bar)
        pixels = bool(getattr(backend, "reads_pixels", True))
        wire = getattr(backend, "wire_image", None)
        submit = None
        if workers is not None and pixels and wire is not None:
            submit = workers.submitter(pixels, tuple(wire))
        try:
            drive(
                pending,
                _preparer(plan, pixels),
                backend.generate,
                outcomes.batch_done,
                outcomes.prepare_failed,
                batch_size=batch_size,
                concurrency=_batches_in_flight(opts, plan.detector),
                workers=opts.prefetch_workers,
                depth=window.depth(),
                max_bytes=window.max_bytes,
                started=started,
                submit=submit,
            )
        finally:
            bar.close()


class _Outcomes:
    """Where each sample's outcome goes, on the calling thread: an answer is parsed and
    appended to the store, a failed request or preparation to the failure log; each is counted
    in the summary and on the progress bar."""

    def __init__(
        self,
        plan: RunPlan,
        store: PredictionStore,
        log: FailureLog,
        summary: RunSummary,
        bar: Any,
    ) -> None:
        self.plan, self.store, self.log, self.summary, self.bar = plan, store, log, summary, bar

    def failed(
        self, sid: str, subset: str, stage: str, error: str, attempts: int, retryable: bool = True
    ) -> None:
        self.summary.failures.append(
            self.log.record(sid, subset, stage, error, attempts, retryable)
        )
        self.summary.n_failed += 1

    def batch_done(self, batch: list[PreparedSample], results: list[Any]) -> None:
        """A batch's results: each a ModelResponse (an answer) or a RequestFailure."""
        backend = self.plan.detector.backend
        if len(results) != len(batch):
            raise RunError(
                f"backend {backend!r} returned {len(results)} results for {len(batch)} requests"
            )
        for prep, res in zip(batch, results, strict=True):
            if isinstance(res, RequestFailure):
                self.failed(
                    prep.sample_id, prep.subset, "request", res.error, res.attempts, res.retryable
                )
            elif isinstance(res, ModelResponse) and not isinstance(res.text, str):
                # A reply whose text is not text is a failed request for this sample.
                self.failed(
                    prep.sample_id, prep.subset, "request",
                    f"the backend returned a {type(res.text).__name__} as the answer text,"
                    " not a string", res.attempts,
                )  # fmt: skip
            elif isinstance(res, ModelResponse):
                self.store.append(_record(prep, res, self.plan.solver))
                self.summary.n_new += 1
            else:
                raise RunError(
                    f"backend {backend!r} returned {type(res).__name__} for"
                    f" sample {prep.sample_id!r}; expected ModelResponse/RequestFailure"
                )
            self.bar.update(1)

    def prepare_failed(self, i: int, err: BaseException) -> None:
        """A sample whose media (or prompt) could not be prepared: a failure, never asked."""
        stop = broken(err)
        if stop is not None:  # its worker died: no fault of the sample's, and the next would
            raise stop from err
        data = self.plan.data
        sid = data.sample_ids[i]
        message = str(err) if isinstance(err, MediaError) else repr(err)
        if sid not in message:
            message = f"sample {sid!r}: {message}"
        stage = getattr(err, "stage", "prepare")
        self.failed(sid, data.subsets[i], stage, message, getattr(err, "attempts", 1))
        self.bar.update(1)


def _batches_in_flight(opts: RunOptions, detector: DetectorConfig) -> int:
    """How many batches :func:`.schedule.drive` keeps in flight.

    Backends with their own concurrency run a batch's calls at once under one backend-wide
    limit; two batches stay in flight so a straggler (a request waiting out a Retry-After) does
    not idle the other slots. For the other backends --concurrency is the number of batches in
    flight.
    """
    if opts.backend_factory is None and backend_takes(detector.backend, "concurrency"):
        return 2
    if opts.concurrency:
        return max(1, int(opts.concurrency))
    return 1


def _record(prep: PreparedSample, res: ModelResponse, solver: Solver) -> PredictionRecord:
    parsed = solver.parser(res.text, res.reasoning)
    extra: dict[str, Any] = {"parse_reason": parsed.reason}
    if parsed.score is not None:
        extra["score"] = parsed.score
    if prep.frame_indices:
        extra["frame_indices"] = prep.frame_indices
    extra.update(prep.extra)
    return PredictionRecord(
        sample_id=prep.sample_id,
        subset=prep.subset,
        label=prep.label,
        prediction=parsed.prediction,
        raw_output=res.text,
        reasoning=parsed.reasoning,
        latency_s=res.latency_s,
        input_tokens=res.input_tokens,
        output_tokens=res.output_tokens,
        attempts=res.attempts,
        extra=extra,
    )


def _progress(enabled: bool, total: int, initial: int, task: TaskConfig, det: DetectorConfig):
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="sample",
        desc=f"{det.name} / {task.name}",
        disable=not enabled,
        dynamic_ncols=True,
        smoothing=0.1,
    )

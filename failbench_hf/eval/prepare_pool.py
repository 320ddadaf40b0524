"""Preparation in worker processes: a wire backend's samples decoded, scaled and encoded off the
runner's GIL.

The runner's prefetch prepares samples on threads (:func:`.schedule.prefetch`). PyAV's decoder
and Pillow's encoder release the GIL for only part of their work, and everything around them
(frame conversion, the request's parts, the HTTP client) holds it: against a fast local server
(issue 27: the full build at ``--concurrency 64``, 0.5 s a request) the threads kept ~1.1 of 2
cores busy while the server waited. For a backend that sends every image in one fixed encoding
(:attr:`.backends.base.Backend.wire_image`: the OpenAI-compatible and Gemini backends sending
frames), each sample is prepared in a worker process instead: the worker reads the row, runs
:meth:`.solver.Solver.prepare`, and encodes the request's images with the backend's own
encoder (:class:`.backends.common.EncodedImage`, made by :func:`.backends.common.encode_image`),
so the backend sends the bytes it would have made and the records are the threads' (tested).

Workers are **forked** (where the platform has ``fork``; elsewhere samples are prepared on
threads): they share the opened dataset and the loaded modules, start in milliseconds, and never
re-run the caller's ``__main__`` (which a spawned worker does: an unguarded script would run
again in each). They are forked before the run folder is locked and before the run starts any
thread (the backend's event loop, the prefetch, the predictions' group commit), so no worker
holds the run's lock or a lock another thread held. Workers ignore Ctrl-C (the runner stops
them when it stops) and end with the runner however it ends, a SIGKILL included
(:func:`_end_with`). A worker that dies mid-run (the OS killed it) stops the run with what is
saved (:class:`PoolBroken`); the same command resumes. ``--prepare-processes 0`` keeps the
threads.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from .backends.common import EncodedImage
from .dataset import RunError
from .solver import PreparedSample, Solver

#: Below this many samples to prepare, threads: forking costs nothing to speak of, but a run
#: this short gains nothing either.
MIN_SAMPLES = 64


class PoolBroken(RunError):
    """A preparation worker died (killed by the OS, out of memory): the run stops."""


def fork_available() -> bool:
    """Whether worker processes can be forked here (Linux; not Windows)."""
    return "fork" in multiprocessing.get_all_start_methods()


def worker_count(requested: int | None, n_samples: int) -> int:
    """How many worker processes to prepare ``n_samples`` samples with: ``requested`` (0 for
    threads), or by default one a core when there are two or more and enough samples."""
    if not fork_available():
        return 0
    if requested is not None:
        return max(0, int(requested))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return int(cores or 1) if (cores or 1) >= 2 and n_samples >= MIN_SAMPLES else 0


# The worker's state, set once when it is forked (inherited, never pickled).
_SOLVER: Solver | None = None
_DATASET: Any = None
_THREAD: ThreadPoolExecutor | None = None


def _start_worker(solver: Solver, dataset: Any, runner: int) -> None:
    global _SOLVER, _DATASET, _THREAD
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the runner stops its workers itself
    _end_with(runner)
    _SOLVER, _DATASET = solver, dataset
    # Samples are prepared on a thread born in the worker. The forked thread carries the
    # runner's thread-locals, and PyAV keeps one frame converter a thread (its swscale
    # context and that context's slice threads, which fork does not copy): a runner that had
    # converted a frame on that thread before (a notebook's earlier run, a thumbnail) left its
    # workers waiting forever on threads that no longer exist (tested).
    _THREAD = ThreadPoolExecutor(max_workers=1, thread_name_prefix="prepare")


def _end_with(runner: int) -> None:
    """Make this worker end when the runner (process ``runner``) does, however it ends.

    A forked worker holds both ends of its task queue's pipe, so the runner's death closes
    nothing it waits on: without this, a SIGKILLed runner left its workers waiting forever.
    Linux kills the worker when its parent dies (``PR_SET_PDEATHSIG``); elsewhere a thread
    watches for the worker being handed to another parent."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, signal.SIGKILL, 0, 0, 0) != 0:  # PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError):
        import threading
        import time

        def watch() -> None:
            while os.getppid() == runner:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="runner-watch", daemon=True).start()
    if os.getppid() != runner:  # it died before the watch began
        os._exit(1)


def _ready() -> int:
    return os.getpid()


def _prepare(i: int, pixels: bool, wire: tuple[str, int, bool]) -> PreparedSample:
    """Row ``i`` prepared (in a worker, on its own thread), its images encoded as ``wire``
    says."""
    assert _THREAD is not None, "not a preparation worker"
    return _THREAD.submit(_prepare_here, i, pixels, wire).result()


def _prepare_here(i: int, pixels: bool, wire: tuple[str, int, bool]) -> PreparedSample:
    assert _SOLVER is not None
    prep = _SOLVER.prepare(_DATASET[i], pixels=pixels)
    encode_ahead(prep, wire)
    return prep


def encode_ahead(prep: PreparedSample, wire: tuple[str, int, bool]) -> None:
    """Replace every image of ``prep``'s request by its :class:`EncodedImage` for ``wire``."""
    fmt, quality, with_url = wire

    def encoded(image: Any) -> Any:
        if isinstance(image, EncodedImage) or not hasattr(image, "getbands"):
            return image  # already encoded, or not an image (the backend's check names it)
        return EncodedImage.of(image, fmt, quality, with_url=with_url)

    for message in prep.request.messages:
        content = message.get("content") if isinstance(message, dict) else None
        for part in content if isinstance(content, list) else []:
            if not isinstance(part, dict):
                continue
            if part.get("type") == "image" and part.get("image") is not None:
                part["image"] = encoded(part["image"])
            elif part.get("type") == "video" and part.get("frames"):
                part["frames"] = [encoded(f) for f in part["frames"]]


class ProcessPreparer:
    """``workers`` forked processes preparing rows of ``dataset`` with ``solver``.

    Made before the run's threads start (see the module docstring); :meth:`submitter` gives the
    prefetch its ``submit`` (:func:`.schedule.prefetch`) once the backend says how it encodes
    images."""

    def __init__(self, solver: Solver, dataset: Any, workers: int) -> None:
        self.workers = workers
        self._pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("fork"),
            initializer=_start_worker,
            initargs=(solver, dataset, os.getpid()),
        )
        # Forked now, all of them (a fork pool starts its workers at the first task), while
        # the process has no thread of the run's yet.
        self._pool.submit(_ready).result()

    def submitter(self, pixels: bool, wire: tuple[str, int, bool]) -> Callable[[int], Future]:
        """Starts row ``i``'s preparation in a worker, its images encoded as ``wire`` says."""

        def submit(i: int) -> Future:
            try:
                return self._pool.submit(_prepare, i, pixels, wire)
            except BrokenProcessPool as exc:  # a worker died since the last sample went out
                raise broken(exc) from exc

        return submit

    def shutdown(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def broken(err: BaseException) -> PoolBroken | None:
    """The run-level stop for a preparation that failed because its worker died, else None."""
    if isinstance(err, BrokenProcessPool):
        return PoolBroken(
            f"a media preparation worker process died ({err}); what was answered is saved:"
            " rerun the same command to continue (add --prepare-processes 0 to prepare on"
            " threads)"
        )
    return None

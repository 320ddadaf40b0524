"""The scheduler: media prepared ahead of the model in a bounded prefetch, requests in batches.

:func:`prefetch` prepares items on a thread pool (or hands each to the runner's worker
processes, :mod:`.prepare_pool`) with a window bounded by count and by the bytes waiting
(:func:`request_nbytes`), so memory stays flat whatever the dataset size;
:func:`drive` cuts the prepared stream into batches, keeps ``concurrency`` of them in flight
and hands each batch's results back on the calling thread, in submission order. Nothing here
knows of run folders or datasets: the runner passes its own ``prepare``, ``generate`` and
``handle``.
"""

from __future__ import annotations

import contextlib
import functools
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from .backends.common import EncodedImage
from .solver import PreparedSample


def prefetch(
    items: Iterable[Any],
    prepare: Callable[[Any], Any],
    *,
    workers: int = 2,
    depth: int | Callable[[], int] = 8,
    max_bytes: int | None = None,
    size_of: Callable[[Any], int] | None = None,
    submit: Callable[[Any], Future] | None = None,
) -> Iterator[tuple[Any, Any | None, BaseException | None]]:
    """``(item, result, error)`` for each item, in order, prepared by a thread pool (or by
    ``submit``, which starts an item's preparation elsewhere and returns its future: the
    runner's worker processes, :mod:`.prepare_pool`).

    The window of items being prepared or waiting to be consumed is bounded by ``depth`` items
    and, with ``max_bytes`` and ``size_of`` (bytes a result holds), by bytes: a new item starts
    only while the finished results waiting plus the ones in preparation (counted at the
    largest size seen so far) fit in the budget. A count alone let a few 4K samples hold
    gigabytes; at least one item is always in the window, so a sample larger than the budget
    still goes through, alone. Until a first size is known, one item starts at a time.
    ``depth`` may be a callable, read at each step: a prefetch started before the backend
    exists (:func:`start_prefetch`) widens to the backend's batch once it is known.
    """
    window_size = depth if callable(depth) else (lambda: depth)
    workers = max(1, workers)
    pool = None
    if submit is None:
        pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="prefetch")
        submit = functools.partial(pool.submit, prepare)
    window: deque[tuple[Any, Future]] = deque()
    sizes: dict[int, int] = {}  # id(future) -> bytes of its result
    largest: int | None = None

    def size(fut: Future) -> int | None:
        nonlocal largest
        if not fut.done():
            return None
        if id(fut) not in sizes:
            n = 0
            if fut.exception() is None and size_of is not None:
                with contextlib.suppress(Exception):
                    n = int(size_of(fut.result()))
            sizes[id(fut)] = n
            largest = n if largest is None else max(largest, n)
        return sizes[id(fut)]

    def full() -> bool:
        if len(window) >= max(1, window_size()):
            return True
        if max_bytes is None or size_of is None or not window:
            return False
        known = [size(f) for _, f in window]
        if largest is None:
            return True  # nothing measured yet: one sample at a time until one is
        held = sum(n if n is not None else largest for n in known)
        return held + largest > max_bytes

    try:
        for item in items:
            while full():
                it, fut = window.popleft()
                settled = _settle(it, fut)
                # Measured once it is done: a result taken before it finished must still
                # count, or the budget never learns a size and one item runs at a time.
                size(fut)
                sizes.pop(id(fut), None)
                yield settled
            window.append((item, submit(item)))
        while window:
            it, fut = window.popleft()
            yield _settle(it, fut)
    finally:
        for _, fut in window:
            fut.cancel()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


class _Started(Iterator[Any]):
    """An iterator whose first item is asked for at once, on its own thread, so the work
    behind it (opening the first clips) runs while the caller does something else."""

    def __init__(self, it: Iterator[Any]) -> None:
        self._it = it
        self._first: tuple[bool, Any] | None = None
        self._thread: threading.Thread | None = threading.Thread(
            target=self._fetch, name="prefetch-start", daemon=True
        )
        self._thread.start()

    def _fetch(self) -> None:
        try:
            self._first = (True, next(self._it))
        except BaseException as exc:  # handed to the consumer, who sees it where it always did
            self._first = (False, exc)

    def _join(self) -> tuple[bool, Any] | None:
        if self._thread is None:
            return None
        self._thread.join()
        self._thread = None
        first, self._first = self._first, None
        return first

    def __next__(self) -> Any:
        first = self._join()
        if first is None:
            return next(self._it)
        ok, value = first
        if not ok:
            raise value
        return value

    def close(self) -> None:
        self._join()
        close = getattr(self._it, "close", None)
        if close is not None:
            close()


def start_prefetch(
    items: Iterable[Any],
    prepare: Callable[[Any], Any],
    *,
    workers: int,
    depth: Callable[[], int],
    max_bytes: int | None = None,
    submit: Callable[[Any], Future] | None = None,
) -> Iterator[tuple[Any, Any | None, BaseException | None]]:
    """:func:`prefetch` as :func:`drive` runs it, started now: its pool begins preparing the
    first items while the caller loads the model. Nothing it finds is reported before
    :func:`drive` consumes it (pass it as ``started``), so errors arrive where they always did;
    ``close()`` it if the run stops before that."""
    return _Started(_prepared(items, prepare, workers, depth, max_bytes, submit))


def _prepared(
    items: Iterable[Any],
    prepare: Callable[[Any], Any],
    workers: int,
    depth: int | Callable[[], int],
    max_bytes: int | None,
    submit: Callable[[Any], Future] | None = None,
) -> Iterator[tuple[Any, Any | None, BaseException | None]]:
    """The prefetch :func:`drive` consumes: bounded by bytes when ``max_bytes`` is given."""
    size_of = request_nbytes if max_bytes is not None else None
    return prefetch(
        items, prepare, workers=workers, depth=depth, max_bytes=max_bytes, size_of=size_of,
        submit=submit,
    )  # fmt: skip


def request_nbytes(prep: Any) -> int:
    """Decoded bytes a prepared sample holds: its images and video frames (width x height x
    bands each), which is what prefetch memory is made of; an image encoded ahead
    (:class:`.backends.common.EncodedImage`) counts its encoded bytes."""
    total = 0
    request = getattr(prep, "request", None)
    for message in getattr(request, "messages", None) or []:
        content = message.get("content") if isinstance(message, Mapping) else None
        for part in content if isinstance(content, list) else []:
            if not isinstance(part, Mapping):
                continue
            images = (
                [part.get("image")] if part.get("type") == "image" else part.get("frames") or []
            )
            for im in images:
                if isinstance(im, EncodedImage):
                    total += len(im.data) + len(im.data_url or b"")
                elif im is not None and hasattr(im, "size"):
                    w, h = im.size
                    total += w * h * len(im.getbands())
    return total


def _settle(item: Any, fut: Future) -> tuple[Any, Any | None, BaseException | None]:
    try:
        return item, fut.result(), None
    except Exception as exc:  # the preparation's own error, reported per sample
        return item, None, exc


def _fill(fut: Future, generate: Callable[[list[Any]], list[Any]], requests: list[Any]) -> None:
    """Run ``generate`` on a pool thread and put its outcome into ``fut`` (see ``submit``)."""
    if not fut.set_running_or_notify_cancel():
        return  # cancelled by drive's handler before any thread took it
    try:
        fut.set_result(generate(requests))
    except BaseException as exc:
        fut.set_exception(exc)


def drive(
    items: Iterable[Any],
    prepare: Callable[[Any], PreparedSample],
    generate: Callable[[list[Any]], list[Any]],
    handle: Callable[[list[PreparedSample], list[Any]], None],
    on_prepare_error: Callable[[Any, BaseException], None],
    *,
    batch_size: int,
    concurrency: int,
    workers: int,
    depth: int,
    max_bytes: int | None = None,
    started: Iterator[tuple[Any, Any | None, BaseException | None]] | None = None,
    submit: Callable[[Any], Future] | None = None,
) -> None:
    """Prefetch -> batches of ``batch_size`` -> ``generate`` (``concurrency`` batches in
    flight) -> ``handle`` in submission order, on the calling thread (so records are appended
    by one thread only). An exception from ``generate`` or ``handle`` (or Ctrl-C) stops
    everything; the batches still in flight then finish (the pool waits for them anyway) and
    the answers they got are handled before the error propagates, so no paid-for answer is
    lost. ``started`` is the same prefetch begun earlier (:func:`start_prefetch`); ``submit``
    prepares items elsewhere (:func:`prefetch`)."""
    with ThreadPoolExecutor(concurrency, thread_name_prefix="generate") as pool:
        inflight: deque[tuple[list[PreparedSample], Future]] = deque()

        def handle_oldest() -> None:
            # The batch leaves the in-flight list only once its answers are in hand: Ctrl-C
            # while waiting for them must leave it there for the handler below.
            done, fut = inflight[0]
            results = fut.result()
            inflight.popleft()
            handle(done, results)

        def send(batch: list[PreparedSample]) -> None:
            # The batch is listed before it is handed to the pool, with a future of our own
            # that the pool's thread fills: Ctrl-C landing inside ``pool.submit`` (it starts
            # threads) must not lose a batch that is already on its way to the model.
            fut: Future = Future()
            inflight.append((batch, fut))
            pool.submit(_fill, fut, generate, [p.request for p in batch])
            while len(inflight) >= concurrency:
                handle_oldest()

        try:
            batch: list[PreparedSample] = []
            # closing(): an error while handling results stops the decoding pool at once
            # rather than whenever the generator is garbage-collected.
            stream = started or _prepared(items, prepare, workers, depth, max_bytes, submit)
            with contextlib.closing(stream):
                for item, prep, err in stream:
                    if err is not None:
                        on_prepare_error(item, err)
                        continue
                    batch.append(prep)
                    if len(batch) >= batch_size:
                        send(batch)
                        batch = []
            if batch:
                send(batch)
            while inflight:
                handle_oldest()
        except BaseException:
            while inflight:
                done, fut = inflight.popleft()
                if fut.cancel():
                    continue  # no thread had started it: nothing was sent, nothing paid
                # Best effort: the first error is the one reported.
                with contextlib.suppress(Exception):
                    handle(done, fut.result())
            raise

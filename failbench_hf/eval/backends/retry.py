"""The retry policy of the API backends, and the event loop they run their calls on.

Remote models fail transiently: rate limits (429), overloaded or restarting servers (5xx), time
outs and dropped connections. One policy handles them for every API backend, so "how hard do we
try" is a single set of numbers recorded in the run's config:

* up to ``max_retries`` retries after the first attempt, so at most ``max_retries + 1`` attempts;
* exponential back-off with full jitter: before retry ``i`` (0-based) wait a uniform random time
  in ``[0, min(backoff_max_s, backoff_base_s * 2**i)]``, which spreads concurrent clients apart;
* a server's ``Retry-After`` (seconds or an HTTP date) or ``retry-after-ms`` is a floor on that
  wait, capped at ``max_retry_after_s`` so a confused server cannot stall a run for hours;
* errors that retrying cannot fix (400, 404, a refused key) stop at once;
* a server that is not there stops the run, not just the request (:class:`ConnectionWatch`):
  once one request has failed to connect on every one of its ``max_retries + 1`` attempts (K = 6
  by default) and no attempt of any request got an answer from the server meanwhile, the
  backend raises :class:`ServerUnreachable`, naming the URL and how to check it. K is the
  patience a request already gets, spread over its back-off (up to 31 s by default), so a server
  still starting or restarting has that window to answer; any answer (an error status
  included) resets the count, so a server that answers some requests is retried as before. A
  closed port took every sample's six attempts, about 2 h for a full run, before this.

The client libraries' own retries are switched off, so every attempt goes through here and is
counted. A request that still fails becomes a :class:`RequestFailure`, never an answer.

The backends' ``generate`` is synchronous (the runner calls it from ordinary code), while the
clients are async so that one process keeps ``concurrency`` requests in flight.
:class:`EventLoopThread` owns one event loop on a background thread for the backend's lifetime,
so an async client and its connection pool stay bound to one loop across batches, and
``generate`` works even when the caller already runs an event loop (a notebook).

:class:`ApiBackend` is the request loop built from these pieces, written once for every API
backend: the concurrency limit, building every request before any is sent, the retries, and
turning the outcome into a :class:`ModelResponse` or a :class:`RequestFailure`. A subclass
supplies only what its client library decides: building a request, sending one attempt,
classifying the library's errors and reading its response.
"""

from __future__ import annotations

import asyncio
import email.utils
import json
import logging
import os
import random
import socket
import threading
import time
from abc import abstractmethod
from collections.abc import Awaitable, Callable, Coroutine, Mapping, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from typing import Any, TypeVar

from ..secrets import mask_url_credentials, url_credentials
from .base import Backend, BackendError, ModelRequest, ModelResponse, ModelResult, RequestFailure
from .common import UsageCheck, as_float, as_int, as_positive, redact
from .reasoning import merge_reasoning, split_reasoning

log = logging.getLogger(__name__)

T = TypeVar("T")


@dataclass(frozen=True)
class ErrorInfo:
    """What a backend's classifier says about one failed attempt."""

    retryable: bool
    message: str
    retry_after_s: float | None = None
    #: Whether a later run should ask again (False: the request itself is bad, e.g. HTTP 400).
    retry_next_run: bool = True
    #: The attempt never reached the server (refused, unresolvable, no route, connect time-out):
    #: what :class:`ConnectionWatch` counts. Set from the exception by :func:`never_connected`.
    connection: bool = False


#: The retry defaults, stated once: the policy's and every API backend's ``--model-args``.
MAX_RETRIES = 5
BACKOFF_BASE_S = 1.0
BACKOFF_MAX_S = 60.0
MAX_RETRY_AFTER_S = 300.0


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how patiently a request is retried (see the module docstring)."""

    max_retries: int = MAX_RETRIES
    backoff_base_s: float = BACKOFF_BASE_S
    backoff_max_s: float = BACKOFF_MAX_S
    max_retry_after_s: float = MAX_RETRY_AFTER_S

    @classmethod
    def from_config(
        cls,
        max_retries: Any = MAX_RETRIES,
        backoff_base_s: Any = BACKOFF_BASE_S,
        backoff_max_s: Any = BACKOFF_MAX_S,
        max_retry_after_s: Any = MAX_RETRY_AFTER_S,
    ) -> RetryPolicy:
        """Build from configuration values, which may be strings (``--model-args``)."""
        retries = as_int("max_retries", max_retries)
        if retries < 0:
            raise BackendError(f"max_retries must be 0 or more, got {max_retries!r}")
        base = as_float("backoff_base_s", backoff_base_s)
        if base < 0:
            raise BackendError(f"backoff_base_s must be 0 or more, got {backoff_base_s!r}")
        cap = as_float("max_retry_after_s", max_retry_after_s)
        if not cap >= 0:
            # A negative cap would turn every server's Retry-After into no wait at all.
            raise BackendError(f"max_retry_after_s must be 0 or more, got {max_retry_after_s!r}")
        return cls(
            max_retries=retries,
            backoff_base_s=base,
            backoff_max_s=as_positive("backoff_max_s", as_float("backoff_max_s", backoff_max_s)),
            max_retry_after_s=cap,
        )

    def delay_s(self, retry_index: int, retry_after_s: float | None, rng: random.Random) -> float:
        """Seconds to wait before retry ``retry_index`` (0 = the first retry)."""
        ceiling = min(self.backoff_max_s, self.backoff_base_s * (2.0**retry_index))
        wait = rng.uniform(0.0, ceiling)
        if retry_after_s is not None:
            wait = max(wait, min(max(retry_after_s, 0.0), self.max_retry_after_s))
        return wait

    def describe(self) -> dict[str, float | int]:
        """The numbers, for ``config.json``."""
        return {
            "max_retries": self.max_retries,
            "backoff_base_s": self.backoff_base_s,
            "backoff_max_s": self.backoff_max_s,
            "max_retry_after_s": self.max_retry_after_s,
        }


def parse_retry_after(headers: Mapping[str, str] | None, now: float | None = None) -> float | None:
    """Seconds a server asked us to wait, from ``retry-after-ms`` or ``Retry-After``.

    ``Retry-After`` is either delta-seconds or an HTTP date (RFC 9110 section 10.2.3); an
    unparseable value is ignored (the back-off still applies).
    """
    if not headers:
        return None
    lowered = {str(k).lower(): str(v) for k, v in headers.items()}
    millis = lowered.get("retry-after-ms")
    if millis is not None:
        try:
            return max(float(millis) / 1000.0, 0.0)
        except ValueError:
            pass
    value = lowered.get("retry-after")
    if value is None:
        return None
    try:
        return max(float(value), 0.0)
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    current = datetime.fromtimestamp(time.time() if now is None else now, tz=UTC)
    return max((when - current).total_seconds(), 0.0)


#: Client-library exceptions that mean no connection was made, by class name: httpx's and
#: httpcore's (and their ``httpx2`` forks') ConnectError / ConnectTimeout, aiohttp's
#: ClientConnectorError (DNS failures are a subclass of it).
_CONNECT_FAILURES = frozenset({"ConnectError", "ConnectTimeout", "ClientConnectorError"})


def never_connected(exc: BaseException) -> bool:
    """Whether ``exc`` (or what it wraps) says the request never reached a server: the one
    rule both API backends' clients are read by. A read time-out or a dropped connection is
    not one: something was listening."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        seen.add(id(cause))
        if isinstance(cause, ConnectionRefusedError | socket.gaierror):
            return True
        if any(k.__name__ in _CONNECT_FAILURES for k in type(cause).__mro__):
            return True
        cause = cause.__cause__ or cause.__context__
    return False


class ServerUnreachable(BackendError):
    """No connection to the backend's server: the run stops (see :class:`ConnectionWatch`)."""


class ConnectionWatch:
    """One backend's count of connection failures against its server's answers.

    Every attempt reports here: an answer (any HTTP response, an error status included) or a
    connection failure. A request that failed to connect on each of its attempts, with no
    answer from the server to any request since its first attempt, stops the run
    (:meth:`give_up`); requests waiting or backing off then stop at their next step without
    another attempt. It lives on the backend's event loop thread, so needs no lock.
    """

    def __init__(self, endpoint: str, check: str) -> None:
        self.endpoint = endpoint  # shown: credentials masked by the caller
        self.check_command = check  # a command the user can run: is the server there?
        self.answers = 0  # attempts the server answered
        self.refused = 0  # connection failures since the last answer
        self.stopped: str | None = None  # the stop's message, once given
        self._stop_event: asyncio.Event | None = None

    def attempt_failed(self, info: ErrorInfo) -> None:
        if info.connection:
            self.refused += 1
        else:
            self.answered()

    def answered(self) -> None:
        self.answers += 1
        self.refused = 0

    def give_up(self, label: str, message: str) -> ServerUnreachable:
        """The run-level stop: from now on every request raises it (:meth:`check`)."""
        if self.stopped is None:
            self.stopped = (
                f"no answer from {self.endpoint}: {self.refused} connection attempts in a row"
                f" failed, every attempt of {label} among them (last: {message}); is the server"
                f" running? Check with: {self.check_command}. Nothing was recorded for the samples not"
                " answered: rerun the same command once the server answers"
            )
            if self._stop_event is not None:
                self._stop_event.set()
        return ServerUnreachable(self.stopped)

    def check(self) -> None:
        """Raise the run-level stop if it was given (before a request's next attempt)."""
        if self.stopped is not None:
            raise ServerUnreachable(self.stopped)

    async def pause(self, seconds: float) -> None:
        """A back-off wait that ends early when the run stops."""
        if self._stop_event is None:
            self._stop_event = asyncio.Event()
            if self.stopped is not None:
                self._stop_event.set()
        try:
            await asyncio.wait_for(self._stop_event.wait(), seconds)
        except TimeoutError:
            pass


@dataclass
class Success:
    """A call that returned, with the attempts it took and its own (last attempt's) latency."""

    value: Any
    attempts: int
    latency_s: float


async def call_with_retries(
    call: Callable[[], Awaitable[T]],
    classify: Callable[[BaseException], ErrorInfo | None],
    policy: RetryPolicy,
    *,
    secrets: list[str | None] | None = None,
    label: str = "request",
    rng: random.Random | None = None,
    sleep: Callable[[float], Awaitable[Any]] = asyncio.sleep,
    watch: ConnectionWatch | None = None,
) -> Success | RequestFailure:
    """Run ``call`` under ``policy``.

    ``classify`` maps an exception to an :class:`ErrorInfo`; it returns None for exceptions that
    are not API failures at all (a bug in our own code), which propagate unchanged. Error
    messages are redacted of ``secrets`` before they are logged or returned. With ``watch``,
    every attempt is reported to it, and a request whose every attempt failed to connect while
    the server answered nothing raises :class:`ServerUnreachable` instead of returning.
    """
    rng = rng or random.Random()
    attempts = 0
    answers_before = watch.answers if watch is not None else 0
    all_refused = True
    while True:
        if watch is not None:
            watch.check()
        attempts += 1
        started = time.perf_counter()
        try:
            value = await call()
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            info = classify(exc)
            if info is None:
                raise
            # Error strings may quote the key or the URL it was sent to (``?key=...``).
            message = mask_url_credentials(redact(info.message, secrets or []))
            all_refused = all_refused and info.connection
            if watch is not None:
                watch.attempt_failed(info)
            if not info.retryable or attempts > policy.max_retries:
                if watch is not None and all_refused and watch.answers == answers_before:
                    raise watch.give_up(label, message) from None
                why = "not retryable" if not info.retryable else f"after {attempts} attempts"
                log.warning("%s failed (%s): %s", label, why, message)
                return RequestFailure(
                    error=message, attempts=attempts, retryable=info.retry_next_run
                )
            wait = policy.delay_s(attempts - 1, info.retry_after_s, rng)
            log.info("%s attempt %d failed (%s); retrying in %.2fs", label, attempts, message, wait)
            await sleep(wait)
            continue
        if watch is not None:
            watch.answered()
        return Success(value=value, attempts=attempts, latency_s=time.perf_counter() - started)


class EventLoopThread:
    """One asyncio loop on a daemon thread; ``run`` submits a coroutine and waits for it."""

    def __init__(self, name: str) -> None:
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name=name, daemon=True)
        self._thread.start()
        self._closed = False

    def run(self, coro: Coroutine[Any, Any, T]) -> T:
        """Run ``coro`` on the loop and return its result (re-raising its exception)."""
        if self._closed:
            coro.close()
            raise BackendError("backend is closed")
        future = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return future.result()
        except BaseException:
            # KeyboardInterrupt in the caller: stop the in-flight calls rather than orphan them.
            future.cancel()
            raise

    def close(self, final: Coroutine[Any, Any, Any] | None = None) -> None:
        """Run ``final`` (e.g. closing the client), then stop the loop and the thread."""
        if self._closed:
            if final is not None:
                final.close()
            return
        try:
            if final is not None:
                asyncio.run_coroutine_threadsafe(final, self._loop).result(timeout=30)
        finally:
            self._closed = True
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=30)
            self._loop.close()


def _runs(items: Sequence[T], n: int) -> list[Sequence[T]]:
    """``items`` cut into at most ``n`` consecutive runs of near-equal length, in order."""
    n = max(1, min(n, len(items)))
    size, extra = divmod(len(items), n)
    out, start = [], 0
    for k in range(n):
        end = start + size + (k < extra)
        out.append(items[start:end])
        start = end
    return out


class MalformedResponse(Exception):
    """A reply that arrived but holds no usable answer (no choices, JSON cut off); retried."""


@dataclass(frozen=True)
class Reply:
    """What a backend reads out of its client's response, before the shared reasoning split.

    ``text`` is the model's text as returned (``<think>`` tags are split off it afterwards);
    ``reasoning`` a trace the API returned apart from the text, if any.
    """

    text: str
    reasoning: str | None = None
    input_tokens: int | None = None
    output_tokens: int | None = None


class ApiBackend(Backend):
    """The request loop of a backend that calls a remote API through an async client.

    ``generate`` builds every request first (in worker threads, so images encode in parallel),
    so a malformed request fails the batch before any call is spent; then it sends up to
    ``concurrency`` at once, each under :func:`call_with_retries` with the backend's policy,
    and returns one :class:`ModelResponse` or :class:`RequestFailure` per request, in order.
    The client lives on the backend's own :class:`EventLoopThread`.

    The keys every API backend takes (``concurrency``, the retry policy's, ``timeout_s``) are
    this class's constructor's, stated once: a subclass's constructor takes its own keys and
    ``**calls``, which it passes to ``super().__init__`` (the registry reads the keys through
    to here, :func:`.registry.init_parameters`), and, once its own settings are read, calls
    :meth:`_connect` with the API key. It implements the
    hooks: :meth:`_make_client`, :meth:`_prepare`, :meth:`_send`, :meth:`_classify`,
    :meth:`_read` and :meth:`_close_client`. The key is kept only to hand to the client and to
    redact error messages with; it never goes into :meth:`describe`.
    """

    concurrency: int
    policy: RetryPolicy
    timeout_s: float

    def __init__(
        self,
        *,
        concurrency: int | str = 8,
        max_retries: int | str = MAX_RETRIES,
        backoff_base_s: float | str = BACKOFF_BASE_S,
        backoff_max_s: float | str = BACKOFF_MAX_S,
        max_retry_after_s: float | str = MAX_RETRY_AFTER_S,
        timeout_s: float | str = 300.0,
    ) -> None:
        """The keys every API backend shares (strings accepted, as from ``--model-args``):

        * ``concurrency`` (8): requests in flight at once; also the runner's batch size.
        * ``max_retries`` (5), ``backoff_base_s`` (1.0), ``backoff_max_s`` (60),
          ``max_retry_after_s`` (300): the retry policy (:class:`RetryPolicy`).
        * ``timeout_s`` (300): per-attempt time limit; a time out is retried.
        """
        self.concurrency = as_int("concurrency", concurrency)
        if self.concurrency < 1:
            raise BackendError(f"concurrency must be at least 1, got {concurrency!r}")
        self.batch_size = self.concurrency
        self._gate: asyncio.Semaphore | None = None
        self.policy = RetryPolicy.from_config(
            max_retries, backoff_base_s, backoff_max_s, max_retry_after_s
        )
        self.timeout_s = as_positive("timeout_s", as_float("timeout_s", timeout_s))

    def _connect(self, api_key: str, thread_name: str) -> None:
        """Start the event loop thread and build the client on it."""
        self._api_key = api_key
        # What error strings are scrubbed of: the key, and credentials in base_url's query.
        self._secrets: list[str | None] = [
            api_key,
            *url_credentials(getattr(self, "base_url", None)),
        ]
        self._loop = EventLoopThread(name=thread_name)
        self._rng = random.Random()
        self._watch = ConnectionWatch(mask_url_credentials(self._endpoint()), self._check_command())
        # Built on the backend's own loop so the client's connection pool lives there.
        self._client: Any = self._loop.run(self._make_client())

    def _call_settings(self) -> dict[str, Any]:
        """The shared keys for :meth:`describe`."""
        return {
            "concurrency": self.concurrency,
            "timeout_s": self.timeout_s,
            "retry": self.policy.describe(),
        }

    # -- hooks ------------------------------------------------------------------------------

    @abstractmethod
    async def _make_client(self) -> Any:
        """The client library's async client, with its own retries switched off."""

    @abstractmethod
    def _prepare(self, request: ModelRequest) -> Any:
        """Everything one call needs (runs in a worker thread); ValueError naming the sample."""

    @abstractmethod
    async def _send(self, prepared: Any) -> Any:
        """One attempt; raises on failure (:class:`MalformedResponse` for a reply that holds no
        answer)."""

    @abstractmethod
    def _classify(self, exc: BaseException) -> ErrorInfo | None:
        """What a failed attempt means; None for exceptions that are not API failures."""

    @abstractmethod
    def _read(self, response: Any) -> Reply:
        """The text, separate reasoning and token counts of a successful response."""

    @abstractmethod
    def _close_client(self, client: Any) -> Coroutine[Any, Any, Any]:
        """A coroutine that closes ``client``'s connections."""

    @abstractmethod
    def _endpoint(self) -> str:
        """The server's URL, as the run-level stop names it."""

    @abstractmethod
    def _check_command(self) -> str:
        """A shell command that shows whether the server answers (no key in it, only the
        name of the variable holding it)."""

    # -- the loop ---------------------------------------------------------------------------

    async def _attempt(self, prepared: Any) -> Any:
        try:
            return await self._send(prepared)
        except json.JSONDecodeError as exc:
            # Raised inside the client while it reads the server's body (a 200 whose JSON is
            # cut off): the reply is broken, not the request, so it is retried.
            raise MalformedResponse(f"the response body is not valid JSON ({exc})") from exc

    def _classify_attempt(self, exc: BaseException) -> ErrorInfo | None:
        if isinstance(exc, MalformedResponse):
            return ErrorInfo(True, f"malformed response: {exc}")
        info = self._classify(exc)
        if info is not None and never_connected(exc):
            info = replace(info, connection=True)
        return info

    async def _one(
        self, request: ModelRequest, prepared: Any, gate: asyncio.Semaphore
    ) -> ModelResult:
        async with gate:
            outcome = await call_with_retries(
                lambda: self._attempt(prepared),
                self._classify_attempt,
                self.policy,
                secrets=self._secrets,
                label=f"sample {request.sample_id!r}",
                rng=self._rng,
                sleep=self._watch.pause,
                watch=self._watch,
            )
        if isinstance(outcome, RequestFailure):
            return outcome
        reply = self._read(outcome.value)
        answer, in_text = split_reasoning(reply.text)
        # What the server says it used is checked before it is written (issue 17 item 5).
        if getattr(self, "_usage", None) is None:
            self._usage = UsageCheck(type(self).__name__)
        return ModelResponse(
            text=answer,
            reasoning=merge_reasoning(reply.reasoning, in_text),
            latency_s=outcome.latency_s,
            input_tokens=self._usage("input token count", reply.input_tokens),
            output_tokens=self._usage("output token count", reply.output_tokens),
            attempts=outcome.attempts,
        )

    def _prepare_run(self, requests: Sequence[ModelRequest]) -> list[Any]:
        return [self._prepare(r) for r in requests]

    async def _batch(self, requests: Sequence[ModelRequest]) -> list[ModelResult]:
        # Every request is built (images encoded, in worker threads) before anything is sent,
        # so a malformed request fails the batch without having spent any calls. One thread
        # a core, each building a run of the batch: the encoders release the GIL, so that
        # uses the cores, while a thread a request handed every one of the batch's results
        # back to the loop by itself (issue 27: at C=64, 64 wake-ups of the loop a batch).
        runs = _runs(requests, os.cpu_count() or 1)
        built = await asyncio.gather(*(asyncio.to_thread(self._prepare_run, run) for run in runs))
        prepared = [p for run in built for p in run]
        # One limit for the whole backend, not per batch: the runner keeps a second batch in
        # flight while the first one's stragglers (a long Retry-After) finish, and the server
        # still never sees more than ``concurrency`` calls at once. Created here, on the loop.
        if self._gate is None:
            self._gate = asyncio.Semaphore(self.concurrency)
        calls = [
            asyncio.ensure_future(self._one(r, p, self._gate))
            for r, p in zip(requests, prepared, strict=True)
        ]
        try:
            return list(await asyncio.gather(*calls))
        except BaseException:
            # gather leaves the other calls running when one raises (a bug, not an API
            # failure): stop them, so no abandoned request keeps retrying against the server.
            for call in calls:
                call.cancel()
            raise

    def generate(self, requests: Sequence[ModelRequest]) -> list[ModelResult]:
        """One result per request, in order; up to ``concurrency`` in flight at once."""
        if not requests:
            return []
        return self._loop.run(self._batch(list(requests)))

    def close(self) -> None:
        """Close the client's connections and stop the event loop thread."""
        client, self._client = self._client, None
        self._loop.close(self._close_client(client) if client is not None else None)

"""Baseline detectors: always-failure, always-success and a seeded random guess.

They set the floor every model is read against (balanced accuracy 0.5 by construction for the
constant ones on a two-class subset; a constant "failure" scores 1.0 failure recall on reflect),
and they run the whole pipeline (media decoding, prompt, parsing, scoring) with no model, which
is what ``failbench demo`` and the runner's tests use.

The random baseline draws per sample from a hash of ``(seed, sample_id)``, so its answer to a
sample does not depend on order, batching, sharding or resuming.

Test hooks (harmless in real use): ``delay_s`` sleeps per request (a slow model, for the
kill-and-resume test) and ``log_requests`` appends each requested ``sample_id`` to a file, so a
test can check that finished samples are never requested again.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections.abc import Sequence
from typing import Any

from .base import Backend, BackendError, ModelRequest, ModelResponse, ModelResult

MODES = ("always_failure", "always_success", "random")


def _number(name: str, value: object, kind: type[int] | type[float]) -> Any:
    """``value`` (a YAML number or a ``--model-args`` string) as ``kind``, else a BackendError.

    ``True`` is not a seed, ``"1.5"`` is not a batch size, and ``"inf"`` is not a delay: each
    is refused with the option's name instead of a ValueError traceback.
    """
    what = "an integer" if kind is int else "a finite number"
    if isinstance(value, bool):
        raise BackendError(f"baseline: {name} {value!r} must be {what}")
    try:
        if kind is int:
            out = value if isinstance(value, int) else int(str(value).strip(), 10)
        else:
            out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise BackendError(f"baseline: {name} {value!r} must be {what}") from None
    if kind is float and not math.isfinite(out):
        raise BackendError(f"baseline: {name} {value!r} must be {what}")
    return out


class BaselineBackend(Backend):
    """Answers ``failure``/``success`` by a fixed rule; never fails a request."""

    #: The answer depends on the sample id alone, never on the frames.
    reads_pixels = False

    def __init__(
        self,
        mode: str = "always_failure",
        seed: int = 0,
        p_success: float = 0.5,
        delay_s: float = 0.0,
        log_requests: str | None = None,
        batch_size: int = 1,
    ) -> None:
        if mode not in MODES:
            raise BackendError(f"baseline: mode {mode!r}; use one of {', '.join(MODES)}")
        self.mode = mode
        self.seed = _number("seed", seed, int)
        self.p_success = _number("p_success", p_success, float)
        if not 0.0 <= self.p_success <= 1.0:
            raise BackendError(f"baseline: p_success {p_success} must lie in [0, 1]")
        self.delay_s = _number("delay_s", delay_s, float)
        if not 0.0 <= self.delay_s <= 3600.0:
            raise BackendError(f"baseline: delay_s {delay_s} must lie in [0, 3600] seconds")
        self.batch_size = _number("batch_size", batch_size, int)
        if self.batch_size < 1:
            raise BackendError(f"baseline: batch_size {batch_size} must be at least 1")
        self.log_requests = log_requests

    def _answer(self, sample_id: str) -> str:
        if self.mode == "always_failure":
            return "failure"
        if self.mode == "always_success":
            return "success"
        digest = hashlib.sha256(f"{self.seed}:{sample_id}".encode()).digest()
        u = int.from_bytes(digest[:8], "big") / 2**64
        return "success" if u < self.p_success else "failure"

    def _log(self, sample_ids: list[str]) -> None:
        if not self.log_requests:
            return
        with open(self.log_requests, "a", encoding="utf-8") as fh:
            fh.write("".join(f"{sid}\n" for sid in sample_ids))
            fh.flush()
            os.fsync(fh.fileno())

    def generate(self, requests: Sequence[ModelRequest]) -> list[ModelResult]:
        self._log([r.sample_id for r in requests])
        out: list[ModelResult] = []
        for r in requests:
            start = time.perf_counter()
            if self.delay_s:
                time.sleep(self.delay_s)
            out.append(
                ModelResponse(
                    text=self._answer(r.sample_id),
                    latency_s=time.perf_counter() - start,
                    # No model, no tokens: None keeps baselines out of token statistics.
                    input_tokens=None,
                    output_tokens=None,
                )
            )
        return out

    def describe(self) -> dict[str, Any]:
        info: dict[str, Any] = {"backend": "baseline", "mode": self.mode}
        if self.mode == "random":
            info.update(seed=self.seed, p_success=self.p_success)
        return info

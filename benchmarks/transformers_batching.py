"""Benchmark of the transformers backend's batching: batch 1 against batch 8, same run.

A tiny random-weight Qwen3-VL checkpoint (built offline by ``tests/models/families.py``: the
real Qwen3-VL classes, processor and video processor, two layers) answers the bundled
``qwen3-vl-8b-instruct`` detector over the embedded mini dataset (``--dataset mini``, 55
samples; armnetbench's have 3 video views), on the transformers backend with the video-native
input (32 decoded frames per view as one video with VideoMetadata). Each repeat runs the whole
``run_eval`` (media decoding, prefetch, processor, generate, parsing, the predictions file)
into a fresh run directory, alternating batch 1 and batch 8, and reports the median samples/s
of each and their ratio, in wall time and in this process's CPU time (the machine may be
shared; CPU time is the steadier of the two). Model loading is outside the timed part.

The model is tiny, so the numbers say how much per-call overhead batching saves (Python,
processor and ``generate`` set-up per call), not what a 8B model gains on a GPU.

Run: ``python benchmarks/transformers_batching.py`` (``--help`` for options; ``--quick``: 8
samples, 2 new tokens, one repeat).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._quick import add_quick  # noqa: E402

sys.path.insert(0, str(ROOT / "tests"))

from failbench_hf import named_datasets  # noqa: E402
from failbench_hf.eval.backends.registry import create_backend  # noqa: E402
from failbench_hf.eval.runner import RunOptions, run_eval  # noqa: E402
from failbench_hf.eval.tasks import load_detector  # noqa: E402
from tests.models.families import build_qwen3_vl  # noqa: E402

DETECTOR = "qwen3-vl-8b-instruct"


named_datasets.register()  # --dataset mini: the builder's maker, as the failbench command does


def one_run(model_dir: Path, out: Path, batch_size: int, limit: int | None, tokens: int) -> tuple:
    """(samples, wall seconds, CPU seconds) of one run; the model is loaded before the clock."""
    detector = load_detector(
        DETECTOR,
        {
            "backend": "transformers",
            "model": str(model_dir),
            "batch_size": batch_size,
            "generation.max_new_tokens": tokens,
        },
    )
    from failbench_hf.eval.backend_factory import make_backend

    backend = make_backend(detector)
    try:
        wall, cpu = time.perf_counter(), time.process_time()
        summary = run_eval(
            RunOptions(
                task="failbench_mini",
                detector=detector,
                out=out,
                dataset="mini",
                limit=limit,
                progress=False,
                print_table=False,
                backend_factory=lambda _d, _c: backend,
            )
        )
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    finally:
        backend.close()
    assert summary.pending == 0, f"{summary.pending} samples not answered"
    return summary.n_new, wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs per batch size (median)")
    parser.add_argument("--limit", type=int, default=None, help="first N mini samples (all: 55)")
    parser.add_argument("--max-new-tokens", type=int, default=16)
    add_quick(parser, "8 samples, 2 tokens, 1 repeat")
    args = parser.parse_args()
    if args.quick:
        args.repeats, args.limit, args.max_new_tokens = 1, 8, 2

    with tempfile.TemporaryDirectory(prefix="fb-batching-") as tmp:
        model_dir = build_qwen3_vl(Path(tmp) / "tiny-qwen3-vl").path
        # Warm-up: imports, the mini dataset's cache, first-call allocations.
        create_backend("transformers", {"model": str(model_dir)}).close()
        one_run(model_dir, Path(tmp) / "warm", 1, 2, args.max_new_tokens)
        times: dict[int, list[tuple[int, float, float]]] = {1: [], 8: []}
        plan = [b for _ in range(args.repeats) for b in (1, 8)]
        for i, batch in enumerate(tqdm(plan, desc="runs", unit="run")):
            out = Path(tmp) / f"run-{i}-b{batch}"
            times[batch].append(one_run(model_dir, out, batch, args.limit, args.max_new_tokens))

    def rates(batch: int) -> tuple[int, float, float]:
        n = times[batch][0][0]
        wall = statistics.median(n / w for _, w, _ in times[batch])
        cpu = statistics.median(n / c for _, _, c in times[batch])
        return n, wall, cpu

    n1, w1, c1 = rates(1)
    n8, w8, c8 = rates(8)
    print(f"\ntiny Qwen3-VL, {DETECTOR} on the transformers backend, mini dataset ({n1} samples),")
    print(f"video-native input, max_new_tokens={args.max_new_tokens}, median of {args.repeats}")
    print(f"{'batch':>5}  {'samples/s (wall)':>16}  {'samples/s (CPU)':>15}  {'ratio (wall)':>12}")
    print(f"{1:>5}  {w1:>16.2f}  {c1:>15.2f}  {1.0:>12.2f}")
    print(f"{8:>5}  {w8:>16.2f}  {c8:>15.2f}  {w8 / w1:>12.2f}")
    print(f"CPU-time ratio batch 8 / batch 1: {c8 / c1:.2f}")
    assert n1 == n8


if __name__ == "__main__":
    main()

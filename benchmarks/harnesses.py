"""Benchmark: ``failbench eval`` against lmms-eval and lm-eval on the same work, side by side.

One tiny random-weight Qwen2.5-VL checkpoint (built offline by ``tests/models/families.py``:
the real Qwen2.5-VL classes and processor, two layers) answers the embedded mini dataset (55
samples, all 14 subsets) three ways, each as its own process, the way a user starts it:

* ``failbench eval`` -- the ``qwen2.5-vl-7b-instruct`` detector on the transformers backend
  (``--model-args backend=transformers,model=DIR``), the ``failbench`` task;
* lmms-eval -- its own ``qwen2_5_vl`` model on ``failbench_frames`` (the sampled frames as
  images; ``min_pixels = max_pixels`` = the checkpoint processor's, so every frame is the same
  size the other two give the model);
* lm-eval -- ``hf-multimodal`` with the README's command (``--apply_chat_template``,
  ``max_images=96``), at ``--batch_size 1`` and, for the README's advice, ``--batch_size 8``.

All of them: 32 frames per view, batch 1 (unless said), 8 new tokens, greedy, CPU,
``OMP_NUM_THREADS=1``, one shared media cache warmed by an untimed first round. Repetitions are
interleaved (round r runs every row once, the order rotated each round), so a neighbour's load
spreads over all rows; each row reports the median wall time with its min and max, the first
model call (process start to the first ``generate`` call, recorded by a ``sitecustomize`` hook on
transformers' ``GenerationMixin.generate``), and the peak RSS of the process tree (sampled every
50 ms). Ratios are against ``failbench eval``'s medians.

For lm-eval the batch-8 answers are compared with batch 1's, per sample (``--log_samples``): the
line under the table says how many of the 55 are the same.

A harness that is not installed is skipped with a line saying so. The machine may be shared:
read the medians, and the min-max spread says how noisy a row was.

Run: ``python benchmarks/harnesses.py`` (``--reps N``, ``--help``; ``--quick``: the first 2
samples, lm-eval at batch 1 only, no warm-up). Nothing is downloaded.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._quick import add_quick  # noqa: E402

FRAMES, TOKENS = 32, 8

# Imported first by every run (PYTHONPATH): the time of the first model.generate call, written
# once to $FB_BENCH_FIRST_CALL. A post-import hook, so nothing is imported earlier than the run
# would import it itself.
_SITECUSTOMIZE = """
import importlib.abc, importlib.machinery, os, sys, time

_OUT = os.environ.get("FB_BENCH_FIRST_CALL")


class _Hook(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != "transformers.generation.utils" or not _OUT:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            generate = module.GenerationMixin.generate

            def first_call(self, *args, **kwargs):
                if not os.path.exists(_OUT):
                    with open(_OUT, "w") as fh:
                        fh.write(repr(time.time()))
                return generate(self, *args, **kwargs)

            first_call.__wrapped__ = generate
            module.GenerationMixin.generate = first_call

        spec.loader.exec_module = exec_module
        return spec


sys.meta_path.insert(0, _Hook())
"""


@dataclass
class Row:
    """One way of running the work: a name, its command, and what it measured."""

    name: str
    argv: list[str]
    out: Path
    wall: list[float] = field(default_factory=list)
    first: list[float] = field(default_factory=list)
    peak_mb: list[float] = field(default_factory=list)


def _peak_rss(proc: subprocess.Popen, stop: threading.Event, into: list[float]) -> None:
    import psutil

    peak = 0
    try:
        parent = psutil.Process(proc.pid)
    except psutil.NoSuchProcess:
        return
    while not stop.is_set():
        total = 0
        try:
            for p in [parent, *parent.children(recursive=True)]:
                try:
                    total += p.memory_info().rss
                except psutil.NoSuchProcess:
                    pass
        except psutil.NoSuchProcess:
            break
        peak = max(peak, total)
        stop.wait(0.05)
    into.append(peak / 2**20)


def run_once(row: Row, env: dict[str, str], tmp: Path, tag: str) -> tuple[float, float, float]:
    """(wall s, first model call s, peak MB) of one run of ``row`` into a fresh output folder."""
    if row.out.exists():
        shutil.rmtree(row.out)
    marker = tmp / f"first-call-{tag}"
    marker.unlink(missing_ok=True)
    log = tmp / f"log-{tag}.txt"
    peak: list[float] = []
    stop = threading.Event()
    start = time.time()
    with open(log, "w") as fh:
        proc = subprocess.Popen(
            row.argv, env={**env, "FB_BENCH_FIRST_CALL": str(marker)}, stdout=fh, stderr=fh
        )
        watcher = threading.Thread(target=_peak_rss, args=(proc, stop, peak))
        watcher.start()
        code = proc.wait()
        wall = time.time() - start
        stop.set()
        watcher.join()
    if code != 0:
        raise SystemExit(f"{row.name} exited {code}; its output: {log}\n{log.read_text()[-3000:]}")
    if not marker.exists():
        raise SystemExit(f"{row.name} never called model.generate; its output: {log}")
    return wall, float(marker.read_text()) - start, peak[0] if peak else float("nan")


def lm_eval_answers(out: Path) -> dict[tuple[str, int], str]:
    """(task, doc_id) -> the filtered answer, from lm-eval's --log_samples files under ``out``."""
    answers: dict[tuple[str, int], str] = {}
    for path in out.rglob("samples_*.jsonl"):
        task = path.name.removeprefix("samples_").rsplit("_", 1)[0]
        for line in path.read_text().splitlines():
            s = json.loads(line)
            answers[(task, s["doc_id"])] = json.dumps(s["filtered_resps"])
    return answers


def _installed(module: str, script: str) -> Path | None:
    """The harness's console script next to this Python, if the harness is installed."""
    if importlib.util.find_spec(module) is None:
        return None
    found = Path(sys.executable).parent / script
    return found if found.exists() else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=3, help="interleaved repetitions (median)")
    parser.add_argument(
        "--lm-eval-batch", type=int, default=8, help="the extra lm-eval batch size (0: none)"
    )
    parser.add_argument("--keep", default=None, metavar="DIR", help="work folder to keep")
    add_quick(parser, "2 samples, lm-eval at batch 1 only, no warm-up")
    args = parser.parse_args()
    # Every harness is given the same --limit: the first samples of the mini dataset.
    limit = ["--limit", "2"] if args.quick else []
    if args.quick:
        # One run per harness: the extra lm-eval batch is the same code path at another size,
        # and each harness run costs a process start with torch (the CI harness step's longest).
        args.reps, args.lm_eval_batch = 1, 0

    from failbench_hf.builder.mini import ensure_mini_dataset
    from tests.harness.common import include_dir
    from tests.models.families import _QWEN_IMAGE_PIXELS, build_qwen2_5_vl

    tmp = Path(args.keep or tempfile.mkdtemp(prefix="fb-harnesses-"))
    tmp.mkdir(parents=True, exist_ok=True)
    hook = tmp / "hook"
    hook.mkdir(exist_ok=True)
    (hook / "sitecustomize.py").write_text(_SITECUSTOMIZE)
    cache = tmp / "cache"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(hook), str(ROOT)]),
        "FAILBENCH_CACHE": str(cache),
        "OMP_NUM_THREADS": "1",
        "HF_HUB_OFFLINE": "1",
        "HF_DATASETS_OFFLINE": "1",
        "HF_EVALUATE_OFFLINE": "1",
        "TRANSFORMERS_OFFLINE": "1",
        "TOKENIZERS_PARALLELISM": "false",
    }
    os.environ["FAILBENCH_CACHE"] = str(cache)
    mini = ensure_mini_dataset(cache / "mini-build")
    model = build_qwen2_5_vl(tmp / "tiny-qwen2_5_vl").path

    # fmt: off
    rows = [
        Row(
            "failbench eval (transformers)",
            [sys.executable, "-m", "failbench_hf.cli", "eval", "--task", "failbench",
             "--detector", "qwen2.5-vl-7b-instruct", "--model-args",
             f"backend=transformers,model={model},batch_size=1,"
             f"generation.max_new_tokens={TOKENS}",
             "--dataset", str(mini), "--out", str(tmp / "out-failbench"), "--no-progress",
             *limit],
            tmp / "out-failbench",
        )
    ]
    # fmt: on
    lmms = _installed("lmms_eval", "lmms-eval")
    if lmms is None:
        print("skipped: lmms-eval is not installed (pip install 'lmms-eval[video-legacy]==0.7.3')")
    else:
        tasks = include_dir("lmms-eval", tmp / "tasks-lmms", mini)
        # fmt: off
        rows.append(
            Row(
                "lmms-eval qwen2_5_vl, failbench_frames",
                [str(lmms), "--model", "qwen2_5_vl", "--model_args",
                 f"pretrained={model},max_num_frames={FRAMES},device_map=cpu,"
                 f"min_pixels={_QWEN_IMAGE_PIXELS},max_pixels={_QWEN_IMAGE_PIXELS}",
                 "--device", "cpu", "--tasks", "failbench_frames", "--include_path", str(tasks),
                 "--batch_size", "1", "--gen_kwargs", f"max_new_tokens={TOKENS}",
                 "--log_samples", "--output_path", str(tmp / "out-lmms"), *limit],
                tmp / "out-lmms",
            )
        )
        # fmt: on
    lm = _installed("lm_eval", "lm-eval")
    if lm is None:
        print("skipped: lm-eval is not installed (pip install lm-eval==0.4.13)")
    else:
        tasks = include_dir("lm-eval", tmp / "tasks-lm", mini)
        for batch in [1, *([args.lm_eval_batch] if args.lm_eval_batch else [])]:
            # fmt: off
            rows.append(
                Row(
                    f"lm-eval hf-multimodal, README, batch {batch}",
                    [str(lm), "run", "--model", "hf-multimodal", "--model_args",
                     f"pretrained={model},max_images=96", "--tasks", "failbench",
                     "--include_path", str(tasks), "--batch_size", str(batch),
                     "--apply_chat_template", "--gen_kwargs", f"max_gen_toks={TOKENS}",
                     "--device", "cpu", "--log_samples",
                     "--output_path", str(tmp / f"out-lm-b{batch}"), *limit],
                    tmp / f"out-lm-b{batch}",
                )
            )
            # fmt: on

    # Untimed: fills the media cache and the OS file cache, so every timed run starts warm.
    for i, row in enumerate([] if args.quick else rows):
        print(f"warm-up: {row.name}", flush=True)
        run_once(row, env, tmp, f"warm{i}")
    lm_answers: dict[int, dict] = {}
    for rep in range(args.reps):
        order = rows[rep % len(rows) :] + rows[: rep % len(rows)]
        for row in order:
            wall, first, peak = run_once(row, env, tmp, f"r{rep}")
            row.wall.append(wall)
            row.first.append(first)
            row.peak_mb.append(peak)
            print(f"round {rep + 1}: {row.name}: {wall:.1f} s", flush=True)
            if row.name.startswith("lm-eval"):
                batch = int(row.name.rsplit(" ", 1)[1])
                lm_answers.setdefault(batch, lm_eval_answers(row.out))

    base_wall = statistics.median(rows[0].wall)
    base_first = statistics.median(rows[0].first)
    print(
        f"\ntiny Qwen2.5-VL, mini dataset ({'2' if args.quick else '55'} samples), {FRAMES} frames"
        f" per view, {TOKENS} new"
        f" tokens, OMP_NUM_THREADS=1, CPU; median [min-max] of {args.reps} interleaved runs\n"
    )
    print("| run | wall s | first model call s | peak MB | wall / failbench | first / failbench |")
    print("|---|---:|---:|---:|---:|---:|")
    for row in rows:
        w, f, m = (statistics.median(v) for v in (row.wall, row.first, row.peak_mb))
        print(
            f"| {row.name} | {w:.1f} [{min(row.wall):.1f}-{max(row.wall):.1f}] "
            f"| {f:.1f} [{min(row.first):.1f}-{max(row.first):.1f}] | {m:,.0f} "
            f"| {w / base_wall:.2f} | {f / base_first:.2f} |"
        )
    if len(lm_answers) == 2:
        (b1, one), (bn, other) = sorted(lm_answers.items())
        same = sum(one.get(k) == v for k, v in other.items())
        print(
            f"\nlm-eval answers, batch {bn} vs batch {b1}: {same} of {len(one)} samples the same"
            + ("" if len(one) == len(other) else f" (batch {bn} answered {len(other)})")
        )
    print(f"\nwork folder: {tmp}" if args.keep else "")
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

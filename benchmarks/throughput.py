"""Benchmark of the eval runner against an API: achieved throughput vs the ideal C / L.

A loopback OpenAI-compatible server answers every chat completion after a fixed delay ``L``
(``--latency``); with ``C`` requests allowed in flight (``--concurrency``) no client can do better
than ``C / L`` answers per second, so that is the reference. Two clients are measured in the same
run, against the same server:

* **client**: the bare ``openai.AsyncOpenAI`` client, ``C`` calls at a time over pre-built
  requests: what the library and the loopback server manage with nothing else in the way;
* **runner**: ``failbench eval`` itself (``run_eval`` with the ``openai-generic`` detector) on a
  generated dataset of small clips: media decoded and encoded in its prefetch, batches, retries,
  records appended (fsynced by a group commit).

Throughput is counted the way the issue asks, "once media is ready": answers per second between
the first request reaching the server and the last answer leaving it (the one-off start: loading
the dataset and decoding the first batch, is reported apart, as "start"). The table prints each
client's answers/s and its ratio to ``C / L``; the issue's target is a runner ratio of at least 0.9.

**Side by side** (``--side-by-side``, issue 19 item 5): the runner of this tree and of the old
code (the merge-base ``25330da`` extracted with ``git archive``, or ``--old DIR``), each in its
own process against the same server, on the mini dataset (55 samples, 32 frames per view) at
``C`` = 8 and ``L`` = 1 s by default, repetitions interleaved. Efficiency is the ideal
``ceil(n / C) x L`` over the time from the first request's arrival to the last answer; the issue
measured 0.92-0.93 for the old code and asks 0.95 or better.

**Cases** (``--cases``, issue 27): the API path at the speed of its inputs. Per case, a
plain process first decodes the same frames with PyAV and JPEG-encodes and base64s them with
Pillow (the floor, its process CPU); then the runner of the old tree (``--old DIR``) and of
this one run against the same server, interleaved, each reporting its own process CPU (every
thread, and the worker processes that prepare its samples: ``getrusage`` of the process and of
its joined children) for ``run_eval``. Cases: the mini dataset at C = 8, L = 1 s (today's
hosted-API case); the 2,197-row fixture build (``failbench fixtures --scale full`` +
``failbench build``, or ``--full-dataset DIR``) at C = 64, L = 0.5 s (a local vLLM server);
and 64 rows of 640x480 clips from the fixtures' own writer at C = 8, L = 1 s (a real frame
size). On a shared machine the CPU ratio is the number to read: contention stretches the wall
clock, not the CPU. ``--cases --quick`` runs the same path small (no full build, one round).

Run: ``python benchmarks/throughput.py`` (``--help`` for options; ``--side-by-side --reps 3``;
``--cases --old DIR``; ``--quick``: C = 1 and 2 at L = 0.05 s, 2 rounds, then the cases small).
Nothing is downloaded.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks._quick import add_quick  # noqa: E402


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    request_queue_size = 512  # the listen backlog: C connections may open at once


class DelayServer:
    """An OpenAI-compatible ``/v1/chat/completions`` that answers after ``delay_s``."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.starts: list[float] = []
        self.ends: list[float] = []
        self.inflight = 0
        self.max_inflight = 0
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: object) -> None:
                pass

            def do_POST(self) -> None:  # noqa: N802 - http.server API
                self.rfile.read(int(self.headers.get("Content-Length", "0")))
                with server._lock:
                    server.starts.append(time.monotonic())
                    server.inflight += 1
                    server.max_inflight = max(server.max_inflight, server.inflight)
                time.sleep(server.delay_s)
                body = json.dumps(
                    {
                        "id": "c", "object": "chat.completion", "created": 0, "model": "m",
                        "choices": [{"index": 0, "finish_reason": "stop",
                                     "message": {"role": "assistant", "content": "Answer: failure"}}],
                        "usage": {"prompt_tokens": 1, "completion_tokens": 2, "total_tokens": 3},
                    }
                ).encode()  # fmt: skip
                with server._lock:
                    server.inflight -= 1
                    server.ends.append(time.monotonic())
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

        self._httpd = _Server(("127.0.0.1", 0), Handler)
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )
        self._thread.start()

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self._httpd.server_address[1]}/v1"

    def reset(self) -> None:
        with self._lock:
            self.starts, self.ends, self.max_inflight = [], [], 0

    def steady_rate(self) -> float:
        """Answers per second from the first arrival to the last answer."""
        span = max(self.ends) - min(self.starts)
        return len(self.ends) / span if span > 0 else float("nan")

    def stop(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()


def make_dataset(
    root: Path, n: int, clip_of: Callable[[int], bytes] | None = None, name: str = "bench"
) -> Path:
    """``n`` simplerenv-shaped rows with small real clips (24 random frames, 64x48), or with
    ``clip_of(k)`` as row ``k``'s clip; ``name`` prefixes the sample ids and file names."""
    import datasets
    import numpy as np

    from failbench_hf.media import encode_video
    from failbench_hf.schema import FEATURES
    from failbench_hf.subsets import SUBSETS

    spec = SUBSETS["simplerenv"]
    rng = np.random.default_rng(0)
    rows = []
    for k in range(n):
        if clip_of is None:
            frames = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(24)]
            data = encode_video(frames, fps=10.0)
        else:
            data = clip_of(k)
        rows.append(
            {
                "sample_id": f"simplerenv/{name}{k}",
                "subset": "simplerenv",
                "instruction": f"put object {k} in the drawer",
                "label": k % 2,
                "views": [{"name": v.name, "role": v.role, "media": v.media} for v in spec.views],
                "videos": [{"bytes": data, "path": f"{name}{k}.mp4"}],
                "frames": [],
                "provenance": {
                    "source_dataset": spec.source, "source_split": "test", "episode_id": str(k),
                    "raw_label": str(k % 2), "task": "t", "robot": "r", "failure_type": None,
                    "failure_origin": spec.failure_origin,
                    "rollout_generation": spec.rollout_generation, "domain": spec.domain,
                    "extra": "{}",
                },
            }
        )  # fmt: skip
    (root / "data").mkdir(parents=True, exist_ok=True)
    ds = datasets.Dataset.from_list(rows, features=FEATURES)
    ds.to_parquet(str(root / "data" / "test-00000-of-00001.parquet"))
    return root


def bare_client(server: DelayServer, concurrency: int, n: int) -> float:
    """``n`` calls through ``openai.AsyncOpenAI``, ``concurrency`` at a time."""
    import openai

    async def main() -> None:
        client = openai.AsyncOpenAI(api_key="EMPTY", base_url=server.base_url, max_retries=3)
        gate = asyncio.Semaphore(concurrency)

        async def one(i: int) -> None:
            async with gate:
                await client.chat.completions.create(
                    model="m", messages=[{"role": "user", "content": f"sample {i}"}]
                )

        await asyncio.gather(*(one(i) for i in range(n)))
        await client.close()

    server.reset()
    asyncio.run(main())
    return server.steady_rate()


def runner(
    server: DelayServer, dataset: Path, out: Path, concurrency: int, frames: int, n: int
) -> tuple[float, float]:
    """``failbench eval`` on the first ``n`` samples; (steady answers/s, start-up seconds)."""
    import dataclasses

    from failbench_hf.eval.runner import RunOptions, run_eval
    from failbench_hf.eval.tasks import load_task

    task = dataclasses.replace(load_task("failbench"), frames_per_view=frames)
    server.reset()
    started = time.monotonic()
    summary = run_eval(
        RunOptions(
            task=task,
            detector="openai-generic",
            out=out,
            dataset=str(dataset),
            model_args={
                "model": "m",
                "base_url": server.base_url,
                "max_retries": 3,
                "backoff_base_s": 0.05,
            },
            concurrency=concurrency,
            limit=n,
            progress=False,
            print_table=False,
        )
    )
    if summary.pending:
        raise SystemExit(f"runner left {summary.pending} samples pending: {summary.failures[:2]}")
    return server.steady_rate(), min(server.starts) - started


_CHILD = """
import dataclasses, json, resource, sys
from pathlib import Path
from failbench_hf.eval.runner import RunOptions, run_eval
from failbench_hf.eval.tasks import load_task
a = json.loads(sys.argv[1])
task = load_task("failbench")
if a["frames"]:
    task = dataclasses.replace(task, frames_per_view=a["frames"])
def cpu():  # every thread of the process, and its preparation workers once they are joined
    return sum(r.ru_utime + r.ru_stime for r in map(resource.getrusage,
               (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)))
before = cpu()
s = run_eval(RunOptions(task=task, detector="openai-generic", out=Path(a["out"]),
    dataset=a["dataset"], model_args={"model": "m", "base_url": a["base_url"], "max_retries": 3,
    "backoff_base_s": 0.05}, concurrency=a["c"], limit=a["n"], progress=False,
    print_table=False))
if a.get("cpu_file"):
    Path(a["cpu_file"]).write_text(str(cpu() - before))
sys.exit(1 if s.pending else 0)
"""


def side_by_side(args: argparse.Namespace) -> None:
    """This tree's runner against the old code's, interleaved, against one server."""
    import math
    import shutil
    import statistics
    import subprocess

    c, latency = int(args.concurrency.split(",")[0]), args.latency
    tmp = Path(tempfile.mkdtemp(prefix="failbench-throughput-sbs-"))
    cache = tmp / "cache"
    os.environ["FAILBENCH_CACHE"] = str(cache)
    old = args.old
    if old is None:
        old = tmp / "old-src"
        old.mkdir()
        tar = subprocess.run(
            ["git", "-C", str(REPO), "archive", "25330da"], check=True, capture_output=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=tar, check=True)
    from failbench_hf.builder.mini import ensure_mini_dataset

    dataset = str(ensure_mini_dataset(cache / "mini-build"))
    n = args.n or 55
    server = DelayServer(latency)
    ideal = math.ceil(n / c) * latency
    spans: dict[str, list[float]] = {"old": [], "new": []}
    load_before = os.getloadavg()
    env = {k: v for k, v in os.environ.items() if k != "OPENAI_API_KEY"}
    for rep in range(args.reps + 1):  # round 0 is an untimed warm-up (media cache, OS files)
        for which in ("old", "new") if rep % 2 else ("new", "old"):
            src = old if which == "old" else REPO
            params = {"frames": args.frames_sbs, "out": str(tmp / f"run-{which}-{rep}"),
                      "dataset": dataset, "base_url": server.base_url, "c": c, "n": n}  # fmt: skip
            server.reset()
            subprocess.run(
                [sys.executable, "-c", _CHILD, json.dumps(params)],
                env={**env, "PYTHONPATH": str(src)}, cwd=tmp, check=True,
            )  # fmt: skip
            span = max(server.ends) - min(server.starts)
            if rep:
                spans[which].append(span)
                print(f"round {rep}: {which}: {span:.3f} s, {ideal / span:.3f}", file=sys.stderr)
    server.stop()
    load_after = os.getloadavg()
    print(f"loopback OpenAI-compatible server, L = {latency:g} s, --concurrency {c}, {n} mini")
    print(f"samples ({args.frames_sbs or 32} frames per view); ideal {ideal:g} s")
    print(f"({math.ceil(n / c)} rounds x L); median [min-max] of {args.reps} interleaved runs;")
    print(f"load average {load_before[0]:.1f} before, {load_after[0]:.1f} after (shared machine)")
    print()
    print("| runner | first arrival -> last answer, s | efficiency (ideal / span) | new / old |")
    print("|---|---:|---:|---:|")
    base = statistics.median(spans["old"])
    for which in ("old", "new"):
        v = spans[which]
        med = statistics.median(v)
        print(
            f"| {which} | {med:.3f} [{min(v):.3f}-{max(v):.3f}] | {ideal / med:.3f}"
            f" [{ideal / max(v):.3f}-{ideal / min(v):.3f}] | {med / base:.3f} |"
        )
    shutil.rmtree(tmp, ignore_errors=True)


# --- issue 27: a fast local server at high concurrency, against the decode + encode floor ------

_FLOOR = """
import base64, io, json, sys, time
import av, numpy as np, PIL.Image
from failbench_hf.eval.dataset import open_dataset
from failbench_hf.eval.tasks import load_task
from failbench_hf.eval.views import frame_budget
a = json.loads(sys.argv[1])
task = load_task("failbench")
handle = open_dataset(a["dataset"], task)
n = min(a["n"] or len(handle.sample_ids), len(handle.sample_ids))
work = []  # the media of each row, read before the clock starts: the floor is decode + encode
for i in range(n):
    row = handle.dataset[i]
    counts = frame_budget(row["views"], task.frames_per_view)
    videos = iter(row["videos"] or [])
    for v in row["views"]:
        if v["media"] == "video":
            data = next(videos)["bytes"]
            if counts[v["name"]]:
                work.append(("video", data, counts[v["name"]]))
        else:
            for f in row["frames"]:
                if f["view"] == v["name"]:
                    work.append(("image", f["image"]["bytes"], 1))

def send(image):  # what a request carries: JPEG (quality 90), base64
    buf = io.BytesIO()
    image.save(buf, format="JPEG", quality=90)
    return len(base64.b64encode(buf.getvalue()))

images = 0
start = time.process_time()
for kind, data, k in work:
    if kind == "image":
        images += bool(send(PIL.Image.open(io.BytesIO(data)).convert("RGB")))
        continue
    with av.open(io.BytesIO(data)) as c:
        count = c.streams.video[0].frames
    if not count:  # no count in the container: counted by a decode (plain, as a user would)
        with av.open(io.BytesIO(data)) as c:
            count = sum(1 for _ in c.decode(video=0))
    wanted = np.round(np.linspace(0, count - 1, k)).astype(int)
    with av.open(io.BytesIO(data)) as c:
        for j, frame in enumerate(c.decode(video=0)):
            for _ in range(int((wanted == j).sum())):
                images += bool(send(PIL.Image.fromarray(frame.to_ndarray(format="rgb24"))))
print(json.dumps({"cpu": time.process_time() - start, "images": images}))
"""


def make_large_dataset(root: Path, n: int, n_frames: int) -> Path:
    """``n`` simplerenv-shaped rows whose clips are 640x480, ``n_frames`` frames each, written
    by the fixtures' own clip writer (:func:`failbench_hf.fixtures._common.clip`)."""
    from failbench_hf.fixtures._common import clip

    return make_dataset(
        root, n, lambda k: clip(f"bench-vga/{k}", n_frames=n_frames, size=(480, 640)), "vga"
    )


def full_build(root: Path) -> Path:
    """The 2,197-row fixture build: ``failbench fixtures --scale full`` + ``failbench build``."""
    import subprocess

    cli = [sys.executable, "-m", "failbench_hf.cli"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    subprocess.run([*cli, "fixtures", "--out", str(root / "src"), "--scale", "full",
                    "--no-progress"], check=True, env=env, stdout=subprocess.DEVNULL)  # fmt: skip
    subprocess.run([*cli, "build", "--sources-root", str(root / "src"), "--out",
                    str(root / "ds"), "--no-progress"], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    return root / "ds"


#: A record's ``latency_s`` field as the prediction store writes it (sorted keys, ``": "``).
_LATENCY = re.compile(rb'"latency_s": (?:null|[0-9][0-9.eE+-]*)')


def _records(run: Path) -> bytes:
    """A run's ``predictions.jsonl`` as written, with the one field that may differ,
    ``latency_s``, blanked: the trees' records must be equal byte for byte otherwise."""
    return _LATENCY.sub(b'"latency_s": _', (run / "predictions.jsonl").read_bytes())


def cases(args: argparse.Namespace) -> None:
    """Issue 27's table: per case, the floor, then the old and this tree's runner, interleaved."""
    import math
    import shutil
    import statistics
    import subprocess

    quick = args.quick
    tmp = Path(tempfile.mkdtemp(prefix="failbench-throughput-cases-"))
    os.environ["FAILBENCH_CACHE"] = str(tmp / "cache")
    from failbench_hf.builder.mini import ensure_mini_dataset

    mini = str(ensure_mini_dataset(tmp / "cache" / "mini-build"))
    vga = str(make_large_dataset(tmp / "vga", 8 if quick else 64, 8 if quick else 32))
    # (name, dataset, samples, C, L): today's hosted-API case, the local server at C=64, and a
    # real frame size (CPU-bound on a small machine: the CPU ratio is the number to read there).
    table = [("mini", mini, 16 if quick else 55, 8, 0.2 if quick else 1.0)]
    if not quick:
        full = str(args.full_dataset or full_build(tmp / "full"))
        table.append(("full build", full, None, 64, 0.5))
    table.append(("640x480", vga, None, 8, 0.2 if quick else 1.0))
    trees = {"new": REPO}
    if args.old is not None:
        trees = {"old": args.old, "new": REPO}
    reps = 1 if quick else args.reps
    env = {k: v for k, v in os.environ.items() if k != "OPENAI_API_KEY"}
    load_before = os.getloadavg()
    rows = []
    for name, dataset, n, c, latency in table:
        floor = json.loads(
            subprocess.run(
                [sys.executable, "-c", _FLOOR, json.dumps({"dataset": dataset, "n": n})],
                env={**env, "PYTHONPATH": str(REPO)}, cwd=tmp, check=True, capture_output=True,
                text=True,
            ).stdout.strip().splitlines()[-1]
        )  # fmt: skip
        server = DelayServer(latency)
        spans: dict[str, list[float]] = {t: [] for t in trees}
        cpus: dict[str, list[float]] = {t: [] for t in trees}
        total = None
        for rep in range(reps):
            order = list(trees) if rep % 2 == 0 else list(reversed(trees))
            for which in order:
                cpu_file = tmp / f"cpu-{which}"
                params = {"frames": None, "out": str(tmp / f"run-{name}-{which}-{rep}"),
                          "dataset": dataset, "base_url": server.base_url, "c": c, "n": n,
                          "cpu_file": str(cpu_file)}  # fmt: skip
                server.reset()
                subprocess.run(
                    [sys.executable, "-c", _CHILD, json.dumps(params)],
                    env={**env, "PYTHONPATH": str(trees[which])}, cwd=tmp, check=True,
                )  # fmt: skip
                total = len(server.ends)
                spans[which].append(max(server.ends) - min(server.starts))
                cpus[which].append(float(cpu_file.read_text()))
                print(f"{name} {which}: {spans[which][-1]:.2f} s, CPU {cpus[which][-1]:.1f} s",
                      file=sys.stderr)  # fmt: skip
        server.stop()
        ideal = math.ceil(total / c) * latency
        same = "-"
        if len(trees) == 2:  # the records, latency aside, must be the old tree's byte for byte
            same = "yes" if len({_records(tmp / f"run-{name}-{t}-0") for t in trees}) == 1 else "NO"
        for which in trees:
            span, cpu = statistics.median(spans[which]), statistics.median(cpus[which])
            rows.append((name, total, c, latency, which, ideal, span, cpu, floor, same))
    load_after = os.getloadavg()
    print("loopback OpenAI-compatible server answering after L; 32 frames a sample; median of")
    print(f"{reps} interleaved runs; load average {load_before[0]:.1f} before, {load_after[0]:.1f}")
    print("after (shared machine: read CPU, which contention barely changes, before the wall)")
    print()
    print("| case | n | C | L s | tree | ideal s | span s | efficiency | CPU s | floor CPU s"
          " | CPU / floor | records = old |")  # fmt: skip
    print("|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---|")
    for name, total, c, latency, which, ideal, span, cpu, floor, same in rows:
        print(f"| {name} | {total} | {c} | {latency:g} | {which} | {ideal:.1f} | {span:.2f} |"
              f" {ideal / span:.3f} | {cpu:.1f} | {floor['cpu']:.1f} ({floor['images']} images)"
              f" | {cpu / floor['cpu']:.2f} | {same} |")  # fmt: skip
    print()
    print("efficiency = ideal (ceil(n / C) x L) / first arrival -> last answer; CPU = the eval")
    print("process's (every thread, and its preparation workers; run_eval only); floor = the")
    print("same frames decoded (PyAV),")
    print("JPEG-encoded and base64-ed (Pillow) in one plain process. Issue 27 asks, for the full")
    print("build at C=64: efficiency >= 0.8 and CPU / floor <= 1.5.")
    shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--latency", type=float, default=0.5, help="server delay L, seconds")
    parser.add_argument(
        "--concurrency", default="1,4,16,32", help="values of C to measure (comma separated)"
    )
    parser.add_argument("--rounds", type=int, default=20, help="samples per run = rounds x C")
    parser.add_argument("--frames", type=int, default=2, help="frames per view sent")
    parser.add_argument("--side-by-side", action="store_true", help="this tree vs the old code")
    parser.add_argument("--old", type=Path, help="the old source tree (default: 25330da)")
    parser.add_argument("--reps", type=int, default=3, help="side by side: repetitions")
    parser.add_argument("--n", type=int, help="side by side: samples (default: all 55)")
    parser.add_argument("--frames-sbs", type=int, help="side by side: frames per view (32)")
    parser.add_argument(
        "--cases", action="store_true",
        help="issue 27's table: mini at C=8, the full build at C=64 and L=0.5 s, 640x480 clips,"
        " each against the decode + encode floor",
    )  # fmt: skip
    parser.add_argument("--full-dataset", type=Path, help="--cases: a built full dataset")
    add_quick(parser, "C = 1 and 2, L = 0.05 s, 2 rounds; the cases small, without the full build")
    args = parser.parse_args()
    if args.quick:
        args.latency, args.concurrency, args.rounds = 0.05, "1,2", 2
    os.environ.pop("OPENAI_API_KEY", None)
    if args.cases:
        cases(args)
        return
    if args.side_by_side:
        if args.latency == 0.5 and "--latency" not in sys.argv:
            args.latency = 1.0
        if "--concurrency" not in sys.argv:
            args.concurrency = "8"
        side_by_side(args)
        return
    levels = [int(c) for c in args.concurrency.split(",")]
    server = DelayServer(args.latency)
    rows = []
    with tempfile.TemporaryDirectory(prefix="failbench-throughput-") as tmp:
        os.environ.setdefault("FAILBENCH_CACHE", str(Path(tmp) / "cache"))
        dataset = make_dataset(Path(tmp) / "ds", max(levels) * args.rounds)
        for c in levels:
            n = c * args.rounds
            ideal = c / args.latency
            raw = bare_client(server, c, n)
            rate, start = runner(server, dataset, Path(tmp) / f"run-c{c}", c, args.frames, n)
            rows.append((c, n, ideal, raw, rate, start, server.max_inflight))
            print(
                f"C={c}: client {raw:.1f}/s, runner {rate:.1f}/s (ideal {ideal:.1f})",
                file=sys.stderr,
            )
    server.stop()
    print(f"loopback OpenAI-compatible server, fixed delay L = {args.latency:g} s;")
    print(
        f"{args.frames} frames per sample (64x48 clips); answers/s once the first request is sent"
    )
    print()
    head = f"{'C':>4} {'n':>5} {'C/L':>7} {'client/s':>9} {'ratio':>6} {'runner/s':>9} {'ratio':>6}"
    print(head + f" {'start s':>8} {'peak C':>7}")
    for c, n, ideal, raw, rate, start, peak in rows:
        print(
            f"{c:>4} {n:>5} {ideal:>7.1f} {raw:>9.1f} {raw / ideal:>6.2f} {rate:>9.1f}"
            f" {rate / ideal:>6.2f} {start:>8.2f} {peak:>7}"
        )
    print()
    print("ratio = answers/s / (C/L); the target is a runner ratio >= 0.9 (peak C: the most")
    print("requests the server saw at once during the runner's run).")
    if args.quick:  # the cases' path too, small, so the quick test runs all of it
        print()
        cases(args)


if __name__ == "__main__":
    main()

"""Benchmark: ``failbench judge`` against reading the frames it shows (issue 24, "frames read
where they lie").

The inputs are LeRobot v3 datasets written with PyAV by the tests' writer
(``tests/judge/v3_shared.py``), 320x240, 30 fps, AV1 with lerobot's GOP of 2, the episodes
packed back to back in one shared file, in two shapes: **short**, the issue's 12 episodes x 300
frames (384 frames read), and **long**, 4 episodes x 1,800 frames (60 s each, 128 frames read:
what the judge costs beyond the frames grows with the video, not with the frames). Each round
runs, for each shape, each as its own process and in a rotated order (the machine is shared;
the load average is printed):

* **floor**: plain PyAV, seeking to and decoding the frames the protocol samples (32 evenly
  spaced per episode, ``linspace(0, n - 1, 32)`` rounded, at the episode's own timestamps) and
  converting them to RGB; written here without the package; the ratios are to this row;
* **floor, one decoder thread**: the same with ``thread_count = 1``, as the judge reads ranges
  (after each seek a threaded decoder fills its pipeline again, decoding frames nobody keeps):
  what tuning the plain read alone gains, for comparison;
* **judge, pixel-free**: ``failbench judge`` with the ``random`` detector (reads no pixels);
* **judge, pixels**: ``failbench judge`` with a backend that reads pixels and answers at once
  (the request is built from the decoded frames, as for a model);
* with ``--old DIR|REV``: the same two judge rows with the code of another tree (a folder, or a
  git revision extracted with ``git archive``, e.g. the merge-base before the change).

Each judge run starts cold (its own ``FAILBENCH_CACHE`` and datasets cache) and is timed from
its call to its return inside the child (interpreter start and the imports before the call are
not counted on either side); the floor is timed the same way. Modules are imported from
bytecode, as an installed package's are: an untimed run of each row first writes it (under
``PYTHONPYCACHEPREFIX`` in the scratch folder); with ``PYTHONDONTWRITEBYTECODE`` set, as on this
machine, every child would otherwise compile the modules the judge imports on its way, a cost
no installed copy pays.
Printed per shape: medians (min-max) of wall time and of the process's CPU time (all its
threads; steadier on a busy machine), and the ratio of each row to the floor; the goal is at
most 1.5x.

Run: ``python benchmarks/judge_frames.py`` (``--reps N``, ``--old REV``, ``--shape short|long``
for one shape, ``--quick``: tiny datasets of both shapes, one round, what
``tests/test_benchmarks.py`` runs). Nothing is downloaded.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CAM = "observation.images.front"
SHAPES = {
    "short": {"episodes": 12, "frames": 300, "width": 320, "height": 240},
    "long": {"episodes": 4, "frames": 1800, "width": 320, "height": 240},
}
QUICK = {
    "short": {"episodes": 3, "frames": 30, "width": 64, "height": 48},
    "long": {"episodes": 2, "frames": 120, "width": 64, "height": 48},
}
FPS = 30
PER_VIEW = 32


# --- the sides, each run in a child process ----------------------------------------------------


def _cpu() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)  # every thread of the process
    return usage.ru_utime + usage.ru_stime


def floor(ds: Path, one_thread: bool = False) -> tuple[float, float]:
    """Seek to and decode the protocol's frames with PyAV alone; returns (wall, CPU) seconds."""
    import av
    import numpy as np
    import pyarrow.parquet as pq

    info = json.loads((ds / "meta" / "info.json").read_text())
    episodes = pq.read_table(next((ds / "meta" / "episodes").glob("*/*.parquet"))).to_pylist()
    start, cpu = time.perf_counter(), _cpu()
    n_read = 0
    for row in episodes:
        path = ds / info["video_path"].format(
            video_key=CAM,
            chunk_index=row[f"videos/{CAM}/chunk_index"],
            file_index=row[f"videos/{CAM}/file_index"],
        )
        t0 = row[f"videos/{CAM}/from_timestamp"]
        wanted = np.round(np.linspace(0, row["length"] - 1, PER_VIEW)).astype(int)
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            if one_thread:
                stream.codec_context.thread_count = 1
            tb = float(stream.time_base)
            for i in np.unique(wanted):
                target = round((t0 + i / info["fps"]) / tb)
                container.seek(target, stream=stream, backward=True)
                for frame in container.decode(stream):
                    if frame.pts >= target:
                        frame.to_ndarray(format="rgb24")
                        n_read += 1
                        break
    elapsed, cpu = time.perf_counter() - start, _cpu() - cpu
    assert n_read == len(episodes) * min(PER_VIEW, episodes[0]["length"]), n_read
    return elapsed, cpu


class _Instant:
    """Reads pixels (the request carries the decoded frames) and answers at once."""

    batch_size = 1
    reads_pixels = True

    def generate(self, requests):
        from failbench_hf.eval.backends.base import ModelResponse

        return [ModelResponse("success") for _ in requests]

    def describe(self):
        return {"backend": "instant benchmark backend"}

    def close(self):
        pass


def judge_run(ds: Path, out: Path, pixels: bool) -> tuple[float, float]:
    # What any judge process has loaded before its first episode (the CLI imports the same):
    # not counted, as the floor's import of av is not.
    import datasets  # noqa: F401

    from failbench_hf.eval.runner import RunOptions
    from failbench_hf.judge import JudgeOptions, judge

    run = {
        "task": "failbench",
        "detector": "always-success" if pixels else "random",
        "out": out,
        "progress": False,
        "print_table": False,
        "backend_factory": (lambda d, c: _Instant()) if pixels else None,
    }
    try:
        opts = JudgeOptions(inputs=[str(ds)], run=RunOptions(**run), bootstrap=50)
    except TypeError:  # an --old tree from before JudgeOptions.run: the run's fields are flat
        opts = JudgeOptions(inputs=[str(ds)], bootstrap=50, **run)
    start, cpu = time.perf_counter(), _cpu()
    result = judge(opts)
    elapsed, cpu = time.perf_counter() - start, _cpu() - cpu
    assert result.run.exit_code == 0
    return elapsed, cpu


def _child(args: argparse.Namespace) -> None:
    if args.tree:
        sys.path.insert(0, args.tree)
    ds = Path(args.dataset)
    if args.side in ("floor", "floor1"):
        seconds, cpu = floor(ds, one_thread=args.side == "floor1")
    else:
        seconds, cpu = judge_run(ds, Path(args.out), pixels=args.side == "pixels")
    print(json.dumps({"seconds": seconds, "cpu": cpu}))


# --- the parent: write the dataset, run the rounds, print the table ----------------------------


def _old_tree(spec: str, scratch: Path) -> Path:
    if Path(spec).is_dir():
        return Path(spec).resolve()
    dest = scratch / "old"
    dest.mkdir()
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", spec], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def _run_side(side: str, ds: Path, scratch: Path, tree: Path, run: str) -> tuple[float, float]:
    folder = scratch / "runs" / run
    env = {
        **os.environ,
        "FAILBENCH_CACHE": str(folder / "cache"),
        "HF_DATASETS_CACHE": str(folder / "hf-datasets"),
        "HF_HUB_OFFLINE": "1",
        "HF_DATASETS_OFFLINE": "1",
        "PYTHONPATH": str(tree),
        "PYTHONPYCACHEPREFIX": str(scratch / "pycache"),
    }
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--side", side, "--dataset", str(ds),
           "--out", str(folder / "out"), "--tree", str(tree)]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=scratch)
    if done.returncode != 0:
        raise SystemExit(f"{side} ({tree}) failed:\n{done.stderr[-3000:]}")
    got = json.loads(done.stdout.strip().splitlines()[-1])
    return float(got["seconds"]), float(got["cpu"])


def _table(shape: dict, reps: int, rows: list, times: dict) -> list[str]:
    """One shape's rows: medians (min-max) of wall and CPU seconds, and their ratio to the
    floor's medians."""
    base = [statistics.median(t[k] for t in times["floor"]) for k in (0, 1)]
    n = shape["episodes"] * min(PER_VIEW, shape["frames"])
    lines = [
        f"{shape['name']}: {shape['episodes']} episodes x {shape['frames']} frames,"
        f" {shape['width']}x{shape['height']}, AV1 GOP 2, one shared file; {n} frames read;"
        f" {reps} round(s)",
        f"{'row':<26} {'wall s':>7} {'min-max':>11} {'x floor':>8}"
        f" {'CPU s':>7} {'min-max':>11} {'x floor':>8}",
    ]
    for name, _, _ in rows:
        cells = []
        for k in (0, 1):
            ts = [t[k] for t in times[name]]
            med = statistics.median(ts)
            cells.append(f"{med:7.2f} {min(ts):5.2f}-{max(ts):<5.2f} {med / base[k]:8.2f}")
        lines.append(f"{name:<26} {' '.join(cells)}")
    ratio = max(
        statistics.median(t[0] for t in times[k]) for k in ("judge, pixel-free", "judge, pixels")
    )
    lines.append(f"ratio, {shape['name']} (slower judge row / floor, wall): {ratio / base[0]:.2f}"
                 " (goal <= 1.5)")  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny datasets, one round")
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--old", help="a tree (folder or git revision) to run the judge rows of")
    parser.add_argument("--shape", choices=sorted(SHAPES), help="one shape only (default both)")
    parser.add_argument(
        "--side", choices=["floor", "floor1", "free", "pixels"], help=argparse.SUPPRESS
    )
    parser.add_argument("--dataset", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--tree", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.side:
        _child(args)
        return 0
    sys.path.insert(0, str(ROOT))
    from tests.judge.v3_shared import write_v3_dataset

    names = [args.shape] if args.shape else list(SHAPES)
    shapes = [{"name": k, **(QUICK if args.quick else SHAPES)[k]} for k in names]
    reps = 1 if args.quick else max(1, args.reps)
    print(f"load average at start: {os.getloadavg()} (a shared machine: compare rows of one run)")
    with tempfile.TemporaryDirectory(prefix="judge-frames-") as tmp:
        scratch = Path(tmp)
        rows = [("floor", "floor", ROOT), ("floor, one decoder thread", "floor1", ROOT),
                ("judge, pixel-free", "free", ROOT), ("judge, pixels", "pixels", ROOT)]  # fmt: skip
        if args.old:
            old = _old_tree(args.old, scratch)
            rows += [("old judge, pixel-free", "free", old), ("old judge, pixels", "pixels", old)]
        data = {}
        for shape in shapes:
            dims = {k: v for k, v in shape.items() if k != "name"}
            data[shape["name"]] = write_v3_dataset(
                scratch / shape["name"], fps=FPS, codec="av1", gop=2, **dims
            )
        # One untimed run of each row first: it writes the bytecode of every module the row
        # imports (the package's and its dependencies') under the scratch folder's prefix.
        for name, side, tree in rows:
            _run_side(
                side,
                data[shapes[0]["name"]],
                scratch,
                tree,
                f"warm-{rows.index((name, side, tree))}",
            )
        times = {s["name"]: {name: [] for name, _, _ in rows} for s in shapes}
        for rep in range(reps):
            for k, shape in enumerate(shapes):
                # Rotated per round and per shape, so no row always runs first or after another.
                turn = (rep + k) % len(rows)
                for name, side, tree in rows[turn:] + rows[:turn]:
                    run = f"{shape['name']}-{side}-{rows.index((name, side, tree))}-{rep}"
                    ds = data[shape["name"]]
                    times[shape["name"]][name].append(_run_side(side, ds, scratch, tree, run))
    for shape in shapes:
        print("\n" + "\n".join(_table(shape, reps, rows, times[shape["name"]])))
    print(f"\nload average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

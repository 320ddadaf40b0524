"""Benchmark: ``failbench judge`` against reading the frames it shows (issue 24, "frames read
where they lie").

The input is a LeRobot v3 dataset of the issue's shape, written with PyAV by the tests' writer
(``tests/judge/v3_shared.py``): 12 episodes x 300 frames, 320x240, 30 fps, AV1 with lerobot's
GOP of 2, the episodes packed back to back in one shared file. Each round runs, each as its own
process and in a rotated order (the machine is shared; the load average is printed):

* **floor**: plain PyAV, seeking to and decoding the 384 frames the protocol samples (32 evenly
  spaced per episode, ``linspace(0, n - 1, 32)`` rounded, at the episode's own timestamps) and
  converting them to RGB; written here without the package;
* **judge, pixel-free**: ``failbench judge`` with the ``random`` detector (reads no pixels);
* **judge, pixels**: ``failbench judge`` with a backend that reads pixels and answers at once
  (the request is built from the decoded frames, as for a model);
* with ``--old DIR|REV``: the same two judge rows with the code of another tree (a folder, or a
  git revision extracted with ``git archive``, e.g. the merge-base before the change).

Each judge run starts cold (its own ``FAILBENCH_CACHE`` and datasets cache) and is timed from
its call to its return inside the child (interpreter start and imports are not counted on
either side); the floor is timed the same way. Printed: medians (min-max) and the ratio of each
row to the floor; the goal is at most 1.5x.

Run: ``python benchmarks/judge_frames.py`` (``--reps N``, ``--old REV``, ``--episodes N``,
``--frames N`` for longer episodes, ``--quick``: a tiny dataset, one round, what
``tests/benchmarks/test_judge_frames.py`` runs). Nothing is downloaded.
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
FULL = {"episodes": 12, "frames": 300, "width": 320, "height": 240}
QUICK = {"episodes": 3, "frames": 30, "width": 64, "height": 48}
FPS = 30
PER_VIEW = 32


# --- the sides, each run in a child process ----------------------------------------------------


def floor(ds: Path) -> float:
    """Seek to and decode the protocol's frames with PyAV alone; returns seconds."""
    import av
    import numpy as np
    import pyarrow.parquet as pq

    info = json.loads((ds / "meta" / "info.json").read_text())
    episodes = pq.read_table(next((ds / "meta" / "episodes").glob("*/*.parquet"))).to_pylist()
    start = time.perf_counter()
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
            tb = float(stream.time_base)
            for i in np.unique(wanted):
                target = round((t0 + i / info["fps"]) / tb)
                container.seek(target, stream=stream, backward=True)
                for frame in container.decode(stream):
                    if frame.pts >= target:
                        frame.to_ndarray(format="rgb24")
                        n_read += 1
                        break
    elapsed = time.perf_counter() - start
    assert n_read == len(episodes) * min(PER_VIEW, episodes[0]["length"]), n_read
    return elapsed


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


def judge_run(ds: Path, out: Path, pixels: bool) -> float:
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
    start = time.perf_counter()
    result = judge(opts)
    elapsed = time.perf_counter() - start
    assert result.run.exit_code == 0
    return elapsed


def _child(args: argparse.Namespace) -> None:
    if args.tree:
        sys.path.insert(0, args.tree)
    ds = Path(args.dataset)
    if args.side == "floor":
        seconds = floor(ds)
    else:
        seconds = judge_run(ds, Path(args.out), pixels=args.side == "pixels")
    print(json.dumps({"seconds": seconds}))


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


def _run_side(side: str, ds: Path, scratch: Path, tree: Path, n: int) -> float:
    run = scratch / f"{side}-{tree.name}-{n}"
    env = {
        **os.environ,
        "FAILBENCH_CACHE": str(run / "cache"),
        "HF_DATASETS_CACHE": str(run / "hf-datasets"),
        "HF_HUB_OFFLINE": "1",
        "HF_DATASETS_OFFLINE": "1",
        "PYTHONPATH": str(tree),
    }
    cmd = [sys.executable, str(Path(__file__).resolve()), "--side", side, "--dataset", str(ds),
           "--out", str(run / "out"), "--tree", str(tree)]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=scratch)
    if done.returncode != 0:
        raise SystemExit(f"{side} ({tree}) failed:\n{done.stderr[-3000:]}")
    return float(json.loads(done.stdout.strip().splitlines()[-1])["seconds"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a tiny dataset, one round")
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--old", help="a tree (folder or git revision) to run the judge rows of")
    parser.add_argument("--episodes", type=int, help="episodes (default 12; quick 3)")
    parser.add_argument("--frames", type=int, help="frames an episode (default 300; quick 30)")
    parser.add_argument("--side", choices=["floor", "free", "pixels"], help=argparse.SUPPRESS)
    parser.add_argument("--dataset", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--tree", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.side:
        _child(args)
        return 0
    sys.path.insert(0, str(ROOT))
    from tests.judge.v3_shared import write_v3_dataset

    shape = dict(QUICK if args.quick else FULL)
    shape.update({k: v for k, v in (("episodes", args.episodes), ("frames", args.frames)) if v})
    reps = 1 if args.quick else max(1, args.reps)
    print(f"load average at start: {os.getloadavg()} (a shared machine: compare rows of one run)")
    with tempfile.TemporaryDirectory(prefix="judge-frames-") as tmp:
        scratch = Path(tmp)
        ds = write_v3_dataset(scratch / "robot", fps=FPS, codec="av1", gop=2, **shape)
        rows = [("floor", "floor", ROOT), ("judge, pixel-free", "free", ROOT),
                ("judge, pixels", "pixels", ROOT)]  # fmt: skip
        if args.old:
            old = _old_tree(args.old, scratch)
            rows += [("old judge, pixel-free", "free", old), ("old judge, pixels", "pixels", old)]
        times: dict[str, list[float]] = {name: [] for name, _, _ in rows}
        for rep in range(reps):
            order = rows[rep % len(rows) :] + rows[: rep % len(rows)]
            for name, side, tree in order:
                times[name].append(_run_side(side, ds, scratch, tree, rep))
    base = statistics.median(times["floor"])
    n = shape["episodes"] * PER_VIEW
    print(
        f"\n{shape['episodes']} episodes x {shape['frames']} frames, {shape['width']}x"
        f"{shape['height']}, AV1 GOP 2, one shared file; {n} frames sampled; {reps} round(s)"
    )
    print(f"{'row':<24} {'median s':>9} {'min-max':>14} {'x floor':>8}")
    for name, _, _ in rows:
        ts = times[name]
        med = statistics.median(ts)
        print(f"{name:<24} {med:9.2f} {min(ts):6.2f}-{max(ts):<7.2f} {med / base:8.2f}")
    ratio = max(statistics.median(times[k]) for k in ("judge, pixel-free", "judge, pixels"))
    print(f"ratio (slower judge row / floor): {ratio / base:.2f} (goal <= 1.5)")
    print(f"load average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Write a tiny LeRobot v3 dataset with the real ``lerobot`` package, for the judge's tests.

Run in an environment with ``lerobot`` installed (``.ci/lerobot.sh`` builds one; it cannot share
the project's venv, whose pins lerobot's own conflict with):

    python tests/judge/make_lerobot_dataset.py OUT

OUT gets one LeRobot dataset per policy (``OUT/policy_a``, ``OUT/policy_b``), each written by
``LeRobotDataset.create`` / ``add_frame`` / ``save_episode`` / ``finalize`` with two cameras
(``observation.images.front``, a fixed camera, and ``observation.images.wrist``), a few frames
per episode, and the outcome as the frame feature ``next.success`` (True on the last frame of a
successful episode). Each frame's pixels encode (episode, frame) so a reader can check it cut the
right clip: the front camera's mean grey level is ``40 + 20 * frame``, the wrist camera's red
channel is ``30 * episode``. ``OUT/expected.json`` lists every episode with its label.

This file imports only lerobot and numpy: it never imports failbench_hf.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

POLICIES = {
    # policy -> the outcome of each of its episodes (1 success, 0 failure)
    "policy_a": [1, 1, 0],
    "policy_b": [0, 1, 0, 0],
}
FRAMES = 6
HEIGHT, WIDTH = 48, 64
FPS = 10
TASK = "put the red cube in the bowl"


def frame_images(episode: int, frame: int) -> tuple[np.ndarray, np.ndarray]:
    front = np.full((HEIGHT, WIDTH, 3), 40 + 20 * frame, dtype=np.uint8)
    wrist = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
    wrist[..., 0] = 30 * episode
    wrist[..., 1] = 100
    return front, wrist


def make(out: Path) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    image = {
        "dtype": "video",
        "shape": (HEIGHT, WIDTH, 3),
        "names": ["height", "width", "channels"],
    }
    features = {
        "observation.images.front": image,
        "observation.images.wrist": image,
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    }
    expected = {}
    for policy, outcomes in POLICIES.items():
        ds = LeRobotDataset.create(
            repo_id=f"local/{policy}",
            fps=FPS,
            root=out / policy,
            robot_type="so101_follower",
            features=features,
            use_videos=True,
        )
        for ep, success in enumerate(outcomes):
            for f in range(FRAMES):
                front, wrist = frame_images(ep, f)
                ds.add_frame(
                    {
                        "observation.images.front": front,
                        "observation.images.wrist": wrist,
                        "observation.state": np.array([ep, f], dtype=np.float32),
                        "action": np.array([0.0, 0.0], dtype=np.float32),
                        "next.success": np.array([bool(success) and f == FRAMES - 1]),
                        "task": TASK,
                    }
                )
            ds.save_episode()
            expected[f"{policy}/episode_{ep:06d}"] = {"policy": policy, "label": success}
        ds.finalize()
    (out / "expected.json").write_text(json.dumps(expected, indent=1), encoding="utf-8")
    return expected


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: make_lerobot_dataset.py OUT")
    target = Path(sys.argv[1])
    if target.exists() and any(target.iterdir()):
        sys.exit(f"{target}: exists and is not empty")
    target.mkdir(parents=True, exist_ok=True)
    made = make(target)
    print(f"{target}: {len(made)} episodes in {len(POLICIES)} LeRobot datasets")

"""Shared pieces of the harness tests: one answer rule, the mini dataset, a `failbench eval` run.

The rule answers from what a model is shown (the text parts joined by newlines and the pixels of
every frame and image, in order), so a harness run and a `failbench eval` run give the same
answers only when they send the same prompt and the same pixels. The pixels are read on a fixed
24 x 24 nearest-neighbour grid, the same for a frame and for that frame scaled up by a whole
factor (each pixel a k x k block), which is how the harness hands decord a clip of a width it
cannot read (failbench_hf.harness.decord_scale). One answer in eight is unparseable, so invalid
predictions are exercised too.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from failbench_hf import media
from failbench_hf.eval.backends.base import Backend, ModelResponse
from failbench_hf.eval.runner import RunOptions, run_eval

REPO = Path(__file__).resolve().parents[2]


def require_harness(module: str) -> None:
    """Import ``module`` or skip; under ``FAILBENCH_REQUIRE_HARNESSES=1`` (``.ci/run``) a missing
    harness fails instead, so CI never skips these tests."""
    if os.environ.get("FAILBENCH_REQUIRE_HARNESSES") == "1":
        __import__(module)
    else:
        pytest.importorskip(module)


def pixels(visual: object) -> np.ndarray:
    """A visual's pixels: a video path is sampled as failbench_hf.media does (32 frames)."""
    if isinstance(visual, str | Path):
        return media.sample_frames(str(visual), num_frames=32)
    assert isinstance(visual, Image.Image), type(visual)
    return np.asarray(visual.convert("RGB"))


GRID = 24


def grid(arr: np.ndarray) -> np.ndarray:
    """The pixels at a fixed GRID x GRID of nearest-neighbour positions: pixel
    floor((i + 0.5) * H / GRID) of a frame is pixel floor((i + 0.5) * kH / GRID) of the frame
    scaled up k times by repetition, so both give the same grid."""
    h, w = arr.shape[-3], arr.shape[-2]
    odd = 2 * np.arange(GRID) + 1  # integer arithmetic: exact at every boundary
    rows, cols = odd * h // (2 * GRID), odd * w // (2 * GRID)
    return arr[..., rows, :, :][..., cols, :]


def answer(texts: Sequence[str], visuals: Sequence[object]) -> str:
    h = hashlib.sha256("\n".join(t.strip() for t in texts).encode())
    for v in visuals:
        arr = np.ascontiguousarray(grid(pixels(v)))
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    b = h.digest()[0]
    if b % 8 == 0:
        return "I cannot tell from these frames."
    return "Answer: success" if b % 2 else "Answer: failure"


class RuleBackend(Backend):
    """`failbench eval`'s side: the same rule over the request the runner built."""

    def __init__(self, video_input: str):
        self.video_input = video_input

    def generate(self, requests):
        out = []
        for req in requests:
            texts, visuals = [], []
            for message in req.messages:
                content = message["content"]
                if isinstance(content, str):
                    texts.append(content)
                    continue
                for part in content:
                    if part["type"] == "text":
                        texts.append(part["text"])
                    elif part["type"] == "image":
                        visuals.append(part["image"])
                    elif self.video_input == "clip":
                        visuals.append(part["path"])
                    else:
                        visuals.extend(part["frames"])
            out.append(ModelResponse(text=answer(texts, visuals)))
        return out


def failbench_eval_and_score(dataset: Path, out: Path, video_input: str) -> Path:
    """A `failbench eval` run (the `failbench` task) with the rule as its backend."""
    det = out.parent / f"rule-{video_input}.yaml"
    det.write_text(f"detector: rule\nbackend: baseline\nvideo_input: {video_input}\n")
    summary = run_eval(
        RunOptions(
            task="failbench",
            detector=str(det),
            out=out,
            dataset=str(dataset),
            progress=False,
            print_table=False,
            backend_factory=lambda d, c: RuleBackend(video_input),
        )
    )
    assert summary.pending == 0
    return out


def score_json(run: Path, capsys) -> dict:
    from failbench_hf.cli import main

    capsys.readouterr()
    assert main(["score", str(run), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def include_dir(harness: str, dst: Path, dataset: Path) -> Path:
    """The harness's task folder pointed at a local dataset folder, written by the command a
    user runs for that (`failbench harness-tasks`)."""
    from failbench_hf.cli import main

    assert (
        main(["harness-tasks", "--harness", harness, "--dataset", str(dataset), "--out", str(dst)])
        == 0
    )
    return dst

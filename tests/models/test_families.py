"""Every bundled local-model detector, run as a user would on a tiny checkpoint of its family.

``failbench eval`` runs the bundled detector YAML over the embedded mini dataset with
``--model-args model=<tiny checkpoint>`` (plus ``backend=transformers`` for YAMLs written for a
vLLM or OpenAI-compatible server). Every selected sample must be answered, and every sample's
processor output must hold exactly the protocol's frames: per video view the task's frame
budget (as frames, or as one video with real timestamps for video-native families), per
start/end view its 2 images, with the visual tokens that implies. The first 6 mini samples are
armnetbench (3 video views) and bdv2fail (one start/end view), so both kinds are covered.

The negative variants hand the processor other frames than the task's (one frame dropped per
view, or the video re-sampled by the processor, the failure this backend once had) and show
that the same checks, or the backend's own guard, catch it.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from failbench_hf.cli import main
from failbench_hf.eval.backends import hf_messages as hm
from failbench_hf.eval.backends import transformers_backend as tb
from failbench_hf.eval.predictions import read_predictions
from failbench_hf.eval.tasks import load_detector

from . import shown as sh

pytestmark = pytest.mark.timeout(300)


@dataclass(frozen=True)
class Case:
    detector: str
    family: str
    as_video: bool  # the YAML sends clips: the video-native path, frames as one video
    served: bool  # the YAML names vllm/openai: run with backend=transformers
    frames_per_view: int = 32
    # Gemma-4's smallest image budget is 70 soft tokens, so 3 views x 32 images are ~6k tokens:
    # its run takes the start/end view of bdv2fail and the one video view of robofac.
    subsets: tuple[str, ...] | None = None


CASES = [
    Case("qwen2.5-vl-7b-instruct", "qwen2_5_vl", as_video=True, served=True),
    Case("robofac-7b", "qwen2_5_vl", as_video=False, served=True),
    Case("qwen3-vl-8b-instruct", "qwen3_vl", as_video=True, served=True),
    Case("qwen3-vl-2b-thinking", "qwen3_vl", as_video=True, served=True),
    Case("qwen3-vl-4b-thinking", "qwen3_vl", as_video=True, served=True),
    Case("qwen3-vl-8b-thinking", "qwen3_vl", as_video=True, served=True),
    Case("roboreward-8b", "qwen3_vl", as_video=True, served=True),
    Case("vifailback-8b", "qwen3_vl", as_video=False, served=False),
    Case("internvl3-8b", "internvl3", as_video=False, served=False),
    Case("guardian-thinking", "internvl3", as_video=False, served=False, frames_per_view=2),
    Case("paligemma2-3b", "paligemma2", as_video=False, served=False),
    Case(
        "gemma-4-31b-it",
        "gemma4",
        as_video=False,
        served=True,
        subsets=("bdv2fail", "robofac"),
    ),  # fmt: skip
]
LIMIT = 6


def model_args(case: Case, model: Path, **extra: str) -> str:
    args = {"model": str(model), "generation.max_new_tokens": "6", **extra}
    if case.served:
        args["backend"] = "transformers"
    else:
        # The bundled transformers YAMLs say cuda + bfloat16; on CPU a user passes these.
        args["device"] = "cpu"
        args["dtype"] = "float32"
    return ",".join(f"{k}={v}" for k, v in args.items())


def task_for(case: Case, tmp: Path) -> str:
    """``failbench_mini``, or the same task over fewer subsets (a YAML including it)."""
    if case.subsets is None:
        return "failbench_mini"
    from failbench_hf.eval.tasks import tasks_dir

    path = tmp / "mini_subset.yaml"
    path.write_text(
        f"include: {tasks_dir() / 'failbench_mini.yaml'}\ntask: failbench_mini_subset\n"
        f"subsets: [{', '.join(case.subsets)}]\n"
    )
    return str(path)


def run(case: Case, model: Path, out: Path, *, limit: int = LIMIT, **extra: str) -> int:
    return main(
        ["eval", "--task", task_for(case, out.parent), "--detector", case.detector,
         "--dataset", "mini", "--model-args", model_args(case, model, **extra),
         "--out", str(out), "--limit", str(limit), "--no-progress"]
    )  # fmt: skip


@pytest.fixture(scope="module")
def rows() -> dict[str, dict]:
    import datasets

    from failbench_hf.builder.mini import ensure_mini_dataset

    ds = datasets.load_dataset(str(ensure_mini_dataset()), split="test")
    return {r["sample_id"]: r for r in ds}


def selected(case: Case, rows: dict[str, dict]) -> list[str]:
    """The sample ids ``--limit`` picks: the first in dataset order of the case's subsets."""
    ids = [sid for sid, r in rows.items() if case.subsets is None or r["subset"] in case.subsets]
    return sorted(ids[:LIMIT])


def check_run(case: Case, built, capture: sh.Capture, rows: dict[str, dict]) -> None:
    assert capture.batches, "the backend was never called"
    for batch in capture.batches:
        (sid,) = batch.sample_ids
        got = sh.shown(case.family, batch)
        want = sh.expected(
            case.family, rows[sid], case.frames_per_view,
            as_video=case.as_video, image_tokens=built.image_tokens,
        )  # fmt: skip
        sh.compare(got, want)


@pytest.mark.parametrize("case", CASES, ids=[c.detector for c in CASES])
def test_bundled_detector_runs_on_its_architecture(case, family_dir, rows, tmp_path, monkeypatch):
    built = family_dir(case.family)
    detector = load_detector(case.detector)
    assert (detector.video_input == "clip") == case.as_video  # the YAML's own input form
    capture = sh.Capture().install(monkeypatch)
    out = tmp_path / "run"
    assert run(case, built.path, out) == 0
    records = read_predictions(out)
    assert sorted(r.sample_id for r in records) == selected(case, rows)  # every one answered
    assert all(r.raw_output is not None and r.output_tokens for r in records)
    check_run(case, built, capture, rows)
    backend = json.loads((out / "config.json").read_text())["backend"]
    assert backend["model_class"].lower().startswith(case.family.split("_")[0][:5])
    assert backend["video_as"] == ("video" if case.as_video else "frames")
    if case.served:
        assert backend["translated_from"]["backend"] == detector.backend
        assert backend["device"] == "cpu"


def drop_two_frames(monkeypatch) -> None:
    """The wrong frames: every video part loses its last two frames on the way to the processor
    (two, so that even a processor that pads to whole temporal patches shows fewer)."""
    original = tb.iter_messages

    def tampered(request):
        for role, parts in original(request):
            yield role, [
                p if p.kind != "video" else hm.Part(
                    "video", frames=p.frames[:-2], fps=p.fps,
                    frame_indices=p.frame_indices and p.frame_indices[:-2],
                    source_fps=p.source_fps, source_frames=p.source_frames,
                )
                for p in parts
            ]  # fmt: skip

    # Both modules read the parts: the backend, and its prompt formatting (hf_messages).
    monkeypatch.setattr(tb, "iter_messages", tampered)
    monkeypatch.setattr(hm, "iter_messages", tampered)


NEGATIVE = [c for c in CASES if c.detector in (
    "qwen2.5-vl-7b-instruct", "qwen3-vl-8b-instruct", "vifailback-8b", "internvl3-8b",
    "paligemma2-3b", "gemma-4-31b-it",
)]  # fmt: skip


@pytest.mark.parametrize("case", NEGATIVE, ids=[c.detector for c in NEGATIVE])
def test_wrong_frames_are_caught(case, family_dir, rows, tmp_path, monkeypatch):
    built = family_dir(case.family)
    if case.subsets is not None:  # the first sample must have a video view to tamper with
        case = dataclasses.replace(case, subsets=("robofac",))
    capture = sh.Capture().install(monkeypatch)
    drop_two_frames(monkeypatch)
    assert run(case, built.path, tmp_path / "run", limit=1) == 0
    with pytest.raises(AssertionError):
        check_run(case, built, capture, rows)


def test_a_processor_that_resamples_the_video_is_refused(family_dir, tmp_path, monkeypatch, capsys):
    # The old behaviour: frames handed over without VideoMetadata, the processor free to sample.
    # Qwen3-VL's video processor then keeps 2 frames a second of a clip it assumes is at 24 fps.
    case = next(c for c in CASES if c.detector == "qwen3-vl-8b-instruct")

    def without_metadata(backend, requests):
        conversations = [hm.to_hf_messages(r, backend.video_as) for r in requests]
        return backend.processor.apply_chat_template(
            conversations, add_generation_prompt=True, tokenize=True, return_dict=True,
            return_tensors="pt", processor_kwargs={"padding": True, "padding_side": "left"},
        )  # fmt: skip

    monkeypatch.setattr(tb.TransformersBackend, "_inputs", without_metadata)
    assert run(case, family_dir(case.family).path, tmp_path / "run", limit=1) == 1
    assert re.search(r"the processor kept \d+ of the 32 frames", capsys.readouterr().err)

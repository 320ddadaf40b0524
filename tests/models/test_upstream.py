"""Every bundled detector names the authors' code it follows and lists where it does otherwise.

The shape is checked by the YAML validator (``tasks._check_upstream``); here, that every bundled
detector carries the record (the upstream families a full one), and the values the issue's
reading of each upstream file fixed (RxBrain's vqa_inference.py, I-FailSense's src/model.py,
RoboFAC's eval.py) are the ones the YAML says.
"""

from __future__ import annotations

import pytest

from failbench_hf.eval.tasks import (
    UPSTREAM_FAMILIES,
    TaskConfigError,
    detectors_dir,
    load_detector,
    validate_detector,
)

BUNDLED = sorted(p.stem for p in detectors_dir().glob("*.yaml"))


@pytest.mark.parametrize("name", BUNDLED)
def test_every_detector_has_an_upstream_record(name):
    raw = load_detector(name).raw
    assert "upstream" in raw and "deviations" in raw, name
    if raw.get("family") in UPSTREAM_FAMILIES:
        up = raw["upstream"]
        assert isinstance(up, dict) and up["repository"] and up["files"], name
        assert up["commit"] != "unpinned" or up["note"], name
        assert raw["deviations"], f"{name}: an upstream family lists its deviations"
    else:
        assert raw["upstream"] == "none" and raw["deviations"] == [], name


def _devs(name: str) -> dict[str, dict[str, str]]:
    return {d["setting"]: d for d in load_detector(name).raw["deviations"]}


def test_rxbrain_decodes_as_its_own_vqa_inference():
    det = load_detector("hy-embodied-vlm-1.0")
    up = det.raw["upstream"]
    assert (up["repository"], up["commit"][:7]) == (
        "Tencent-Hunyuan/Hy-Embodied-RxBrain-1.0",
        "4098c6b",
    )
    assert "vqa_inference.py" in up["files"]
    assert det.generation == {"do_sample": False, "max_new_tokens": 256}
    assert "chat_template_kwargs" not in det.backend_options
    assert (
        "UnifiedMoTForConditionalGeneration"
        in _devs("hy-embodied-vlm-1.0")["model class"]["upstream"]
    )


def test_failsense_loads_float32_and_records_the_truncation():
    det = load_detector("failsense-calvin-3b")
    up = det.raw["upstream"]
    assert (up["repository"], up["commit"][:8]) == ("clemgris/I-FailSense", "b4c1ce93")
    assert "src/model.py" in up["files"]
    assert det.backend_options["dtype"] == "float32"
    trunc = _devs("failsense-calvin-3b")["processor truncation"]
    assert "truncation=True, max_length=512" in trunc["upstream"]
    assert "8,192" in trunc["why"]


def test_robofac_asks_its_official_question():
    det = load_detector("robofac-7b")
    assert det.raw["upstream"]["commit"].startswith("feb60e3")
    assert det.prompt["template"] == (
        "In the video, the robotic arm executes a task, can you determine whether it was successful?"
    )
    assert "task in the prompt" in _devs("robofac-7b")


def test_guardian_says_what_was_searched():
    det = load_detector("guardian-thinking")
    note = det.raw["upstream"]["note"]
    assert "NOT READ" in note and "Guardian-FailCot" in note and "find_files" in note
    assert "prompt" in _devs("guardian-thinking")


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"upstream": "n/a"}, "'none'"),
        ({"upstream": "none", "deviations": [{"setting": "x"}]}, "must be empty"),
        (
            {"upstream": {"repository": "a/b", "commit": "zz", "files": ["f"]}, "deviations": []},
            "git commit",
        ),
        (
            {
                "upstream": {"repository": "a/b", "commit": "unpinned", "files": ["f"]},
                "deviations": [],
            },
            "note",
        ),
        ({"upstream": {"repository": "a/b", "commit": "abcdef1", "files": ["f"]}}, "deviations"),
        (
            {
                "upstream": {"repository": "a/b", "commit": "abcdef1", "files": ["f"]},
                "deviations": [{"setting": "x", "upstream": "y", "ours": "z"}],
            },
            "exactly the keys",
        ),
        ({"deviations": []}, "upstream"),
    ],
)
def test_a_malformed_record_is_refused(tmp_path, patch, message):
    data = {"detector": "d", "backend": "baseline", **patch}
    with pytest.raises(TaskConfigError, match=message):
        validate_detector(data, tmp_path / "d.yaml")

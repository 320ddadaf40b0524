"""RoboFAC (real-world split) adapter, fixture and sampling rule."""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

from failbench_hf import sources
from failbench_hf.builder.rules.robofac import FAILURE_QUOTAS
from failbench_hf.media import probe_video
from failbench_hf.sources.robofac import CAMERA, question_text, strip_injected_error, yes_means

from . import _support as support

NAME = "robofac"

full_root = support.tree_fixture(NAME, "full")
full_pool = support.pool_fixture(NAME)
mini_tree = support.tree_fixture(NAME, "mini")
mini_root = support.copy_fixture(NAME, "mini_tree")


def _qa(root: Path) -> dict[Path, dict]:
    qa_dir = root / NAME / "test_qa_realworld"
    return {p: json.loads(p.read_text()) for p in sorted(qa_dir.glob("*.json"))}


def _save(qa: dict[Path, dict]) -> None:
    for p, data in qa.items():
        p.write_text(json.dumps(data))


def _items(qa: dict[Path, dict]):
    for p, data in qa.items():
        for vid, item in data.items():
            yield p, vid, item


def test_question_prefix_is_stripped_whichever_placeholder():
    # the real-world release writes <image>\n; other RoboFAC files <video>\n
    assert question_text("<image>\nWhat is the robot doing?") == "What is the robot doing?"
    assert question_text("<video>\nWhat is the robot doing?") == "What is the robot doing?"
    assert question_text("What <image> is it?") == "What <image> is it?"


def test_yes_means_and_stripping():
    opts = "(Your answer should choose one of the following options: ['Yes', 'No'])"
    assert yes_means(f"Is the task in the video executed successfully? {opts}") == 1
    assert yes_means("Did the robot complete the task?") == 1
    assert yes_means(f"Is there any failure in the robot's execution? {opts}") == 0
    assert yes_means("Did an error occur?") == 0
    assert yes_means("Did the robot succeed or fail?") is None
    assert yes_means("What happened?") is None
    assert strip_injected_error(
        "Pick up the red cube and put it in the box with position offset when grasping."
    ) == ("Pick up the red cube and put it in the box.")
    assert strip_injected_error("Stack the cube with rotation offset when lowering") == (
        "Stack the cube"
    )
    assert strip_injected_error("Pull the cube without errors.") == "Pull the cube."
    assert strip_injected_error("Insert the cylinder with choice error when inserting.") == (
        "Insert the cylinder."
    )
    assert strip_injected_error("Pick up the cube with the gripper.") == (
        "Pick up the cube with the gripper."
    )


def test_mini_pool(mini_root):
    pool = support.read_pool(NAME, mini_root)
    assert Counter((c.label, c.failure_type) for c in pool) == {
        (1, None): 2,
        (0, "grasping error"): 1,
        (0, "position deviation"): 1,
    }
    items = list(_items(_qa(mini_root)))
    assert len(items) == 8, "every episode is annotated twice, once per camera"
    assert all(
        i["annos"]["Failure detection"][0]["value"].startswith("<image>\n") for *_, i in items
    )
    support.assert_views_match_registry(NAME, pool)
    for c in pool:
        (view,) = c.views
        assert view.camera == CAMERA and f"/{CAMERA}/" in view.video.describe()
        assert c.source_key == f"{c.task}/{c.episode_id}" and "error" not in c.source_key
        assert len(c.attributes["qa_video_ids"]) == 2
        assert sorted(c.attributes["annotated_cameras"]) == [
            "observation.images.above",
            "observation.images.rightfront",
        ]
        # the answer exactly as the release writes it
        assert c.raw_label == ("Yes." if c.label else "No.")
        text = json.dumps([c.source_key, c.episode_id, c.task, dict(c.attributes)]).lower()
        assert not any(w in text for w in ("error", "success", "fail", "yes", "no."))
    # successes are the highest-numbered episodes of their task, in the same _error folders
    for task in {c.task for c in pool}:
        eps = sorted((c.episode_id, c.label) for c in pool if c.task == task)
        assert [label for _, label in eps] == sorted(label for _, label in eps)
    info = probe_video(pool[0].views[0].video.read_bytes())
    assert info.n_frames == 8 and ("av1" in info.codec or "dav1d" in info.codec)


def test_instruction_never_carries_the_injected_error(full_pool, mini_root):
    for pool in (full_pool, support.read_pool(NAME, mini_root)):
        raw = [
            item["annos"]["Task identification"][1]["value"]
            for _, _, item in _items(_qa(mini_root))
        ]
        assert any(" with " in r and "offset" in r or "without errors" in r for r in raw)
        support.assert_instruction_clean(
            pool, ("error", "offset", "deviation", "without", "fail", "explanation")
        )


def test_polarity_follows_the_question(mini_root):
    before = {c.source_key: c.label for c in sources.read(NAME, mini_root)}
    qa = _qa(mini_root)
    for _, _, item in _items(qa):
        turns = item["annos"]["Failure detection"]
        turns[0]["value"] = "<image>\nIs there any failure in the video?"
        turns[1]["value"] = "No." if turns[1]["value"].startswith("Yes") else "Yes, it failed."
    _save(qa)
    after = support.read_pool(NAME, mini_root)
    assert {c.source_key: c.label for c in after} == before


def test_mixed_or_unclear_polarity_is_an_error(mini_root):
    qa = _qa(mini_root)
    path, vid, item = list(_items(qa))[-1]
    item["annos"]["Failure detection"][0]["value"] = "<video>\nDid anything fail?"
    _save(qa)
    support.read_fails(NAME, mini_root, "polarity must be the same for every item")
    item["annos"]["Failure detection"][0]["value"] = "<video>\nWhat happened?"
    _save(qa)
    support.read_fails(NAME, mini_root, rf"{path.name}: video id '{vid}': cannot tell")


def test_bad_answers_are_errors(mini_root):
    qa = _qa(mini_root)
    path, vid, item = next(
        (p, v, i) for p, v, i in _items(qa) if "Failure identification" in i["annos"]
    )
    original = json.dumps(item)
    injected = "Push the cube; the gripper error shows."
    # (edit of the annotation item, the error it must raise); each starts from the original
    cases = [
        (
            lambda i: i["annos"]["Failure detection"][1].update(value="Maybe"),
            rf"'{vid}': unknown 'Failure detection' answer",
        ),
        (
            lambda i: i["annos"]["Failure identification"][1].update(value="Slipping"),
            "unknown failure type in the 'Failure identification' answer 'Slipping'",
        ),
        (
            lambda i: i["annos"].pop("Failure identification"),
            "a failure without 'Failure identification'",
        ),
        (
            lambda i: i["annos"]["Task identification"][1].update(value=injected),
            "still names an injected error",
        ),
        (
            lambda i: i.update(video="videos/episode_1.mp4"),
            "expected a path ending in so100_<task>",
        ),
    ]
    for edit, match in cases:
        item.update(json.loads(original))
        edit(item)
        _save(qa)
        support.read_fails(NAME, mini_root, match)


def test_conflicting_annotations_of_one_episode(mini_root):
    qa = _qa(mini_root)
    _, _, item = next(
        (p, v, i)
        for p, v, i in _items(qa)
        if "rightfront" in i["video"] and "Failure identification" in i["annos"]
    )
    item["annos"]["Failure identification"][1]["value"] = "Timing error."
    _save(qa)
    support.read_fails(NAME, mini_root, "different label or failure type")


def test_missing_files(mini_root, tmp_path):
    src = mini_root / NAME
    video = next(src.glob(f"realworld_data/*/videos/chunk-000/{CAMERA}/episode_000001.mp4"))
    video.unlink()
    support.read_fails(NAME, mini_root, rf"{video.name}: missing the {CAMERA} video")
    for p in (src / "test_qa_realworld").glob("*.json"):
        p.unlink()
    support.read_fails(NAME, mini_root, "annos_per_video_split0.json: missing metadata")
    (src / "test_qa_realworld" / "annos_per_video_split0.json").write_text("{not json")
    support.read_fails(NAME, mini_root, "not valid JSON")
    shutil.rmtree(src / "realworld_data")
    support.read_fails(NAME, mini_root, "missing the real-world video tree")
    support.empty_source(NAME, tmp_path / "empty")


def test_full_rule(full_pool):
    assert {c.failure_type for c in full_pool if c.label == 0} == set(FAILURE_QUOTAS)
    support.assert_views_match_registry(NAME, full_pool)
    rule, sel = support.select_registry_counts(NAME, full_pool, seed=0)
    assert Counter(c.failure_type for c in sel if c.label == 0) == {
        "grasping error": 10,
        "orientation deviation": 10,
        "position deviation": 10,
    }
    assert set(Counter(c.task for c in sel if c.label == 1).values()) == {5}
    assert len({c.task for c in sel if c.label == 1}) == 6
    support.assert_seeded(rule, full_pool, sel, 0, 2)
    victim = next(c for c in sel if c.label == 1)
    redo = support.assert_exclusion_replaced(
        rule, full_pool, sel, victim, exclude=victim.source_key
    )
    (new,) = set(support.keys(redo)) - set(support.keys(sel))
    assert next(c for c in redo if c.source_key == new).task == victim.task


def test_shortfall(full_pool):
    small = [c for c in full_pool if not (c.label == 1 and c.task == "stack_cube")]
    small = [c for c in small if c.failure_type != "orientation deviation"][:-5] + [
        c for c in full_pool if c.failure_type == "orientation deviation"
    ][:4]
    support.assert_shortfall(
        NAME,
        small,
        "success/stack_cube: wanted 5, pool has 0",
        "failure/orientation deviation: wanted 10, pool has 4",
    )


def test_mutated_values_are_errors_naming_the_item(mini_root):
    qa = _qa(mini_root)
    path, vid, item = next(iter(_items(qa)))
    original = json.dumps(item)
    cases = [
        (lambda i: i["annos"].update({"Failure detection": "Yes."}), "must be \\[\\{from: human"),
        (lambda i: i["annos"]["Failure detection"][1].update(value=["Yes"]), "must be \\[\\{from"),
        (
            lambda i: i["annos"]["Task identification"][1].update(value="t" * 9000),
            "characters long",
        ),
        (lambda i: i.update(video="x" * 5000 + ".mp4"), "video is 5004 characters long"),
        (lambda i: i.update(task=["PushCube"]), "task must be a string"),
        (lambda i: i.update(annos=None), "expected an 'annos' object"),
    ]
    for edit, match in cases:
        item.update(json.loads(original))
        edit(item)
        _save(qa)
        err = support.read_fails(NAME, mini_root, match)
        assert path.name in str(err)
    item.update(json.loads(original))
    _save(qa)
    text = path.read_text()
    path.write_text(text[:-1] + f', "{vid}": {{}}}}')
    support.read_fails(NAME, mini_root, "duplicate key")


def test_fixture_is_deterministic(tmp_path):
    support.assert_fixture_deterministic(NAME, tmp_path)


def test_a_video_name_over_the_file_system_limit_is_an_error(mini_root):
    qa = _qa(mini_root)
    _, _, item = next(iter(_items(qa)))
    item["video"] = item["video"].replace("so100_", "so100_" + "x" * 300, 1)
    _save(qa)
    support.read_fails(NAME, mini_root, "video .* cannot be looked up")

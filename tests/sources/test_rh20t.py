"""RH20T adapter, fixture and sampling rule."""

from __future__ import annotations

import json
import shutil
from collections import Counter

import pytest

from failbench_hf.builder.rules.rh20t import category_quotas
from failbench_hf.media import probe_video
from failbench_hf.sources import SourceFormatError
from failbench_hf.sources.rh20t import camera_table, map_rating, skill_categories
from failbench_hf.subsets import SUBSETS

from . import _support as support

NAME = "rh20t"

full_root = support.tree_fixture(NAME, "full")
full_pool = support.pool_fixture(NAME)
mini_tree = support.tree_fixture(NAME, "mini")
mini_root = support.copy_fixture(NAME, "mini_tree")


def test_rating_mapping():
    assert map_rating(0, "x") == (0, "robot_fault")
    assert map_rating(1, "x") == (0, "task_failure")
    for r in range(2, 10):
        assert map_rating(r, "x") == (1, None)
    assert map_rating(None, "x") is None
    for bad in (10, -1, "3", 2.5, True, float("inf"), float("-inf"), float("nan"), 10**30):
        with pytest.raises(SourceFormatError, match="rating"):
            map_rating(bad, "somewhere/metadata.json")


def test_rating_infinity_in_metadata_is_an_error_naming_the_scene(mini_root):
    meta = sorted((mini_root / NAME).glob("RH20T_cfg*/task_*/metadata.json"))[0]
    meta.write_text(meta.read_text().replace('"rating": ', '"rating": Infinity, "x": ', 1))
    # The strict JSON reader refuses it, naming the scene's metadata file.
    support.read_fails(NAME, mini_root, rf"{meta.parent.name}.*Infinity is not a number")


def test_a_description_that_is_not_text_is_an_error(mini_root):
    path = mini_root / NAME / "task_description.json"
    data = json.loads(path.read_text())
    key = sorted(data)[0]
    data[key]["task_description_english"] = 7
    path.write_text(json.dumps(data))
    support.read_fails(NAME, mini_root, rf"{key}: task_description_english must be a string")


def test_skill_table_covers_147_tasks_in_15_categories():
    table = skill_categories()
    assert len(table) == 147
    assert len(set(table.values())) == 15
    assert "task_0220" not in table and "task_0221" not in table


def test_mini_pool_and_filters(mini_root):
    pool = support.read_pool(NAME, mini_root)
    assert Counter(c.label for c in pool) == {0: 2, 1: 2}
    assert Counter(c.failure_type for c in pool) == {"robot_fault": 1, "task_failure": 1, None: 2}
    keys = {c.source_key for c in pool}
    assert not any(k.endswith("_human") for k in keys)
    assert not any(k.startswith(("task_0220", "task_0027")) for k in keys)
    tree = mini_root / NAME
    # The filtered cases really are in the tree.
    assert list(tree.glob("RH20T_cfg*/*_human"))
    no_rating = [
        p
        for p in tree.glob("RH20T_cfg*/task_*/metadata.json")
        if "rating" not in json.loads(p.read_text()) and not p.parent.name.endswith("_human")
    ]
    assert len(no_rating) == 1 and no_rating[0].parent.name not in keys
    for c in pool:
        assert c.raw_label == str(c.attributes["rating"])
        assert c.instruction == "Press the button from top to bottom"
        assert c.task == "task_0001"


def test_views_match_registry_and_cameras(mini_root):
    pool = support.read_pool(NAME, mini_root)
    support.assert_views_match_registry(NAME, pool)
    for c in pool:
        ext, wrist = c.views
        assert ext.camera != wrist.camera
        assert probe_video(ext.video.read_bytes()).n_frames == 8
    table = camera_table()
    fallback = [
        c for c in pool if c.views[0].camera == f"cam_{table[c.attributes['cfg']]['external'][1]}"
    ]
    assert fallback, "the scene without its front camera uses the overhead camera"


def test_instruction_does_not_leak(full_pool):
    support.assert_instruction_clean(full_pool, ("fail", "success", "fault", "rating"))


def test_full_rule_counts_and_determinism(full_pool):
    assert len(full_pool) > SUBSETS[NAME].n
    rule, sel = support.select_registry_counts(NAME, full_pool, 0)
    per_cat = Counter(c.attributes["skill_category"] for c in sel)
    assert set(per_cat.values()) == {20} and len(per_cat) == 15
    support.assert_seeded(rule, full_pool, sel, 0, 1)
    # An exclusion is replaced from its own (category, kind) stratum.
    gone = next(c for c in sel if rule.stratum(c) == "cutting/success")
    support.assert_exclusion_replaced(rule, full_pool, sel, gone)


def test_shortfall_fill_order():
    kinds = ("robot_fault", "task_failure", "success")
    # (pool size per kind) -> (quota per kind), both in the order of ``kinds``
    cases = {
        (9, 9, 30): (5, 5, 10),
        (2, 6, 30): (2, 6, 12),
        (0, 20, 30): (0, 10, 10),
        (8, 8, 4): (8, 8, 4),
    }
    for have, want in cases.items():
        assert category_quotas(dict(zip(kinds, have, strict=True))) == dict(
            zip(kinds, want, strict=True)
        ), have


def test_shortfall_error_on_small_pool(mini_root):
    pool = support.read_pool(NAME, mini_root)
    support.assert_shortfall(NAME, pool, "category press_button: wanted 20, pool has 4")


def test_bad_inputs(mini_root):
    tree = mini_root / NAME
    scene = next(p for p in tree.glob("RH20T_cfg*/task_0001_*") if not p.name.endswith("_human"))
    meta = scene / "metadata.json"
    meta.write_text(json.dumps({"rating": 12}))
    support.read_fails(NAME, mini_root, rf"{scene.name}.*unknown rating 12")
    meta.unlink()
    support.read_fails(NAME, mini_root, rf"metadata.json.*{scene.name}")
    shutil.rmtree(scene)
    (tree / "task_description.json").write_text("[]")
    support.read_fails(
        NAME, mini_root, "task_description.json: .* must hold a JSON object, not list"
    )
    (tree / "task_description.json").unlink()
    support.read_fails(NAME, mini_root, "task_description.json")


def test_curated_task_without_description_is_skipped_with_a_warning(mini_root, caplog):
    path = mini_root / NAME / "task_description.json"
    descriptions = json.loads(path.read_text())
    del descriptions["task_0001"]
    path.write_text(json.dumps(descriptions))
    with caplog.at_level("WARNING", logger="failbench_hf.sources.rh20t"):
        with pytest.raises(SourceFormatError, match="yielded no candidates"):
            support.read_pool(NAME, mini_root)
    assert "no task_description_english for task_0001" in caplog.text


def test_wrong_layout_and_empty_folder(tmp_path):
    folder = support.empty_source(NAME, tmp_path)
    (folder / "task_0001_user_0001_scene_0001_cfg_0001").mkdir()
    support.read_fails(NAME, tmp_path, "RH20T_cfg<N>")


def test_missing_cameras_everywhere_is_an_error(mini_root):
    for mp4 in (mini_root / NAME).glob("RH20T_cfg*/task_*/cam_*/color.mp4"):
        mp4.unlink()
    support.read_fails(NAME, mini_root, "cam_<serial>/color.mp4")

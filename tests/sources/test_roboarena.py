"""RoboArena adapter, fixture and sampling rule."""

from __future__ import annotations

import uuid
from collections import Counter

import pytest
import yaml

from failbench_hf import sources
from failbench_hf.builder.rules import rule_for
from failbench_hf.builder.rules.roboarena import band
from failbench_hf.builder.sampling import apply_rule
from failbench_hf.fixtures._common import (
    ROBOARENA_IN_ROBOREWARD,
    ROBOARENA_SIZE,
    roboarena_session_id,
)
from failbench_hf.media import probe_video
from failbench_hf.sources import SourceFormatError
from failbench_hf.sources.roboarena import map_binary_success

from . import _support as support

NAME = "roboarena"
SHARED = {f"{roboarena_session_id(0, i)}/{letter}" for i, letter, _, _ in ROBOARENA_IN_ROBOREWARD}


def _drop_shared(pool):
    """What the builder's overlap rule does with the episodes the roboreward fixture ships."""
    return [c for c in pool if f"{c.attributes['session']}/{c.attributes['letter']}" not in SHARED]


full_root = support.tree_fixture(NAME, "full")
full_pool = support.pool_fixture(NAME)
mini_tree = support.tree_fixture(NAME, "mini")
mini_root = support.copy_fixture(NAME, "mini_tree")


def test_binary_success_mapping():
    assert map_binary_success(1, "x") == 1
    assert map_binary_success(0.0, "x") == 0
    assert map_binary_success(True, "x") == 1
    for bad in (2, 0.5, "yes", None):
        with pytest.raises(SourceFormatError, match="binary_success"):
            map_binary_success(bad, "session/metadata.yaml")


def test_mini_pool(mini_root):
    pool = support.read_pool(NAME, mini_root)
    assert len(pool) == 9  # one episode without videos is skipped
    assert len(_drop_shared(pool)) == 4
    assert Counter(c.label for c in _drop_shared(pool)) == {0: 2, 1: 2}
    assert len(pool) - len(_drop_shared(pool)) == len(ROBOARENA_IN_ROBOREWARD)
    support.assert_views_match_registry(NAME, pool)
    for c in pool:
        # sessions are uuid folders, the join key with RoboReward's clip names
        assert c.attributes["session"] == str(uuid.UUID(c.attributes["session"]))
        assert "content_sha256" not in c.attributes  # no media is read while pooling
        assert c.raw_label in ("0", "1")
    assert "right" in {c.views[0].camera for c in pool}  # the fallback when left is missing
    card = [c for c in pool if c.views[1].video.path.name == "wrist.mp4"]
    assert card, "the dataset card's file names are read too"
    info = probe_video(pool[0].views[0].video.read_bytes())
    assert (info.height, info.width) == ROBOARENA_SIZE


def test_preferred_camera(mini_root):
    meta_path = next((mini_root / NAME / "evaluation_sessions").glob("*/metadata.yaml"))
    meta = yaml.safe_load(meta_path.read_text())
    meta["third_person_camera_type"] = "right_image"
    meta_path.write_text(yaml.safe_dump(meta))
    sid = meta_path.parent.name
    pool = [c for c in sources.read(NAME, mini_root) if c.attributes["session"] == sid]
    assert {c.views[0].camera for c in pool} == {"right"}


def test_instruction_does_not_leak(full_pool):
    support.assert_instruction_clean(full_pool, ("fail", "success", "partial", "progress"))


def test_bands():
    class C:
        def __init__(self, label, p):
            self.label, self.attributes = label, {"partial_success": p}

    assert band(C(0, 0.25)) == "quarter" and band(C(0, 0.125)) == "quarter"
    assert band(C(0, 0.375)) == "half" and band(C(0, 0.625)) == "half"
    assert band(C(0, 0.1)) is None and band(C(0, 0.7)) is None and band(C(1, 1.0)) is None


@pytest.mark.parametrize("drop", [False, True])
def test_full_rule_counts(full_pool, drop):
    pool = _drop_shared(full_pool) if drop else full_pool
    rule, sel = support.select_registry_counts(NAME, pool, 0)
    per_session = Counter(c.attributes["session"] for c in sel)
    assert len(per_session) == 50 and set(per_session.values()) == {2}
    for sid in per_session:
        assert sorted(c.label for c in sel if c.attributes["session"] == sid) == [0, 1]
    assert Counter(band(c) for c in sel if c.label == 0) == {"quarter": 25, "half": 25}
    support.assert_seeded(rule, pool, sel, 0, 1)


def test_exclusion_is_replaced_within_its_session(full_pool):
    rule = rule_for(NAME)
    sel = apply_rule(rule, full_pool, 0)
    assert all(rule.stratum(c).startswith(c.attributes["session"] + "/") for c in sel)
    # Every fixture session has one failure per band, so a rejected failure has no replacement
    # that would keep the pair scene-matched.
    gone = next(c for c in sel if c.label == 0)
    support.assert_shortfall(
        NAME,
        full_pool,
        "replacements in stratum",
        gone.attributes["session"],
        exclude=[gone.sample_id],
    )


def test_shortfall_error(full_pool):
    half_only = [c for c in full_pool if band(c) != "quarter"]
    support.assert_shortfall(NAME, half_only, "quarter-progress failure: wanted 25, pool has 0")


def test_bad_inputs(mini_root):
    meta_path = sorted((mini_root / NAME / "evaluation_sessions").glob("*/metadata.yaml"))[0]
    meta = yaml.safe_load(meta_path.read_text())
    meta["policies"]["A"]["binary_success"] = 7
    meta_path.write_text(yaml.safe_dump(meta))
    sid = meta_path.parent.name
    support.read_fails(NAME, mini_root, rf"session {sid}, policy A.*binary_success 7")
    meta["policies"]["A"]["binary_success"] = 0
    for bad in ("half", 40):  # a string, and the evaluator's 0-100 scale left undivided
        meta["policies"]["A"]["partial_success"] = bad
        meta_path.write_text(yaml.safe_dump(meta))
        support.read_fails(NAME, mini_root, rf"session {sid}, policy A.*partial_success {bad!r}")
    meta["policies"]["A"]["partial_success"] = 0.25
    meta_path.write_text(yaml.safe_dump(meta))
    other = next(p for p in meta_path.parent.iterdir() if p.is_dir() and p.name.startswith("A_"))
    (meta_path.parent / "A_zcopy").mkdir()
    support.read_fails(
        NAME, mini_root, rf"{sid}: two folders for policy A: {other.name} and A_zcopy"
    )
    (meta_path.parent / "A_zcopy").rmdir()
    meta_path.unlink()
    support.read_fails(NAME, mini_root, rf"{sid}/metadata.yaml: missing")


def test_wrong_layout_and_empty(tmp_path):
    folder = support.empty_source(NAME, tmp_path)
    (folder / "sessions").mkdir()
    support.read_fails(NAME, tmp_path, "evaluation_sessions")

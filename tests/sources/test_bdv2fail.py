"""BDV2-Fail adapter, fixture and sampling rule (the shared Guardian reader is also covered by
test_ur5fail)."""

from __future__ import annotations

from collections import Counter

from failbench_hf.builder.rules import rule_for
from failbench_hf.builder.sampling import apply_rule
from failbench_hf.sources.bdv2fail import NO_PROGRESS, WRONG_OBJECT, WRONG_STATE

from . import _support as support

NAME = "bdv2fail"

full_root = support.tree_fixture(NAME, "full")
full_pool = support.pool_fixture(NAME)
mini_tree = support.tree_fixture(NAME, "mini")
mini_root = support.copy_fixture(NAME, "mini_tree")


def test_mini_pool(mini_root):
    pool = support.read_pool(NAME, mini_root)
    assert Counter((c.label, c.failure_type) for c in pool) == {
        (1, None): 2,
        (0, WRONG_OBJECT): 1,
        (0, WRONG_STATE): 1,
    }
    for c in pool:
        row = support.guardian_row_of(mini_root, NAME, c)
        assert row["images"][0].startswith("data/failure_forge/data/bdv2fail_test_dataset/")
        assert c.robot == "WidowX 250"
        assert len(c.views) == 1 and c.views[0].camera == "viewpoint_front"
        assert c.views[0].name == "viewpoint_0"
        assert c.views[0].start_frame.describe().endswith("start_img_viewpoint_front.png")
        assert c.views[0].end_frame.read_bytes().startswith(b"\x89PNG")
        assert c.attributes["task_name"] == row["task_name"]
    support.assert_views_match_registry(NAME, pool)


def test_rows_sharing_a_success_frames(full_pool, full_root):
    rows = support.guardian_rows(full_root, NAME)
    paths = Counter(tuple(r["images"]) for r in rows)
    shared = [r for r in rows if paths[tuple(r["images"])] > 1]
    assert len(shared) >= 60, "mismatched-instruction failures re-use a success's frames"
    still = [r for r in rows if r["images"][0] == r["images"][1]]
    assert still and all(r["execution_reward"] == 0 for r in still)
    assert len(full_pool) == len(rows) and len({c.source_key for c in full_pool}) == len(rows)
    for c in full_pool:
        row = support.guardian_row_of(full_root, NAME, c)
        if row["images"][0] == row["images"][1]:  # END=START: the start frame both times
            assert c.views[0].start_frame.read_bytes() == c.views[0].end_frame.read_bytes()


def test_instruction_is_the_task_sentence_only(full_pool, full_root):
    for c in full_pool:
        row = support.guardian_row_of(full_root, NAME, c)
        # detailed_subtask_name repeats the instruction or is null in this release
        assert c.instruction == row["task_instruction"]
        for field in ("start_caption", "end_caption", "failure_reason"):
            if isinstance(row[field], str):
                assert row[field].lower() not in c.instruction.lower()
        assert row["failure_mode"] not in c.instruction


def test_full_rule_counts(full_pool):
    assert Counter(c.failure_type for c in full_pool if c.label == 0)[NO_PROGRESS] > 0
    support.assert_views_match_registry(NAME, full_pool)
    rule, sel = support.select_registry_counts(NAME, full_pool, seed=0)
    assert Counter(c.failure_type for c in sel if c.label == 0) == {
        WRONG_OBJECT: 25,
        WRONG_STATE: 25,
    }
    support.assert_seeded(rule, full_pool, sel, 0, 1)


def test_exclusion_is_replaced_within_its_stratum(full_pool):
    rule = rule_for(NAME)
    sel = apply_rule(rule, full_pool, seed=0)
    victim = next(c for c in sel if c.failure_type == WRONG_STATE)
    support.assert_exclusion_replaced(
        rule,
        full_pool,
        sel,
        victim,
        exclude=f"{NAME}/{victim.source_key}",
        also_by=[lambda c: c.failure_type],
    )


def test_shortfall_lists_the_short_strata(full_pool):
    small = [c for c in full_pool if c.failure_type != WRONG_OBJECT][:-20]
    support.assert_shortfall(NAME, small, "failure/wrong object manipulated: wanted 25, pool has 0")


def test_unknown_failure_mode_is_an_error(mini_root):
    rows = support.guardian_rows(mini_root, NAME)
    i = next(i for i, r in enumerate(rows) if r["failure_mode"] == WRONG_OBJECT)
    rows[i]["failure_mode"] = "revert action"
    support.write_guardian_rows(mini_root, NAME, rows)
    support.read_fails(NAME, mini_root, rf"line {i + 1} .*unknown failure_mode 'revert")


def test_missing_metadata_and_tarball(mini_root):
    (mini_root / NAME / "records.tar.gz").unlink()
    support.read_fails(NAME, mini_root, r"bdv2fail/records\.tar\.gz: missing images")
    support.guardian_metadata(mini_root, NAME).unlink()
    support.read_fails(NAME, mini_root, "missing metadata file")

"""UR5-Fail adapter, fixture and sampling rule, and the shared Guardian reader behind it."""

from __future__ import annotations

import dataclasses
import io
import json
import re
import shutil
import tarfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from failbench_hf import sources
from failbench_hf.builder.rules import rule_for
from failbench_hf.builder.sampling import apply_rule
from failbench_hf.fixtures._common import png
from failbench_hf.media import read_index_pattern
from failbench_hf.sources import SourceFormatError
from failbench_hf.sources._guardian import compose_instruction, parse_frames, strip_to_records

from . import _support as support

NAME = "ur5fail"

full_root = support.tree_fixture(NAME, "full")
full_pool = support.pool_fixture(NAME)
mini_tree = support.tree_fixture(NAME, "mini")
mini_root = support.copy_fixture(NAME, "mini_tree")


def _index(ref) -> int:
    return read_index_pattern(np.asarray(Image.open(io.BytesIO(ref.read_bytes())).convert("RGB")))


def _number(member: str) -> int:
    return int(re.search(r"/(\d+)_img_viewpoint_", member)[1])


def test_mini_pool_labels_views_and_list_order(mini_root):
    pool = support.read_pool(NAME, mini_root)
    assert Counter(c.label for c in pool) == {0: 2, 1: 2}
    support.assert_views_match_registry(NAME, pool)
    layouts = Counter(tuple((v.name, v.role, v.camera) for v in c.views) for c in pool)
    assert set(layouts) == {
        (
            ("viewpoint_0", "fixed", "viewpoint_0"),
            ("viewpoint_1", "fixed", "viewpoint_1"),
            ("viewpoint_2", "fixed", "viewpoint_2"),
        ),
        (("left", "fixed", "viewpoint_left"), ("right", "fixed", "viewpoint_right"),
         ("wrist", "wrist", "viewpoint_wrist")),
    }  # fmt: skip
    backwards = 0
    for c in pool:
        row = support.guardian_row_of(mini_root, NAME, c)
        assert c.label == int(row["execution_reward"])
        assert c.raw_label == json.dumps(row["execution_reward"])
        assert (c.failure_type is None) == (row["failure_mode"] == "ground_truth")
        assert c.failure_type in (None, row["failure_mode"])
        assert c.robot == "UR5" and c.split == "test" and c.episode_id == str(row["episode_id"])
        for i, v in enumerate(c.views):
            # list order: image i is view i's start, image i + 3 its end; the fixture stamps
            # each frame with its position in the episode, the end one step after the start
            assert v.start_frame.describe().endswith(row["images"][i])
            assert v.end_frame.describe().endswith(row["images"][i + 3])
            assert _index(v.end_frame) == _index(v.start_frame) + 1
        starts = [_number(p) for p in row["images"][:3]]
        ends = [_number(p) for p in row["images"][3:]]
        backwards += starts[0] > ends[0]
    assert backwards, "the mini tree has an episode whose frame numbers run backwards"
    json.dumps([dict(c.attributes) for c in pool])


def test_shared_image_files_and_label_free_ids(full_pool, full_root):
    rows = support.guardian_rows(full_root, NAME)
    refs = [p for r in rows for p in r["images"]]
    assert len(set(refs)) < len(refs) * 0.7, "rows share their episode's frames"
    with tarfile.open(full_root / NAME / "records.tar.gz") as tar:
        assert len(set(refs)) < len(tar.getnames())  # some frames no row refers to
    by_images: dict[tuple, set[int]] = {}
    for r in rows:
        by_images.setdefault(tuple(r["images"]), set()).add(int(r["execution_reward"]))
    assert {0, 1} in by_images.values(), "a success and a failure show the same images"
    assert len({c.source_key for c in full_pool}) == len(rows)
    for c in full_pool:
        text = json.dumps([c.source_key, c.episode_id, c.task, dict(c.attributes)]).lower()
        assert "ground_truth" not in text and "records/" not in text
        assert c.failure_type is None or c.failure_type not in text


def test_instruction_never_leaks_evaluation_fields(full_pool, full_root):
    for c in full_pool:
        row = support.guardian_row_of(full_root, NAME, c)
        text = c.instruction.lower()
        assert text.startswith(row["task_instruction"].lower())
        assert row["detailed_subtask_name"].lower() in text
        if isinstance(row["failure_reason"], str):
            assert row["failure_reason"].lower() not in text
        assert "reason" not in text
        if c.label == 0:
            assert row["failure_mode"].replace("_", " ") not in text
            assert row["failure_mode"] not in text


def test_compose_instruction():
    assert compose_instruction("put the lemon in the box", "grasp the lemon") == (
        "put the lemon in the box. Subtask: grasp the lemon"
    )
    assert compose_instruction("Put the lemon in the box.", "put the lemon in the box") == (
        "Put the lemon in the box."
    )
    assert compose_instruction("open  the drawer", None) == "open the drawer"


def test_full_rule_counts_and_determinism(full_pool):
    assert len(full_pool) == 139 and Counter(c.label for c in full_pool) == {0: 70, 1: 69}
    support.assert_views_match_registry(NAME, full_pool)
    assert {c.views[2].role for c in full_pool} == {"fixed", "wrist"}
    rule, sel = support.select_registry_counts(NAME, full_pool, seed=0)
    # the rule is the whole pool at 139, so another seed gives the same set
    support.assert_seeded(rule, full_pool, sel, 0, 5, other_differs=False)
    assert set(support.keys(sel)) == {c.source_key for c in full_pool}


def test_rule_on_a_140_pool_drops_one_failure_by_seed(full_pool):
    extra = full_pool[[c.label for c in full_pool].index(0)]
    pool140 = full_pool + [dataclasses.replace(extra, source_key=extra.source_key + "-extra")]
    rule = rule_for(NAME)
    picks = {frozenset(c.source_key for c in apply_rule(rule, pool140, seed=s)) for s in range(6)}
    assert all(len(p) == 139 for p in picks)
    assert len(picks) > 1, "different seeds should drop different failures"


def test_shortfall_and_exclusion(full_pool):
    short = [c for c in full_pool if c.label == 1][:60] + [c for c in full_pool if c.label == 0]
    support.assert_shortfall(NAME, short, "success: wanted 69, pool has 60")
    # the pool is the selection, so an excluded sample has no replacement
    failure = next(c for c in full_pool if c.label == 0)
    support.assert_shortfall(
        NAME, full_pool, "replacements in stratum failure", exclude=[f"{NAME}/{failure.source_key}"]
    )


def test_reads_unpacked_records_and_the_ood_bundle(mini_root):
    before = {
        c.source_key: c.views[1].end_frame.read_bytes() for c in sources.read(NAME, mini_root)
    }
    src = mini_root / NAME
    # the OOD bundle keeps the split in ur5fail_test/
    bundle = src / "ur5fail_test"
    bundle.mkdir()
    for f in ("metadata_execution.jsonl", "records.tar.gz"):
        shutil.move(src / f, bundle / f)
    via_bundle = {c.source_key: c for c in sources.read(NAME, mini_root)}
    assert via_bundle.keys() == before.keys()
    # an unpacked records/ folder is read directly
    with tarfile.open(bundle / "records.tar.gz") as tar:
        tar.extractall(bundle, filter="data")
    (bundle / "records.tar.gz").unlink()
    unpacked = {c.source_key: c for c in sources.read(NAME, mini_root)}
    for k, c in unpacked.items():
        assert c.views[1].end_frame.read_bytes() == before[k]
    # a metadata path that climbs out of the split folder is refused, as is a non-file
    rows = support.read_jsonl(bundle / "metadata_execution.jsonl")
    bad = [dict(r) for r in rows]
    bad[0]["images"] = ["records/../../../etc/" + p.split("/")[-1] for p in bad[0]["images"]]
    support.write_jsonl(bundle / "metadata_execution.jsonl", bad)
    support.read_fails(NAME, mini_root, "image path .* points outside")
    bad = [dict(r) for r in rows]
    bad[0]["images"] = [
        p.replace("records/", "records/" + "y" * 300 + "/") for p in bad[0]["images"]
    ]
    support.write_jsonl(bundle / "metadata_execution.jsonl", bad)
    support.read_fails(NAME, mini_root, "image .* cannot be looked up")
    support.write_jsonl(bundle / "metadata_execution.jsonl", rows)
    target = bundle / strip_to_records(rows[0]["images"][0])
    target.unlink()
    target.mkdir()
    support.read_fails(NAME, mini_root, "is not a regular file")


def test_frame_lists_are_read_in_list_order():
    meta = Path("metadata_execution.jsonl")
    pre = "data/failure_forge/data/ur5fail_test/"
    # frame numbers running backwards: list order decides, the start half comes first
    numeric = [f"{pre}records/t+0/7/{t}_img_viewpoint_{v}.png" for t in (4, 2) for v in (0, 1, 2)]
    views = parse_frames(numeric, 3, "line 1", meta)
    assert [(v.viewpoint, v.start.split("/")[-1], v.end.split("/")[-1]) for v in views] == [
        (str(v), f"4_img_viewpoint_{v}.png", f"2_img_viewpoint_{v}.png") for v in range(3)
    ]
    assert all(v.start.startswith("records/") for v in views)
    assert strip_to_records("./records/a/b.png") == "records/a/b.png"
    named = ["records/s/9/start_img_viewpoint_front.png", "records/s/9/end_img_viewpoint_front.png"]
    assert [v.viewpoint for v in parse_frames(named, 1, "line 1", meta)] == ["front"]
    # END=START: one file as both frames
    same = parse_frames([named[0], named[0]], 1, "line 1", meta)
    assert same[0].start == same[0].end
    with pytest.raises(SourceFormatError, match=r"4 images; expected 6"):
        parse_frames(numeric[:2] + numeric[3:5], 3, "line 1", meta)
    with pytest.raises(SourceFormatError, match="each of 3 viewpoint"):
        parse_frames(numeric[:3] + numeric[3:][::-1], 3, "line 1", meta)
    with pytest.raises(SourceFormatError, match="expected a name like"):
        parse_frames(["records/a/frame_000.png"] * 2, 1, "line 1", meta)
    with pytest.raises(SourceFormatError, match="no 'records/' segment"):
        parse_frames(["images/start_img_viewpoint_0.png"] * 2, 1, "line 1", meta)
    with pytest.raises(SourceFormatError, match="is not a path"):
        parse_frames([None, 3], 1, "line 1", meta)


def test_unknown_reward_and_disagreement(mini_root):
    rows = support.guardian_rows(mini_root, NAME)
    bad = [dict(r) for r in rows]
    bad[1]["execution_reward"] = 0.5
    support.write_guardian_rows(mini_root, NAME, bad)
    support.read_fails(NAME, mini_root, r"line 2 .*unknown execution_reward value 0.5")
    bad = [dict(r) for r in rows]
    i = next(i for i, r in enumerate(rows) if r["failure_mode"] == "ground_truth")
    bad[i]["execution_reward"] = 0.0
    support.write_guardian_rows(mini_root, NAME, bad)
    support.read_fails(NAME, mini_root, "disagrees with failure_mode='ground_truth'")
    bad = [dict(r) for r in rows]
    bad[0]["execution_reward"] = "1"
    support.write_guardian_rows(mini_root, NAME, bad)
    support.read_fails(NAME, mini_root, "is not a number")


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("taskvar", None, "no taskvar"),
        ("taskvar", "t" * 300, "taskvar is 300 characters long"),
        ("episode_id", [1], "episode_id must be a string"),
        ("episode_id", True, "episode_id must be a string"),
        ("task_instruction", {"a": 1}, "task_instruction must be a string"),
        ("task_instruction", "y" * 50_000, "characters long"),
        ("detailed_subtask_name", 12, "detailed_subtask_name must be a string"),
        ("failure_mode", ["x"], "disagrees with failure_mode|failure_mode must be a string"),
        ("images", "records/a.png", "'images' must be a non-empty list"),
    ],
)
def test_mutated_values_are_errors_naming_the_line(mini_root, field, value, match):
    rows = support.guardian_rows(mini_root, NAME)
    bad = [dict(r) for r in rows]
    bad[2][field] = value
    support.write_guardian_rows(mini_root, NAME, bad)
    err = support.read_fails(NAME, mini_root, match)
    assert "line 3" in str(err)


def test_duplicate_rows_and_bad_inputs(mini_root, tmp_path, caplog):
    src = mini_root / NAME
    rows = support.guardian_rows(mini_root, NAME)
    # the same sample twice is read once; the same sample with the other label is an error
    support.write_guardian_rows(mini_root, NAME, rows + [rows[0]])
    with caplog.at_level("WARNING", logger="failbench_hf.sources._guardian"):
        assert len(support.read_pool(NAME, mini_root)) == len(rows)
    assert "repeats the sample of line 1" in caplog.text
    flipped = dict(rows[0])
    success = flipped["failure_mode"] == "ground_truth"
    flipped.update(
        execution_reward=0 if success else 1, failure_mode="slip" if success else "ground_truth"
    )
    support.write_guardian_rows(mini_root, NAME, rows + [flipped])
    support.read_fails(NAME, mini_root, "same sample as line 1 .* with the other label")
    # an image the metadata points at but the tarball lacks
    bad = [dict(r) for r in rows]
    bad[0]["images"] = [p.replace("records/", "records/x") for p in bad[0]["images"]]
    support.write_guardian_rows(mini_root, NAME, bad)
    support.read_fails(NAME, mini_root, r"records\.tar\.gz: image .* is not in the tarball")
    # views that form no known camera set
    bad = [dict(r) for r in rows]
    bad[0]["images"] = [
        re.sub(r"viewpoint_\w+\.", "viewpoint_top.", p, count=1) for p in bad[0]["images"]
    ]
    support.write_guardian_rows(mini_root, NAME, bad)
    support.read_fails(NAME, mini_root, "line 1 .*viewpoint")
    # broken JSON line, duplicate key, Infinity
    (src / "metadata_execution.jsonl").write_text('{"taskvar": "x"\n')
    support.read_fails(NAME, mini_root, "line 1: not valid JSON")
    (src / "metadata_execution.jsonl").write_text('{"taskvar": "x", "taskvar": "y"}\n')
    support.read_fails(NAME, mini_root, "line 1: duplicate key 'taskvar'")
    (src / "metadata_execution.jsonl").write_text('{"execution_reward": Infinity}\n')
    support.read_fails(NAME, mini_root, "line 1: Infinity is not a number")
    support.write_guardian_rows(mini_root, NAME, rows)
    # a corrupt tarball
    (src / "records.tar.gz").write_bytes(b"not a tarball")
    support.read_fails(NAME, mini_root, r"records\.tar\.gz: cannot read the image tarball")
    (src / "records.tar.gz").unlink()
    support.read_fails(NAME, mini_root, r"records\.tar\.gz: missing images")
    # no metadata file at all
    support.guardian_metadata(mini_root, NAME).unlink()
    support.read_fails(NAME, mini_root, r"metadata_execution\.jsonl: missing metadata file")
    # empty source folder
    support.empty_source(NAME, tmp_path / "empty")


def test_media_is_read_lazily_and_tarball_extracted_once(mini_root, monkeypatch):
    import failbench_hf.sources._guardian as g

    calls = []
    real_extract = g._TarballRecords._extract

    def counting(self, names):
        calls.append(len(names))
        return real_extract(self, names)

    monkeypatch.setattr(g._TarballRecords, "_extract", counting)
    pool = support.read_pool(NAME, mini_root)
    assert calls == []
    members = set()
    for c in pool:
        for v in c.views:
            v.start_frame.read_bytes()
            v.end_frame.read_bytes()
            members |= {v.start_frame.describe(), v.end_frame.describe()}
    assert calls == [len(members)], "one pass for every image the pool refers to"
    assert len(members) < 6 * len(pool), "rows share image files"
    first = pool[0].views[0].start_frame
    name = first.describe().split("::", 1)[1]
    assert first.read_bytes() == png(name, index=_index(first))
    assert first.suffix == ".png"


def test_fixture_is_deterministic(tmp_path):
    support.assert_fixture_deterministic(NAME, tmp_path)

"""RoboMeter OOD adapter, fixture and rule: label filters, wrist copies, rig exclusion, pairs."""

from __future__ import annotations

import json
import os
import shutil
from collections import Counter
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from failbench_hf import sources
from failbench_hf.sources.robometer import MOVING_CAMERA_RIG, RBM_MIT_FOLDER

from . import _support as support

NAME = "robometer"

mini_root = support.tree_fixture(NAME, "mini")
full_root = support.tree_fixture(NAME, "full")
mini_copy = support.copy_fixture(NAME, "mini_root")


def _table(root: Path, folder: str) -> Path:
    return root / NAME / "train" / folder / "metadata.parquet"


def _rbm_table(root: Path) -> Path:
    (path,) = (root / NAME / RBM_MIT_FOLDER).rglob("*.parquet")
    return path


def _frames_by_id(root: Path) -> dict[str, str]:
    return {r["id"]: r["frames"] for r in pq.read_table(_rbm_table(root)).to_pylist()}


def test_mini_pool_filters(mini_root):
    pool = support.read_pool(NAME, mini_root)
    assert Counter(c.label for c in pool) == {0: 2, 1: 2}
    keys = sorted(c.source_key for c in pool)
    # MIT: the export's table is in completion order and names no camera (the real export's
    # columns); the RBM repo's frames path, joined on id, says which rows are ext.
    mit = pq.read_table(_table(mini_root, "mit_franka")).to_pylist()
    assert set(mit[0]) == {
        "file_name", "quality_label", "id", "task", "data_source", "is_robot", "partial_success"
    }  # fmt: skip
    frames = _frames_by_id(mini_root)
    ext = sorted(
        f"mit_franka/{r['file_name']}"
        for r in mit
        if frames[r["id"]].endswith("_ext.mp4") and r["quality_label"] != "suboptimal"
    )
    is_ext = [frames[r["id"]].endswith("_ext.mp4") for r in mit[::2]]
    assert is_ext != [True] * (len(mit) // 2)
    assert keys == sorted(ext + ["usc_koch/video_000000.mp4", "usc_koch/video_000002.mp4"])
    assert not any(c.attributes["rig"] == MOVING_CAMERA_RIG for c in pool)
    assert not any(c.raw_label == "suboptimal" for c in pool)
    assert not any("utd_so101_wrist" in c.source_key for c in pool)


def test_task_naming_the_outcome_is_refused(mini_copy):
    # USC Koch tasks come from repo names that carry the tier (usc_koch_failure_<task>).
    def edit(rows):
        rows[0]["task"] = "failure pick up the cube"
        return rows

    support.edit_parquet(_table(mini_copy, "usc_koch"), edit)
    support.read_fails(
        NAME, mini_copy, r"usc_koch/metadata.parquet: row 0 .*'failure pick up the cube' names an"
    )


def test_file_name_outside_the_split_is_an_error(mini_copy):
    outside = mini_copy / NAME / "stray.mp4"
    outside.write_bytes(b"x")

    def edit(rows):
        rows[0]["file_name"] = "../../stray.mp4"
        return rows

    support.edit_parquet(_table(mini_copy, "usc_koch"), edit)
    support.read_fails(NAME, mini_copy, r"row 0: file_name '../../stray.mp4' points outside")


def test_symlinked_videos_keep_their_keys(mini_copy):
    # A Hub snapshot's files are symlinks into a blob store outside train/.
    blobs = mini_copy / "blobs"
    blobs.mkdir()
    video = mini_copy / NAME / "train" / "usc_koch" / "video_000000.mp4"
    (blobs / "0123abcd").write_bytes(video.read_bytes())
    video.unlink()
    video.symlink_to(blobs / "0123abcd")
    keys = {c.source_key for c in support.read_pool(NAME, mini_copy)}
    assert "usc_koch/video_000000.mp4" in keys


def test_both_success_spellings(mini_copy):
    def edit(rows):
        for r in rows:
            if r["quality_label"] == "success":
                r["quality_label"] = "successful"
        return rows

    support.edit_parquet(_table(mini_copy, "usc_koch"), edit, keep_schema=False)
    pool = {c.source_key: c for c in sources.read(NAME, mini_copy)}
    assert pool["usc_koch/video_000002.mp4"].label == 1
    assert pool["usc_koch/video_000002.mp4"].raw_label == "successful"


def test_views_and_instruction(mini_root):
    pool = support.read_pool(NAME, mini_root)
    support.assert_views_match_registry(NAME, pool)
    support.assert_instruction_clean(pool, ("success", "fail", "suboptimal"))
    for c in pool:
        assert c.views[0].video.read_bytes()[4:8] == b"ftyp"
        assert c.instruction == c.task


def test_mit_rows_without_the_rbm_repo_are_an_error_not_a_guess(mini_copy):
    # The export's video_*.mp4 names and its unordered rows cannot tell ext from wrist.
    shutil.rmtree(mini_copy / NAME / RBM_MIT_FOLDER)
    msg = str(support.read_fails(NAME, mini_copy))
    assert "6 of 6 MIT Franka rows" in msg and "carry no camera" in msg
    assert "imap_unordered" in msg and "jesbu1/rfm_new_mit_franka_rfm" in msg
    assert "download it there" in msg


def test_mit_ids_missing_from_the_rbm_repo_are_an_error(mini_copy):
    def edit(rows):
        return rows[1:]

    support.edit_parquet(_rbm_table(mini_copy), edit)
    msg = str(support.read_fails(NAME, mini_copy))
    assert "1 of 6 MIT Franka rows" in msg and "ids are not in rfm_new_mit_franka_rfm/" in msg


def test_a_camera_path_kept_in_the_export_is_read_from_the_row(mini_copy):
    frames = _frames_by_id(mini_copy)
    shutil.rmtree(mini_copy / NAME / RBM_MIT_FOLDER)

    def edit(rows):
        for r in rows:
            r["frames"] = frames[r["id"]]
        return rows

    support.edit_parquet(_table(mini_copy, "mit_franka"), edit, keep_schema=False)
    assert Counter(c.label for c in support.read_pool(NAME, mini_copy)) == {0: 2, 1: 2}


def test_mit_ext_and_wrist_of_one_trajectory_must_agree(mini_copy):
    frames = _frames_by_id(mini_copy)

    def edit(rows):
        wrist = next(r for r in rows if frames[r["id"]].endswith("_wrist.mp4"))
        wrist["task"] = "a different task"
        return rows

    support.edit_parquet(_table(mini_copy, "mit_franka"), edit, keep_schema=False)
    support.read_fails(NAME, mini_copy, r"rows \d+ and \d+ \(episodes .*differ in task")


def test_a_file_name_too_long_for_the_file_system_is_an_error(mini_copy):
    def edit(rows):
        rows[0]["file_name"] = "v" * 300 + ".mp4"
        return rows

    support.edit_parquet(_table(mini_copy, "usc_koch"), edit)
    support.read_fails(NAME, mini_copy, r"cannot stat video file of row 0 .*File name too long")


def test_a_fifo_clip_is_refused(mini_copy):
    video = mini_copy / NAME / "train/usc_koch/video_000000.mp4"
    video.unlink()
    os.mkfifo(video)
    support.read_fails(NAME, mini_copy, r"video_000000.mp4: video file of row 0 .* not a regular")


def test_indexed_layout_gives_the_same_pool(mini_root, mini_copy):
    train = mini_copy / NAME / "train"
    rows = []
    for folder in sorted(p for p in train.iterdir() if p.is_dir()):
        for r in pq.read_table(folder / "metadata.parquet").to_pylist():
            r["file_name"] = f"{folder.name}/{r['file_name']}"
            r["data_source"] = folder.name  # the indexed export's short source names
            rows.append(r)
        (folder / "metadata.parquet").unlink()
    pq.write_table(pa.Table.from_pylist(rows), train / "index.parquet")
    meta = mini_copy / NAME / "meta"
    meta.mkdir()
    info = {
        "dataset_name": "rbm-1m-ood-eval",
        "splits": {"train": f"0:{len(rows)}"},
        "video_path": "{split}/{file_name}",
        "metadata_path": "train/index.parquet",
    }
    (meta / "info.json").write_text(json.dumps(info))
    got = {(c.source_key, c.label) for c in sources.read(NAME, mini_copy)}
    want = {(c.source_key, c.label) for c in sources.read(NAME, mini_root)}
    assert got == want
    info["video_path"] = "videos/{file_name}"
    (meta / "info.json").write_text(json.dumps(info))
    support.read_fails(NAME, mini_copy, "info.json: video_path 'videos/")
    info["video_path"] = "{split}/{file_name}"
    info["metadata_path"] = "train/missing.parquet"
    (meta / "info.json").write_text(json.dumps(info))
    support.read_fails(NAME, mini_copy, "missing.parquet: missing metadata file")


def test_full_rule_gives_matched_pairs(full_root):
    pool = support.read_pool(NAME, full_root)
    assert len(pool) == 150
    rule, chosen = support.select_registry_counts(NAME, pool, seed=0)
    cells = Counter((c.attributes["rig"], c.task, c.label) for c in chosen)
    for (rig, task, label), n in cells.items():
        assert cells[(rig, task, 1 - label)] == n  # every failure has a success in its cell
    assert set(cells.values()) == {4}  # 60 pairs over 15 cells
    support.assert_seeded(rule, pool, chosen, 0, 2)


def test_shortfall_on_small_pool(mini_root):
    pool = support.read_pool(NAME, mini_root)
    support.assert_shortfall(NAME, pool, "pairs matched within rig and task: wanted 60")


def test_unknown_quality_label(mini_copy):
    def edit(rows):
        rows[1]["quality_label"] = "great"
        return rows

    support.edit_parquet(_table(mini_copy, "usc_koch"), edit, keep_schema=False)
    msg = str(support.read_fails(NAME, mini_copy))
    assert "usc_koch/metadata.parquet" in msg
    assert "video_000001.mp4" in msg and "'great'" in msg


def test_missing_metadata_and_video(mini_copy):
    (mini_copy / NAME / "train/usc_koch/video_000002.mp4").unlink()
    support.read_fails(NAME, mini_copy, "video_000002.mp4: missing video file of row 2")
    _table(mini_copy, "usc_koch").unlink()
    support.read_fails(NAME, mini_copy, "usc_koch/metadata.parquet: missing metadata file")


def test_unknown_source_folder(mini_copy):
    (mini_copy / NAME / "train/new_lab_rig").mkdir()
    support.read_fails(NAME, mini_copy, "new_lab_rig: unknown source folder 'new_lab_rig'")


def test_empty_and_wrong_folders(tmp_path):
    folder = support.empty_source(NAME, tmp_path)
    (folder / "notes.txt").write_text("x")
    support.read_fails(NAME, tmp_path, "expected train/<source>/metadata.parquet")


def test_fixture_is_deterministic(tmp_path):
    support.assert_fixture_deterministic(NAME, tmp_path)

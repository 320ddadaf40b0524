"""REFLECT / RoboFail (real) adapter, fixture and sampling rule."""

from __future__ import annotations

import json
import re
import shutil
import zipfile
from pathlib import Path

import pytest

from failbench_hf import sources
from failbench_hf.media import read_index_pattern, sample_video
from failbench_hf.sources import FileMedia, SourceFormatError
from failbench_hf.sources.reflect import FPS, RAW_LABEL
from failbench_hf.subsets import SUBSETS

from . import _support as support

NAME = "reflect"
SPEC = SUBSETS[NAME]

full_root = support.tree_fixture(NAME, "full")
full_pool = support.pool_fixture(NAME)
mini_tree = support.tree_fixture(NAME, "mini")
mini_root = support.copy_fixture(NAME, "mini_tree")


def _tasks(root: Path) -> dict:
    return json.loads((root / NAME / "tasks_real_world.json").read_text())


def _save_tasks(root: Path, tasks: dict) -> None:
    (root / NAME / "tasks_real_world.json").write_text(json.dumps(tasks))


def _unzip(root: Path) -> Path:
    src = root / NAME
    with zipfile.ZipFile(src / "real_data.zip") as zf:
        zf.extractall(src)
    (src / "real_data.zip").unlink()
    return src / "real_data"


def _rezip(root: Path, edit) -> None:
    """Rewrite real_data.zip with ``edit(name, data)`` -> data, or None to drop the member."""
    path = root / NAME / "real_data.zip"
    with zipfile.ZipFile(path) as zf:
        members = [(i.filename, zf.read(i)) for i in zf.infolist()]
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members:
            new = edit(name, data)
            if new is not None:
                zf.writestr(name, new)


def _set_in_zarray(field: str, value):
    """A ``_rezip`` edit setting ``field`` of the colour array's .zarray metadata to ``value``."""

    def edit(name, data):
        if name.endswith("color/.zarray"):
            return json.dumps({**json.loads(data), field: value})
        return data

    return edit


def test_mini_pool(mini_root):
    pool = support.read_pool(NAME, mini_root)
    tasks = _tasks(mini_root)
    assert len(pool) == 3 and {c.label for c in pool} == {0}
    by_folder = {e["general_folder_name"]: (k, e) for k, e in tasks.items()}
    for c in pool:
        key, entry = by_folder[c.source_key]
        assert c.raw_label == RAW_LABEL and c.failure_type is None
        assert c.instruction == entry["name"] and c.task == entry["name"]
        assert c.attributes["explanation"] == entry["gt_failure_reason"]
        assert c.attributes["task_key"] == key
        assert c.attributes["event_time"] == [entry["gt_failure_step"]]
        for text in (entry["gt_failure_reason"], entry["gt_failure_step"], "EXPLAIN"):
            assert text not in c.instruction
        json.dumps(dict(c.attributes))
    # the three episode forms the authors' and others' readers use
    assert {c.attributes["color_layout"] for c in pool} == {
        "chunks:videos/0/0/color",
        "chunks:videos/color",
        "mp4",
    }
    support.assert_views_match_registry(NAME, pool)


def test_every_form_becomes_a_video_in_order(mini_root):
    for c in sources.read(NAME, mini_root):
        data = c.views[0].video.read_bytes()
        got = sample_video(data, num_frames=8)
        assert got.n_frames == 8, c.attributes["color_layout"]
        assert [read_index_pattern(f) for f in got.frames] == list(range(8))
        if c.attributes["color_layout"] != "mp4":
            assert abs(got.fps - FPS) < 1e-6


def test_unpacked_folder_and_missing_forms(mini_root):
    zipped = {c.source_key: c.views[0].video.read_bytes() for c in sources.read(NAME, mini_root)}
    real = _unzip(mini_root)
    unpacked = {c.source_key: c for c in sources.read(NAME, mini_root)}
    assert {k: c.views[0].video.read_bytes() for k, c in unpacked.items()} == zipped
    mp4 = next(k for k, c in unpacked.items() if c.attributes["color_layout"] == "mp4")
    assert isinstance(unpacked[mp4].views[0].video, FileMedia)
    # the nested form wins over the flat one when an episode has both
    nested = next(k for k, c in unpacked.items() if "0/0" in c.attributes["color_layout"])
    shutil.copytree(real / nested / "videos/0/0/color", real / nested / "videos/color")
    again = {c.source_key: c for c in sources.read(NAME, mini_root)}
    assert again[nested].attributes["color_layout"] == "chunks:videos/0/0/color"
    shutil.rmtree(real / nested / "videos")
    support.read_fails(NAME, mini_root, r"expected the RGB camera as frame chunks in videos/0/0")
    (real / nested / "videos").mkdir()
    (real / nested / "videos" / "color.mp4").mkdir()
    support.read_fails(NAME, mini_root, r"color.mp4: video is not a regular file")


def test_full_rule(full_pool):
    assert len(full_pool) == 30 and {c.label for c in full_pool} == {0}
    assert len({c.attributes["color_layout"] for c in full_pool}) == 3
    support.assert_views_match_registry(NAME, full_pool)
    rule, sel = support.select_registry_counts(NAME, full_pool, seed=0)
    assert len(sel) == SPEC.n == 30 and {c.label for c in sel} == {0}
    # The rule takes the whole pool, so another seed gives the same selection.
    support.assert_seeded(rule, full_pool, sel, 0, 3, other_differs=False)
    support.assert_shortfall(NAME, full_pool[1:], "failure: wanted 30, pool has 29")
    support.assert_shortfall(
        NAME, full_pool, "replacements in stratum failure", exclude=[full_pool[0].source_key]
    )


def test_task_list_errors(mini_root, tmp_path):
    tasks = _tasks(mini_root)
    broken = json.loads(json.dumps(tasks))
    del broken["Task 2"]["gt_failure_reason"]
    _save_tasks(mini_root, broken)
    support.read_fails(NAME, mini_root, "entry 'Task 2': no gt_failure_reason")
    broken = json.loads(json.dumps(tasks))
    broken["Task 3"]["general_folder_name"] = "noSuchEpisode7"
    _save_tasks(mini_root, broken)
    support.read_fails(NAME, mini_root, "noSuchEpisode7: no episode folder for")
    broken = json.loads(json.dumps(tasks))
    broken["Task 3"]["general_folder_name"] = broken["Task 1"]["general_folder_name"]
    _save_tasks(mini_root, broken)
    support.read_fails(NAME, mini_root, "also used by 'Task 1'")
    for folder, match in (
        ("/etc", "general_folder_name '/etc' is absolute"),
        ("../../outside", "points outside"),
        ("x/..", "names no episode folder"),
        (["makeCoffee1"], "general_folder_name must be a string"),
    ):
        broken = json.loads(json.dumps(tasks))
        broken["Task 3"]["general_folder_name"] = folder
        _save_tasks(mini_root, broken)
        support.read_fails(NAME, mini_root, match)
    for field, value, match in (
        ("name", 5, "name must be a string"),
        ("name", "n" * 10_000, "characters long"),
        ("gt_failure_reason", {"x": 1}, "gt_failure_reason must be a string"),
        ("gt_failure_step", [{"a": 1}], "gt_failure_step must be a string"),
        ("actions", ["\x00"], "control characters"),
    ):
        broken = json.loads(json.dumps(tasks))
        broken["Task 1"][field] = value
        _save_tasks(mini_root, broken)
        support.read_fails(NAME, mini_root, match)
    # a repeated "Task N" key would silently drop an episode
    text = json.dumps(tasks, indent=1)
    dup = text.replace('"Task 2"', '"Task 1"')
    (mini_root / NAME / "tasks_real_world.json").write_text(dup)
    support.read_fails(NAME, mini_root, "duplicate key 'Task 1'")
    (mini_root / NAME / "tasks_real_world.json").write_text("[")
    support.read_fails(NAME, mini_root, "not valid JSON")
    (mini_root / NAME / "tasks_real_world.json").unlink()
    support.read_fails(NAME, mini_root, r"tasks_real_world\.json: missing metadata file")
    support.empty_source(NAME, tmp_path / "empty")


def test_archive_errors(mini_root):
    src = mini_root / NAME
    good = (src / "real_data.zip").read_bytes()
    (src / "real_data.zip").write_bytes(b"PK not really")
    support.read_fails(NAME, mini_root, "not a readable zip")
    (src / "real_data.zip").unlink()
    support.read_fails(NAME, mini_root, "missing the real-robot data")
    (src / "real_data.zip").write_bytes(good)

    _rezip(mini_root, _set_in_zarray("chunks", [4, 32, 32, 3]))
    support.read_fails(NAME, mini_root, "chunked one frame per chunk")
    (src / "real_data.zip").write_bytes(good)

    _rezip(mini_root, _set_in_zarray("compressor", {"id": "blosc", "cname": "zstd"}))
    support.read_fails(NAME, mini_root, "unknown zarr compressor 'blosc'")
    (src / "real_data.zip").write_bytes(good)

    _rezip(mini_root, _set_in_zarray("shape", [8, 32, 1e308, 3]))
    support.read_fails(NAME, mini_root, "expected a uint8 array")
    (src / "real_data.zip").write_bytes(good)


def _corrupt_member(path: Path, suffix: str) -> str:
    """Flip one byte of a stored member's data (its CRC no longer matches); return its name."""
    with zipfile.ZipFile(path) as zf:
        info = next(i for i in zf.infolist() if i.filename.endswith(suffix))
    data = bytearray(path.read_bytes())
    header = info.header_offset
    name_len, extra_len = (
        int.from_bytes(data[header + 26 : header + 28], "little"),
        int.from_bytes(data[header + 28 : header + 30], "little"),
    )
    at = header + 30 + name_len + extra_len + info.compress_size // 2
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))
    return info.filename


def test_bad_crc_is_an_error_naming_the_member(mini_root):
    zpath = mini_root / NAME / "real_data.zip"
    good = zpath.read_bytes()
    member = _corrupt_member(zpath, "makeCoffee1/videos/0/0/color/.zarray")
    support.read_fails(NAME, mini_root, rf"{re.escape(member)}: damaged zip member .*CRC")
    zpath.write_bytes(good)
    member = _corrupt_member(zpath, "makeCoffee1/videos/0/0/color/4.0.0.0")
    pool = {c.source_key: c for c in sources.read(NAME, mini_root)}
    with pytest.raises(SourceFormatError, match=rf"{re.escape(member)}: damaged zip member"):
        pool["makeCoffee1"].views[0].video.read_bytes()


def test_frame_chunk_errors(mini_root):
    src = mini_root / NAME
    good = (src / "real_data.zip").read_bytes()
    # with a .zarray every frame it announces must be there
    _rezip(
        mini_root, lambda n, d: None if n.endswith("makeCoffee1/videos/0/0/color/3.0.0.0") else d
    )
    support.read_fails(NAME, mini_root, r"color/3\.0\.0\.0: missing frame 3 of 8")
    (src / "real_data.zip").write_bytes(good)
    # without one, the chunk files must run 0 .. T-1
    _rezip(
        mini_root,
        lambda n, d: (
            None if n.endswith(("putAppleBowl1/videos/color/2.0.0.0", "color/.zarray")) else d
        ),
    )
    support.read_fails(NAME, mini_root, r"putAppleBowl1/videos/color/2\.0\.0\.0: missing frame 2")
    (src / "real_data.zip").write_bytes(good)
    _rezip(
        mini_root,
        lambda n, d: b"garbage" if n.endswith("makeCoffee1/videos/0/0/color/2.0.0.0") else d,
    )
    pool = {c.source_key: c for c in sources.read(NAME, mini_root)}
    with pytest.raises(
        SourceFormatError, match=r"color/2\.0\.0\.0: frame chunk is not a decodable"
    ):
        pool["makeCoffee1"].views[0].video.read_bytes()


def test_fixture_is_deterministic(tmp_path):
    support.assert_fixture_deterministic(NAME, tmp_path)


def test_a_folder_name_over_the_file_system_limit_is_an_error(mini_root):
    _unzip(mini_root)
    tasks = _tasks(mini_root)
    tasks["Task 2"]["general_folder_name"] = "é" * 200  # 400 bytes: ENAMETOOLONG on lookup
    _save_tasks(mini_root, tasks)
    support.read_fails(NAME, mini_root, "episode folder .* cannot be looked up")

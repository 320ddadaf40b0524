"""Builder pieces on hand-made candidates: rows and media checks, manifest, exclusions, overlap,
the registry check. These need no source adapter; the full pipeline is in test_build_full.py."""

from __future__ import annotations

import io
import json
import re
import threading
import time
import uuid
from collections import Counter
from pathlib import Path

import pytest
from PIL import Image

from failbench_hf.builder import pipeline as builder
from failbench_hf.builder.manifest import (
    Manifest,
    ManifestEntry,
    ManifestError,
    load_manifest,
    read_exclude_file,
)
from failbench_hf.builder.pipeline import BuildError, BuildPlan, RegistryCountError, SubsetSelection
from failbench_hf.builder.rows import MediaCheckError, candidate_to_row, media_basename, ordered_map
from failbench_hf.fixtures._common import clip, jpg, png
from failbench_hf.schema import validate_row
from failbench_hf.sources.base import Candidate, FileMedia, LoadedMedia, View


def _video_candidate(tmp: Path, key: str, label: int = 0, data: bytes | None = None) -> Candidate:
    path = tmp / f"{key}.mp4"
    path.write_bytes(clip(f"robofac/{key}") if data is None else data)
    return Candidate(
        subset="robofac",
        source_key=key,
        instruction="put the cup on the plate",
        label=label,
        raw_label="fail" if label == 0 else "success",
        task="cup_on_plate",
        robot="so100",
        views=(View("external", "fixed", "video", camera="cam_top", video=FileMedia(path)),),
        split="test",
        episode_id=key,
        failure_type="grasp" if label == 0 else None,
        attributes={"z": 1, "a": [1, 2]},
    )


def _frames_candidate(tmp: Path, key: str, start: bytes, end: bytes, suffix: str) -> Candidate:
    (tmp / f"{key}_s{suffix}").write_bytes(start)
    (tmp / f"{key}_e{suffix}").write_bytes(end)
    return Candidate(
        subset="bdv2fail",
        source_key=key,
        instruction="open the drawer",
        label=1,
        raw_label="1",
        task="drawer",
        robot="widowx",
        views=(
            View(
                "viewpoint_0",
                "fixed",
                "frames",
                start_frame=FileMedia(tmp / f"{key}_s{suffix}"),
                end_frame=FileMedia(tmp / f"{key}_e{suffix}"),
            ),
        ),
    )


# --- rows -----------------------------------------------------------------------------------------


def test_video_candidate_becomes_a_valid_row(tmp_path):
    c = _video_candidate(tmp_path, "ep_0001")
    row = candidate_to_row(c)
    assert validate_row(row) == []
    assert row["sample_id"] == "robofac/ep_0001"
    assert row["videos"] == [
        {"bytes": clip("robofac/ep_0001"), "path": "robofac--ep_0001__external.mp4"}
    ]
    assert row["frames"] == []
    prov = row["provenance"]
    assert prov["source_dataset"] == "RoboFAC (real)"
    assert (prov["domain"], prov["failure_origin"], prov["rollout_generation"]) == (
        "real",
        "planned",
        "teleoperation",
    )
    assert (prov["failure_type"], prov["raw_label"], prov["source_split"]) == (
        "grasp",
        "fail",
        "test",
    )
    # extra: the attributes plus the source's camera names, as JSON with sorted keys
    assert prov["extra"] == '{"a": [1, 2], "source_cameras": {"external": "cam_top"}, "z": 1}'


def test_frame_candidate_gets_start_and_end_images_with_real_format(tmp_path):
    c = _frames_candidate(tmp_path, "t1", png("k", 0), jpg("k", 5), ".bin")
    row = candidate_to_row(c)
    assert validate_row(row) == []
    assert [(f["view"], f["position"], f["image"]["path"]) for f in row["frames"]] == [
        ("viewpoint_0", "start", "bdv2fail--t1__viewpoint_0_start.png"),
        ("viewpoint_0", "end", "bdv2fail--t1__viewpoint_0_end.jpg"),
    ]
    assert Image.open(io.BytesIO(row["frames"][1]["image"]["bytes"])).size == (32, 32)


def test_truncated_video_names_sample_view_and_file(tmp_path):
    good = clip("robofac/bad")
    c = _video_candidate(tmp_path, "bad", data=good[: len(good) // 2])
    with pytest.raises(MediaCheckError) as exc:
        candidate_to_row(c)
    msg = str(exc.value)
    assert "robofac/bad" in msg and "'external'" in msg and str(tmp_path / "bad.mp4") in msg


def test_garbage_video_and_missing_video_are_caught(tmp_path):
    c = _video_candidate(tmp_path, "junk", data=b"not a video at all" * 10)
    with pytest.raises(MediaCheckError, match="robofac/junk"):
        candidate_to_row(c)
    c = _video_candidate(tmp_path, "gone")
    (tmp_path / "gone.mp4").unlink()
    with pytest.raises(MediaCheckError, match=r"robofac/gone.*cannot read media"):
        candidate_to_row(c)


@pytest.mark.parametrize("kind", ["png", "jpg"])
def test_truncated_image_is_caught(tmp_path, kind):
    data = png("k", 3) if kind == "png" else jpg("k", 3)
    c = _frames_candidate(tmp_path, "t2", data, data[: len(data) // 2], f".{kind}")
    with pytest.raises(MediaCheckError) as exc:
        candidate_to_row(c)
    assert "bdv2fail/t2" in str(exc.value) and "end frame" in str(exc.value)
    assert f"t2_e.{kind}" in str(exc.value)


def test_loaded_media_error_names_sample(tmp_path):
    def boom() -> bytes:
        raise OSError("member missing from archive")

    c = _video_candidate(tmp_path, "z")
    v = c.views[0]
    broken = Candidate(
        **{
            **c.__dict__,
            "views": (View(v.name, v.role, v.media, video=LoadedMedia(boom, "archive.zip:z.mp4")),),
        }
    )
    with pytest.raises(MediaCheckError, match=r"robofac/z.*archive\.zip:z\.mp4.*member missing"):
        candidate_to_row(broken)


def test_any_loader_failure_names_sample(tmp_path):
    import zipfile

    zpath = tmp_path / "clips.zip"
    with zipfile.ZipFile(zpath, "w") as z:
        z.writestr("other.mp4", b"x")

    def member() -> bytes:
        with zipfile.ZipFile(zpath) as z:
            return z.read("ep.mp4")

    c = _video_candidate(tmp_path, "m")
    v = c.views[0]
    ref = LoadedMedia(member, "clips.zip:ep.mp4")
    broken = Candidate(**{**c.__dict__, "views": (View(v.name, v.role, v.media, video=ref),)})
    with pytest.raises(MediaCheckError, match=r"robofac/m.*clips\.zip:ep\.mp4.*KeyError"):
        candidate_to_row(broken)


def test_media_basename_is_safe_and_unique():
    assert media_basename("a/x", "v", "end") == "a--x__v_end"  # safe ids stay readable
    lossy = media_basename("a/b c/d", "wrist")
    assert lossy.startswith("a--b_c_d-") and lossy.endswith("__wrist")
    # roboreward ids that differ only where sanitising loses the difference
    ids = [
        "roboreward/droid/c.mp4#put the cup away.",
        "roboreward/droid/c.mp4#put the cup away!",
        "roboreward/droid/c.mp4#put the cup_away.",
        "roboreward/droid/c.mp4#" + "x" * 300,
        "roboreward/droid/c.mp4#" + "x" * 301,
    ]
    names = [media_basename(i, "external") for i in ids]
    assert len(set(names)) == len(names)
    assert all(len(n) < 160 and re.fullmatch(r"[A-Za-z0-9._-]+", n) for n in names)
    assert names == [media_basename(i, "external") for i in ids]  # stable


def test_ordered_map_keeps_order_bounds_window_and_raises_in_order():
    in_flight = 0
    peak = 0
    lock = threading.Lock()

    def work(i):
        nonlocal in_flight, peak
        with lock:
            in_flight += 1
            peak = max(peak, in_flight)
        time.sleep(0.002 * (i % 3))
        with lock:
            in_flight -= 1
        if i == 7:
            raise ValueError("seven")
        return i * i

    got = []
    with pytest.raises(ValueError, match="seven"):
        for v in ordered_map(work, range(20), workers=2, window=3):
            got.append(v)
    assert got == [i * i for i in range(7)]
    assert peak <= 2
    assert list(ordered_map(lambda i: -i, range(50), workers=2, window=4)) == [
        -i for i in range(50)
    ]


# --- manifest and exclusions ---------------------------------------------------------------------


def _manifest() -> Manifest:
    return Manifest(
        seed=3,
        subsets=("rh20t", "reflect"),
        entries=(
            ManifestEntry("reflect", "b", 0, "s1"),
            ManifestEntry("rh20t", "z", 1, "t|1"),
            ManifestEntry("rh20t", "a", 0, "t|0"),
        ),
        exclude=("rh20t/q",),
        overlap_dropped={"roboarena": 2},
    )


def test_manifest_round_trip_and_canonical_order(tmp_path):
    m = _manifest()
    path = m.write(tmp_path / "m.jsonl")
    lines = path.read_text().splitlines()
    head = json.loads(lines[0])
    assert head["seed"] == 3 and head["n"] == 3 and head["failbench_manifest"] == 1
    # registry order (rh20t before reflect), then source_key
    assert [json.loads(x)["sample_id"] for x in lines[1:]] == ["rh20t/a", "rh20t/z", "reflect/b"]
    back = load_manifest(path)
    assert back.dumps() == m.dumps() and back.sha256() == m.sha256()
    assert path.stat().st_mode & 0o777 == 0o644


def test_manifest_errors_name_file_and_line(tmp_path):
    path = _manifest().write(tmp_path / "m.jsonl")
    lines = path.read_text().splitlines()
    (tmp_path / "trunc.jsonl").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(ManifestError, match=r"trunc\.jsonl.*n=3 but 2.*truncated"):
        load_manifest(tmp_path / "trunc.jsonl")
    (tmp_path / "bad.jsonl").write_text(lines[0] + "\n{oops\n")
    with pytest.raises(ManifestError, match=r"bad\.jsonl:2: not a JSON line"):
        load_manifest(tmp_path / "bad.jsonl")
    bad_label = json.loads(lines[1]) | {"label": 2}
    (tmp_path / "lab.jsonl").write_text(lines[0] + "\n" + json.dumps(bad_label) + "\n")
    with pytest.raises(ManifestError, match=r"lab\.jsonl:2: label must be 0 or 1"):
        load_manifest(tmp_path / "lab.jsonl")
    (tmp_path / "other.jsonl").write_text('{"hello": 1}\n')
    with pytest.raises(ManifestError, match="not a FailBench manifest"):
        load_manifest(tmp_path / "other.jsonl")
    with pytest.raises(ManifestError, match="cannot read"):
        load_manifest(tmp_path / "absent.jsonl")


def test_exclude_file_parsing(tmp_path):
    f = tmp_path / "rej.txt"
    f.write_text("# reviewer: A\nrh20t/task_1   # blurry\n\n  phail/x_y  \n")
    assert read_exclude_file(f) == ["rh20t/task_1", "phail/x_y"]
    # roboreward keys are <file_name>#<task>: a '#' inside an id is not a comment.
    f.write_text("roboreward/droid/clip_1.mp4#put the cup away  # wrong camera\n")
    assert read_exclude_file(f) == ["roboreward/droid/clip_1.mp4#put the cup away"]
    f.write_text("rh20t/ok\nnot-a-sample\n")
    with pytest.raises(ManifestError, match=r"rej\.txt:2: 'not-a-sample'"):
        read_exclude_file(f)
    f.write_text("nosuchsubset/k\n")
    with pytest.raises(ManifestError, match=r"rej\.txt:1"):
        read_exclude_file(f)


# --- overlap and registry check --------------------------------------------------------------------


SESSIONS = [str(uuid.UUID(int=i + 1)) for i in range(5)]


def _arena(i: int, letter: str = "A", session: str | None = None) -> Candidate:
    ref = LoadedMedia(lambda: b"x", f"roboarena:{i}")
    return Candidate(
        subset="roboarena",
        source_key=f"{SESSIONS[i] if session is None else session}/{letter}",
        instruction="wipe the table",
        label=0,
        raw_label="0",
        task="wipe",
        robot="droid",
        views=(
            View("external", "fixed", "video", video=ref),
            View("wrist", "wrist", "video", video=ref),
        ),
        attributes={"session": SESSIONS[i] if session is None else session, "letter": letter},
    )


def _reward_tree(root: Path, names: list[tuple[str, int]]) -> None:
    test = root / "roboreward" / "test"
    test.mkdir(parents=True)
    lines = [json.dumps({"file_name": n, "task": "wipe", "reward": r}) for n, r in names]
    (test / "metadata.jsonl").write_text("\n".join(lines) + "\n")


def test_overlap_joins_on_session_uuid_and_policy_letter(tmp_path):
    # RoboReward ships one camera per clip, re-encoded: only the names can join the two sources.
    _reward_tree(
        tmp_path,
        [
            (f"robo_arena/{SESSIONS[1]}_A_wrist.mp4", 5),
            (f"robo_arena/{SESSIONS[1].upper()}_A_left.mp4", 5),  # the same episode again
            (f"robo_arena/{SESSIONS[3]}_B_right.mp4", 1),  # score 1: not a candidate, still shipped
            (f"robo_arena/{SESSIONS[4]}_B_left.mp4", 3),  # letter B of session 4 only
            ("droid/droid_originalsplit_train_index_3.mp4", 5),
        ],
    )
    arena = [_arena(0), _arena(1), _arena(2), _arena(3, "B"), _arena(4, "A")]
    pools = {"roboarena": list(arena)}
    assert builder.drop_overlap(pools, tmp_path) == {"roboarena": 2}
    assert [c.source_key for c in pools["roboarena"]] == [
        f"{SESSIONS[0]}/A",
        f"{SESSIONS[2]}/A",
        f"{SESSIONS[4]}/A",
    ]


def test_overlap_rule_that_cannot_be_applied_fails_the_build(tmp_path):
    # no roboreward release: building roboarena alone still needs it
    with pytest.raises(BuildError, match=r"needs the 'roboreward' release.*no folder"):
        builder.drop_overlap({"roboarena": [_arena(0)]}, tmp_path)
    # a release without any RoboArena clip is not the one the paper's rule was written for
    _reward_tree(tmp_path, [("droid/droid_originalsplit_train_index_3.mp4", 5)])
    with pytest.raises(BuildError, match=r"no robo_arena/ clip at all"):
        builder.drop_overlap({"roboarena": [_arena(0)]}, tmp_path)
    # a roboarena session that is not a uuid cannot be joined
    meta = tmp_path / "roboreward" / "test" / "metadata.jsonl"
    meta.write_text(
        json.dumps({"file_name": f"robo_arena/{SESSIONS[1]}_A_left.mp4", "task": "t", "reward": 5})
    )
    with pytest.raises(BuildError, match=r"session 'session0001'.*cannot be applied"):
        builder.drop_overlap({"roboarena": [_arena(0, session="session0001")]}, tmp_path)
    # a RoboArena clip name without camera / letter cannot be joined either
    meta.write_text(
        json.dumps({"file_name": "robo_arena/session0001_A.mp4", "task": "t", "reward": 5})
    )
    with pytest.raises(BuildError, match=r"cannot read the 'roboreward' release.*<session uuid>"):
        builder.drop_overlap({"roboarena": [_arena(0)]}, tmp_path)


def test_exclusions_other_subsets_pass_typos_fail():
    keys = {"rh20t": {"task_1", "task_2"}}
    # another subset's review rejections are not this build's business
    assert builder._check_exclusions(["phail/x", "rh20t/task_2"], keys) == ["rh20t/task_2"]
    for bad in ("rh20tt/task_1", "task_1", "rh20t/"):
        with pytest.raises(BuildError, match="is not a sample id"):
            builder._check_exclusions([bad], keys)
    with pytest.raises(BuildError, match="not in the candidate pool.*rh20t/task_9"):
        builder._check_exclusions(["rh20t/task_9"], keys)


def test_a_rule_refusing_its_pool_is_a_build_error_naming_the_subset(tmp_path, monkeypatch):
    from failbench_hf.builder.sampling import SamplingRule

    def refuse(pool, seed):
        raise ValueError("phail: the pool gives 31 successes, more than the frozen 13")

    rule = SamplingRule("phail", "test rule", refuse, lambda c: "s")
    (tmp_path / "phail").mkdir()
    monkeypatch.setattr(builder, "read_pool", lambda name, root: [])
    monkeypatch.setattr(builder, "sampling_rule", lambda name: rule)
    with pytest.raises(BuildError, match=r"(?s)31 successes.*pool: 0 eligible candidates under"):
        builder.plan_build(tmp_path, "phail", progress=False)


def test_registry_check_reports_gap_per_stratum(tmp_path):
    sel = [_video_candidate(tmp_path, f"k{i}", label=i % 2) for i in range(10)]
    plan = BuildPlan(
        seed=0,
        whole_pool=False,
        exclude=(),
        subsets=[
            SubsetSelection(
                name="robofac",
                pool_size=12,
                selected=sel,
                strata={c.source_key: f"label={c.label}" for c in sel},
                pool_strata=Counter({"label=0": 6, "label=1": 6}),
            )
        ],
    )
    with pytest.raises(RegistryCountError) as exc:
        builder.check_registry(plan)
    msg = str(exc.value)
    assert "robofac" in msg and "n 10 (registry 60, short by 50)" in msg
    assert "failures 5 (registry 30, short by 25)" in msg
    assert "label=0: 5 selected of 6 in pool" in msg
    assert "robofac" in builder.summary_table(plan) and "MISMATCH" in builder.summary_table(plan)


def test_sources_root_must_exist(tmp_path):
    with pytest.raises(BuildError, match="sources root is not a folder"):
        builder.plan_build(tmp_path / "nope", "rh20t", progress=False)


def test_pool_with_duplicate_keys_or_foreign_layout_is_rejected(tmp_path, monkeypatch):
    a = _video_candidate(tmp_path, "dup")
    monkeypatch.setattr(builder.sources, "read", lambda name, root: iter([a, a]))
    with pytest.raises(BuildError, match=r"robofac.*share the source key 'dup'"):
        builder.read_pool("robofac", tmp_path)
    v = a.views[0]
    wrist = Candidate(**{**a.__dict__, "views": (View("wrist", "wrist", "video", video=v.video),)})
    monkeypatch.setattr(builder.sources, "read", lambda name, root: iter([wrist]))
    with pytest.raises(BuildError, match=r"robofac/dup.*not a layout of subset 'robofac'"):
        builder.read_pool("robofac", tmp_path)

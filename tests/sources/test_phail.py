"""PhAIL adapter, fixture and sampling rule."""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

import pytest

from failbench_hf.media import probe_video
from failbench_hf.sources import SourceFormatError
from failbench_hf.sources.phail import OUTCOMES, map_outcome

from . import _support as support

NAME = "phail"

full_root = support.tree_fixture(NAME, "full")
full_pool = support.pool_fixture(NAME)
mini_tree = support.tree_fixture(NAME, "mini")
mini_root = support.copy_fixture(NAME, "mini_tree")


def _rollouts(root: Path) -> Path:
    return root / NAME / "dataset" / "rollouts"


def _episodes(root: Path) -> list[Path]:
    return sorted(_rollouts(root).glob("*/*"))


def _uid(ep: Path) -> str:
    return f"ts-{json.loads((ep / 'meta.json').read_text())['created_ts_ns']}"


def test_outcome_mapping():
    assert map_outcome("Success", "x") == (1, None)
    assert map_outcome("Ran out of time", "x") == (0, "timeout")
    assert {v[0] for k, v in OUTCOMES.items() if k != "Success"} == {0}
    assert map_outcome("Safety", "x") == (0, "safety")
    assert map_outcome("System", "x") == (0, "system")
    # The operator console offered "Stalled" through the whole v1.0 collection window.
    assert map_outcome("Stalled", "x") == (0, "stalled")
    with pytest.raises(SourceFormatError, match="unknown eval.outcome 'Aborted'"):
        map_outcome("Aborted", "ep/static.json")
    with pytest.raises(SourceFormatError, match="no eval.outcome"):
        map_outcome(None, "ep/static.json")
    with pytest.raises(SourceFormatError, match=r"unknown eval.outcome \['Success'\]"):
        map_outcome(["Success"], "ep/static.json")


def test_mini_pool_v1_meta_without_uid_edits_and_filters(mini_root):
    metas = [json.loads((p / "meta.json").read_text()) for p in _episodes(mini_root)]
    assert metas and not any("uid" in m for m in metas), "v1.0 meta.json carries no uid"
    pool = support.read_pool(NAME, mini_root)
    assert Counter(c.label for c in pool) == {0: 2, 1: 2}
    assert {c.attributes["policy"] for c in pool} == {"openpi"}
    statics = [json.loads((p / "static.json").read_text()) for p in _episodes(mini_root)]
    assert {s["model"] for s in statics} == {"openpi", "groot", "act"}
    assert sum(s["model"] == "openpi" for s in statics) == 5  # one of them is dropped
    # source keys are the uids upstream derives from created_ts_ns
    by_uid = {_uid(p): p for p in _episodes(mini_root)}
    assert all(c.source_key in by_uid and c.source_key.startswith("ts-") for c in pool)
    assert all(c.episode_id == "/".join(by_uid[c.source_key].parts[-2:]) for c in pool)
    edited = [c for c in pool if c.attributes["edited"]]
    assert len(edited) == 1
    # The edit moved the item category; the recorded task text is left as it was.
    assert edited[0].task == "Wooden spoons" and "towels" in edited[0].instruction
    stalled = next(c for c in pool if c.raw_label == "Stalled")  # dropped, then undropped
    assert stalled.failure_type == "stalled" and stalled.label == 0
    assert all(c.attributes["layout"] == "dataset/rollouts" for c in pool)


def test_views_match_registry(mini_root):
    pool = support.read_pool(NAME, mini_root)
    support.assert_views_match_registry(NAME, pool)
    for c in pool:
        assert [v.camera for v in c.views] == ["image.exterior", "image.wrist"]
        assert probe_video(c.views[1].video.read_bytes()).n_frames == 8


def test_instruction_and_ids_do_not_leak(full_pool):
    support.assert_instruction_clean(full_pool, ("fail", "success", "time", "safety", "stall"))
    for c in full_pool:
        text = json.dumps([c.source_key, c.episode_id, dict(c.attributes)]).lower()
        assert not any(w in text for w in ("success", "fail", "stall", "timeout", "safety"))


def test_full_hub_mirror_layout_rule_counts_and_determinism(full_pool, full_root):
    src = full_root / NAME
    assert {p.name for p in src.iterdir() if p.is_dir()} == {
        "inference", "human", "training", "inference_legacy", "sample", "annotations"
    }  # fmt: skip
    assert {c.attributes["layout"] for c in full_pool} == {"inference"}
    assert Counter(c.raw_label for c in full_pool)["Stalled"] == 1
    rule, sel = support.select_registry_counts(NAME, full_pool, 0)
    # The v1.0 split's ledger counts: 129 openpi rollouts, 13 Pass, 4 Safety, 112 Fail.
    assert len(full_pool) == 129
    assert Counter(c.raw_label for c in full_pool)["Safety"] == 4
    # Each category is filled to 20 samples: its successes, then failures.
    per_cat = Counter(c.task for c in sel)
    assert per_cat == dict.fromkeys(per_cat, 20) and len(per_cat) == 4
    assert Counter(c.label for c in sel) == {0: 67, 1: 13}
    scissors = [c for c in full_pool if c.attributes["edited"] and c.task == "Scissors"]
    assert scissors  # the episode whose category an edit corrected counts as Scissors
    support.assert_seeded(rule, full_pool, sel, 0, 3)
    gone = next(c for c in sel if c.task == "Towels" and c.label == 0)
    support.assert_exclusion_replaced(rule, full_pool, sel, gone)


def test_policy_is_the_server_type_else_model(mini_root):
    # v1.0's `model` is derived from inference.policy.server.type; an episode may carry either.
    eps = _episodes(mini_root)
    statics = {ep: json.loads((ep / "static.json").read_text()) for ep in eps}
    openpi = [ep for ep, s in statics.items() if s["model"] == "openpi"]
    groot = next(ep for ep, s in statics.items() if s["model"] == "groot")
    before = {c.source_key for c in support.read_pool(NAME, mini_root)}
    first = statics[openpi[0]]
    del first["model"]
    first["inference.policy.server.type"] = "openpi"
    (openpi[0] / "static.json").write_text(json.dumps(first))
    # the server type wins over a derived model that says otherwise
    statics[groot]["inference.policy.server.type"] = "openpi"
    (groot / "static.json").write_text(json.dumps(statics[groot]))
    after = {c.source_key for c in support.read_pool(NAME, mini_root)}
    assert after == before | {_uid(groot)}


def test_edit_logs_compose_per_level(full_root, tmp_path):
    # The top-level log drops the 14th success the split's own log had undropped.
    shutil.copytree(full_root / NAME, tmp_path / NAME)
    (tmp_path / NAME / "edits.jsonl").unlink()
    pool = support.read_pool(NAME, tmp_path)
    assert Counter(c.label for c in pool)[1] == 14


def test_both_layouts_give_the_same_pool(mini_root):
    before = {c.source_key: c.label for c in support.read_pool(NAME, mini_root)}
    src = mini_root / NAME
    shutil.move(src / "dataset" / "rollouts", src / "inference")
    shutil.rmtree(src / "dataset")
    after = {c.source_key: c.label for c in support.read_pool(NAME, mini_root)}
    assert after == before
    # both at once is two copies of the split
    shutil.copytree(src / "inference", src / "dataset" / "rollouts")
    support.read_fails(NAME, mini_root, "holds the inference split twice")


def test_shortfall_error(full_pool):
    no_scissors = [c for c in full_pool if c.task != "Scissors" or c.label == 1]
    support.assert_shortfall(
        NAME,
        no_scissors,
        "failures in all: wanted 67, pool has 50",
        "failure/Scissors (fills its category to 20): wanted 17, pool has 0",
    )
    fewer_successes = [c for c in full_pool if not (c.label == 1 and c.task == "Batteries")]
    support.assert_shortfall(NAME, fewer_successes, "success")


def test_bad_inputs(mini_root):
    ep = _episodes(mini_root)[0]
    static = json.loads((ep / "static.json").read_text())
    (ep / "static.json").write_text(json.dumps({**static, "eval.outcome": "Maybe"}))
    support.read_fails(NAME, mini_root, rf"{ep.name}.*unknown eval.outcome 'Maybe'")
    for bad, match in (
        ({"eval.outcome": {"a": 1}}, "unknown eval.outcome"),
        ({"task": ["x"]}, "task .* must be a string"),
        ({"task": "x" * 100_000}, "task .* characters long"),
        ({"eval.object": None}, "no eval.object"),
        ({"model": 7}, "model must be a string"),
        ({"task": "grab \ud800 it"}, "not valid Unicode"),
    ):
        (ep / "static.json").write_text(json.dumps({**static, **bad}))
        support.read_fails(NAME, mini_root, match)
    (ep / "static.json").write_text(json.dumps(static)[:-1] + ', "task": "dup"}')
    support.read_fails(NAME, mini_root, "duplicate key 'task'")
    (ep / "static.json").write_text(json.dumps(static)[:-1] + ', "eval.duration": NaN}')
    support.read_fails(NAME, mini_root, "NaN is not a number")
    (ep / "static.json").write_text(json.dumps(static))
    (ep / "image.wrist.mp4").unlink()
    support.read_fails(NAME, mini_root, r"image.wrist.mp4: missing; episode .* has")
    (ep / "image.wrist.mp4").mkdir()
    support.read_fails(NAME, mini_root, r"image.wrist.mp4: video is not a regular file")
    (ep / "static.json").unlink()
    support.read_fails(NAME, mini_root, "static.json: missing static.json")


def test_meta_json_variants(mini_root, caplog):
    rollouts = _rollouts(mini_root)
    edits = rollouts / "edits.jsonl"
    record = {"op": "set_static", "v": 1, "ep": "no-such-uid", "data": {"eval.object": "Towels"}}
    edits.write_text(edits.read_text() + json.dumps(record) + "\n")
    with caplog.at_level("WARNING", logger="failbench_hf.sources.phail"):
        support.read_pool(NAME, mini_root)
    assert "1 edit(s)" in caplog.text and "no-such-uid" in caplog.text
    meta_path = _episodes(mini_root)[0] / "meta.json"
    meta = json.loads(meta_path.read_text())
    # a uid the writer stamped (after v1.0) wins over the derived one
    meta_path.write_text(json.dumps({**meta, "uid": "a1b2c3"}))
    assert "a1b2c3" in {c.source_key for c in support.read_pool(NAME, mini_root)}
    for bad, match in (
        ({"uid": "../x"}, "uid '../x' is not a plain name"),
        ({"created_ts_ns": 10**20}, "out of range"),
        ({"created_ts_ns": 10**30}, "integer of 31 digits"),
        ({"created_ts_ns": "soon"}, "created_ts_ns must be an integer"),
        ({"created_ts_ns": 1.5e300}, "created_ts_ns must be an integer"),
    ):
        meta_path.write_text(json.dumps({**meta, **bad}))
        support.read_fails(NAME, mini_root, match)
    meta_path.write_text(json.dumps({k: v for k, v in meta.items() if k != "created_ts_ns"}))
    support.read_fails(NAME, mini_root, rf"{meta_path.parent.name}/meta.json: no uid and no")
    second = _episodes(mini_root)[1] / "meta.json"
    meta_path.write_text(second.read_text())
    support.read_fails(NAME, mini_root, "uids must be unique")


def test_bad_edit_record(mini_root):
    edits = _rollouts(mini_root) / "edits.jsonl"
    edits.write_text(json.dumps({"op": "drop", "ep": "x"}) + "\n")
    support.read_fails(NAME, mini_root, r"edits.jsonl:1.*unsupported edit record")
    edits.write_text(json.dumps({"op": "set_static", "v": 1, "ep": "x", "data": [1]}) + "\n")
    support.read_fails(NAME, mini_root, r"edits.jsonl:1.*unsupported edit record")


def test_wrong_layout_and_empty(tmp_path):
    folder = support.empty_source(NAME, tmp_path)
    (folder / "rollouts").mkdir()
    support.read_fails(NAME, tmp_path, r"dataset/rollouts/ .* or inference/.*found rollouts/")
    (folder / "sample" / "inference").mkdir(parents=True)
    support.read_fails(NAME, tmp_path, "only the mirror's 20 sample episodes")
    (folder / "inference" / "blocks").mkdir(parents=True)
    support.read_fails(NAME, tmp_path, "12-digit episode block folders .* found 'blocks'")


def test_fixture_is_deterministic(tmp_path):
    support.assert_fixture_deterministic(NAME, tmp_path)

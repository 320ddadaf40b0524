"""The whole pipeline on ``--scale full`` fixture trees: pools -> rules -> rows -> parquet.

The fixture trees are written once for this module. The tests run on every subset whose adapter,
fixture writer and sampling rule exist (``READY``); ``test_all_14_subsets_give_the_papers_2197_rows``
needs all 14 and fails, naming the missing ones, until they exist.
"""

from __future__ import annotations

import hashlib
import importlib.util
import shutil
from collections import Counter
from pathlib import Path

import datasets
import pytest

from failbench_hf import fixtures, sources
from failbench_hf.builder import pipeline as builder
from failbench_hf.builder.manifest import ManifestError, load_manifest
from failbench_hf.builder.rows import MediaCheckError
from failbench_hf.builder.rules import rule_for
from failbench_hf.builder.sampling import ShortfallError
from failbench_hf.cli import main as cli_main
from failbench_hf.sources.base import FileMedia, SourceFormatError
from failbench_hf.subsets import SUBSETS, TOTAL_FAILURE, TOTAL_N, TOTAL_SUCCESS


def _ready() -> list[str]:
    return [
        n
        for n in sources.available()
        if importlib.util.find_spec(f"failbench_hf.fixtures.{n}") is not None
        and importlib.util.find_spec(f"failbench_hf.builder.rules.{n}") is not None
        # roboarena's overlap check needs roboreward's release beside it
        and (n != "roboarena" or importlib.util.find_spec("failbench_hf.sources.roboreward"))
    ]


# Every subset: a missing adapter, fixture writer or rule fails test_every_subset_is_ready
# instead of quietly shrinking what the build tests cover.
READY = list(SUBSETS)


def test_every_subset_is_ready():
    assert _ready() == list(SUBSETS)


def _tree_digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def full_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sources_full")
    fixtures.write(root, "full", subsets=READY, progress=False)
    return root


@pytest.fixture(scope="module")
def built(full_root, tmp_path_factory) -> builder.BuildResult:
    out = tmp_path_factory.mktemp("built") / "failbench"
    return builder.build(full_root, out, subsets=READY, seed=0, workers=2, progress=False)


def test_counts_match_the_registry_per_subset(built):
    assert [s.name for s in built.plan.subsets] == READY
    for name, s in built.emitted.subsets.items():
        reg = SUBSETS[name]
        assert (s.n, s.n_failure, s.n_success) == (reg.n, reg.n_failure, reg.n_success), name
    assert built.emitted.n == sum(SUBSETS[n].n for n in READY)


def test_all_14_subsets_give_the_papers_2197_rows(built):
    missing = [n for n in SUBSETS if n not in READY]
    assert not missing, f"adapters/fixtures/rules not available yet for: {', '.join(missing)}"
    assert (
        (built.emitted.n, built.emitted.n_failure, built.emitted.n_success)
        == (
            TOTAL_N,
            TOTAL_FAILURE,
            TOTAL_SUCCESS,
        )
        == (2197, 1176, 1021)
    )
    ds = datasets.load_dataset(str(built.out_dir), "phail", split="test")
    assert len(ds) == 80 and Counter(ds["label"]) == {0: 67, 1: 13}


def test_dataset_loads_with_unique_ids_and_registry_views(built):
    ds = datasets.load_dataset(str(built.out_dir), split="test")
    assert len(ds) == built.emitted.n
    ids = ds["sample_id"]
    assert len(set(ids)) == len(ids)
    for row in ds.select_columns(["sample_id", "subset", "views", "label"]):
        assert row["sample_id"].startswith(row["subset"] + "/")
        triples = [(v["name"], v["role"], v["media"]) for v in row["views"]]
        assert SUBSETS[row["subset"]].accepts_layout(triples), row["sample_id"]
    counts = Counter(zip(ds["subset"], ds["label"], strict=True))
    for name in READY:
        assert counts[(name, 0)] == SUBSETS[name].n_failure
        assert counts[(name, 1)] == SUBSETS[name].n_success
    # one config per subset
    name = READY[0]
    one = datasets.load_dataset(str(built.out_dir), name, split="test")
    assert set(one["subset"]) == {name} and len(one) == SUBSETS[name].n
    for row in one.select(range(min(5, len(one)))):
        video_views = [v["name"] for v in row["views"] if v["media"] == "video"]
        assert len(row["videos"]) == len(video_views)
        assert all(
            v["bytes"] and v["path"].endswith((".mp4", ".webm", ".avi")) for v in row["videos"]
        )


def test_manifest_lists_the_selection(built):
    m = load_manifest(built.manifest_path)
    assert m.seed == 0 and not m.whole_pool and list(m.subsets) == READY
    assert len(m.entries) == built.emitted.n
    assert m.sha256() == built.manifest_sha256
    card = (built.out_dir / "README.md").read_text()
    assert built.manifest_sha256 in card and "--seed 0" in card


def test_rebuild_from_manifest_is_byte_identical(built, full_root, tmp_path):
    out = tmp_path / "again"
    again = builder.build(full_root, out, manifest=built.manifest_path, workers=1, progress=False)
    assert again.manifest_sha256 == built.manifest_sha256
    assert _tree_digest(out) == _tree_digest(built.out_dir)


def test_same_seed_same_selection_other_seed_differs(full_root):
    a = builder.plan_build(full_root, READY, seed=0, progress=False).manifest()
    b = builder.plan_build(full_root, READY, seed=0, progress=False).manifest()
    c = builder.plan_build(full_root, READY, seed=1, progress=False).manifest()
    assert a.dumps() == b.dumps()
    sampled = [
        n for n in READY if SUBSETS[n].n < len(list(sources.read(n, full_root)))
    ]  # subsets where the rule really chooses
    if sampled:
        assert {e.sample_id for e in a.entries} != {e.sample_id for e in c.entries}


def _subset_with_spares(root: Path) -> tuple[str, list, dict]:
    """A ready subset with selected samples whose stratum has unselected candidates left."""
    for name in READY:
        if name == "roboarena":
            continue
        plan = builder.plan_build(root, name, seed=0, progress=False).subsets[0]
        rule = rule_for(name)
        pool = builder.read_pool(name, root)
        chosen = {c.source_key for c in plan.selected}
        spare = Counter(rule.stratum(c) for c in pool if c.source_key not in chosen)
        victims = [c for c in plan.selected if spare[rule.stratum(c)] > 0]
        if len(victims) >= 2:
            return name, victims[:2], plan.strata
    pytest.fail("no subset has spare candidates in a selected stratum")


def test_exclusion_is_replaced_within_its_stratum(full_root, tmp_path):
    name, victims, strata = _subset_with_spares(full_root)
    excl = tmp_path / "rejected.txt"
    excl.write_text("# review\n" + "".join(f"{c.sample_id}  # bad\n" for c in victims))
    base = builder.plan_build(full_root, name, seed=0, progress=False).subsets[0]
    from failbench_hf.builder.manifest import read_exclude_file

    plan = builder.plan_build(
        full_root, name, seed=0, exclude=read_exclude_file(excl), progress=False
    )
    new = plan.subsets[0]
    gone = {c.source_key for c in victims}
    old_keys = {c.source_key for c in base.selected}
    new_keys = {c.source_key for c in new.selected}
    assert not (gone & new_keys)
    assert old_keys - gone <= new_keys  # nobody else moved
    added = new_keys - old_keys
    assert len(added) == len(gone)
    assert Counter(new.strata[k] for k in added) == Counter(strata[k] for k in gone)
    assert (new.n, new.n_failure, new.n_success) == (base.n, base.n_failure, base.n_success)
    assert sorted(plan.exclude) == sorted(c.sample_id for c in victims)
    # the manifest of the reviewed build rebuilds it without the exclusion file
    m = plan.manifest()
    assert sorted(m.exclude) == sorted(c.sample_id for c in victims)
    again = builder.plan_build(full_root, manifest=m, progress=False).subsets[0]
    assert {c.source_key for c in again.selected} == new_keys


def test_exclusion_of_unknown_sample_is_an_error(full_root):
    with pytest.raises(builder.BuildError, match=rf"{READY[0]}/no_such_episode"):
        builder.plan_build(
            full_root, READY[0], exclude=[f"{READY[0]}/no_such_episode"], progress=False
        )


def test_manifest_entry_missing_or_relabelled_is_named(built, full_root, tmp_path):
    text = built.manifest_path.read_text().splitlines()
    import json

    head = json.loads(text[0])
    first, second = json.loads(text[1]), json.loads(text[2])
    first["source_key"] = "ghost_episode"
    first["sample_id"] = f"{first['subset']}/ghost_episode"
    second["label"] = 1 - second["label"]
    bad = tmp_path / "bad_manifest.jsonl"
    bad.write_text(
        "\n".join([json.dumps(head), json.dumps(first), json.dumps(second), *text[3:]]) + "\n"
    )
    with pytest.raises(ManifestError) as exc:
        builder.plan_build(full_root, manifest=load_manifest(bad), progress=False)
    msg = str(exc.value)
    assert "ghost_episode: missing from the pool" in msg
    assert f"{second['sample_id']}: label changed" in msg


def test_too_small_pool_fails_with_shortfall(full_root, tmp_path):
    """A pool that cannot meet a rule fails loudly (rule or registry check), naming strata."""
    name = READY[0]
    mini = tmp_path / "mini"
    fixtures.write(mini, "mini", subsets=[name], progress=False)
    with pytest.raises((builder.BuildError, ShortfallError)) as exc:
        builder.plan_build(mini, name, progress=False)
    assert name in str(exc.value) and ("wanted" in str(exc.value) or "short by" in str(exc.value))


# --- bad input, through the CLI --------------------------------------------------------------------


def test_missing_source_folder_is_named(full_root, tmp_path, capsys):
    root = tmp_path / "root"
    root.mkdir()
    code = cli_main(
        ["build", "--sources-root", str(root), "--out", str(tmp_path / "o"), "--subsets",
         READY[0], "--no-progress"]
    )  # fmt: skip
    assert code == 1
    err = capsys.readouterr().err
    assert str(root / READY[0]) in err and "no folder" in err
    assert not (tmp_path / "o").exists()


def test_empty_source_folder_is_named(tmp_path, capsys):
    (tmp_path / "root" / READY[0]).mkdir(parents=True)
    code = cli_main(
        ["build", "--sources-root", str(tmp_path / "root"), "--out", str(tmp_path / "o"),
         "--subsets", READY[0], "--no-progress"]
    )  # fmt: skip
    assert code == 1
    err = capsys.readouterr().err
    assert str(tmp_path / "root" / READY[0]) in err and "empty" in err


def test_corrupt_video_is_named_with_its_sample(full_root, tmp_path, capsys):
    """Truncate one selected sample's mp4 in a copy of its tree: the build names both."""
    for name in READY:
        if name == "roboarena":
            continue
        plan = builder.plan_build(full_root, name, progress=False).subsets[0]
        target = next(
            (
                (c, v.video.path)
                for c in plan.selected
                for v in c.views
                if isinstance(v.video, FileMedia) and v.video.path.suffix == ".mp4"
            ),
            None,
        )
        if target:
            break
    else:
        pytest.fail("no subset keeps its videos as plain mp4 files")
    cand, path = target
    root = tmp_path / "root"
    shutil.copytree(full_root / name, root / name)
    copy = root / path.relative_to(full_root)
    data = copy.read_bytes()
    copy.write_bytes(data[: len(data) // 3])
    with pytest.raises(MediaCheckError) as exc:
        builder.build(root, tmp_path / "o", subsets=name, progress=False, workers=2)
    assert cand.sample_id in str(exc.value) and str(copy) in str(exc.value)
    assert not (tmp_path / "o").exists()
    code = cli_main(
        ["build", "--sources-root", str(root), "--out", str(tmp_path / "o"), "--subsets", name,
         "--no-progress"]
    )  # fmt: skip
    assert code == 1 and cand.sample_id in capsys.readouterr().err


def test_unknown_subset_is_rejected(tmp_path, capsys):
    code = cli_main(
        ["build", "--sources-root", str(tmp_path), "--out", str(tmp_path / "o"), "--subsets",
         "nosuch"]
    )  # fmt: skip
    assert code == 2 and "unknown subset 'nosuch'" in capsys.readouterr().err


def test_a_keyerror_inside_the_build_is_not_reported_as_a_user_error(tmp_path, monkeypatch):
    # A KeyError past the --subsets check is a bug (an adapter reading a field that is not
    # there): it must keep its traceback, not print as a bare key name with exit code 1.
    def broken(*args, **kwargs):
        raise KeyError("episode_index")

    monkeypatch.setattr(builder, "build", broken)
    with pytest.raises(KeyError, match="episode_index"):
        cli_main(["build", "--sources-root", str(tmp_path), "--out", str(tmp_path / "o")])


def test_source_format_error_type_is_kept(tmp_path):
    with pytest.raises(SourceFormatError):
        builder.plan_build(tmp_path, READY[0], progress=False)


def test_roboarena_drops_the_episodes_roboreward_ships(built, full_root):
    from failbench_hf.fixtures._common import ROBOARENA_IN_ROBOREWARD
    from failbench_hf.sources.roboreward import shipped_roboarena_episodes

    arena = next(s for s in built.plan.subsets if s.name == "roboarena")
    assert arena.overlap_dropped == len(ROBOARENA_IN_ROBOREWARD)
    shipped = shipped_roboarena_episodes(full_root / "roboreward")
    assert len(shipped) == len(ROBOARENA_IN_ROBOREWARD)
    assert all(
        f"{c.attributes['session']}/{c.attributes['letter']}" not in shipped for c in arena.selected
    )
    assert load_manifest(built.manifest_path).overlap_dropped == {
        "roboarena": len(ROBOARENA_IN_ROBOREWARD)
    }
    # building roboarena alone still reads roboreward's release for the check
    alone = builder.plan_build(full_root, "roboarena", progress=False).subsets[0]
    assert alone.overlap_dropped == arena.overlap_dropped
    assert [c.source_key for c in alone.selected] == [c.source_key for c in arena.selected]


def test_same_seed_twice_gives_byte_identical_parquet(full_root, tmp_path):
    """Two seeded builds, different worker counts. The subsets whose adapters re-encode clips
    (cut out of longer recordings) are the ones where encoder nondeterminism would show."""
    names = [n for n in ("armnetbench", "reassemble", "reflect") if n in READY] or READY[:1]
    a = builder.build(full_root, tmp_path / "a", subsets=names, workers=1, progress=False)
    b = builder.build(full_root, tmp_path / "b", subsets=names, workers=2, progress=False)
    assert a.manifest_sha256 == b.manifest_sha256
    assert _tree_digest(tmp_path / "a") == _tree_digest(tmp_path / "b")


def test_cli_exclude_then_manifest_rebuild(full_root, tmp_path, capsys):
    name, victims, _ = _subset_with_spares(full_root)
    excl = tmp_path / "rejected.txt"
    excl.write_text("\n".join(c.sample_id for c in victims) + "\n")
    first, second = tmp_path / "first", tmp_path / "second"
    base = ["build", "--sources-root", str(full_root), "--subsets", name, "--no-progress"]
    assert cli_main([*base, "--out", str(first), "--exclude", str(excl)]) == 0
    out = capsys.readouterr().out
    assert f"{name}" in out and " ok" in out
    m = load_manifest(first / "manifest.jsonl")
    assert sorted(m.exclude) == sorted(c.sample_id for c in victims)
    assert not {c.sample_id for c in victims} & {e.sample_id for e in m.entries}
    man = ["--manifest", str(first / "manifest.jsonl")]
    assert cli_main([*base, "--out", str(second), *man, "--workers", "1"]) == 0
    assert _tree_digest(first) == _tree_digest(second)
    excl.write_text("rh20t/\n")
    assert cli_main([*base, "--out", str(tmp_path / "third"), "--exclude", str(excl)]) == 1
    assert f"{excl}:1" in capsys.readouterr().err


def test_no_id_media_name_or_provenance_of_the_full_build_reveals_a_label(built):
    from failbench_hf.builder.leaks import dataset_rows, find_leaks

    rows = dataset_rows(built.out_dir)
    assert len(rows) == 2197
    leaks = find_leaks(rows)
    assert not leaks, "label leaks:\n" + "\n".join(leaks[:40])

"""The embedded mini dataset (whole-pool build of the mini fixtures, cached) and the CLI commands."""

from __future__ import annotations

import importlib.util
import json
import threading
from collections import Counter

import datasets
import pytest

from failbench_hf import sources
from failbench_hf.builder import mini
from failbench_hf.builder.manifest import load_manifest
from failbench_hf.cli import main as cli_main
from failbench_hf.subsets import SUBSETS

READY = list(SUBSETS)


def test_every_subset_has_an_adapter_and_a_fixture():
    missing = [
        n
        for n in SUBSETS
        if n not in sources.available()
        or importlib.util.find_spec(f"failbench_hf.fixtures.{n}") is None
    ]
    assert missing == []


def _expected_mini(name: str) -> tuple[int, int]:
    """The contract's mini pool: 2 failures + 2 successes; a one-class subset 3 failures."""
    return (3, 0) if not SUBSETS[name].is_two_class else (2, 2)


def test_mini_dataset_is_the_whole_mini_pool(tmp_path):
    path = mini.ensure_mini_dataset(tmp_path, subsets=READY)
    assert path.parent.parent == tmp_path and path.parent.name.startswith("mini-0.")
    ds = datasets.load_dataset(str(path), split="test")
    counts = Counter(zip(ds["subset"], ds["label"], strict=True))
    for name in READY:
        fail, succ = _expected_mini(name)
        assert (counts[(name, 0)], counts[(name, 1)]) == (fail, succ), name
    m = load_manifest(path / "manifest.jsonl")
    assert m.whole_pool and len(m.entries) == len(ds)
    card = (path / "README.md").read_text()
    assert "whole-pool build" in card and "registry count check was skipped" in card
    assert not (path.parent / "sources").exists()  # only the dataset is kept


def test_mini_dataset_is_cached_and_rebuilt_when_incomplete(tmp_path):
    names = READY[:2]
    path = mini.ensure_mini_dataset(tmp_path, subsets=names)
    record = path.parent / mini.COMPLETE_NAME
    stamp = record.stat().st_mtime_ns
    assert mini.ensure_mini_dataset(tmp_path, subsets=names) == path
    assert record.stat().st_mtime_ns == stamp  # not rebuilt
    shard = sorted(path.rglob("*.parquet"))[0]
    shard.write_bytes(shard.read_bytes()[:100])  # a damaged cache
    assert mini.ensure_mini_dataset(tmp_path, subsets=names) == path
    assert json.loads(record.read_text())["files"][str(shard.relative_to(path.parent))] == (
        shard.stat().st_size
    )
    assert len(datasets.load_dataset(str(path), split="test")) > 0
    leftovers = [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name]
    assert leftovers == []


def test_mini_cache_location_from_env_and_concurrent_callers(tmp_path, monkeypatch):
    monkeypatch.setenv("FAILBENCH_CACHE", str(tmp_path / "envcache"))
    names = READY[:1]
    results: list = []
    threads = [
        threading.Thread(target=lambda: results.append(mini.ensure_mini_dataset(subsets=names)))
        for _ in range(2)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 2 and results[0] == results[1]
    assert results[0].is_relative_to(tmp_path / "envcache")
    assert len([p for p in (tmp_path / "envcache").iterdir() if p.name.startswith("mini-")]) == 1


def test_default_mini_dataset_holds_all_14_subsets(tmp_path):
    missing = [n for n in SUBSETS if n not in READY]
    assert not missing, f"adapters/fixtures not available yet for: {', '.join(missing)}"
    path = mini.ensure_mini_dataset(tmp_path)
    ds = datasets.load_dataset(str(path), split="test")
    assert set(ds["subset"]) == set(SUBSETS)
    assert len(ds) == sum(sum(_expected_mini(n)) for n in SUBSETS)


def test_cli_fixtures_then_whole_pool_build(tmp_path, capsys):
    name = READY[0]
    root = tmp_path / "src"
    assert (
        cli_main(
            ["fixtures", "--out", str(root), "--scale", "mini", "--subsets", name, "--no-progress"]
        )
        == 0
    )
    assert (root / name).is_dir() and any((root / name).iterdir())
    out = tmp_path / "ds"
    code = cli_main(
        ["build", "--sources-root", str(root), "--out", str(out), "--subsets", name,
         "--whole-pool", "--no-progress", "--workers", "1"]
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    fail, succ = _expected_mini(name)
    assert f"{name}" in printed and "whole pool" in printed
    assert f"wrote {fail + succ} rows ({fail} failures, {succ} successes)" in printed
    assert (out / "manifest.jsonl").is_file()


def test_cli_fixtures_refuses_a_non_empty_source_folder(tmp_path, capsys):
    name = READY[0]
    root = tmp_path / "src"
    (root / name).mkdir(parents=True)
    (root / name / "release_file.json").write_text("{}")
    code = cli_main(
        ["fixtures", "--out", str(root), "--scale", "mini", "--subsets", name, "--no-progress"]
    )
    assert code == 1
    assert f"{root / name}: not empty" in capsys.readouterr().err
    assert [p.name for p in (root / name).iterdir()] == ["release_file.json"]


def test_cli_sampled_build_on_mini_tree_reports_shortfall(tmp_path, capsys):
    name = READY[0]
    root = tmp_path / "src"
    cli_main(
        ["fixtures", "--out", str(root), "--scale", "mini", "--subsets", name, "--no-progress"]
    )
    code = cli_main(
        ["build", "--sources-root", str(root), "--out", str(tmp_path / "ds"), "--subsets", name,
         "--no-progress"]
    )  # fmt: skip
    assert code == 1
    err = capsys.readouterr().err
    assert name in err and ("short by" in err or "wanted" in err)
    # ... and names the two ways out (issue 16: the defaults used to end here, unexplained).
    assert "--whole-pool" in err and "failbench fixtures --scale full" in err
    assert not (tmp_path / "ds").exists()


def test_cli_rejects_seed_with_manifest(tmp_path):
    with pytest.raises(SystemExit):
        cli_main(
            ["build", "--sources-root", str(tmp_path), "--out", str(tmp_path / "o"), "--seed", "1",
             "--manifest", "m.jsonl"]
        )  # fmt: skip


def test_a_crashed_mini_build_leaves_nothing_behind_for_the_next_call(tmp_path):
    """A SIGKILLed cache build leaves ``.mini-*.tmp-*`` (fixture trees and a half dataset,
    marked); the next call removes those nobody holds, of this key or an older one, and no
    other: not a build running now (it holds its folder's lock), not a folder without the
    marker."""
    import fcntl
    import os

    names = READY[:1]
    key = mini._key(names)
    crashed = tmp_path / f".{key}.tmp-99999-deadbeef"
    old = tmp_path / ".mini-0.0.1-0123456789ab.tmp-4242-cafef00d"
    busy = tmp_path / ".mini-0.0.2-ba9876543210.tmp-4343-0badf00d"
    for folder in (crashed, old, busy):
        (folder / "sources" / "rh20t").mkdir(parents=True)
        (folder / "sources" / "rh20t" / "clip.mp4").write_bytes(b"\0" * 1000)
        (folder / ".failbench-mini").write_text('{"failbench": "mini"}\n')
    unmarked = tmp_path / ".mini-0.0.3-aaaaaaaaaaaa.tmp-1-2"  # someone's copy: no marker
    (unmarked / "sources").mkdir(parents=True)
    mine = tmp_path / ".not-mini.tmp-1-2"  # not the cache's: never touched
    mine.mkdir()
    fd = os.open(busy, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # a build of that key running now
        path = mini.ensure_mini_dataset(tmp_path, subsets=names)
    finally:
        os.close(fd)
    assert path.is_dir()
    assert not crashed.exists() and not old.exists()
    assert busy.exists() and mine.exists() and unmarked.exists()
    mini.ensure_mini_dataset(tmp_path, subsets=names)  # cached; the lock is free now
    assert not busy.exists() and mine.exists() and unmarked.exists()

"""``failbench sources check``: a release is read and judged without building or reading media."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from failbench_hf import fixtures, sources
from failbench_hf.builder.check import check_sources, format_report
from failbench_hf.cli import main
from failbench_hf.sources.base import FileMedia, LoadedMedia, UnrecognisedValueError

ARMNET_TABLE = Path(
    "armnetbench/armnetbench_v01_lerobot_so101/meta/episodes/chunk-000/file-000.parquet"
)


@pytest.fixture(scope="module")
def full_root(tmp_path_factory) -> Path:
    return fixtures.write(
        tmp_path_factory.mktemp("full"), "full", subsets=["armnetbench", "robofac"], progress=False
    )


@pytest.fixture
def no_media(monkeypatch):
    """Any attempt to read media bytes fails the test: check must stream metadata only."""

    def refuse(self):
        raise AssertionError(f"sources check read media: {self.describe()}")

    monkeypatch.setattr(FileMedia, "read_bytes", refuse)
    monkeypatch.setattr(LoadedMedia, "read_bytes", refuse)


def test_a_full_release_can_be_built(full_root, capsys, no_media):
    code = main(["sources", "check", "--sources-root", str(full_root), "armnetbench", "robofac"])
    out = capsys.readouterr().out
    assert code == 0
    assert "2 of 2 source(s) can be built" in out
    block = out.split("== robofac")[1]
    assert "paper's counts: can be drawn (60 = 30 failures + 30 successes)" in block
    assert "views:\n    external / fixed / video (camera observation.images.above):" in block
    [report] = check_sources(full_root, ["armnetbench"], progress=False)
    assert report.buildable and report.drawn == (300, 150, 150)
    assert sum(report.drawn_strata.values()) == 300
    assert report.raw_labels == {"failure": report.labels[0], "successful": report.labels[1]}
    assert report.files.files > 0 and report.files.suffixes[".mp4"] > 0


def test_unrecognised_values_are_all_listed_with_an_example(tmp_path, full_root, capsys, no_media):
    root = tmp_path / "root"
    shutil.copytree(full_root / "armnetbench", root / "armnetbench")
    table = root / ARMNET_TABLE
    rows = pq.read_table(table).to_pylist()
    pi05 = [r for r in rows if r["policy_type"] == "pi0.5"]
    pi05[0]["success_class"] = "meh"
    pi05[1]["success_class"] = "partial"
    pi05[2]["success_class"] = "partial"
    pq.write_table(pa.Table.from_pylist(rows), table)

    code = main(["sources", "check", "--sources-root", str(root), "armnetbench", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 1
    assert "NOT RECOGNISED (2 distinct value(s)" in out

    def where(r):  # the adapter names the episode table's file, the row and the episode
        return f"{table} row {rows.index(r)} (episode {r['episode_index']})"

    assert f"success_class 'partial' x2, e.g. {where(pi05[1])}" in out
    assert f"success_class 'meh' x1, e.g. {where(pi05[0])}" in out
    assert "known: failure, suboptimal, successful" in out
    # The build itself still stops at the first unknown value.
    with pytest.raises(UnrecognisedValueError, match="unknown success_class 'meh'"):
        list(sources.read("armnetbench", root))


def test_a_small_or_missing_release_cannot_be_built(tmp_path, capsys):
    root = fixtures.write(tmp_path / "mini", "mini", subsets=["robofac"], progress=False)
    code = main(["sources", "check", "--sources-root", str(root), "robofac", "reflect"])
    captured = capsys.readouterr()
    assert code == 1
    assert "checking sources" in captured.err  # the progress bar
    robofac, reflect = captured.out.split("== reflect")
    assert "paper's counts: CANNOT be drawn (60 = 30 failures + 30 successes needed)" in robofac
    assert "the paper's rule is short:" in robofac and "short by" in robofac
    assert "CANNOT BE READ:" in reflect and "no folder for source 'reflect'" in reflect
    # a user who has not downloaded it yet is told which command says where to get it
    assert f"failbench sources fetch --dry-run --sources-root {root} reflect" in reflect
    assert "0 of 2 source(s) can be built; cannot: robofac, reflect" in captured.out


def test_skipped_items_are_reported(tmp_path):
    root = fixtures.write(tmp_path / "mini", "mini", subsets=["botfails"], progress=False)
    [report] = check_sources(root, ["botfails"], progress=False)
    assert any("is not a candidate: no label file" in m for m in report.skipped)
    assert "skipped by the adapter:" in format_report(report)


def test_bad_arguments(tmp_path, capsys):
    assert main(["sources", "check", "--sources-root", str(tmp_path / "nope")]) == 1
    assert "the sources root is not a folder" in capsys.readouterr().err
    assert main(["sources", "check", "--sources-root", str(tmp_path), "robofake"]) == 2
    assert "robofake" in capsys.readouterr().err


def test_the_file_walk_survives_a_symlink_loop(tmp_path):
    from failbench_hf.builder.check import walk_files

    (tmp_path / "src" / "a").mkdir(parents=True)
    (tmp_path / "src" / "a" / "clip.mp4").write_bytes(b"x" * 10)
    (tmp_path / "src" / "a" / "loop").symlink_to(tmp_path / "src")
    stats = walk_files(tmp_path / "src")
    assert (stats.files, stats.bytes) == (1, 10)


def _unknown_values_tree(root: Path) -> dict[str, list[tuple[str, str, Path]]]:
    """A mini tree whose phail, rh20t and roboreward releases each hold two values their adapter
    does not know; returns, per source, (field, shown value, file it is in) of each."""
    import json

    fixtures.write(root, "mini", subsets=["phail", "rh20t", "roboreward"], progress=False)
    planted: dict[str, list[tuple[str, str, Path]]] = {}
    statics = sorted((root / "phail").rglob("static.json"))
    openpi = [p for p in statics if json.loads(p.read_text()).get("model") == "openpi"]
    for path, outcome in zip(openpi, ("Aborted", "Maybe"), strict=False):
        path.write_text(json.dumps({**json.loads(path.read_text()), "eval.outcome": outcome}))
        planted.setdefault("phail", []).append(("eval.outcome", repr(outcome), path))
    scenes = sorted(
        p
        for p in (root / "rh20t").glob("RH20T_cfg*/task_*/metadata.json")
        if not p.parent.name.endswith("_human")
    )
    for path, rating in zip(scenes, (12, 42), strict=False):
        path.write_text(json.dumps({**json.loads(path.read_text()), "rating": rating}))
        planted.setdefault("rh20t", []).append(("rating", repr(rating), path))
    metadata = root / "roboreward" / "test" / "metadata.jsonl"
    rows = [json.loads(line) for line in metadata.read_text().splitlines() if line.strip()]
    rows[0]["reward"] = 7
    rows[1].update(file_name="mystery_lab/clip.mp4", reward=5)
    metadata.write_text("".join(json.dumps(r) + "\n" for r in rows))
    planted["roboreward"] = [("reward", "7", metadata), ("sub-source", "'mystery_lab'", metadata)]
    return planted


def test_unknown_values_of_several_sources_are_all_listed_and_a_build_stops(tmp_path, capsys):
    root = tmp_path / "root"
    planted = _unknown_values_tree(root)
    assert sorted(planted) == ["phail", "rh20t", "roboreward"]
    assert all(len(found) == 2 for found in planted.values())

    names = sorted(planted)
    code = main(["sources", "check", "--sources-root", str(root), *names, "--no-progress"])
    out = capsys.readouterr().out
    assert code == 1
    for name, found in planted.items():
        block = out.split(f"== {name}")[1].split("\n== ")[0]
        assert "CANNOT BE READ" not in block  # read on past every unknown value
        assert "NOT RECOGNISED (2 distinct value(s); a build stops here)" in block
        for field_, value, path in found:
            assert f"{field_} {value} x1, e.g. {path}" in block, (name, field_, value)
    reports = check_sources(root, names, progress=False)
    assert {r.name: len(r.unrecognised) for r in reports} == {n: 2 for n in names}
    assert not any(r.buildable for r in reports)

    # A build on the same tree stops with the first unknown value, and writes nothing.
    out_dir = tmp_path / "ds"
    code = main(
        ["build", "--sources-root", str(root), "--out", str(out_dir), "--subsets",
         ",".join(names), "--whole-pool", "--no-progress", "--workers", "1"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1
    assert "unknown " in err and "expected one of" in err
    assert not out_dir.exists()
    for name in names:
        with pytest.raises(UnrecognisedValueError):
            list(sources.read(name, root))


def test_each_adapters_vocabulary_checks_report_through_unrecognised():
    """The mapping functions that take a vocabulary value: under `sources check` each records
    the unknown value and returns None (skip the item); in a build each raises."""
    from failbench_hf.sources import (
        armnetbench,
        bdv2fail,
        phail,
        reassemble,
        rh20t,
        roboarena,
        robofac,
    )
    from failbench_hf.sources.base import collecting_unrecognised

    calls = [
        ("success_class", lambda: armnetbench.map_success_class("meh", "w")),
        ("failure_mode", lambda: bdv2fail.failure_type("revert", "line 1", Path("m.jsonl"))),
        ("eval.outcome", lambda: phail.map_outcome("Aborted", "w")),
        ("low-level skill", lambda: reassemble.skill_name("Wiggle", "w")),
        ("rating", lambda: rh20t.map_rating(12, "w")),
        ("binary_success", lambda: roboarena.map_binary_success(7, "w")),
        (
            "failure type in the 'Failure identification' answer",
            lambda: robofac.failure_type_of("Slipping", "w", Path("qa.json")),
        ),
    ]
    with collecting_unrecognised() as found:
        assert [call() for _, call in calls] == [None] * len(calls)
    assert [u.field for u in found] == [f for f, _ in calls]
    assert all(u.expected for u in found)
    for _, call in calls:
        with pytest.raises(UnrecognisedValueError):
            call()

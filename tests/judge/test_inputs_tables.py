"""Episode tables as users write them: CSV with or without Excel's BOM, JSON arrays, JSON Lines,
parquet; ids that are integers (0 too); video paths kept inside the table's folder; FIFOs named;
task names mapped to instructions; every refusal one line naming the file and row."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from failbench_hf.cli import main
from failbench_hf.judge import JudgeInputError, read_episodes
from failbench_hf.judge.instructions import parse_instructions
from failbench_hf.judge.tables import read_table_episodes
from failbench_hf.media import encode_video, index_pattern


def _rows(folder: Path, n: int = 2) -> list[dict]:
    (folder / "videos").mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(n):
        video = folder / "videos" / f"{i}.mp4"
        video.write_bytes(encode_video([index_pattern(k, 32, 32) for k in range(3)]))
        rows.append(
            {
                "episode_id": i,
                "instruction": "stack the blocks",
                "policy": "A",
                "label": i % 2,
                "video.front": f"videos/{i}.mp4",
            }
        )
    return rows


def _csv(path: Path, rows: list[dict], encoding: str = "utf-8") -> Path:
    with path.open("w", newline="", encoding=encoding) as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


@pytest.mark.parametrize("encoding", ["utf-8", "utf-8-sig"])
def test_csv_with_or_without_excels_bom(tmp_path, encoding):
    table = _csv(tmp_path / "episodes.csv", _rows(tmp_path), encoding)
    if encoding == "utf-8-sig":
        assert table.read_bytes().startswith(b"\xef\xbb\xbf")  # as Excel's "CSV UTF-8" saves it
    episodes = read_table_episodes(table)
    assert [e.episode_id for e in episodes] == ["0", "1"]
    assert [e.label for e in episodes] == [0, 1]


def test_json_array_jsonl_and_parquet_give_the_same_episodes(tmp_path):
    rows = _rows(tmp_path)
    (tmp_path / "a.json").write_text(json.dumps(rows))
    (tmp_path / "a.jsonl").write_text("\n".join(map(json.dumps, rows)))
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "a.parquet")
    got = [
        [(e.episode_id, e.label, e.cameras["front"].path) for e in read_table_episodes(p)]
        for p in (tmp_path / "a.json", tmp_path / "a.jsonl", tmp_path / "a.parquet")
    ]
    assert got[0] == got[1] == got[2]
    assert got[0][0][0] == "0"  # integer id 0 is an id (refused on c54d8c8)


def test_a_json_lines_file_named_json_says_so(tmp_path):
    rows = _rows(tmp_path)
    (tmp_path / "a.json").write_text(json.dumps(rows[0]))
    with pytest.raises(JudgeInputError, match="expected a JSON array .*read as .jsonl"):
        read_table_episodes(tmp_path / "a.json")


@pytest.mark.parametrize(
    "value, why",
    [
        ("/etc/hosts", "is absolute"),
        ("../outside.mp4", "points outside"),
        ("videos/../../outside.mp4", "points outside"),
        ("videos/a\x00b.mp4", "is not a path"),
        (7, "is not a path"),
    ],
)
def test_video_paths_stay_inside_the_tables_folder(tmp_path, value, why):
    (tmp_path / "outside.mp4").write_bytes(b"x")
    data = tmp_path / "data"
    rows = _rows(data)
    rows[1]["video.front"] = value
    (data / "t.json").write_text(json.dumps(rows))
    with pytest.raises(JudgeInputError, match=rf"t.json row 2 \(episode '1'\).*{why}") as err:
        read_table_episodes(data / "t.json")
    assert len(str(err.value).splitlines()) == 1


def test_a_nul_in_a_csv_video_path_is_one_line(tmp_path):
    rows = _rows(tmp_path)
    rows[0]["video.front"] = "videos/0\x00.mp4"
    table = _csv(tmp_path / "t.csv", rows)
    with pytest.raises(JudgeInputError, match=r"t.csv row 1 .*is not a path"):
        read_table_episodes(table)


def test_a_ragged_csv_row_is_named(tmp_path):
    table = _csv(tmp_path / "t.csv", _rows(tmp_path))
    table.write_text(table.read_text() + "9,stack,A,1,videos/0.mp4,extra\n")
    with pytest.raises(JudgeInputError, match=r"t.csv row 3 \(line 4\): 6 cells, the header has 5"):
        read_table_episodes(table)
    table.write_text("episode_id,episode_id\n1,2\n")
    with pytest.raises(JudgeInputError, match="names column.*episode_id.* twice"):
        read_table_episodes(table)


def test_a_fifo_video_is_named_and_never_opened(tmp_path):
    rows = _rows(tmp_path)
    os.mkfifo(tmp_path / "videos" / "pipe.mp4")
    rows[1]["video.front"] = "videos/pipe.mp4"
    (tmp_path / "t.json").write_text(json.dumps(rows))
    with pytest.raises(JudgeInputError, match=r"row 2 .*pipe.mp4 is a FIFO, not a video file"):
        read_table_episodes(tmp_path / "t.json")


@pytest.mark.parametrize(
    "cell, why",
    [
        ({"episode_id": True}, "episode_id True is not text"),
        ({"episode_id": 1.5}, "episode_id 1.5 is not text"),
        ({"episode_id": None}, "no episode_id"),
        ({"label": "maybe"}, "label 'maybe' is neither"),
        ({"label": [1]}, "label .* is neither"),
        ({"policy": {"a": 1}}, "policy .* is not text"),
    ],
)
def test_cells_of_the_wrong_type_are_named(tmp_path, cell, why):
    rows = _rows(tmp_path)
    rows[0].update(cell)
    (tmp_path / "t.json").write_text(json.dumps(rows))
    with pytest.raises(JudgeInputError, match=rf"t.json row 1.*{why}"):
        read_table_episodes(tmp_path / "t.json")


def test_task_names_mapped_to_instructions(tmp_path):
    rows = _rows(tmp_path)
    for r in rows:
        del r["instruction"]
        r["task"] = "stack"
    (tmp_path / "t.json").write_text(json.dumps(rows))
    with pytest.raises(JudgeInputError, match=r"1 task\(s\) without an instruction: \['stack'\]"):
        read_episodes([str(tmp_path / "t.json")])
    got = read_episodes(
        [str(tmp_path / "t.json")],
        instructions=parse_instructions(["stack=Stack the red block on the blue one."]),
    )
    assert {e.instruction for e in got} == {"Stack the red block on the blue one."}
    assert {e.task for e in got} == {"stack"}
    # A file too; the command line wins; an entry that matches no task is a typo, refused.
    (tmp_path / "i.json").write_text(json.dumps({"stack": "from the file"}))
    assert parse_instructions([], tmp_path / "i.json") == {"stack": "from the file"}
    assert parse_instructions(["stack=cli"], tmp_path / "i.json") == {"stack": "cli"}
    (tmp_path / "i.csv").write_text("task,instruction\nstack,from csv\n")
    assert parse_instructions([], tmp_path / "i.csv") == {"stack": "from csv"}
    with pytest.raises(JudgeInputError, match=r"for task\(s\) \['stak'\] that no episode has"):
        read_episodes([str(tmp_path / "t.json")], instructions={"stak": "x"})
    with pytest.raises(JudgeInputError, match="expected TASK=TEXT"):
        parse_instructions(["stack"])


def test_the_cli_names_a_bad_table_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FAILBENCH_CACHE", str(tmp_path / "cache"))
    rows = _rows(tmp_path)
    rows[0]["video.front"] = "../x.mp4"
    _csv(tmp_path / "t.csv", rows, "utf-8-sig")
    code = main(["judge", str(tmp_path / "t.csv"), "--detector", "random", "--out",
                 str(tmp_path / "run"), "--no-progress"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "t.csv row 1 (episode '0')" in err and "points outside" in err
    assert not (tmp_path / "run").exists()

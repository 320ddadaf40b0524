"""A local dataset folder is read by its bytes: a parquet edited in place is seen by eval, score
and resume, even when its size and modification time are what they were (an edit within the
file system's time resolution, ``cp -p``, ``rsync -t``, a restored backup).

Before: ``datasets`` keys the cache of a local folder by its files' modification times, so
``load_dataset`` returned the old label; ``failbench score`` scored it and a resume accepted it.
"""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from failbench_hf.cli import main
from failbench_hf.eval.dataset import open_dataset
from failbench_hf.eval.tasks import load_task

from .conftest import make_row, write_rows


def flip_first_label_in_place(folder: Path) -> None:
    """Rewrite the parquet with its first label flipped, its mtime put back as it was."""
    path = next((folder / "data").glob("*.parquet"))
    before = os.stat(path)
    table = pq.read_table(path)
    i = table.schema.get_field_index("label")
    labels = table.column(i).to_pylist()
    labels[0] = 1 - labels[0]
    table = table.set_column(i, table.schema.field(i), pa.array(labels, table.schema.field(i).type))
    pq.write_table(table, path)
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    assert os.stat(path).st_mtime_ns == before.st_mtime_ns


@pytest.fixture
def local_build(tmp_path) -> Path:
    rows = [make_row("rh20t", f"ep{k}", k % 2, n_frames=8) for k in range(4)]
    return write_rows(tmp_path / "build", rows)


def test_open_dataset_sees_a_label_edited_in_place(local_build):
    task = load_task("failbench")
    before = open_dataset(str(local_build), task)
    flip_first_label_in_place(local_build)
    after = open_dataset(str(local_build), task)
    assert after.labels[0] == 1 - before.labels[0] and after.labels[1:] == before.labels[1:]
    assert after.fingerprint != before.fingerprint
    assert open_dataset(str(local_build), task).labels == after.labels  # and stays seen


def test_score_and_resume_see_the_edit(local_build, tmp_path, capsys):
    out = tmp_path / "run"
    command = ["eval", "--task", "failbench", "--detector", "always-failure", "--dataset",
               str(local_build), "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(command) == 0
    flip_first_label_in_place(local_build)
    capsys.readouterr()
    # score takes the labels from the folder as it is now, and says the run was made on other data
    main(["score", str(out), "--allow-partial"])
    err = capsys.readouterr().err
    assert "the run was made on dataset fingerprint" in err and "now has" in err
    # a resume into the run is refused: the data it was made on changed
    assert main(command) == 1
    err = capsys.readouterr().err
    assert "holds a run with a different configuration" in err and "dataset" in err

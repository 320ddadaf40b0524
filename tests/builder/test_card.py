"""The dataset card meets the Hub's and datasets' conventions, checked by datasets itself.

The mini dataset (the real builder over the generated fixture trees) is the fixture build:
``datasets-cli test DIR --all_configs`` must pass on it, the card's split sizes must be the ones
``datasets`` computes (``verification_mode="all_checks"`` raises on any mismatch), and the parquet
carries a page index.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import datasets
import pyarrow.parquet as pq
import pytest

from failbench_hf.builder.card import LICENSE_LINK, LICENSE_NAME, SOURCE_LICENCES, citation
from failbench_hf.hub import read_front_matter
from failbench_hf.subsets import SUBSETS


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    from failbench_hf.builder.mini import ensure_mini_dataset

    return ensure_mini_dataset(tmp_path_factory.mktemp("mini"))


def test_card_metadata(built):
    header = read_front_matter(built / "README.md")
    assert header["license"] == "other"
    assert header["license_name"] == LICENSE_NAME and header["license_link"] == LICENSE_LINK
    assert header["task_categories"] == ["video-text-to-text", "robotics"]
    infos = {i["config_name"]: i for i in header["dataset_info"]}
    assert set(infos) == {"default", *SUBSETS}
    for info in infos.values():
        (split,) = info["splits"]
        assert info["dataset_size"] == split["num_bytes"] > 0
        assert info["download_size"] > 0
    assert infos["default"]["splits"][0]["num_examples"] == sum(
        infos[s]["splits"][0]["num_examples"] for s in SUBSETS
    )
    body = (built / "README.md").read_text()
    assert citation() in body and "@inproceedings{navasardyan2027failbench" in body
    # mini is a fixture build: it claims no source's licence (test_publish checks the banner).
    licences = body.split("## Licences and provenance", 1)[1]
    assert "Not applicable to this build" in licences and "| rh20t |" not in licences


def test_a_release_card_has_every_sources_licence(tmp_path):
    from rowfactory import small_benchmark

    from failbench_hf.builder.emit import write_dataset

    write_dataset(small_benchmark(1), tmp_path / "ds")
    body = (tmp_path / "ds" / "README.md").read_text()
    for name, (licence, url) in SOURCE_LICENCES.items():
        assert f"| {name} | {SUBSETS[name].source} |" in body and url in body
        if licence:
            assert licence in body


@pytest.mark.parametrize("config", ["default", "phail", "reflect"])
def test_split_sizes_are_the_ones_datasets_computes(built, tmp_path, config):
    builder = datasets.load_dataset_builder(str(built), config, cache_dir=str(tmp_path))
    card = builder.info.splits["test"]
    # all_checks recomputes the split and raises NonMatchingSplitsSizesError on any difference.
    builder.download_and_prepare(verification_mode="all_checks")
    assert builder.info.splits["test"].num_bytes == card.num_bytes
    assert builder.info.splits["test"].num_examples == card.num_examples


def test_parquet_has_a_page_index(built):
    shard = sorted((built / "data" / "phail").glob("test-*.parquet"))[0]
    meta = pq.ParquetFile(shard).metadata
    column = meta.row_group(0).column(0)
    assert column.has_offset_index and column.has_column_index


def test_datasets_cli_test_passes_on_the_fixture_build(built, tmp_path):
    cli = Path(sys.executable).with_name("datasets-cli")
    assert cli.exists(), "datasets-cli is installed with datasets"
    folder = Path(shutil.copytree(built, tmp_path / "failbench"))
    proc = subprocess.run(
        [str(cli), "test", str(folder), "--all_configs", "--cache_dir", str(tmp_path / "c")],
        capture_output=True,
        text=True,
        env={**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"},
        timeout=600,
    )
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    out = proc.stdout + proc.stderr
    n = len(SUBSETS) + 1  # default + one config per subset
    assert "Test successful" in out and f"({n}/{n})" in out

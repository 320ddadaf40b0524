"""The dataset card meets the Hub's and datasets' conventions, checked by datasets itself.

The mini dataset (the real builder over the generated fixture trees) is the fixture build:
``datasets-cli test DIR --all_configs`` must pass on it, the card's split sizes must be the ones
``datasets`` computes (``verification_mode="all_checks"`` raises on any mismatch), and the parquet
carries a page index.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import datasets
import pyarrow.parquet as pq
import pytest

from failbench_hf.builder.card import (
    LICENSE_LINK,
    LICENSE_NAME,
    NOT_STATED,
    SOURCE_RELEASES,
    citation,
    source_datasets,
)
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


@pytest.fixture(scope="module")
def release(tmp_path_factory) -> Path:
    """A release build (not a fixture build) of every subset: rows made in the test."""
    from rowfactory import small_benchmark

    from failbench_hf.builder.emit import write_dataset

    out = tmp_path_factory.mktemp("release") / "ds"
    write_dataset(small_benchmark(1), out)
    return out


def _section(body: str, heading: str) -> str:
    """The text under ``heading`` (a full heading line), up to the next heading of its level."""
    level = heading.split(" ", 1)[0]
    rest = body.split(f"\n{heading}\n", 1)[1]
    return re.split(rf"\n{level} ", rest, maxsplit=1)[0]


def test_the_sources_registry_and_the_card_registry_agree():
    from failbench_hf.sources.fetch import HUB_SOURCES, MANUAL_SOURCES

    assert list(SOURCE_RELEASES) == list(SUBSETS)
    # A source off the Hub names its release by URL; one on the Hub, by its repositories.
    for name, rel in SOURCE_RELEASES.items():
        assert (rel.release is not None) == (name in MANUAL_SOURCES) != (name in HUB_SOURCES)
    # Seven releases give no licence (the source notes).
    assert sorted(n for n, r in SOURCE_RELEASES.items() if r.licence is None) == [
        "bdv2fail", "phail", "reassemble", "reflect", "robofac", "robometersim", "ur5fail"]  # fmt: skip


def test_a_release_card_has_the_hub_card_sections(release):
    body = (release / "README.md").read_text()
    headings = re.findall(r"^(#+ .+)$", body, flags=re.M)
    for heading in ("## Uses", "### Direct use", "### Out-of-scope use",
                    "## Bias, Risks, and Limitations", "## Licences and provenance",
                    "### Gated sources and agreements", "## Dataset Card Contact"):  # fmt: skip
        assert heading in headings, heading
        assert len(_section(body, heading).split()) > 20 or heading == "## Uses", heading
    risks = _section(body, "## Bias, Risks, and Limitations")
    for topic in ("Each source's own labels", "Label noise", "Simulated and real", "Class balance",
                  "What a score does not say"):  # fmt: skip
        assert f"**{topic}" in risks, topic
    # The class-balance line is computed from the build's own counts (reflect: failures only).
    assert "keep their native imbalance: reflect (1 failures, 0 successes)." in " ".join(
        risks.split()
    )
    contact = _section(body, "## Dataset Card Contact")
    assert "@metricailab.com" in contact and "discussions" in contact
    assert "Fixture build" not in body


def test_the_licence_table_has_one_row_per_source_of_the_registry(release):
    body = (release / "README.md").read_text()
    licences = _section(body, "## Licences and provenance")
    rows = [ln for ln in licences.splitlines() if ln.startswith("| ") and "---" not in ln][1:]
    names = [ln.split(" | ")[0].removeprefix("| ") for ln in rows]
    assert sorted(names) == sorted(SUBSETS) and len(names) == len(SUBSETS)
    for row, name in zip(rows, names, strict=True):
        rel = SOURCE_RELEASES[name]
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert cells[1] == SUBSETS[name].source and cells[3] == f"<{rel.read_at}>"
        assert cells[2].startswith(rel.licence or f"**{NOT_STATED}**")
        assert cells[4] == rel.access
    assert "7 of these 14 releases state no licence" in licences
    gating = _section(body, "### Gated sources and agreements")
    assert "FAILED to fetch datasets/" in gating and "HF_TOKEN" in gating


def test_the_header_parses_with_huggingface_hubs_dataset_card(release):
    from datasets.info import DatasetInfosDict
    from datasets.utils.metadata import MetadataConfigs
    from huggingface_hub import DatasetCard, DatasetCardData

    card = DatasetCard.load(release / "README.md")
    assert isinstance(card.data, DatasetCardData)
    data = card.data
    # source_datasets: a list of strings (the card spec's type), one per release read.
    assert sorted(data.source_datasets) == sorted(source_datasets(SUBSETS))
    assert len(set(data.source_datasets)) == len(data.source_datasets) == 18
    assert all(isinstance(x, str) and x for x in data.source_datasets)
    assert "kantine/BotFails" in data.source_datasets
    assert "https://rh20t.github.io" in data.source_datasets
    assert {"armnet/armnetbench_v01_lerobot_so101", "aliangdw/metaworld"} <= set(
        data.source_datasets
    )
    assert data.license == "other" and data.license_name == LICENSE_NAME
    # Re-rendered by huggingface_hub, the header is the same metadata.
    assert DatasetCard(str(card)).data.to_dict() == data.to_dict()
    # datasets reads the same header as configs and split infos.
    configs = MetadataConfigs.from_dataset_card_data(data)
    assert set(configs) == {"default", *SUBSETS}
    infos = DatasetInfosDict.from_dataset_card_data(data)
    assert infos["reflect"].splits["test"].num_examples > 0


def test_the_imbalanced_subsets_of_the_paper_are_the_ones_the_card_names():
    from failbench_hf.builder.card import class_balance
    from failbench_hf.builder.summary import EmitSummary, SubsetSummary

    frozen = EmitSummary(Path("."), {
        name: SubsetSummary(n=s.n, n_failure=s.n_failure, n_success=s.n_success)
        for name, s in SUBSETS.items()})  # fmt: skip
    assert class_balance(frozen) == (
        "botfails (108 failures, 36 successes), phail (67 failures, 13 successes),"
        " reflect (30 failures, 0 successes)"
    )


def test_a_fixture_build_claims_no_source_datasets(built):
    from huggingface_hub import DatasetCard

    card = DatasetCard.load(built / "README.md")
    assert card.data.source_datasets is None
    gating = _section(card.text, "### Gated sources and agreements")
    assert "Not applicable to this build" in gating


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

"""Render the dataset card (``README.md``) from the template in ``dataset_card/`` and real counts.

The YAML front matter is built with the Hub's and ``datasets``' own classes, never by hand:
``huggingface_hub.DatasetCardData`` for the metadata (``license: other`` with ``license_name`` /
``license_link``, task categories, tags, the ``configs`` list: ``default`` for all subsets and one
per subset) and ``datasets.info.DatasetInfosDict.to_dataset_card_data`` for ``dataset_info``, so
the sizes are written as ``datasets`` writes them: per split ``num_bytes`` (the Arrow size of the
rows, what ``datasets`` counts) and ``num_examples``, per config ``download_size`` (the parquet
files) and ``dataset_size`` (the sum of the splits' ``num_bytes``). The body comes from
``dataset_card/README.md`` with ``$placeholders`` filled in (``string.Template``): the subset
table, the per-source licence table and the BibTeX, which is read from the metric module's
``_CITATION`` so the card and the metric cite the paper the same way.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from string import Template
from typing import Any

import datasets
from datasets.info import DatasetInfosDict
from huggingface_hub import DatasetCardData

from ..resources import bundled_path, metric_path
from ..schema import FEATURES
from ..subsets import SUBSETS
from .summary import EmitSummary

LICENSE_NAME = "failbench-per-source-licences"
# The card's own section, on the Hub repo the dataset is published under.
LICENSE_LINK = "https://huggingface.co/datasets/metric-ai-lab/failbench#licences-and-provenance"
TASK_CATEGORIES = ["video-text-to-text", "robotics"]

#: Each source's licence as its publisher states it on the release's own page or card (None
#: where we found none stated), and where the release is.
SOURCE_LICENCES: dict[str, tuple[str | None, str]] = {
    "rh20t": (
        "CC BY-SA 4.0 (scenes 0001-0005) / CC BY-NC 4.0 (scenes 0006-0010)",
        "https://rh20t.github.io",
    ),
    "armnetbench": ("Apache-2.0", "https://huggingface.co/armnet"),
    "botfails": ("Apache-2.0", "https://huggingface.co/datasets/kantine/BotFails"),
    "ur5fail": (None, "https://huggingface.co/datasets/paulpacaud/ur5fail_test_dataset"),
    "reassemble": (
        "CC BY 4.0 (TU Wien Research Data record; code MIT)",
        "https://tuwien-asl.github.io/REASSEMBLE_page",
    ),
    "robometer": ("Apache-2.0", "https://huggingface.co/datasets/robometer/rbm-1m-ood"),
    "bdv2fail": (None, "https://huggingface.co/datasets/paulpacaud/bdv2fail_test_dataset"),
    "roboarena": ("MIT", "https://robo-arena.github.io"),
    "roboreward": ("CC BY 4.0", "https://huggingface.co/datasets/teetone/RoboReward"),
    "phail": (None, "https://phail.ai"),
    "robofac": (None, "https://huggingface.co/datasets/MINT-SJTU/RoboFAC-dataset"),
    "reflect": (None, "https://robot-reflect.github.io"),
    "robometersim": (None, "https://robometer.github.io"),
    "simplerenv": (
        "MIT",
        "https://huggingface.co/datasets/xuanlinli17/simpler-env-eval-example-videos",
    ),
}


def citation() -> str:
    """The paper's BibTeX, as the ``failbench_ba`` metric module states it (``_CITATION``)."""
    source = (metric_path() / "failbench_ba.py").read_text(encoding="utf-8")
    for node in ast.parse(source).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "_CITATION" for t in node.targets
        ):
            return str(ast.literal_eval(node.value)).strip()
    raise RuntimeError("metrics/failbench_ba/failbench_ba.py defines no _CITATION")


def _info(config: str, num_bytes: int, n: int, download_size: int) -> datasets.DatasetInfo:
    splits = datasets.SplitDict()
    splits.add(datasets.SplitInfo(name="test", num_bytes=num_bytes, num_examples=n))
    return datasets.DatasetInfo(
        features=FEATURES,
        splits=splits,
        download_size=download_size,
        dataset_size=num_bytes,
        config_name=config,
    )


def card_data(summary: EmitSummary) -> DatasetCardData:
    """The card's metadata: configs and ``dataset_info`` for ``default`` and each subset."""
    configs = [
        {
            "config_name": "default",
            "default": True,
            "data_files": [{"split": "test", "path": "data/*/test-*.parquet"}],
        }
    ]
    infos = DatasetInfosDict()
    infos["default"] = _info(
        "default",
        sum(s.arrow_bytes for s in summary.subsets.values()),
        summary.n,
        sum(s.num_bytes for s in summary.subsets.values()),
    )
    for name, s in summary.subsets.items():
        configs.append(
            {
                "config_name": name,
                "data_files": [{"split": "test", "path": f"data/{name}/test-*.parquet"}],
            }
        )
        infos[name] = _info(name, s.arrow_bytes, s.n, s.num_bytes)
    n = summary.n
    size = "n<1K" if n < 1000 else "1K<n<10K" if n < 10000 else "10K<n<100K"
    data = DatasetCardData(
        pretty_name="FailBench",
        license="other",
        license_name=LICENSE_NAME,
        license_link=LICENSE_LINK,
        language=["en"],
        size_categories=[size],
        task_categories=TASK_CATEGORIES,
        tags=["robotics", "failure-detection", "vlm-evaluation", "balanced-accuracy"],
        configs=configs,
    )
    infos.to_dataset_card_data(data)
    return data


def front_matter(summary: EmitSummary) -> dict[str, Any]:
    """The card's YAML header as a dict (what :func:`render_card` writes)."""
    return card_data(summary).to_dict()


def licence_table(summary: EmitSummary) -> str:
    """Markdown table: each subset's source, its licence as published, and its release."""
    lines = [
        "| subset | source | licence (as the publisher states it) | release |",
        "|---|---|---|---|",
    ]
    for name in summary.subsets:
        licence, url = SOURCE_LICENCES[name]
        stated = licence or "not stated in the release: ask its authors before redistributing"
        lines.append(f"| {name} | {SUBSETS[name].source} | {stated} | {url} |")
    return "\n".join(lines)


def subset_table(summary: EmitSummary) -> str:
    """Markdown table of the written counts beside the registry's frozen counts."""
    lines = [
        "| subset | domain | failure origin | media | views shown (paper) | n | failures | successes | paper n |",
        "|---|---|---|---|---|---:|---:|---:|---:|",
    ]
    for name, s in summary.subsets.items():
        sub = SUBSETS[name]
        lines.append(
            f"| {name} | {sub.domain} | {sub.failure_origin} | {sub.media} | {sub.views_shown} "
            f"| {s.n} | {s.n_failure} | {s.n_success} | {sub.n} |"
        )
    lines.append(
        f"| **total** | | | | | **{summary.n:,}** | **{summary.n_failure:,}** "
        f"| **{summary.n_success:,}** | **{sum(SUBSETS[k].n for k in summary.subsets):,}** |"
    )
    return "\n".join(lines)


def render_card(summary: EmitSummary, build: Mapping[str, Any]) -> str:
    """The full README.md: generated YAML header + the template body with real numbers."""
    template = Template((bundled_path("dataset_card") / "README.md").read_text(encoding="utf-8"))
    build_lines = [f"- {k}: `{v}`" for k, v in sorted(build.items()) if k != "notes"]
    notes = build.get("notes")
    if notes:
        build_lines += [f"- note: {n}" for n in ([notes] if isinstance(notes, str) else notes)]
    fixtures = build.get("fixtures")
    licences = licence_table(summary)
    if fixtures:
        # Generated rows: no source release's licence or provenance is claimed for them.
        licences = (
            f"**Not applicable to this build.** Its rows ({fixtures}) were generated by"
            " `failbench fixtures`, not taken from the source releases, so no source licence"
            " applies to them and none is claimed here; the statements above describe the real"
            " FailBench release."
        )
    body = template.substitute(
        n_samples=f"{summary.n:,}",
        n_failure=f"{summary.n_failure:,}",
        n_success=f"{summary.n_success:,}",
        n_subsets=len(summary.subsets),
        subset_table=subset_table(summary),
        build_info="\n".join(build_lines) or "- (no build information given)",
        licence_table=licences,
        bibtex=citation(),
    )
    if fixtures:
        body = (
            f"> **Fixture build, not FailBench.** Every row of this build ({fixtures}) comes from"
            " source trees generated by `failbench fixtures` (synthetic videos and labels), not"
            " from the public source releases; it tests the pipeline and measures nothing.\n\n"
            + body.lstrip()
        )
    header = card_data(summary).to_yaml()
    return f"---\n{header}\n---\n\n{body.lstrip()}"

"""Render the dataset card (``README.md``) from the template in ``dataset_card/`` and real counts.

The YAML front matter is built with the Hub's and ``datasets``' own classes, never by hand:
``huggingface_hub.DatasetCardData`` for the metadata (``license: other`` with ``license_name`` /
``license_link``, task categories, tags, the ``configs`` list: ``default`` for all subsets and one
per subset) and ``datasets.info.DatasetInfosDict.to_dataset_card_data`` for ``dataset_info``, so
the sizes are written as ``datasets`` writes them: per split ``num_bytes`` (the Arrow size of the
rows, what ``datasets`` counts) and ``num_examples``, per config ``download_size`` (the parquet
files) and ``dataset_size`` (the sum of the splits' ``num_bytes``). The body comes from
``dataset_card/README.md`` with ``$placeholders`` filled in (``string.Template``): the subset
table, the subsets whose classes are far from even, the per-source licence table and gating
note, and the BibTeX, which is read from the metric module's ``_CITATION`` so the card and the
metric cite the paper the same way.

What each source's release says of its licence and access is :data:`SOURCE_RELEASES` (one entry
per subset of the registry, from the project's source notes, marked "third-party" where the
notes mark it; "not stated" where the release gives none). ``source_datasets`` names each
source's Hub datasets as ``failbench sources fetch`` downloads them (``HUB_SOURCES``), or its
release's URL. A fixture build claims neither: its rows come from no release.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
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


@dataclass(frozen=True)
class SourceRelease:
    """What a source's own release says about reuse and access, as the project's source notes
    (``/work/shared/sources``) record it from the release's card, page or code.

    ``licence`` is the release's own statement, None where the release as read states none;
    ``note`` qualifies it (a third-party report, code vs data), marked as the notes mark it;
    ``read_at`` is where it was read; ``access`` is what the release says of gating, agreements
    or forms (none of the fourteen states one); ``release`` is the release's URL for a source
    that is not on the Hub (the Hub ones are named by ``sources.fetch.HUB_SOURCES``).
    """

    licence: str | None
    read_at: str
    access: str = "no gate, agreement or form stated"
    note: str = ""
    release: str | None = None


_HF = "https://huggingface.co/datasets/"

#: One entry per subset of the registry (:data:`~failbench_hf.subsets.SUBSETS`), same order.
SOURCE_RELEASES: dict[str, SourceRelease] = {
    "rh20t": SourceRelease(
        "CC BY-SA 4.0 for scenes 0001-0005 (RH20T-C), CC BY-NC 4.0 for scenes 0006-0010 (RH20T-NC)",
        "https://rh20t.github.io",
        access="no gate stated; tarballs on Google Drive and Baidu Cloud, linked from the page",
        release="https://rh20t.github.io",
    ),
    "armnetbench": SourceRelease(
        "Apache-2.0",
        f"{_HF}armnet/armnetbench_v01_lerobot_so101",
        note="on both cards, single-arm and bimanual",
    ),
    "robometersim": SourceRelease(
        None,
        f"{_HF}robometer/rbm-1m-id-eval",
        note="none on the eval export's card nor on the three RBM repos the build reads:"
        " aliangdw/metaworld, abraranwar/libero_rfm, ykorkmaz/libero_failure_rfm; Robometer's"
        " code is MIT",
    ),
    "simplerenv": SourceRelease("MIT", f"{_HF}xuanlinli17/simpler-env-eval-example-videos"),
    "botfails": SourceRelease("Apache-2.0", f"{_HF}kantine/BotFails"),
    "ur5fail": SourceRelease(None, f"{_HF}paulpacaud/ur5fail_test_dataset"),
    "reassemble": SourceRelease(
        None,
        "https://github.com/TUWIEN-ASL/REASSEMBLE",
        access="no gate stated; the README and page link a Google Drive folder",
        note="the code is MIT; third-party: a note records the TU Wien Research Data record"
        " 0ewrv-8cb44 as CC-BY-4.0; the record was not opened",
        release="https://researchdata.tuwien.ac.at/records/0ewrv-8cb44",
    ),
    "robometer": SourceRelease(
        "Apache-2.0",
        f"{_HF}robometer/rbm-1m-ood",
        note="of robometer/rbm-1m-ood; the MIT rig's table jesbu1/rfm_new_mit_franka_rfm, read"
        " only to pair its camera copies, has no licence in the notes",
    ),
    "bdv2fail": SourceRelease(None, f"{_HF}paulpacaud/bdv2fail_test_dataset"),
    "roboarena": SourceRelease("MIT", f"{_HF}RoboArena/DataDump_08-05-2025"),
    "roboreward": SourceRelease("CC BY 4.0", f"{_HF}teetone/RoboReward"),
    "phail": SourceRelease(
        None,
        "https://github.com/Positronic-Robotics/positronic",
        access="no gate: a public S3 bucket readable without credentials (the release script)",
        note="the release script and leaderboard https://phail.ai state none",
        release="s3://positronic-public/phail/v1.0/",
    ),
    "robofac": SourceRelease(None, f"{_HF}MINT-SJTU/RoboFAC-dataset"),
    "reflect": SourceRelease(
        None,
        "https://github.com/real-stanford/reflect",
        access="no gate stated; files on the authors' web host, linked from the README",
        release="https://www.cs.columbia.edu/~liuzeyi/reflect_data",
    ),
}

NOT_STATED = "not stated"

#: How the releases' access is handled: what ``failbench sources fetch`` and the builder do
#: (sources/fetch.py, sources/__init__.py), for a gate the notes could not have seen.
ACCESS_NOTE = (
    "None of the 14 releases, as its card, page or code was read, states a gate, an agreement"
    " to accept or a form to fill in before download (PhAIL's bucket is readable without"
    " credentials). Those notes were taken from stored copies, so a gate added since would not"
    " show there. The build handles one as it handles any refusal: `failbench sources fetch`"
    " downloads the Hub sources with your own Hub login (`HF_TOKEN` or `hf auth login`, never"
    " a command-line argument), reports a repository the Hub answers gated, missing or"
    " unreachable as `<subset>: FAILED to fetch datasets/<repo>: <the Hub's reason>`, still"
    " fetches the others and records nothing for it in `sources.lock.json`; a `failbench build`"
    " of that subset then stops, naming the missing source folder, rather than build without"
    " it. Accept the"
    " gate on the dataset's Hub page with that account and fetch again. The four sources not"
    " on the Hub (rh20t, reassemble, phail, reflect) are downloaded by hand from where"
    " `failbench sources fetch --dry-run` prints, laid out as it says."
)


def source_datasets(subsets: Iterable[str]) -> list[str]:
    """The card's ``source_datasets``: each subset's Hub dataset ids (those ``failbench sources
    fetch`` downloads), or its release's URL for a source that is not on the Hub."""
    from ..sources.fetch import HUB_SOURCES

    out: list[str] = []
    for name in subsets:
        hub = HUB_SOURCES.get(name)
        ids = [r.repo_id for r in hub] if hub else [SOURCE_RELEASES[name].release or ""]
        out += [i for i in ids if i and i not in out]
    return out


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


def card_data(summary: EmitSummary, *, fixtures: bool = False) -> DatasetCardData:
    """The card's metadata: configs and ``dataset_info`` for ``default`` and each subset, and
    ``source_datasets`` (not for a fixture build: its rows come from no source release)."""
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
        source_datasets=None if fixtures else source_datasets(summary.subsets),
    )
    infos.to_dataset_card_data(data)
    return data


def front_matter(summary: EmitSummary, *, fixtures: bool = False) -> dict[str, Any]:
    """The card's YAML header as a dict (what :func:`render_card` writes)."""
    return card_data(summary, fixtures=fixtures).to_dict()


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def licence_table(summary: EmitSummary) -> str:
    """Markdown table: each subset's source, its licence as its release states it ("not
    stated" where it gives none), where that was read, and what it says of access."""
    lines = [
        "| subset | source | licence (as the release states it) | read at | access |",
        "|---|---|---|---|---|",
    ]
    for name in summary.subsets:
        rel = SOURCE_RELEASES[name]
        stated = rel.licence or f"**{NOT_STATED}**"
        if rel.note:
            stated += f" ({rel.note})"
        lines.append(
            f"| {name} | {_cell(SUBSETS[name].source)} | {_cell(stated)} | <{rel.read_at}> "
            f"| {_cell(rel.access)} |"
        )
    return "\n".join(lines)


def class_balance(summary: EmitSummary) -> str:
    """The subsets whose classes are far from even (failures outside 40-60%), with counts."""
    skewed = [
        f"{name} ({s.n_failure} failures, {s.n_success} successes)"
        for name, s in summary.subsets.items()
        if s.n and not 0.4 <= s.n_failure / s.n <= 0.6
    ]
    return ", ".join(skewed) if skewed else "none in this build"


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
    not_stated = sum(SOURCE_RELEASES[n].licence is None for n in summary.subsets)
    licences = (
        f"{licence_table(summary)}\n\n{not_stated} of these {len(summary.subsets)} releases"
        f' state no licence ("{NOT_STATED}"): ask their authors before you redistribute them.'
    )
    access = ACCESS_NOTE
    if fixtures:
        # Generated rows: no source release's licence or provenance is claimed for them.
        licences = (
            f"**Not applicable to this build.** Its rows ({fixtures}) were generated by"
            " `failbench fixtures`, not taken from the source releases, so no source licence"
            " applies to them and none is claimed here; the statements above describe the real"
            " FailBench release."
        )
        access = "Not applicable to this build: it downloaded nothing."
    body = template.substitute(
        n_samples=f"{summary.n:,}",
        n_failure=f"{summary.n_failure:,}",
        n_success=f"{summary.n_success:,}",
        n_subsets=len(summary.subsets),
        subset_table=subset_table(summary),
        build_info="\n".join(build_lines) or "- (no build information given)",
        licence_table=licences,
        access_note=access,
        class_balance=class_balance(summary),
        bibtex=citation(),
    )
    if fixtures:
        body = (
            f"> **Fixture build, not FailBench.** Every row of this build ({fixtures}) comes from"
            " source trees generated by `failbench fixtures` (synthetic videos and labels), not"
            " from the public source releases; it tests the pipeline and measures nothing.\n\n"
            + body.lstrip()
        )
    header = card_data(summary, fixtures=bool(fixtures)).to_yaml()
    return f"---\n{header}\n---\n\n{body.lstrip()}"

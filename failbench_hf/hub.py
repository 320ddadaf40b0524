"""Publishing to the Hugging Face Hub: the dataset folder, and the metric as an evaluate Space.

The dataset folder that ``failbench build`` writes is already the Hub layout (parquet shards with
embedded media and a card whose YAML declares the configs), so pushing it is one
``upload_folder``. The metric is staged first: the repository links ``scoring.py`` and
``subsets.py`` and ``tables.py`` into ``metrics/failbench_ba/`` so the package and the metric
share one implementation; the Space needs real files. Its ``app.py`` (in the folder, a gradio
app on the card's ``sdk_version``) scores a predictions file against the dataset's labels or
pasted columns, and shows ``failbench score``'s tables.

The token comes from the environment (``HF_TOKEN``) or the user's ``hf auth login``; it is never
printed or written anywhere.

Only files this module checked are uploaded: the card, the parquet shards (regular files that
are parquet, never symlinks: ``upload_folder`` follows a link and would upload whatever it points
to) and the build's own ``manifest.jsonl``; for the Space, the staged folder minus its marker.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import yaml

from .atomic import FolderRefused, StagedFolder
from .resources import DEFAULT_DATASET_REPO, metric_path
from .usage import UsageError

DEFAULT_METRIC_REPO = "metric-ai-lab/failbench_ba"


class PublishError(RuntimeError):
    """A folder that is not ready to publish, or a push that failed; the message says what is
    missing or what the Hub answered."""


class RepoIdError(PublishError, UsageError):
    """A repo id that is not ``owner/name`` as the Hub spells it: the caller's mistake (a
    ``--repo`` typed wrong), so a usage error (exit 2) where the id came from the command line.
    A caller that read the id from a file says so with an error of its own."""


#: Written into every folder :func:`stage_metric` makes; only such a folder is ever replaced.
STAGED_MARKER = ".failbench-space"
_PARQUET_MAGIC = b"PAR1"


@contextmanager
def hub_call(what: str) -> Iterator[None]:
    """A push that fails on the Hub's side as a :class:`PublishError` saying ``what`` failed and
    why (the exception chained). huggingface_hub raises its HTTP errors as ``OSError`` but a
    dropped connection as the HTTP client's own error class, and a missing token as yet
    another: one class, so a failed push is a failure (exit 1) whatever broke."""
    try:
        yield
    except PublishError:
        raise
    except Exception as exc:
        raise PublishError(f"{what} failed: {exc}") from exc


def _manifest_name() -> str:
    from .builder.manifest import MANIFEST_NAME

    return MANIFEST_NAME


def validate_repo_id(repo_id: str, what: str = "--repo") -> str:
    """``owner/name`` as the Hub spells it, or a :class:`RepoIdError` saying what is wrong.

    Checked before the id is used anywhere (it is pasted into the Space's ``app.py``).
    """
    from huggingface_hub.errors import HFValidationError
    from huggingface_hub.utils import validate_repo_id as hub_validate

    if not isinstance(repo_id, str) or repo_id.count("/") != 1:
        raise RepoIdError(f"{what} {repo_id!r}: expected owner/name, e.g. {DEFAULT_METRIC_REPO}")
    try:
        hub_validate(repo_id)
    except HFValidationError as exc:
        raise RepoIdError(f"{what} {repo_id!r}: not a valid Hub repo id ({exc})") from exc
    return repo_id


def read_front_matter(card: Path) -> dict:
    """The YAML header of a card, or a :class:`PublishError` naming the file and the problem."""
    text = card.read_text(encoding="utf-8")
    lines = text.splitlines()
    if not lines or lines[0].strip() != "---":
        raise PublishError(
            f"{card}: no YAML front matter (the card must start with a line '---', then the "
            "YAML header with configs, then '---')"
        )
    try:
        end = next(i for i, line in enumerate(lines[1:], start=1) if line.strip() == "---")
    except StopIteration:
        raise PublishError(f"{card}: the YAML front matter is not closed by a line '---'") from None
    try:
        header = yaml.safe_load("\n".join(lines[1:end]))
    except yaml.YAMLError as exc:
        raise PublishError(f"{card}: the YAML front matter is not valid YAML ({exc})") from exc
    if not isinstance(header, dict):
        raise PublishError(f"{card}: the YAML front matter is not a mapping")
    return header


def _check_shard(path: Path, folder: Path) -> None:
    rel = path.relative_to(folder)
    if path.is_symlink():
        raise PublishError(
            f"{folder}: {rel} is a symlink (to {os.readlink(path)}); upload_folder would upload "
            "what it points to. Copy the real shard in place."
        )
    if not path.is_file():
        raise PublishError(f"{folder}: {rel} is not a regular file")
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(4)
        fh.seek(max(0, size - 4))
        tail = fh.read(4)
    if size < 12 or head != _PARQUET_MAGIC or tail != _PARQUET_MAGIC:
        raise PublishError(f"{folder}: {rel} is not a parquet file (no PAR1 header and footer)")


def fixture_sources(folder: str | Path) -> dict[str, str]:
    """``{subset: scale}`` of a built folder's subsets made from generated fixture trees, as its
    manifest records them (empty for a release build, or a folder without a manifest)."""
    from .builder.manifest import ManifestError, load_manifest

    path = Path(folder) / _manifest_name()
    if not path.is_file():
        return {}
    try:
        return dict(load_manifest(path).fixtures)
    except ManifestError as exc:
        raise PublishError(str(exc)) from exc


def check_dataset_folder(folder: str | Path) -> list[Path]:
    """The files a dataset push would upload, after checking the folder is a built FailBench:
    the card (with a YAML header declaring configs), every ``data/<subset>/test-*.parquet``
    (regular parquet files) and the build's ``manifest.jsonl`` when present. Nothing else."""
    folder = Path(folder)
    card = folder / "README.md"
    if card.is_symlink() or not card.is_file():
        raise PublishError(
            f"{folder}: no README.md dataset card (is this a `failbench build` output?)"
        )
    header = read_front_matter(card)
    if not header.get("configs"):
        raise PublishError(f"{card}: the YAML header declares no configs")
    shards = sorted(folder.glob("data/*/test-*.parquet"))
    if not shards:
        raise PublishError(f"{folder}: no parquet shards under data/<subset>/")
    for shard in shards:
        _check_shard(shard, folder)
    # eval.yaml registers the repo as a Hub benchmark; like the card, only a regular file.
    evaluation = folder / "eval.yaml"
    if evaluation.is_symlink() or (evaluation.exists() and not evaluation.is_file()):
        raise PublishError(f"{folder}: eval.yaml is not a regular file")
    files = [card, *([evaluation] if evaluation.is_file() else []), *shards]
    manifest = folder / _manifest_name()
    if manifest.exists() or manifest.is_symlink():
        if manifest.is_symlink() or not manifest.is_file():
            raise PublishError(f"{folder}: {manifest.name} is not a regular file")
        files.append(manifest)
    return files


def stage_metric(out_dir: str | Path, repo_id: str = DEFAULT_METRIC_REPO) -> Path:
    """Copy the metric folder into ``out_dir`` as a Space: links resolved (``app.py`` is one of
    its files), plus a marker naming ``repo_id``.

    ``out_dir`` is a :class:`~failbench_hf.atomic.StagedFolder` (kind ``space``): it may exist
    only as an empty folder or as a folder this function made before, holding no file it did
    not write; anything else is refused, never deleted. The folder is built beside ``out_dir``
    and swapped into place.
    """
    validate_repo_id(repo_id)
    out_dir = Path(out_dir)
    staged = StagedFolder(
        out_dir, "space", command="push_metric", what="a Space folder staged by push_metric"
    )
    try:
        staged.check_target()
        staged.clean_leftovers()
        with staged:
            shutil.copytree(
                metric_path(),
                staged.path,
                symlinks=False,
                ignore=shutil.ignore_patterns("__pycache__"),
                dirs_exist_ok=True,
            )
            staged.commit(info={"staged_by": "failbench_hf.hub.stage_metric", "repo": repo_id})
    except FolderRefused as exc:
        raise PublishError(str(exc)) from None
    return out_dir


def staged_files(staged: str | Path) -> list[Path]:
    """The files of a staged Space that are uploaded (everything but the marker)."""
    staged = Path(staged)
    return sorted(p for p in staged.rglob("*") if p.is_file() and p.name != STAGED_MARKER)


def push_dataset(
    folder: str | Path,
    repo_id: str = DEFAULT_DATASET_REPO,
    *,
    private: bool = False,
    revision: str | None = None,
    message: str = "Upload FailBench",
) -> str:
    """Create (if needed) and upload the dataset repo; returns the commit URL."""
    from huggingface_hub import HfApi

    validate_repo_id(repo_id)
    files = check_dataset_folder(folder)
    api = HfApi()
    with hub_call(f"upload to datasets/{repo_id}"):
        api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
        info = api.upload_folder(
            repo_id=repo_id,
            repo_type="dataset",
            folder_path=str(folder),
            revision=revision,
            commit_message=message,
            allow_patterns=[f.relative_to(Path(folder)).as_posix() for f in files],
        )
    return str(info.commit_url)


def push_metric(
    repo_id: str = DEFAULT_METRIC_REPO,
    *,
    staging: str | Path | None = None,
    message: str = "Upload failbench_ba",
) -> str:
    """Stage the metric and upload it as a gradio Space; returns the commit URL."""
    from huggingface_hub import HfApi

    validate_repo_id(repo_id)
    with tempfile.TemporaryDirectory() as tmp:
        staged = stage_metric(staging or Path(tmp) / "failbench_ba", repo_id)
        api = HfApi()
        with hub_call(f"upload to spaces/{repo_id}"):
            api.create_repo(repo_id, repo_type="space", space_sdk="gradio", exist_ok=True)
            info = api.upload_folder(
                repo_id=repo_id,
                repo_type="space",
                folder_path=str(staged),
                commit_message=message,
                ignore_patterns=[STAGED_MARKER],
            )
    return str(info.commit_url)

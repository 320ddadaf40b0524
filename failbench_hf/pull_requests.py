"""The two pull requests a scored submission opens on the Hub, and their dry runs.

1. :func:`submission_files`: the leaderboard PR on the results dataset repo
   (``upload_scripts/push_submission.py``): ``submissions/<org>__<name>/<revision>/`` with the
   predictions and metadata, plus ``eval_results/<org>__<name>.yaml``.
2. :func:`model_results_files`: the PR on the model's own repo
   (``upload_scripts/push_model_results.py``): :data:`MODEL_RESULTS_PATH`, the same scores in
   the form the Hub reads from a model repo's ``.eval_results/`` folder, each entry's ``source``
   linking the leaderboard submission (the first PR's URL), so the model page's score leads to
   the predictions it came from.

Both are built from the submission folder, validated and scored here against the dataset's own
labels (never from a scores file someone hands over), and both name the dataset only under
:func:`~.results.leaderboard.reference.eval_results_target`'s rule (a Hub dataset at a pinned commit). The YAML is
huggingface_hub's own ``.eval_results`` form (:mod:`.results.leaderboard.hub_forms`). :func:`open_pull_request`
sends one commit on a new PR branch with ``HfApi.create_commit(create_pr=True)``; the token is
whatever huggingface_hub resolves (``HF_TOKEN`` from the environment, else the saved ``hf auth
login``): never an argument, never printed, never written into a file.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from .results.leaderboard.hub_forms import (
    BENCHMARK_TASK,
    eval_result_entries,
    eval_results_yaml,
    slug,
)
from .results.leaderboard.reference import describe_dataset, eval_results_target, reference_summary
from .results.leaderboard.submission import (
    METADATA_FILE,
    PREDICTIONS_FILE,
    SubmissionArgumentError,
    SubmissionError,
    Validation,
)

#: Where the Hub reads a model's scores on this benchmark (one file per benchmark).
MODEL_RESULTS_PATH = f".eval_results/{BENCHMARK_TASK}.yaml"
#: How the model page names the link each entry's ``source.url`` points at.
SOURCE_NAME = "FailBench leaderboard submission"


def _validated(folder: Path, dataset: str | None) -> Validation:
    from .results.leaderboard.submission import validate_submission

    validation = validate_submission(folder, dataset)
    if not validation.ok:
        raise SubmissionError(
            f"{folder}: invalid submission, nothing uploaded:\n  "
            + "\n  ".join(validation.problems)
        )
    return validation


def _entries(validation: Validation, target: tuple[str, str], source_url: str | None) -> list:
    from .results.leaderboard.board import score_submission

    row = score_submission(validation, bootstrap=0)
    return eval_result_entries(
        row,
        target[0],
        dataset_revision=target[1],
        source_url=source_url,
        source_name=SOURCE_NAME if source_url else None,
    )


def submission_files(
    folder: str | Path, dataset: str | None, allow_test_dataset: bool = False
) -> dict[str, bytes]:
    """``{path_in_repo: bytes}`` of the leaderboard PR; raises :class:`SubmissionError` when the
    submission is invalid, or when it was scored on a dataset that is not a Hub dataset at a
    pinned commit (unless ``allow_test_dataset``: then the PR carries no eval results, only the
    submission)."""
    folder = Path(folder)
    validation = _validated(folder, dataset)
    meta = validation.metadata
    scored_on = reference_summary(validation.reference)
    # The leaderboard's rule: eval results name a Hub dataset at its commit, or are not made.
    target = eval_results_target(scored_on)
    if target is None and not allow_test_dataset:
        raise SubmissionError(
            f"{folder}: scored on {describe_dataset(scored_on)}, not a Hub dataset at a pinned"
            " revision: its eval results would name a dataset that was not scored; run on the"
            " benchmark's dataset (--allow-test-dataset to try the upload path without them)"
        )
    base = f"submissions/{slug(meta['model'])}/{meta.get('revision') or 'main'}"
    files = {
        f"{base}/{PREDICTIONS_FILE}": (folder / PREDICTIONS_FILE).read_bytes(),
        f"{base}/{METADATA_FILE}": (folder / METADATA_FILE).read_bytes(),
    }
    if target is not None:
        entries = _entries(validation, target, None)
        files[f"eval_results/{slug(meta['model'])}.yaml"] = eval_results_yaml(entries).encode()
    return files


def check_source_url(url: str) -> str:
    """``url`` if it can be published as every entry's ``source.url``: an http(s) URL with a
    host, no user name or password (a token pasted into a URL is refused, and not echoed), no
    whitespace; else a :class:`SubmissionArgumentError` saying which rule failed (``--source``
    is typed on the command line: a usage error)."""
    if not isinstance(url, str) or not url or any(c.isspace() for c in url):
        raise SubmissionArgumentError("--source: expected the submission's URL (no spaces)")
    parts = urlsplit(url)
    if parts.username is not None or parts.password is not None:
        raise SubmissionArgumentError(
            "--source: the URL carries a user name or password; give the submission's public URL"
        )
    if parts.scheme not in ("https", "http") or not parts.hostname:
        raise SubmissionArgumentError(
            f"--source {url[:200]!r}: expected an http(s) URL of the submission, e.g. the pull"
            " request push_submission printed"
        )
    return url


def model_results_files(
    folder: str | Path, dataset: str | None, source_url: str
) -> tuple[str, dict[str, bytes]]:
    """``(model repo, {MODEL_RESULTS_PATH: bytes})``: the PR on the submission's model repo.

    The entries are the leaderboard PR's (:func:`submission_files`), each with ``source``
    ``{url: source_url, name: SOURCE_NAME}``. Refused, like the leaderboard's eval results,
    for a submission scored on anything but a Hub dataset at a pinned commit: the model page
    would show a score on ``mini`` or a local build as the benchmark's.
    """
    from .hub import PublishError, validate_repo_id

    check_source_url(source_url)
    folder = Path(folder)
    validation = _validated(folder, dataset)
    model = validation.metadata["model"]
    try:
        validate_repo_id(model, "metadata.yaml model")
    except PublishError as exc:
        raise SubmissionError(f"{folder / METADATA_FILE}: {exc}") from None
    scored_on = reference_summary(validation.reference)
    target = eval_results_target(scored_on)
    if target is None:
        raise SubmissionError(
            f"{folder}: scored on {describe_dataset(scored_on)}, not a Hub dataset at a pinned"
            f" revision: a model page cannot show it as a score on the benchmark; nothing to"
            f" open on {model}"
        )
    entries = _entries(validation, target, source_url)
    return model, {MODEL_RESULTS_PATH: eval_results_yaml(entries).encode()}


#: The kind of the folder a ``--dry-run`` stages (:class:`~failbench_hf.atomic.StagedFolder`).
DRY_RUN_KIND = "pull-request"


def write_dry_run(files: Mapping[str, bytes], out: str | Path, command: str) -> list[Path]:
    """Stage ``files`` at their repo paths in the folder ``out`` (what the PR would add), as a
    :class:`~failbench_hf.atomic.StagedFolder`: ``out`` may be new, empty or a dry run staged
    before (replaced whole); a folder of anything else is refused
    (:class:`~failbench_hf.atomic.FolderRefused`), never written into. A path that would
    leave ``out`` is refused. Returns the staged files' paths."""
    from .atomic import StagedFolder, write_bytes_atomic
    from .sources.base import resolve_inside

    staged = StagedFolder(
        out,
        DRY_RUN_KIND,
        command=command,
        what=f"a pull request {command} staged",
        flag="--dry-run",
    )
    staged.check_target()
    staged.clean_leftovers()
    with staged:
        for path_in_repo, data in files.items():
            write_bytes_atomic(
                resolve_inside(staged.path, path_in_repo, "upload path", command), data
            )
        staged.commit()
    return [staged.target / p for p in files]


def dry_run(
    files: Mapping[str, bytes], out: str | Path, command: str, destination: str, *, show: bool
) -> None:
    """A script's ``--dry-run OUT``: stage ``files`` (:func:`write_dry_run`), print each staged
    path (and, with ``show``, each file's text: what would be sent) and where the PR would go.
    A folder refused raises :class:`~failbench_hf.atomic.FolderRefused` (a failure by
    :func:`failbench_hf.cli.exit_code`)."""
    staged = write_dry_run(files, out, command)
    for path in staged:
        print(path)
    if show:
        for path_in_repo, data in files.items():
            print(f"--- {path_in_repo} ({len(data)} bytes)\n{data.decode()}", end="")
    print(f"{len(files)} file(s) would go to a pull request on {destination}")
    return 0


def open_pull_request(
    files: Mapping[str, bytes],
    repo: str,
    *,
    repo_type: str,
    title: str,
    description: str,
) -> str:
    """One commit adding ``files`` on a new PR branch of ``repo``; returns the PR's URL. A PR
    the Hub does not open (network, auth, a missing repo) is a
    :class:`~failbench_hf.hub.PublishError` naming the repo and the Hub's answer."""
    from huggingface_hub import CommitOperationAdd, HfApi

    from .hub import hub_call

    api = HfApi()  # token: HF_TOKEN or the saved login, resolved by huggingface_hub itself
    operations = [CommitOperationAdd(path_in_repo=p, path_or_fileobj=b) for p, b in files.items()]
    where = repo if repo_type == "model" else f"{repo_type}s/{repo}"
    with hub_call(f"pull request on {where}"):
        info: Any = api.create_commit(
            repo_id=repo,
            repo_type=repo_type,
            operations=operations,
            commit_message=title,
            commit_description=description,
            create_pr=True,
        )
    return str(info.pr_url or info.commit_url)

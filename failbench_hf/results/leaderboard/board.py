"""The leaderboard: every submission under a folder scored against one reference and ranked.

:func:`build_leaderboard` validates each submission (:mod:`.submission`) against the one
reference (:mod:`.reference`), scores the valid ones with bootstrap CIs
(:func:`score_submission`, through :func:`failbench_hf.eval.join.score_joined` and
:func:`failbench_hf.scoring.score`), lists the invalid or hostile ones as rejected, adds
the paper's published panel as rows marked ``reported`` (``data/paper_panel.csv``) so a new
model is read beside the paper, and ranks by macro balanced accuracy (the paper's rows among
the submissions only when the reference is the benchmark itself). The files written from the
board are :mod:`.files`; the Hub's forms are :mod:`.hub_forms`.
"""

from __future__ import annotations

import csv
import os
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ...eval.join import score_joined
from ...eval.prediction_lines import Problems
from ...scoring import subset_score_key
from ...subsets import PAPER_ORDER
from .files import SUMMARY, Leaderboard
from .reference import (
    BENCHMARK_DATASET,
    PAPER_DATASET,
    PAPER_N,
    comparable_with_paper,
    is_hub_dataset,
    leaderboard_reference,
    reference_summary,
)
from .submission import (
    METADATA_FILE,
    SubmissionError,
    Validation,
    claimed_dataset,
    parse_params,
    validate_submission,
)

DEFAULT_BOOTSTRAP = 1000
PANEL_FILE = Path(__file__).resolve().parents[2] / "data" / "paper_panel.csv"
#: The reason a submission that crashed the scorer is rejected with (never expected).
UNREADABLE = "could not be scored"


# --- scoring into rows -------------------------------------------------------------------------


def score_submission(
    validation: Validation, *, bootstrap: int = DEFAULT_BOOTSTRAP, seed: int = 0
) -> dict[str, Any]:
    """The leaderboard row of a valid submission (scores with bootstrap CIs)."""
    if not validation.ok or validation.joined is None:
        raise SubmissionError(
            f"{validation.folder}: invalid submission:\n  "
            + "\n  ".join(validation.problems.lines())
        )
    results = score_joined(validation.joined, bootstrap=bootstrap, seed=seed)
    meta = validation.metadata
    row: dict[str, Any] = {
        "kind": "submission",
        "model": meta["model"],
        "revision": meta.get("revision"),
        "detector": (meta.get("detector") or {}).get("name"),
        "type": meta["type"],
        "weights": meta["weights"],
        "params": parse_params(meta.get("params")),
        "date": str(meta["date"]),
        "n_samples": results["n_samples"],
        "n_invalid": results["n_invalid"],
        "path": str(validation.folder),
        **_dataset_fields(reference_summary(validation.joined.reference)),
    }
    for key in SUMMARY:
        _put(row, key, results, key)
    for s in PAPER_ORDER:
        key = subset_score_key(results, s)
        if key is not None:
            _put(row, s, results, key)
    return row


def _dataset_fields(d: Mapping[str, Any]) -> dict[str, Any]:
    """The columns that say what a row was scored on: every row of every output carries them."""
    at = f"@{d['revision'][:12]}" if d.get("revision") else ""
    return {
        "dataset": f"{d.get('id')}{at}",
        "dataset_id": d.get("id"),
        "dataset_revision": d.get("revision"),
        "dataset_fingerprint": d.get("fingerprint"),
    }


def _put(row: dict[str, Any], name: str, results: Mapping[str, Any], key: str) -> None:
    row[name] = results.get(key)
    if f"{key}_ci_low" in results:
        row[f"{name}_ci"] = [results[f"{key}_ci_low"], results[f"{key}_ci_high"]]


def reported_panel(path: Path = PANEL_FILE) -> list[dict[str, Any]]:
    """The paper's published panel as leaderboard rows marked ``reported``."""
    rows = []
    with path.open(newline="", encoding="utf-8") as fh:
        for number, raw in enumerate(csv.DictReader(fh), start=2):
            try:
                row: dict[str, Any] = {
                    "kind": "reported",
                    "model": raw["model"],
                    "hub_model": raw["hub_model"] or None,
                    "type": raw["type"],
                    "weights": raw["weights"],
                    "params": parse_params(raw["params"] or None),
                    "source": "paper (tab:results, tab:results-subsets)",
                    # The paper scored its panel on the full benchmark.
                    "n_samples": PAPER_N,
                    **_dataset_fields(PAPER_DATASET),
                }
                for key in (*SUMMARY, *PAPER_ORDER):
                    row[key] = float(raw[key])
            except (KeyError, ValueError, SubmissionError) as exc:
                raise SubmissionError(f"{path}:{number}: bad reported row ({exc})") from exc
            rows.append(row)
    return rows


def find_submissions(root: str | Path) -> list[Path]:
    """Every folder under ``root`` (``root`` included) that holds an entry named
    ``metadata.yaml`` of any kind (a FIFO or a link is a submission to reject, not to skip).
    Links to folders are not followed: a link to ``/`` does not walk the file system."""
    root = Path(root)
    if not root.is_dir():
        raise SubmissionError(f"{root}: not a folder of submissions")
    found = []
    for here, dirs, files in os.walk(root, followlinks=False):
        dirs.sort()
        if METADATA_FILE in files or METADATA_FILE in dirs:
            found.append(Path(here))
    return sorted(found)


def default_dataset(root: str | Path) -> tuple[str, str]:
    """The one reference of a board given no ``--dataset``, and the sentence that says why.

    The dataset every submission under ``root`` names, when they all name the same one and it
    can be opened by name (``mini``, a Hub id): a researcher's board of their own runs on mini
    is scored on mini, offline. Otherwise the benchmark; the submissions made on anything else
    are rejected as ever, each saying what it was made on.
    """
    claimed = Counter(claimed_dataset(folder) for folder in find_submissions(root))
    if len(claimed) == 1:
        (only,) = claimed
        if only == "mini" or is_hub_dataset(only):
            n = claimed[only]
            return only, f"scored on {only}, the dataset all {n} submission(s) under {root} name"
    named = ", ".join(f"{d or 'none'} ({n})" for d, n in sorted(claimed.items(), key=str))
    return BENCHMARK_DATASET, (
        f"scored on the benchmark, {BENCHMARK_DATASET} (from the Hub); the submissions under"
        f" {root} name {named or 'no dataset'}"
    )


def build_leaderboard(
    root: str | Path,
    dataset: str | None = None,
    *,
    revision: str | None = None,
    bootstrap: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
    include_reported: bool = True,
    progress: bool = True,
) -> Leaderboard:
    """Validate and score every submission under ``root`` against ONE reference; add the
    paper's rows.

    The reference is ``dataset`` (given once, for every submission), else
    :func:`default_dataset`'s (the submissions' one dataset, or the benchmark,
    :data:`BENCHMARK_DATASET`); a Hub dataset at ``revision``, default ``main``, pinned to its
    commit.
    What a submission's metadata names is checked against it, never used instead: one made on
    another dataset (``mini``, a build shipped in its own folder) is rejected, saying what it
    was made on. An invalid or hostile submission is listed in ``rejected`` with its problems
    and the others are scored. Rows are sorted by macro BA; the paper's rows are ranked among
    them only when the reference is the benchmark (:func:`comparable_with_paper`), else they
    are listed after, unranked.
    """
    from tqdm.auto import tqdm

    reference = leaderboard_reference(dataset or default_dataset(root)[0], revision)
    summary = reference_summary(reference)
    folders = find_submissions(root)
    rows, rejected = [], []
    for folder in tqdm(folders, desc="submissions", unit="sub", disable=not progress):
        try:
            v = validate_submission(folder, reference=reference)
            row = score_submission(v, bootstrap=bootstrap, seed=seed) if v.ok else None
        except Exception as exc:  # a bug must not take the board down; the fuzz test bans this
            v = Validation(
                folder, problems=Problems([f"{folder}: {UNREADABLE} ({type(exc).__name__}: {exc})"])
            )
            row = None
        if row is None:
            rejected.append({"path": str(folder), "problems": v.problems.lines()})
            continue
        rows.append(row)
    ranked = rows
    unranked: list[dict[str, Any]] = []
    if include_reported:
        if comparable_with_paper(summary):
            ranked = rows + reported_panel()
        else:
            unranked = reported_panel()
    key = lambda r: (r.get("macro_ba") is None, -(r.get("macro_ba") or 0.0))  # noqa: E731
    ranked.sort(key=key)
    unranked.sort(key=key)
    for rank, row in enumerate(ranked, start=1):
        row["rank"] = rank
    for row in unranked:
        row["rank"] = None
    return Leaderboard(ranked + unranked, rejected, {"reference": summary})

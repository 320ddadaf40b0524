"""The failbench_ba Space: FailBench's balanced accuracy on predictions as users have them.

    python app.py [--reference DATASET] [--revision REV] [--host H] [--port P]
    python metrics/failbench_ba/app.py --reference mini     # from a checkout of failbench-hf

Two ways in, both computed by this folder's evaluate metric (``failbench_ba.py``, the same code
as ``failbench_hf.scoring``) and shown as the tables ``failbench score`` prints:

* **Predictions file**: a ``predictions.jsonl`` (a run's or a leaderboard submission's), one
  JSON object per line with ``sample_id`` and ``prediction`` (0 failure, 1 success, -1
  invalid). Each line is read and checked by ``prediction_lines.py``, the package's own line
  check (linked beside ``scoring.py``), so the Space refuses what ``failbench score`` refuses,
  naming the line (the first ten problems, then the count of the rest). With the run's
  ``config.json`` or the submission's ``metadata.yaml`` beside it, every prediction must also
  follow from its ``raw_output`` by the parser that names (``parsing.py``, linked too). The
  labels and subsets are the reference dataset's, looked up by ``sample_id``: a ``label`` in
  the file is never scored, and one that disagrees with the dataset is refused, as ``failbench
  score`` does. Each subset the file touches must be answered whole.
* **Columns**: predictions, references and subsets pasted one value per line, exactly what
  ``evaluate``'s ``compute`` takes. These references are the user's own: the result is the
  metric on them, headed as such, not a FailBench score.

The reference dataset is ``--reference`` or ``FAILBENCH_REFERENCE`` (a Space variable), default
the benchmark ``metric-ai-lab/failbench``: a Hub id (pinned to the commit ``--revision`` /
``FAILBENCH_REVISION``, default ``main``, points at), a local dataset folder, or ``mini`` when
the failbench-hf package is installed. Its test shards are fetched once (the Hugging Face cache
keeps them) and only their ``sample_id``, ``subset`` and ``label`` columns are read, on the first
request.
"""

from __future__ import annotations

import argparse
import fnmatch
import functools
import importlib
import json
import os
import re
import sys
import tempfile
import types
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent

try:
    import gradio as gr
except ImportError:  # a script run outside the Space's environment: say what it needs
    _sdk = re.search(r"^sdk_version: *(\S+)", (HERE / "README.md").read_text("utf-8"), re.M)
    sys.exit(
        f"app.py: gradio is not installed; the Space runs on gradio {_sdk.group(1)} (the card's"
        f" sdk_version) with requirements.txt: pip install gradio=={_sdk.group(1)} -r"
        f" {HERE / 'requirements.txt'}"
    )
DEFAULT_REFERENCE = "metric-ai-lab/failbench"
INDEX_COLUMNS = ("sample_id", "subset", "label")
MAX_FILE_BYTES = 256 << 20
#: A run's config.json or a submission's metadata.yaml is a few kilobytes.
MAX_CONFIG_BYTES = 1 << 20

# tables.py, scoring.py and subsets.py use relative imports: load this folder as a package,
# whatever it is called (a Space checks it out as /home/user/app).
_PKG = "_failbench_ba_space"
if _PKG not in sys.modules:
    _package = types.ModuleType(_PKG)
    _package.__path__ = [str(HERE)]
    sys.modules[_PKG] = _package
tables = importlib.import_module(f"{_PKG}.tables")
lines = importlib.import_module(f"{_PKG}.prediction_lines")
scoring = importlib.import_module(f"{_PKG}.scoring")


@functools.lru_cache(maxsize=1)
def metric():
    """This folder's evaluate metric (offline: it is a local folder)."""
    import evaluate

    return evaluate.load(str(HERE), keep_in_memory=True, cache_dir=tempfile.mkdtemp())


@dataclass
class ReferenceIndex:
    """The reference dataset's ids, subsets and labels, in dataset order."""

    name: str
    sample_ids: list[str]
    subset_of: dict[str, str]
    label_of: dict[str, int]


def _is_test_shard(name: str) -> bool:
    parts = name.split("/")
    return len(parts) == 3 and parts[0] == "data" and fnmatch.fnmatch(parts[2], "test-*.parquet")


def _parquet_files(spec: str, revision: str | None) -> tuple[str, list[str]]:
    """``(name as shown, local parquet files of the test split)``. A Hub dataset is pinned to
    the commit ``revision`` (default ``main``) points at; its shards are downloaded once into
    the Hugging Face cache."""
    if spec == "mini":
        from failbench_hf.builder.mini import ensure_mini_dataset  # only from a checkout

        spec = str(ensure_mini_dataset())
    folder = Path(spec).expanduser()
    if folder.is_dir():
        files = sorted(str(p) for p in folder.glob("data/*/*.parquet") if _is_test_shard(
            p.relative_to(folder).as_posix()))  # fmt: skip
        return str(folder), files
    from huggingface_hub import HfApi, hf_hub_download

    info = HfApi().dataset_info(spec, revision=revision or "main")
    names = sorted(s.rfilename for s in info.siblings or [] if _is_test_shard(s.rfilename))
    files = [hf_hub_download(spec, name, repo_type="dataset", revision=info.sha) for name in names]
    return f"{spec}@{info.sha}", files


@functools.lru_cache(maxsize=4)
def load_reference(spec: str, revision: str | None = None) -> ReferenceIndex:
    """The index columns of ``spec``; a gr.Error naming the dataset when it cannot be read."""
    import pyarrow.parquet as pq

    try:
        name, files = _parquet_files(spec, revision)
        if not files:
            raise ValueError("no data/<subset>/test-*.parquet files")
        ids, subset_of, label_of = [], {}, {}
        for f in files:
            table = pq.read_table(f, columns=list(INDEX_COLUMNS)).to_pydict()
            for sid, subset, label in zip(*(table[c] for c in INDEX_COLUMNS), strict=True):
                if sid in subset_of:
                    raise ValueError(f"sample_id {sid!r} appears twice")
                ids.append(sid)
                subset_of[sid], label_of[sid] = subset, int(label)
    except Exception as exc:  # not found, offline, not FailBench: say which dataset, and why
        raise gr.Error(f"reference dataset {spec!r} cannot be read: {exc}") from exc
    return ReferenceIndex(name, ids, subset_of, label_of)


def _reference() -> ReferenceIndex:
    return load_reference(
        os.environ.get("FAILBENCH_REFERENCE") or DEFAULT_REFERENCE,
        os.environ.get("FAILBENCH_REVISION") or None,
    )


def _counts(predictions, references, subsets) -> dict[str, dict[str, int]]:
    counts: dict[str, dict[str, int]] = {}
    for p, r, s in zip(predictions, references, subsets, strict=True):
        c = counts.setdefault(s, {"n": 0, "n_failure": 0, "n_success": 0, "n_invalid": 0})
        c["n"] += 1
        c["n_failure" if r == 0 else "n_success"] += 1
        c["n_invalid"] += int(p == -1)
    return counts


def _compute(predictions, references, subsets, invalid: str, bootstrap) -> dict:
    try:
        return metric().compute(
            predictions=predictions,
            references=references,
            subsets=subsets,
            invalid=invalid,
            bootstrap=int(bootstrap or 0),
        )
    except ValueError as exc:
        raise gr.Error(str(exc).splitlines()[0]) from exc


def _refuse(problems) -> None:
    raise gr.Error("\n".join(lines.shown_lines(problems)))


def _config_parser(path: str | None):
    """The parser named by a run's ``config.json`` or a submission's ``metadata.yaml``
    (:func:`prediction_lines.run_parser`, the CLI's rule), or None when none was given."""
    if not path:
        return None
    name = Path(path).name
    try:
        if os.path.getsize(path) > MAX_CONFIG_BYTES:
            raise ValueError(f"larger than {MAX_CONFIG_BYTES >> 10} KB")
        text = Path(path).read_text(encoding="utf-8")
        if name.endswith((".yaml", ".yml")):
            safe_yaml = importlib.import_module(f"{_PKG}.safe_yaml")
            config = safe_yaml.safe_load_bounded(text)
        else:
            config = json.loads(text)
        if not isinstance(config, dict):
            raise ValueError("not a mapping")
        parser = lines.run_parser(config)
    except (OSError, UnicodeDecodeError, RecursionError) as exc:
        raise gr.Error(f"{name}: cannot be read ({type(exc).__name__})") from exc
    except Exception as exc:  # not JSON/YAML, or a parser it names cannot be made
        raise gr.Error(f"{name}: not a run's config.json or a submission's metadata.yaml"
                       f" ({str(exc).splitlines()[0][:200]})") from exc  # fmt: skip
    if parser is None:
        raise gr.Error(f"{name}: names no detector config, so no parser to check answers by")
    return parser


def score_file(
    path: str | None,
    invalid: str = scoring.INVALID_DEFAULT,
    bootstrap: float = 0,
    config: str | None = None,
) -> tuple[str, dict]:
    """A predictions.jsonl joined by sample_id to the reference's labels -> (tables, results).

    Every line is checked by the package's one line check (``prediction_lines``), read as a
    stream; only the first ten problems are kept, the rest counted. With ``config`` (the run's
    config.json or the submission's metadata.yaml), each prediction must follow from its
    raw_output by the parser it names."""
    if not path:
        raise gr.Error("upload a predictions.jsonl first")
    if os.path.getsize(path) > MAX_FILE_BYTES:
        raise gr.Error(f"the file is larger than {MAX_FILE_BYTES >> 20} MB")
    parser = _config_parser(config)
    ref = _reference()
    # The package's own reader of answers: every line checked, the problems bounded.
    name = Path(path).name
    found = lines.read_answer_lines(Path(path), parser, name)
    problems = lines.Problems(found.problems)
    if found.torn_line is not None:
        problems.append(f"{name}:{found.torn_line}: the last line is incomplete (no newline)")
    answers: dict[str, int] = {}
    for a in found.answers:
        where = f"{name}:{a.line}: sample {a.sample_id[:80]!r}"
        if a.sample_id not in ref.label_of:
            problems.append(f"{where} is not in {ref.name}")
        elif a.label is not None and a.label != ref.label_of[a.sample_id]:
            problems.append(
                f"{where}: label {a.label} disagrees with the dataset's"
                f" {ref.label_of[a.sample_id]} (labels come from the dataset)"
            )
        else:
            answers[a.sample_id] = a.prediction
    if problems:
        _refuse(problems)
    if not answers:
        raise gr.Error("the file holds no predictions")
    touched = {ref.subset_of[sid] for sid in answers}
    chosen = [sid for sid in ref.sample_ids if ref.subset_of[sid] in touched]
    missing = [sid for sid in chosen if sid not in answers]
    if missing:
        by_subset: dict[str, int] = {}
        for sid in missing:
            by_subset[ref.subset_of[sid]] = by_subset.get(ref.subset_of[sid], 0) + 1
        _refuse(
            [
                f"incomplete: no prediction for {n} sample(s) of {s}; the Space scores whole"
                " subsets (`failbench score --allow-partial` scores a partial run)"
                for s, n in sorted(by_subset.items())
            ]
        )
    predictions = [answers[sid] for sid in chosen]
    references = [ref.label_of[sid] for sid in chosen]
    subsets = [ref.subset_of[sid] for sid in chosen]
    results = _compute(predictions, references, subsets, invalid, bootstrap)
    title = f"FailBench — {Path(path).name}, labels from {ref.name}"
    text = tables.format_results_table(
        results, title=title, counts=_counts(predictions, references, subsets)
    )
    checked = "" if parser is None else "; every prediction follows from its raw_output"
    return text + f"\nscored {len(chosen)} samples: {', '.join(sorted(touched))}{checked}", results


def _column(text: str | None) -> list[str]:
    """One value per line (or comma-separated), blanks dropped."""
    return [v.strip() for v in (text or "").replace(",", "\n").splitlines() if v.strip()]


def score_columns(
    predictions: str,
    references: str,
    subsets: str,
    invalid: str = scoring.INVALID_DEFAULT,
    bootstrap: float = 0,
) -> tuple[str, dict]:
    """evaluate's compute on pasted columns -> (tables, results). The references are the user's."""
    preds, refs, subs = _column(predictions), _column(references), _column(subsets)
    if not (len(preds) == len(refs) == len(subs)) or not preds:
        raise gr.Error(
            f"the three columns need the same, non-zero length; got {len(preds)} predictions,"
            f" {len(refs)} references and {len(subs)} subsets"
        )
    results = _compute(preds, refs, subs, invalid, bootstrap)
    numbers = metric_module().as_numbers
    counts = _counts(numbers(preds, "predictions"), numbers(refs, "references"), subs)
    title = "failbench_ba on the references given (not checked against FailBench's labels)"
    return tables.format_results_table(results, title=title, counts=counts), results


def metric_module():
    """The metric's own module, for its reading of words and numbers."""
    return sys.modules[type(metric()).__module__]


_INTRO = """# FailBench balanced accuracy

Balanced accuracy per subset, the macro over the 13 two-class subsets, real and simulated
macros and the micro over every sample, as [`failbench score`](https://metric-ai-lab.github.io/failbench/)
prints them. **Predictions file**: labels come from the reference dataset (`{reference}`),
looked up by `sample_id`. **Columns**: the metric on the references you paste.
"""


def build_app() -> gr.Blocks:
    reference = os.environ.get("FAILBENCH_REFERENCE") or DEFAULT_REFERENCE
    with gr.Blocks(title="FailBench balanced accuracy") as app:
        gr.Markdown(_INTRO.format(reference=reference))
        with gr.Row():
            invalid = gr.Radio(
                list(scoring.INVALID_POLICIES),
                value=scoring.INVALID_DEFAULT,
                label="unparseable answers (-1)",
            )
            bootstrap = gr.Number(value=0, precision=0, minimum=0, label="bootstrap resamples")
        with gr.Tab("Predictions file"):
            upload = gr.File(label="predictions.jsonl", file_types=[".jsonl"], type="filepath")
            config = gr.File(
                label="the run's config.json or the submission's metadata.yaml (optional: each"
                " prediction is then checked against its raw_output by the detector's parser)",
                file_types=[".json", ".yaml", ".yml"],
                type="filepath",
            )
            go_file = gr.Button("Score", variant="primary")
            file_table = gr.Code(label="tables", language=None)
            file_json = gr.JSON(label="results")
        with gr.Tab("Columns"):
            with gr.Row():
                preds = gr.Textbox(lines=8, label="predictions (0, 1, -1 or words)")
                refs = gr.Textbox(lines=8, label="references (0, 1 or words)")
                subs = gr.Textbox(lines=8, label="subsets (e.g. phail)")
            go_cols = gr.Button("Compute", variant="primary")
            cols_table = gr.Code(label="tables", language=None)
            cols_json = gr.JSON(label="results")
        go_file.click(
            score_file,
            [upload, invalid, bootstrap, config],
            [file_table, file_json],
            api_name="score_file",
        )
        go_cols.click(
            score_columns,
            [preds, refs, subs, invalid, bootstrap],
            [cols_table, cols_json],
            api_name="score_columns",
        )
    return app


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reference", default=None, help=f"default {DEFAULT_REFERENCE}")
    parser.add_argument("--revision", default=None, help="the Hub dataset's revision")
    parser.add_argument("--host", default=None, help="default: gradio's (a Space sets it)")
    parser.add_argument("--port", type=int, default=None)
    args = parser.parse_args(argv)
    if args.reference:
        os.environ["FAILBENCH_REFERENCE"] = args.reference
    if args.revision:
        os.environ["FAILBENCH_REVISION"] = args.revision
    build_app().launch(server_name=args.host, server_port=args.port, max_file_size=MAX_FILE_BYTES)


if __name__ == "__main__":
    main()

"""FailBench inside lmms-eval and lm-eval: the functions their task YAMLs call by ``!function``.

``tasks/lmms_eval/`` (lmms-eval's own format) and ``tasks/lm_eval/`` (lm-eval's) hold only YAML;
every hook they name is an attribute of :mod:`failbench_hf.harness` (``!function
failbench_hf.harness.<name>``), defined here or in :mod:`.media`, and calls the package, so a
harness run and ``failbench eval`` share one implementation of each rule:

* **Docs.** :func:`process_docs` replaces each row's embedded videos and start/end images by
  file paths, written once into a cache folder named by the dataset's content fingerprint. That
  media step (the ``media.json`` record, the content-digest checks, the decord-readable copies)
  is :mod:`failbench_hf.harness.media`, which imports nothing from this module (no cycle).
* **Request.** The views, frame sampling (``failbench_hf.media``: 32 evenly spaced frames per
  video view), view headers and prompt come from :class:`failbench_hf.eval.solver.Solver` over
  the ``failbench`` task (``tasks/failbench.yaml``, or ``$FAILBENCH_HARNESS_TASK``), exactly
  what ``failbench eval`` sends. In lmms-eval, ``video_input: clip`` (the default) passes each
  video view as its file path (the model samples it, e.g. ``--model_args max_num_frames=32``);
  ``video_input: frames`` passes the 32 sampled frames as images, for image-only models. lm-eval
  has no video, so it always gets the frames, with one ``<image>`` placeholder per image.
* **Score.** :func:`process_results` parses the answer with the task's parser
  (``failbench_hf.eval.parsing``) and returns one record per doc (sample id, subset, label,
  prediction) under the keys :func:`slice_filter` found ``score`` gives over the docs asked;
  the aggregations call :func:`failbench_hf.scoring.score` on those records, so
  every number equals ``failbench score`` on the same answers. The scoring hooks stay here, not
  in a module of their own: they read the task's parser, subsets and ``invalid`` policy through
  :func:`solver`.
"""

from __future__ import annotations

import functools
import logging
import math
import os
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import PIL.Image

from ..scoring import INVALID, SUMMARY_KEYS, mean_over_subsets, score
from .media import CACHE_SUBDIR, HarnessError

log = logging.getLogger(__name__)

#: Our task whose prompt, parser, views and frame count the harness tasks use.
TASK = "failbench"
VIDEO_INPUTS = ("clip", "frames")


# --- the request: the Solver of our own `failbench` task -----------------------------------------


def _options(kwargs: Mapping[str, Any] | None) -> tuple[str, int | None]:
    kwargs = kwargs or {}
    video_input = kwargs.get("video_input", "clip")
    if video_input not in VIDEO_INPUTS:
        raise HarnessError(
            f"lmms_eval_specific_kwargs video_input={video_input!r}; use one of {VIDEO_INPUTS}"
        )
    fpv = kwargs.get("frames_per_view")
    if fpv is not None and (not isinstance(fpv, int) or isinstance(fpv, bool) or fpv < 1):
        raise HarnessError(f"frames_per_view={fpv!r}: must be a positive integer")
    return video_input, fpv


#: Names the ``failbench eval`` task (a name under ``tasks/`` or a YAML path) whose prompt,
#: parser, views, frame count and metric (``invalid: wrong | exclude``) the hooks follow.
TASK_ENV = "FAILBENCH_HARNESS_TASK"


def harness_task() -> str:
    """The task the hooks follow: ``$FAILBENCH_HARNESS_TASK``, else :data:`TASK`."""
    return os.environ.get(TASK_ENV) or TASK


def solver(video_input: str = "clip", frames_per_view: int | None = None) -> Any:
    """The :class:`~failbench_hf.eval.solver.Solver` of :func:`harness_task` for a harness
    model that takes the clip (its file) or the sampled frames."""
    return _solver(harness_task(), video_input, frames_per_view)


@functools.lru_cache(maxsize=8)
def _solver(task: str, video_input: str, frames_per_view: int | None) -> Any:
    from ..eval.solver import Solver
    from ..eval.tasks import load_task, validate_detector
    from ..resources import cache_root

    detector: dict[str, Any] = {
        "detector": f"harness-{video_input}",
        "backend": "baseline",
        "video_input": video_input,
    }
    if frames_per_view is not None:
        detector["frames_per_view"] = frames_per_view
    det = validate_detector(detector, Path(f"<harness {video_input}>"))
    return Solver(load_task(task), det, cache_dir=cache_root() / CACHE_SUBDIR / "clips")


def _prompt_counts_frames() -> bool:
    prompt = solver().prompt
    return any("{frames_per_view}" in str(prompt.get(k) or "") for k in ("template", "system"))


def _row(doc: Mapping[str, Any]) -> dict[str, Any]:
    """A dataset row for the Solver from a doc of :func:`process_docs`."""
    if "video_files" not in doc:
        raise HarnessError(
            f"doc {doc.get('sample_id', '?')!r} has no video_files: the task must set "
            "process_docs: !function failbench_hf.harness.process_docs"
        )
    return {
        **doc,
        "videos": list(doc["video_files"]),
        "frames": [
            {"view": f["view"], "position": f["position"], "image": f["file"]}
            for f in doc.get("frame_files") or []
        ],
    }


# Small per-process memo: a model asks for a doc's visuals and its text separately.
_PREPARED: OrderedDict[tuple, Any] = OrderedDict()
_MEMO_SIZE = 8


def prepare(doc: Mapping[str, Any], video_input: str = "clip", frames_per_view: int | None = None):
    """The :class:`~failbench_hf.eval.solver.PreparedSample` ``failbench eval`` would build."""
    # The files' names hold their content hashes: a rebuilt dataset never hits a stale entry.
    files = tuple(doc.get("video_files") or ()) + tuple(
        f["file"] for f in doc.get("frame_files") or ()
    )
    key = (doc["sample_id"], files, harness_task(), video_input, frames_per_view)
    if key in _PREPARED:
        _PREPARED.move_to_end(key)
        return _PREPARED[key]
    prep = solver(video_input, frames_per_view).prepare(_row(doc))
    _PREPARED[key] = prep
    if len(_PREPARED) > _MEMO_SIZE:
        _PREPARED.popitem(last=False)
    return prep


def _parts(doc: Mapping[str, Any], kwargs: Mapping[str, Any] | None) -> list[tuple[str, list]]:
    """(role, [(kind, value)]) per message: kind text / image (PIL) / video (path)."""
    video_input, fpv = _options(kwargs)
    if video_input == "clip" and fpv is None and not _prompt_counts_frames():
        # The model gets the clip and samples it itself; the Solver's own frames of a clip view
        # are never sent, so decode one instead of 32 (the prompt does not name the count).
        fpv = 1
    prep = prepare(doc, video_input, fpv)
    out = []
    for message in prep.request.messages:
        content = message["content"]
        if isinstance(content, str):
            out.append((message["role"], [("text", content)]))
            continue
        items: list[tuple[str, Any]] = []
        for part in content:
            if part["type"] == "text":
                items.append(("text", part["text"]))
            elif part["type"] == "image":
                items.append(("image", part["image"]))
            elif part["type"] == "video" and video_input == "clip":
                items.append(("video", part["path"]))
            elif part["type"] == "video":
                items.extend(("image", im) for im in part["frames"])
        out.append((message["role"], items))
    return out


def doc_to_messages(doc: Mapping[str, Any], lmms_eval_specific_kwargs: Mapping | None = None):
    """lmms-eval chat models: our request as lmms-eval messages, media interleaved with the view
    headers as ``failbench eval`` sends them."""
    messages = []
    for role, items in _parts(doc, lmms_eval_specific_kwargs):
        content = [
            {"type": "text", "text": value} if kind == "text" else {"type": kind, "url": value}
            for kind, value in items
        ]
        messages.append({"role": role, "content": content})
    return messages


def doc_to_visual(doc: Mapping[str, Any], lmms_eval_specific_kwargs: Mapping | None = None) -> list:
    """lmms-eval simple models: video file paths (``clip``) or PIL frames, then frame pairs."""
    return [
        value
        for role, items in _parts(doc, lmms_eval_specific_kwargs)
        if role == "user"
        for kind, value in items
        if kind != "text"
    ]


def doc_to_text(doc: Mapping[str, Any], lmms_eval_specific_kwargs: Mapping | None = None) -> str:
    """lmms-eval simple models: the view headers, then the prompt (the media come first)."""
    texts = [
        value
        for role, items in _parts(doc, lmms_eval_specific_kwargs)
        for kind, value in items
        if kind == "text"
    ]
    return "\n".join(texts)


def doc_to_target(doc: Mapping[str, Any]) -> str:
    """The label's name (``failure`` / ``success``), stored as ``target`` in the sample logs."""
    from ..subsets import LABEL_NAMES

    return LABEL_NAMES[int(doc["label"])]


def lm_doc_to_image(doc: Mapping[str, Any]) -> list[PIL.Image.Image]:
    """lm-eval (``doc_to_image``): every image the model is shown, in order: 32 sampled frames
    per video view, start and end frames for frame views."""
    return [
        value
        for _, items in _parts(doc, {"video_input": "frames"})
        for kind, value in items
        if kind == "image"
    ]


def lm_doc_to_text(doc: Mapping[str, Any]) -> str:
    """lm-eval: the whole request as text with one ``<image>`` where each image goes (the
    placeholder lm-eval's multimodal models replace with their own image token)."""
    chunks = []
    for _, items in _parts(doc, {"video_input": "frames"}):
        for kind, value in items:
            chunks.append(value + "\n" if kind == "text" else "<image>")
    return "".join(chunks).strip()


# --- scoring --------------------------------------------------------------------------------------


def _record(doc: Mapping[str, Any], results: Sequence[Any]) -> dict[str, Any]:
    text = _answer_text(results[0]) if results else ""
    parsed = solver().parser(text)
    return {
        "sample_id": doc["sample_id"],
        "subset": doc["subset"],
        "label": int(doc["label"]),
        "prediction": int(parsed.prediction),
        "parsed": parsed.prediction != INVALID,
    }


def subset_metric(subset: str) -> str:
    """The key a per-subset task reports: ``ba``, or for a subset whose samples are all of one
    class in the registry (reflect) ``failure_recall`` / ``success_recall``."""
    from ..subsets import SUBSETS

    if subset not in SUBSETS:
        raise HarnessError(f"{subset!r} is not a FailBench subset ({', '.join(SUBSETS)})")
    s = SUBSETS[subset]
    if s.n_success == 0:
        return "failure_recall"
    if s.n_failure == 0:
        return "success_recall"
    return "ba"


class SliceAnswer(str):
    """A model's answer, carrying the keys :func:`failbench_hf.scoring.score` gives over every
    doc the harness asked in that task (see :func:`slice_filter`)."""

    scored_keys: frozenset[str] = frozenset()


def _answer_text(answer: Any) -> str:
    if isinstance(answer, list | tuple):  # a filter gets each doc's list of responses
        answer = answer[0] if answer else ""
    if not isinstance(answer, str):  # lmms-eval may hand over a GenerationResult
        answer = getattr(answer, "text", str(answer))
    return str(answer)


def slice_filter(resps: Sequence[Any], docs: Sequence[Mapping[str, Any]]) -> list[SliceAnswer]:
    """The task's filter (``filter_list``, ``function: custom``): each doc's first answer, tagged
    with the keys ``score`` gives over all the docs asked (the whole split, or a ``--limit`` /
    ``--samples`` slice).

    A harness filter is the one hook that sees every doc of a run at once, and which scores
    exist depends on them all: a slice whose docs of a subset are all failures has that subset's
    ``failure_recall`` and no ``ba`` (and stays out of ``macro_ba``), and a slice that lacks a
    subset gives no macro over that subset's group, as in ``failbench score``.
    :func:`process_results` then reports exactly those keys, so the task reports no NaN and the
    group's mean runs over the subsets that have a ``ba``.
    """
    from types import SimpleNamespace

    from ..eval.rundir import macros_withheld

    texts = [_answer_text(r) for r in resps]
    records = [_record(doc, [text]) for doc, text in zip(docs, texts, strict=True)]
    keys = frozenset(_score(records)) if records else frozenset()
    # As `failbench score` on a partial run: no macro over a group one of whose subsets (of the
    # task's selection) has no doc asked.
    present = {r["subset"] for r in records}
    lacking = [s for s in solver().task.subsets if s not in present]
    keys -= frozenset(macros_withheld(SimpleNamespace(subsets_lacking=lacking)))  # type: ignore[arg-type]
    out = []
    for text in texts:
        answer = SliceAnswer(text)
        answer.scored_keys = keys
        out.append(answer)
    return out


def _scored_keys(results: Sequence[Any]) -> frozenset[str] | None:
    return getattr(results[0], "scored_keys", None) if results else None


def process_results(doc: Mapping[str, Any], results: Sequence[Any]) -> dict[str, dict]:
    """A per-subset task: parse the answer with the task's parser; the doc's record under its
    subset's score key and ``n_invalid``.

    After :func:`slice_filter` the score key is the one ``score`` gives over the docs asked
    (``ba``, or ``failure_recall`` / ``success_recall`` for a one-class slice, none when every
    answer of the slice was excluded); without it, the subset's key in the registry
    (:func:`subset_metric`). Only keys of the task's ``metric_list`` are returned (lmms-eval
    reports any other key as an empty metric). The record is also what ``--log_samples``
    writes per sample.
    """
    record = _record(doc, results)
    subset = record["subset"]
    keys = _scored_keys(results)
    if keys is None:
        return {subset_metric(subset): record, "n_invalid": record}
    out = {k: record for k in _SUBSET_KEYS if f"{k}_{subset}" in keys}
    out["n_invalid"] = record
    return out


_SUBSET_KEYS = ("ba", "failure_recall", "success_recall")
POOLED_KEYS = (*SUMMARY_KEYS, "n_invalid")


def process_results_pooled(doc: Mapping[str, Any], results: Sequence[Any]) -> dict[str, dict]:
    """The all-subsets task: the record under every pooled key (after :func:`slice_filter`,
    every pooled key ``score`` gives over the docs asked)."""
    record = _record(doc, results)
    keys = _scored_keys(results)
    return {key: record for key in POOLED_KEYS if keys is None or key in keys}


def _invalid_policy() -> str:
    """The task's ``metric.invalid``: an unparseable answer counts as wrong, or is left out."""
    return solver().task.metric["invalid"]


def _score(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    if not records:
        raise HarnessError("no scored samples to aggregate")
    return score(
        [r["prediction"] for r in records],
        [r["label"] for r in records],
        [r["subset"] for r in records],
        invalid=_invalid_policy(),  # type: ignore[arg-type]
    )


def _subset_key(records: Sequence[Mapping[str, Any]], prefix: str) -> float:
    subsets = sorted({r["subset"] for r in records})
    if len(subsets) != 1:
        raise HarnessError(f"a per-subset FailBench task got samples of {subsets}")
    result = _score(records)
    key = f"{prefix}_{subsets[0]}"
    if key not in result:
        have = [k for k in result if k.endswith(f"_{subsets[0]}")]
        log.warning("FailBench %s: no %s (the samples scored give %s)", subsets[0], key, have)
        return math.nan
    return float(result[key])


def agg_ba(records: Sequence[Mapping[str, Any]]) -> float:
    """One subset's balanced accuracy (``ba_<subset>`` of :func:`failbench_hf.scoring.score`)."""
    return _subset_key(records, "ba")


def agg_failure_recall(records: Sequence[Mapping[str, Any]]) -> float:
    """A one-class (failures only) subset's score: its failure recall (reflect)."""
    return _subset_key(records, "failure_recall")


def agg_success_recall(records: Sequence[Mapping[str, Any]]) -> float:
    """A one-class (successes only) subset's score: its success recall."""
    return _subset_key(records, "success_recall")


def _pooled(key: str):
    def agg(records: Sequence[Mapping[str, Any]]) -> float:
        result = _score(records)
        return float(result[key]) if key in result else math.nan

    agg.__name__ = f"agg_{key}"
    agg.__doc__ = f"``{key}`` of :func:`failbench_hf.scoring.score` over every sample."
    return agg


agg_micro_ba = _pooled("micro_ba")
agg_macro_ba = _pooled("macro_ba")
agg_macro_ba_real = _pooled("macro_ba_real")
agg_macro_ba_sim = _pooled("macro_ba_sim")


def agg_n_invalid(records: Sequence[Mapping[str, Any]]) -> int:
    """How many answers the parser could not read (by default wrong in subset scores and macros,
    left out of micro_ba)."""
    return int(_score(records)["n_invalid"])


def group_macro(metrics: Sequence[float], sizes: Sequence[int], weight_by_size: bool = False):
    """A group's score from its subset tasks' ``ba``: the unweighted mean (``macro_ba``) of
    :func:`failbench_hf.scoring.mean_over_subsets`; ``weight_by_size`` is refused (FailBench
    weighs every subset the same)."""
    if weight_by_size:
        raise HarnessError("FailBench's macro scores weigh every subset the same")
    values = [m for m in metrics if not (isinstance(m, float) and math.isnan(m))]
    return float(mean_over_subsets(values)) if values else math.nan


def group_sum(metrics: Sequence[float], sizes: Sequence[int], weight_by_size: bool = False) -> int:
    """A group's ``n_invalid``: the sum over its tasks."""
    return int(sum(metrics))

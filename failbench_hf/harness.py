"""FailBench inside lmms-eval and lm-eval: the functions their task YAMLs call by ``!function``.

``tasks/lmms_eval/`` (lmms-eval's own format) and ``tasks/lm_eval/`` (lm-eval's) hold only YAML;
every hook they name lives here and calls the package, so a harness run and ``failbench eval``
share one implementation of each rule:

* **Docs.** :func:`process_docs` writes each row's embedded videos and start/end images once
  into a cache folder keyed by the loaded dataset's fingerprint (``$FAILBENCH_CACHE/harness/
  <fingerprint>/``, every file written atomically under a name holding its content hash) and
  replaces the byte columns by file paths. Docs then carry no media bytes, so ``--log_samples``
  (lm-eval logs the whole doc) never writes video into the logs, and video-native models get the
  real file paths they want (an AV1 clip, which decord cannot open, as a lossless H.264 copy).
* **Request.** The views, frame sampling (``failbench_hf.media``: 32 evenly spaced frames per
  video view), view headers and prompt come from :class:`failbench_hf.eval.solver.Solver` over
  the ``failbench`` task (``tasks/failbench.yaml``), exactly what ``failbench eval`` sends. In
  lmms-eval, ``video_input: clip`` (the default) passes each video view as its file path (the
  model samples it, e.g. ``--model_args max_num_frames=32``); ``video_input: frames`` passes the
  32 sampled frames as images, for image-only models. lm-eval has no video, so it always gets
  the frames, with one ``<image>`` placeholder per image in the text.
* **Score.** :func:`process_results` parses the answer with the task's parser
  (``failbench_hf.eval.parsing``) and returns one record per doc (sample id, subset, label,
  prediction); the aggregations call :func:`failbench_hf.scoring.score` on those records, so
  every number equals ``failbench score`` on the same answers.
"""

from __future__ import annotations

import functools
import io
import logging
import math
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import PIL.Image

from . import media
from .atomic import write_bytes_atomic
from .scoring import INVALID, mean_over_subsets, score

log = logging.getLogger(__name__)

#: Our task whose prompt, parser, views and frame count the harness tasks use.
TASK = "failbench"
VIDEO_INPUTS = ("clip", "frames")
_CACHE_SUBDIR = "harness"


class HarnessError(ValueError):
    """A doc or a task option the harness hooks cannot use; the message names which."""


# --- docs: media bytes -> files, once ------------------------------------------------------------


def media_cache_dir(fingerprint: str) -> Path:
    """Where :func:`process_docs` writes the media of the dataset with this fingerprint."""
    from .resources import cache_root

    safe = "".join(c for c in fingerprint if c.isalnum() or c in "-_")
    if not safe:
        raise HarnessError(f"dataset fingerprint {fingerprint!r} cannot name a folder")
    return cache_root() / _CACHE_SUBDIR / safe


def _image_file(entry: Mapping[str, Any], folder: Path, key: str) -> str:
    """A real file for one ``frames`` image (``Image(decode=False)``): its own path when that
    file exists, else its bytes written once by :func:`failbench_hf.media.materialize_video`
    (content-hashed name, atomic), with the suffix of the image's format."""
    if not entry.get("bytes") and entry.get("path"):
        path = Path(entry["path"])
        if path.is_file():
            return str(path)
        raise media.MediaError(f"{key}: image file {path} does not exist")
    if not entry.get("bytes"):
        raise media.MediaError(f"{key}: the image entry holds neither bytes nor a path")
    data = bytes(entry["bytes"])
    try:
        with PIL.Image.open(io.BytesIO(data)) as im:
            suffix = "." + (im.format or "png").lower().replace("jpeg", "jpg")
    except (OSError, PIL.UnidentifiedImageError) as exc:
        raise media.MediaError(f"{key}: cannot read as an image ({exc})") from exc
    return str(media.materialize_video(data, folder, key, suffix=suffix))


#: Codecs the harnesses' video readers cannot open: lmms-eval's models read clip paths with
#: decord, whose bundled FFmpeg has no AV1 decoder (RoboFAC ships AV1), and torchvision >= 0.22
#: no longer reads video at all, so qwen-vl-utils' fallback fails too.
_UNREADABLE_CODECS = frozenset({"av1"})


def _readable_clip(path: Path) -> Path:
    """``path``, or for a clip in one of :data:`_UNREADABLE_CODECS` a lossless H.264 copy beside
    it (x264 at qp 0 on the same yuv420p planes, same timestamps and time base), so the model
    decodes exactly the frames ``failbench eval`` samples. Written once, atomically."""
    import av

    with av.open(str(path)) as probe:
        codec = probe.streams.video[0].codec_context.codec.canonical_name
    if codec not in _UNREADABLE_CODECS:
        return path
    target = path.with_name(f"{path.stem}-h264.mp4")
    if target.is_file():  # the copy is named after the content-hashed original: never stale
        return target
    buf = io.BytesIO()
    with av.open(str(path)) as src, av.open(buf, mode="w", format="mp4") as out:
        stream = src.streams.video[0]
        ctx = stream.codec_context
        enc = out.add_stream("libx264", rate=stream.average_rate or stream.guessed_rate)
        enc.width, enc.height, enc.pix_fmt = ctx.width, ctx.height, "yuv420p"
        enc.time_base = stream.time_base
        enc.codec_context.color_range, enc.codec_context.colorspace = (
            ctx.color_range,
            ctx.colorspace,
        )
        # qp 0 is x264's lossless mode; mbtree off keeps the bytes deterministic (media.encode_video).
        enc.options = {"qp": "0", "preset": "veryfast", "x264-params": "mbtree=0"}
        for frame in src.decode(stream):
            if frame.format.name != "yuv420p":
                raise media.MediaError(
                    f"{path}: {codec} clip in {frame.format.name}, not yuv420p: cannot copy it "
                    "losslessly to H.264 for the harness"
                )
            frame.pict_type = av.video.frame.PictureType.NONE
            for packet in enc.encode(frame):
                out.mux(packet)
        for packet in enc.encode():
            out.mux(packet)
    return write_bytes_atomic(target, buf.getvalue())


def process_docs(dataset: Any) -> Any:
    """The docs without media bytes: ``videos`` / ``frames`` become ``video_files`` (one path
    per video view, in ``views`` order) and ``frame_files`` (``{view, position, file}``).

    Files go to :func:`media_cache_dir` of the dataset's fingerprint, each written once and
    atomically; a second run (or a second task over the same split) reuses them. Within one
    process the result is kept per fingerprint: lm-eval calls ``process_docs`` on every access
    to a task's docs, and each pass would otherwise re-read every video.
    """
    fingerprint = dataset._fingerprint
    key = (fingerprint, str(media_cache_dir(fingerprint)))
    if key not in _PROCESSED:
        _PROCESSED[key] = _process_docs(dataset, fingerprint)
    return _PROCESSED[key]


_PROCESSED: dict[tuple[str, str], Any] = {}


def _process_docs(dataset: Any, fingerprint: str) -> Any:
    import datasets
    from tqdm.auto import tqdm

    missing = [
        c for c in ("sample_id", "views", "videos", "frames") if c not in dataset.column_names
    ]
    if missing:
        raise HarnessError(
            f"the dataset has no column(s) {missing}: is it FailBench? (columns: "
            f"{', '.join(dataset.column_names)})"
        )
    folder = media_cache_dir(fingerprint)
    raw = dataset.select_columns(["sample_id", "views", "videos", "frames"])
    # Frame images as {bytes, path}: written out as they are, never decoded and re-encoded.
    raw = raw.cast_column(
        "frames",
        datasets.List(
            {
                "view": datasets.Value("string"),
                "position": datasets.Value("string"),
                "image": datasets.Image(decode=False),
            }
        ),
    )
    video_files: list[list[str]] = []
    frame_files: list[list[dict[str, str]]] = []
    for row in tqdm(raw, desc="FailBench media -> files", unit="doc", leave=False):
        sid = row["sample_id"]
        video_views = [v["name"] for v in row["views"] if v["media"] == "video"]
        if len(video_views) != len(row["videos"]):
            raise media.MediaError(
                f"sample {sid!r}: {len(row['videos'])} videos for the video views {video_views}"
            )
        video_files.append(
            [
                str(_readable_clip(media.video_path(entry, folder, f"{sid}-{name}")))
                for name, entry in zip(video_views, row["videos"], strict=True)
            ]
        )
        frame_files.append(
            [
                {
                    "view": f["view"],
                    "position": f["position"],
                    "file": _image_file(f["image"], folder, f"{sid}-{f['view']}-{f['position']}"),
                }
                for f in row["frames"] or []
            ]
        )
    features = dataset.features.copy()
    del features["videos"], features["frames"]
    features["video_files"] = datasets.List(datasets.Value("string"))
    features["frame_files"] = datasets.List(
        {
            "view": datasets.Value("string"),
            "position": datasets.Value("string"),
            "file": datasets.Value("string"),
        }
    )
    kept = dataset.remove_columns(["videos", "frames"])
    table = kept.to_dict()
    table["video_files"] = video_files
    table["frame_files"] = frame_files
    return datasets.Dataset.from_dict(table, features=features)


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


@functools.lru_cache(maxsize=8)
def solver(video_input: str = "clip", frames_per_view: int | None = None) -> Any:
    """The :class:`~failbench_hf.eval.solver.Solver` of the ``failbench`` task for a harness
    model that takes the clip (its file) or the sampled frames."""
    from .eval.solver import Solver
    from .eval.tasks import load_task, validate_detector

    detector: dict[str, Any] = {
        "detector": f"harness-{video_input}",
        "backend": "baseline",
        "video_input": video_input,
    }
    if frames_per_view is not None:
        detector["frames_per_view"] = frames_per_view
    from .resources import cache_root

    det = validate_detector(detector, Path(f"<harness {video_input}>"))
    return Solver(load_task(TASK), det, cache_dir=cache_root() / _CACHE_SUBDIR / "clips")


@functools.lru_cache(maxsize=1)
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
    key = (doc["sample_id"], files, video_input, frames_per_view)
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
    from .subsets import LABEL_NAMES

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
    text = results[0] if results else ""
    if not isinstance(text, str):  # lmms-eval may hand over a GenerationResult
        text = getattr(text, "text", str(text))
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
    from .subsets import SUBSETS

    if subset not in SUBSETS:
        raise HarnessError(f"{subset!r} is not a FailBench subset ({', '.join(SUBSETS)})")
    s = SUBSETS[subset]
    if s.n_success == 0:
        return "failure_recall"
    if s.n_failure == 0:
        return "success_recall"
    return "ba"


def process_results(doc: Mapping[str, Any], results: Sequence[Any]) -> dict[str, dict]:
    """A per-subset task: parse the answer with the task's parser; the doc's record under its
    subset's key (:func:`subset_metric`) and ``n_invalid``.

    Only the keys of the task's ``metric_list`` are returned (lmms-eval reports any other key as
    an empty metric). The record is also what ``--log_samples`` writes per sample.
    """
    record = _record(doc, results)
    return {subset_metric(record["subset"]): record, "n_invalid": record}


POOLED_KEYS = ("micro_ba", "macro_ba", "macro_ba_real", "macro_ba_sim", "n_invalid")


def process_results_pooled(doc: Mapping[str, Any], results: Sequence[Any]) -> dict[str, dict]:
    """The all-subsets task: the record under every pooled key."""
    record = _record(doc, results)
    return {key: record for key in POOLED_KEYS}


@functools.lru_cache(maxsize=1)
def _invalid_policy() -> str:
    from .eval.rundir import invalid_policy

    return invalid_policy(solver().task.metric)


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
    """How many answers the parser could not read (counted as wrong by default)."""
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

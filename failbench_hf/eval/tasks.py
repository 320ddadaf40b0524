"""Task and detector YAMLs: finding, loading (with ``include:``), validating, resolving.

A **task** (``tasks/<name>.yaml``) says what a sample becomes: the dataset and its config, the
subsets, which views, how many frames per view, the prompt, transforms, the answer parser and the
metric. A **detector** (``tasks/detectors/<name>.yaml``) is a model bound to a backend, with its
intended prompt, decoding settings, parser and media protocol; where a detector leaves the prompt
or parser unset, the task's generic ones apply (DESIGN section 6).

Conventions follow lm-eval / lmms-eval (conventions file 1.2, 1.3): shared defaults live in a file
named without the ``.yaml`` suffix (``tasks/_failbench_template_yaml``), pulled in with
``include:`` resolved relative to the including file; the including file's keys win (a shallow,
top-level override, as in lm-eval). Everything that varies is declarative YAML; no code hides in
strings: prompts are ``str.format`` templates whose placeholders are checked against a fixed set.

Every error names the file and the key: a YAML syntax error (with its line), an unknown key, a
value of the wrong type, a missing include, an unknown parser or backend.
"""

from __future__ import annotations

import copy
import re
import string
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..names import UnknownName
from ..resources import bundled_path
from ..safe_yaml import YamlLoadError, not_utf8_message, safe_load_bounded
from ..scoring import INVALID_DEFAULT, INVALID_POLICIES
from ..subsets import SUBSETS
from .parsing import ParserConfigError, make_parser

#: The Hub id of the dataset; a task's ``dataset.path`` defaults to it.
DEFAULT_DATASET = "metric-ai-lab/failbench"


class TaskConfigError(ValueError):
    """A task or detector YAML that cannot be used; the message names the file and the key."""


class UnknownConfigName(TaskConfigError, UnknownName):
    """A task or detector name that is neither a YAML file nor bundled: a usage error."""


def tasks_dir() -> Path:
    """The bundled ``tasks/`` folder (the repo's, or the wheel's ``failbench_hf/_bundled``)."""
    return bundled_path("tasks")


def detectors_dir() -> Path:
    return tasks_dir() / "detectors"


# --- reading YAML with includes ---------------------------------------------------------------


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise TaskConfigError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TaskConfigError(not_utf8_message(path, raw, exc, "the YAML file")) from None
    try:
        data = safe_load_bounded(text)
    except YamlLoadError as exc:
        raise TaskConfigError(f"{path}: refused: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise TaskConfigError(f"{path}:{where}: YAML syntax error: {problem}") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise TaskConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return data


def load_yaml_with_includes(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The file's mapping over the mappings it ``include:``s (relative paths, in order)."""
    path = Path(path).resolve()
    if path in _chain:
        cycle = " -> ".join(str(p) for p in (*_chain, path))
        raise TaskConfigError(f"{path}: include cycle: {cycle}")
    data = _read_yaml(path)
    includes = data.pop("include", None)
    if includes is None:
        return data
    if isinstance(includes, str):
        includes = [includes]
    if not isinstance(includes, list) or not all(isinstance(i, str) for i in includes):
        raise TaskConfigError(f"{path}: key 'include' must be a file name or a list of them")
    merged: dict[str, Any] = {}
    for inc in includes:
        target = (path.parent / inc).resolve()
        if not target.is_file():
            raise TaskConfigError(f"{path}: key 'include': {inc!r} not found (looked at {target})")
        merged.update(load_yaml_with_includes(target, (*_chain, path)))
    merged.update(data)
    return merged


# --- schema checking ---------------------------------------------------------------------------


class _Checker:
    """Checks one mapping against a key -> type table, naming the file and the key path."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, message: str) -> TaskConfigError:
        return TaskConfigError(f"{self.path}: key {key!r}: {message}")

    def keys(self, data: Mapping, allowed: Mapping[str, Any], prefix: str = "") -> None:
        for key in data:
            if key not in allowed:
                raise self.fail(
                    f"{prefix}{key}", f"unknown key; allowed keys are: {', '.join(sorted(allowed))}"
                )
        for key, types in allowed.items():
            if key in data and data[key] is not None and not isinstance(data[key], types):
                want = types if isinstance(types, tuple) else (types,)
                names = " or ".join(t.__name__ for t in want)
                got = type(data[key]).__name__
                raise self.fail(f"{prefix}{key}", f"must be {names}, got {got} {data[key]!r}")

    def required(self, data: Mapping, key: str) -> None:
        if data.get(key) in (None, ""):
            raise self.fail(key, "is required")


def _positive_int(checker: _Checker, key: str, value: Any) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise checker.fail(key, f"must be a positive integer, got {value!r}")


# Placeholders a prompt template may use, and a view header, and what they mean (also listed in
# tasks/_failbench_template_yaml so a YAML author sees them).
TEMPLATE_FIELDS = {
    "instruction": "the task sentence given to the robot",
    "num_views": "how many views are shown",
    "view_names": "the views' names, comma separated",
    "frames_per_view": "frames sampled per video view (or 'varying' under a mixed budget)",
}
VIEW_HEADER_FIELDS = {
    "index": "1-based view number",
    "name": "view name",
    "role": "fixed / wrist / moving",
    "camera": "a readable camera kind: 'fixed camera', 'wrist camera', 'moving camera'",
    "count": "images shown for this view",
    "kind": "'video' or 'frames'",
    "content": "'video clip', '<n> frames in chronological order' or 'start and end frames'",
}
MEDIA_POSITIONS = ("before_text", "after_text")

_PROMPT_KEYS = {
    "system": str,
    "template": str,
    "view_header": str,
    "media_position": str,
}


def _check_format(checker: _Checker, key: str, text: str, allowed: Mapping[str, str]) -> None:
    try:
        fields = [
            (f, spec, conv) for _, f, spec, conv in string.Formatter().parse(text) if f is not None
        ]
    except ValueError as exc:
        raise checker.fail(
            key, f"is not a valid template ({exc}); write literal braces as {{{{ }}}}"
        ) from None
    for name, spec, conversion in fields:
        # A format spec or conversion is refused here, not at run time: ``{instruction:d}``
        # fails every sample, and ``{instruction:>1500000000}`` allocates 1.5 GB per prompt.
        if spec or conversion:
            written = name + (f"!{conversion}" if conversion else "") + (f":{spec}" if spec else "")
            raise checker.fail(
                key,
                f"placeholder {{{written}}} has a format spec or conversion; only plain"
                f" {{{name}}} placeholders are allowed",
            )
    for name, _, _ in fields:
        if name not in allowed:
            raise checker.fail(
                key, f"unknown placeholder {{{name}}}; allowed: {', '.join(sorted(allowed))}"
            )


def _check_prompt(checker: _Checker, key: str, prompt: Any) -> None:
    if prompt is None:
        return
    if not isinstance(prompt, Mapping):
        raise checker.fail(key, f"must be a mapping with 'template', got {prompt!r}")
    checker.keys(prompt, _PROMPT_KEYS, f"{key}.")
    if "template" not in prompt:
        raise checker.fail(f"{key}.template", "is required")
    _check_format(checker, f"{key}.template", prompt["template"], TEMPLATE_FIELDS)
    if prompt.get("view_header") is not None:
        _check_format(checker, f"{key}.view_header", prompt["view_header"], VIEW_HEADER_FIELDS)
    if prompt.get("system") is not None:
        _check_format(checker, f"{key}.system", prompt["system"], TEMPLATE_FIELDS)
    pos = prompt.get("media_position", "before_text")
    if pos not in MEDIA_POSITIONS:
        raise checker.fail(f"{key}.media_position", f"{pos!r}; use one of {MEDIA_POSITIONS}")


def _check_parser(checker: _Checker, key: str, spec: Any) -> None:
    if spec is None:
        return
    try:
        make_parser(spec)
    except ParserConfigError as exc:
        raise checker.fail(key, str(exc)) from exc


def _check_generation(checker: _Checker, gen: Mapping[str, Any]) -> None:
    from .backends.common import GENERATION_KEYS

    unknown = [k for k in gen if k not in GENERATION_KEYS and k != "max_tokens"]
    if unknown:
        raise checker.fail(
            f"generation.{unknown[0]}",
            f"unknown decoding setting; known: {', '.join(sorted(GENERATION_KEYS))}",
        )


# --- tasks ------------------------------------------------------------------------------------

_TASK_KEYS = {
    "task": str,
    "description": str,
    "tag": (str, list),
    "dataset": dict,
    "subsets": (str, list),
    "views": (str, dict),
    "frames_per_view": (int, dict),
    "max_side": int,
    "prompt": dict,
    "parser": (str, dict),
    "metric": (str, dict),
    "transforms": list,
    "generation": dict,
    "metadata": dict,
    "notes": str,
}
_DATASET_KEYS = {"path": str, "name": str, "split": str, "revision": str}
_VIEW_KEYS = {"roles": list, "names": list}
_METRIC_KEYS = {"name": str, "invalid": str}
TRANSFORM_TYPES = ("localize_crop",)
RENDER_MODES = ("crop", "mask", "upscale")
_TRANSFORM_KEYS = {
    "type": str,
    "localizer": str,
    "render": str,
    "localizer_frames": int,
    "prompt": str,
    "model_args": dict,
}
# Placeholders of a localizer prompt (failbench_hf/eval/transforms.py has the default one).
LOCALIZER_FIELDS = {
    "instruction": "the task sentence",
    "view_name": "the camera view's name",
    "num_frames": "how many frames are shown",
}


@dataclass
class TransformConfig:
    """An input transform with its own model call (the localize-then-crop pipeline).

    ``localizer`` names a detector YAML whose model draws one box per fixed camera view from
    ``localizer_frames`` frames and the instruction (never the outcome); those views are then
    rendered by ``render`` (crop to the box, mask outside it, or crop and upscale back). Wrist
    and moving cameras are sent whole. ``prompt`` replaces the default localizer prompt;
    ``model_args`` override the localizer detector's fields as ``--model-args`` do.
    """

    type: str
    localizer: str
    render: str = "crop"
    localizer_frames: int = 4
    prompt: str | None = None
    model_args: dict[str, Any] = field(default_factory=dict)


@dataclass
class TaskConfig:
    """A validated task. ``raw`` is the merged YAML mapping (what ``config.json`` records)."""

    name: str
    source: Path
    dataset_path: str
    dataset_name: str | None
    split: str
    revision: str | None
    subsets: list[str]
    view_roles: list[str] | None
    view_names: list[str] | None
    # An int (every video view), or a budget mapping for failbench_hf.eval.views.frame_budget:
    # {per_view: n}, {total: N}, or {by_view: {...}, by_role: {...}, per_view: n}.
    frames_per_view: int | dict[str, Any]
    prompt: dict[str, Any]
    parser: dict[str, Any]
    metric: dict[str, Any]
    transforms: list[TransformConfig]
    generation: dict[str, Any]
    raw: dict[str, Any]
    #: Longest side (pixels) of every frame shown; None (the paper protocol) keeps their size.
    max_side: int | None = None


def _check_transforms(checker: _Checker, items: list) -> list[TransformConfig]:
    out = []
    for i, item in enumerate(items):
        key = f"transforms[{i}]"
        if not isinstance(item, Mapping):
            raise checker.fail(key, f"must be a mapping with 'type', got {item!r}")
        checker.keys(item, _TRANSFORM_KEYS, f"{key}.")
        if item.get("type") not in TRANSFORM_TYPES:
            raise checker.fail(f"{key}.type", f"{item.get('type')!r}; known: {TRANSFORM_TYPES}")
        if not item.get("localizer"):
            raise checker.fail(f"{key}.localizer", "is required (a detector name or YAML path)")
        render = item.get("render", "crop")
        if render not in RENDER_MODES:
            raise checker.fail(f"{key}.render", f"{render!r}; use one of {RENDER_MODES}")
        _positive_int(checker, f"{key}.localizer_frames", item.get("localizer_frames"))
        if item.get("prompt") is not None:
            _check_format(checker, f"{key}.prompt", item["prompt"], LOCALIZER_FIELDS)
        try:
            load_detector(item["localizer"], item.get("model_args") or {})
        except TaskConfigError as exc:
            raise checker.fail(f"{key}.localizer", str(exc)) from exc
        out.append(
            TransformConfig(
                type=item["type"],
                localizer=item["localizer"],
                render=render,
                localizer_frames=item.get("localizer_frames", 4),
                prompt=item.get("prompt"),
                model_args=dict(item.get("model_args") or {}),
            )
        )
    return out


def validate_task(data: dict[str, Any], path: Path) -> TaskConfig:
    """A :class:`TaskConfig` from a merged mapping, or a :class:`TaskConfigError`."""
    c = _Checker(path)
    c.keys(data, _TASK_KEYS)
    c.required(data, "task")
    dataset = data.get("dataset") or {}
    c.keys(dataset, _DATASET_KEYS, "dataset.")
    subsets = data.get("subsets", "all")
    if subsets == "all":
        subsets = list(SUBSETS)
    elif isinstance(subsets, str):
        raise c.fail("subsets", f"must be 'all' or a list of subset names, got {subsets!r}")
    unknown = [s for s in subsets if s not in SUBSETS]
    if unknown:
        raise c.fail("subsets", f"unknown subset(s) {unknown}; known: {', '.join(SUBSETS)}")
    if not subsets:
        raise c.fail("subsets", "is empty")
    views = data.get("views", "all")
    roles = names = None
    if isinstance(views, str):
        if views != "all":
            raise c.fail("views", f"must be 'all' or a mapping with roles/names, got {views!r}")
    else:
        c.keys(views, _VIEW_KEYS, "views.")
        roles, names = views.get("roles"), views.get("names")
        if roles is not None:
            bad = [r for r in roles if r not in ("fixed", "wrist", "moving")]
            if bad:
                raise c.fail("views.roles", f"unknown role(s) {bad}; use fixed/wrist/moving")
    budget = data.get("frames_per_view", 32)
    if isinstance(budget, dict):
        from .views import frame_budget

        # Checked against every layout the task's subsets can have, so a budget that cannot
        # be met (a total smaller than the number of video views) fails now, not mid-run.
        for name in subsets:
            for layout in SUBSETS[name].layouts:
                try:
                    frame_budget(layout, budget)
                except ValueError as exc:
                    raise c.fail("frames_per_view", f"{exc} (subset {name!r})") from None
    else:
        _positive_int(c, "frames_per_view", budget)
    _positive_int(c, "max_side", data.get("max_side"))
    if data.get("prompt") is None:
        raise c.fail("prompt", "is required (usually from the included template)")
    _check_prompt(c, "prompt", data["prompt"])
    if data.get("parser") is None:
        raise c.fail("parser", "is required (usually from the included template)")
    _check_parser(c, "parser", data["parser"])
    metric = data.get("metric", "failbench_ba")
    metric = {"name": metric} if isinstance(metric, str) else dict(metric)
    c.keys(metric, _METRIC_KEYS, "metric.")
    # A mapping that sets only ``invalid`` replaces the template's whole ``metric`` (the
    # override is shallow), so the one metric there is stays the default name.
    metric.setdefault("name", "failbench_ba")
    if metric.get("name") != "failbench_ba":
        raise c.fail("metric.name", f"{metric.get('name')!r}; the only metric is 'failbench_ba'")
    if metric.setdefault("invalid", INVALID_DEFAULT) not in INVALID_POLICIES:
        raise c.fail(
            "metric.invalid",
            f"{metric['invalid']!r}; use {' or '.join(repr(p) for p in INVALID_POLICIES)}",
        )
    transforms = _check_transforms(c, data.get("transforms") or [])
    # Task-level decoding defaults reach the backend like a detector's, so a typo is as fatal.
    _check_generation(c, data.get("generation") or {})
    parser = data["parser"]
    return TaskConfig(
        name=data["task"],
        source=path,
        dataset_path=dataset.get("path", DEFAULT_DATASET),
        dataset_name=dataset.get("name"),
        split=dataset.get("split", "test"),
        revision=dataset.get("revision"),
        subsets=[s for s in SUBSETS if s in set(subsets)],
        view_roles=roles,
        view_names=names,
        frames_per_view=copy.deepcopy(budget),
        prompt=dict(data["prompt"]),
        parser={"name": parser} if isinstance(parser, str) else dict(parser),
        metric=metric,
        transforms=transforms,
        generation=dict(data.get("generation") or {}),
        raw=copy.deepcopy(data),
        max_side=data.get("max_side"),
    )


# --- detectors ---------------------------------------------------------------------------------

_DETECTOR_KEYS = {
    "detector": str,
    "description": str,
    "paper_name": str,
    "family": str,
    "backend": str,
    "model": str,
    "backend_options": dict,
    "generation": dict,
    "prompt": dict,
    "parser": (str, dict),
    "video_input": str,
    "frames_per_view": int,
    "max_side": int,
    "image_size": list,
    "notes": str,
    "prompt_provenance": str,
    "upstream": (str, dict),
    "deviations": list,
    "metadata": dict,
}
# Families whose authors published their own inference code: their YAML names that code
# (``upstream``) and lists every setting where FailBench does otherwise (``deviations``), so a
# reader can check "the official prompt and decoding" (paper L305) line by line.
UPSTREAM_FAMILIES = ("embodied", "specialist")
_UPSTREAM_KEYS = {"repository": str, "commit": str, "files": list, "note": str}
_DEVIATION_KEYS = ("setting", "upstream", "ours", "why")
# The model family a detector belongs to (the paper's table grouping). Not `group`: lm-eval and
# lmms-eval index every YAML under --include_path and turn a `group:` key into a task group.
DETECTOR_FAMILIES = ("general", "embodied", "specialist", "base", "baseline", "generic")
VIDEO_INPUTS = ("frames", "clip")


@dataclass
class DetectorConfig:
    """A validated detector; ``prompt``/``parser`` None means "use the task's"."""

    name: str
    source: Path
    backend: str
    model: str | None
    backend_options: dict[str, Any]
    generation: dict[str, Any]
    prompt: dict[str, Any] | None
    parser: dict[str, Any] | None
    video_input: str
    frames_per_view: int | None
    max_side: int | None
    image_size: tuple[int, int] | None
    raw: dict[str, Any]


def _known_backends() -> list[str]:
    from .backends.registry import available_backends

    return available_backends()


def _check_upstream(c: _Checker, data: Mapping[str, Any]) -> None:
    """``upstream`` and ``deviations``, in their one shape.

    ``upstream`` is ``none`` (no authors' detection code: the generic protocol, and then no
    deviations) or ``{repository, commit, files[, note]}`` (commit ``unpinned`` needs the note); each deviation is exactly
    ``{setting, upstream, ours, why}``, all non-empty strings. Optional for a user's own YAML;
    a bundled detector of an upstream family carries both (tests/models/test_upstream.py).
    """
    up, devs = data.get("upstream"), data.get("deviations")
    if up is None and devs is None:
        return
    if up is None:
        raise c.fail("upstream", "is required when 'deviations' is given")
    if isinstance(up, str):
        if up != "none":
            raise c.fail("upstream", f"{up!r}; a mapping, or 'none' (no authors' code)")
        if devs:
            raise c.fail("deviations", "must be empty when upstream is 'none'")
    else:
        c.keys(up, _UPSTREAM_KEYS, "upstream.")
        for key in ("repository", "commit", "files"):
            if not up.get(key):
                raise c.fail(f"upstream.{key}", "is required")
        # "unpinned": the stored material gives no commit of that file; the note says what was
        # read instead, so the gap is visible rather than a made-up hash.
        if up["commit"] == "unpinned":
            if not up.get("note"):
                raise c.fail("upstream.note", "is required when the commit is 'unpinned'")
        elif not re.fullmatch(r"[0-9a-f]{7,40}", up["commit"]):
            raise c.fail(
                "upstream.commit", f"{up['commit']!r}; a git commit (7-40 hex) or 'unpinned'"
            )
        if not all(isinstance(f, str) and f for f in up["files"]):
            raise c.fail("upstream.files", "must be a list of paths")
    if devs is None:
        raise c.fail("deviations", "is required with 'upstream' (use [] for none)")
    for i, dev in enumerate(devs):
        if not isinstance(dev, Mapping) or set(dev) != set(_DEVIATION_KEYS):
            raise c.fail(f"deviations[{i}]", f"must have exactly the keys {_DEVIATION_KEYS}")
        for key in _DEVIATION_KEYS:
            if not isinstance(dev[key], str) or not dev[key].strip():
                raise c.fail(f"deviations[{i}].{key}", "must be a non-empty string")


def validate_detector(data: dict[str, Any], path: Path) -> DetectorConfig:
    """A :class:`DetectorConfig` from a merged mapping, or a :class:`TaskConfigError`."""
    c = _Checker(path)
    c.keys(data, _DETECTOR_KEYS)
    c.required(data, "detector")
    c.required(data, "backend")
    known = _known_backends()
    if data["backend"] not in known and ":" not in data["backend"]:
        raise c.fail("backend", f"unknown backend {data['backend']!r}; known: {', '.join(known)}")
    if data.get("family") is not None and data["family"] not in DETECTOR_FAMILIES:
        raise c.fail("family", f"{data['family']!r}; use one of {DETECTOR_FAMILIES}")
    _check_prompt(c, "prompt", data.get("prompt"))
    _check_parser(c, "parser", data.get("parser"))
    gen = data.get("generation") or {}
    _check_generation(c, gen)
    video_input = data.get("video_input", "frames")
    if video_input not in VIDEO_INPUTS:
        raise c.fail("video_input", f"{video_input!r}; use one of {VIDEO_INPUTS}")
    _positive_int(c, "frames_per_view", data.get("frames_per_view"))
    _positive_int(c, "max_side", data.get("max_side"))
    _check_upstream(c, data)
    size = data.get("image_size")
    if size is not None:
        if len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size):
            raise c.fail("image_size", f"must be [width, height] in pixels, got {size!r}")
        size = (size[0], size[1])
    parser = data.get("parser")
    return DetectorConfig(
        name=data["detector"],
        source=path,
        backend=data["backend"],
        model=data.get("model"),
        backend_options=dict(data.get("backend_options") or {}),
        generation=dict(gen),
        prompt=dict(data["prompt"]) if data.get("prompt") else None,
        parser=({"name": parser} if isinstance(parser, str) else dict(parser)) if parser else None,
        video_input=video_input,
        frames_per_view=data.get("frames_per_view"),
        max_side=data.get("max_side"),
        image_size=size,
        raw=copy.deepcopy(data),
    )


# --- finding and loading -----------------------------------------------------------------------


def find_yaml(name_or_path: str | Path, kind: str) -> Path:
    """The YAML file for a task/detector name (bundled) or a path to a YAML file."""
    text = str(name_or_path)
    candidate = Path(text).expanduser()
    if candidate.suffix in (".yaml", ".yml") or candidate.is_file():
        if not candidate.is_file():
            raise TaskConfigError(f"{candidate}: {kind} YAML file not found")
        return candidate.resolve()
    folder = tasks_dir() if kind == "task" else detectors_dir()
    path = folder / f"{text}.yaml"
    if path.is_file():
        return path
    from ..names import did_you_mean

    names = sorted(p.stem for p in folder.glob("*.yaml"))
    raise UnknownConfigName(
        f"unknown {kind} {text!r}{did_you_mean(text, names)}: not a file, and not bundled in"
        f" {folder}; bundled: {', '.join(names)}"
    )


def load_task(name_or_path: str | Path) -> TaskConfig:
    path = find_yaml(name_or_path, "task")
    return validate_task(load_yaml_with_includes(path), path)


def parse_model_args(spec: str | None) -> dict[str, Any]:
    """``"k=v,k2=v2"`` -> a dict; values are read as YAML scalars (``4`` -> 4, ``true`` -> True)."""
    out: dict[str, Any] = {}
    if not spec:
        return out
    for part in _split_top_level(spec):
        if not part.strip():
            continue
        key, sep, value = part.partition("=")
        if not sep or not key.strip():
            raise TaskConfigError(f"--model-args: {part!r} is not key=value")
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError:
            parsed = value
        # Keep strings that YAML would turn into dates or nulls as written.
        out[key.strip()] = parsed if isinstance(parsed, bool | int | float | str) else value
    return out


def _split_top_level(spec: str) -> list[str]:
    """``spec`` split at the commas outside brackets and quotes, so a JSON value
    (``extra_body={"a": 1, "b": 2}``) stays one argument."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(spec):
        if quote:
            if ch == quote and spec[i - 1] != "\\":
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "{[(":
            depth += 1
        elif ch in "}])":
            depth = max(0, depth - 1)
        elif ch == "," and depth == 0:
            parts.append(spec[start:i])
            start = i + 1
    parts.append(spec[start:])
    return parts


def apply_model_args(data: dict[str, Any], model_args: Mapping[str, Any]) -> dict[str, Any]:
    """Override detector fields (lm-eval's ``--model_args``): ``model``, ``backend``,
    ``generation.<key>``, ``video_input``/``frames_per_view``/``max_side`` and any other key as a
    backend option."""
    data = copy.deepcopy(data)
    top = {"model", "backend", "video_input", "frames_per_view", "max_side"}
    for key, value in model_args.items():
        if key in top:
            data[key] = value
        elif key.startswith("generation."):
            data.setdefault("generation", {})[key.split(".", 1)[1]] = value
        else:
            data.setdefault("backend_options", {})[key] = value
    return data


def load_detector(
    name_or_path: str | Path, model_args: Mapping[str, Any] | None = None
) -> DetectorConfig:
    path = find_yaml(name_or_path, "detector")
    data = load_yaml_with_includes(path)
    if not model_args:
        return validate_detector(data, path)
    try:
        return validate_detector(apply_model_args(data, model_args), path)
    except TaskConfigError as exc:
        # Keys only: a value may be a credential (api_key=...).
        raise TaskConfigError(f"{exc} (with --model-args {', '.join(model_args)})") from exc


def bundled_names(kind: str) -> list[str]:
    """Names of the bundled tasks (``kind="task"``) or detectors."""
    folder = tasks_dir() if kind == "task" else detectors_dir()
    return sorted(p.stem for p in folder.glob("*.yaml"))

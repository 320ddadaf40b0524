"""A detector's backend, constructed: the detector config's ``model`` + ``backend_options``.

:func:`make_backend` is what the runner (and the benchmarks) call, and :func:`localizer_backend`
the same for a ``localize_crop`` transform's localizer, with an error that says how to pick
another; the registry (:mod:`.backends.registry`) maps a backend's name to its class. This
lives above ``backends/`` because it reads detector configs (:mod:`failbench_hf.eval.tasks`),
and the task loader asks the registry which backend names exist: below, the two packages would
import each other.
"""

from __future__ import annotations

import contextlib
import inspect

from .backends.base import Backend, BackendError
from .backends.registry import (
    backend_class,
    backend_takes,
    create_backend,
    init_parameters,
    require,
)
from .tasks import (
    DetectorConfig,
    TaskConfig,
    TaskConfigError,
    bundled_names,
    load_detector,
    load_yaml_with_includes,
)


def make_backend(detector: DetectorConfig, concurrency: int | None = None) -> Backend:
    """The detector's backend, constructed from ``model`` + ``backend_options``.

    ``concurrency`` (``--concurrency``) is handed to backends that take a ``concurrency``
    option (the API backends run that many calls at once); it is a run setting, not part of
    the detector, so it never enters ``config.json`` and may differ between reruns.
    """
    options = dict(detector.backend_options)
    declared = _declared_backend(detector)
    if detector.backend == "transformers" and declared in ("vllm", "openai"):
        # --model-args backend=transformers on a server detector: its options, translated.
        # Imported here: the transformers backend module is loaded only when it is the one.
        from .backends.transformers_backend import options_from_served

        torch = require("torch", backend="transformers", extra="transformers")

        options, record = options_from_served(
            declared, options, cuda_available=torch.cuda.is_available()
        )
        options["translated_from"] = record
    if detector.model is not None:
        options.setdefault("model", detector.model)
    if concurrency is not None and backend_takes(detector.backend, "concurrency"):
        options["concurrency"] = concurrency
    params = init_parameters(backend_class(detector.backend))
    missing = [
        k
        for k, p in params.items()
        if k != "self"
        and p.default is inspect.Parameter.empty
        and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
        and k not in options
    ]
    if missing:
        raise BackendError(
            f"detector {detector.name!r} ({detector.source}): backend {detector.backend!r} needs"
            f" {', '.join(missing)}; set it with --model-args "
            + ",".join(f"{k}=..." for k in missing)
        )
    return create_backend(detector.backend, options)


def _declared_backend(detector: DetectorConfig) -> str | None:
    """The backend the detector's YAML file names (before any --model-args override)."""
    if not detector.source.is_file():
        return None
    try:
        return load_yaml_with_includes(detector.source).get("backend")
    except TaskConfigError:
        return None


def localizer_backend(task: TaskConfig, n: int, loc: DetectorConfig) -> Backend:
    """The backend of ``task``'s ``transforms[n]`` localizer ``loc``, or a BackendError that
    says which transform needs it and how to pick another localizer."""
    try:
        return make_backend(loc)
    except BackendError as exc:
        others = []
        for name in bundled_names("detector"):
            with contextlib.suppress(Exception):
                other = load_detector(name)
                if name != loc.name and other.backend in ("openai", "gemini", "vllm"):
                    others.append(f"{name} ({other.backend})")
        raise BackendError(
            f"task {task.name!r}: transforms[{n}] (localize_crop) draws its boxes with the"
            f" localizer {loc.name!r}, which cannot start: {exc}. The localizer runs before the"
            " detector, so the task needs it. Provide what it needs, or pick another localizer:"
            f" copy {task.source} and set transforms[{n}].localizer to another detector, a YAML"
            f" path or a bundled name ({', '.join(others[:6]) or 'see tasks/detectors'}), with"
            f" transforms[{n}].model_args for its settings (e.g. model and base_url)"
        ) from exc

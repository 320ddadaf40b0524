"""A detector's backend, constructed: the detector config's ``model`` + ``backend_options``.

:func:`make_backend` is what the runner (and the benchmarks) call; the registry
(:mod:`.registry`) maps the backend's name to its class. It lives apart from the registry because
it reads detector configs (:mod:`failbench_hf.eval.tasks`), and the task loader asks the
registry which backend names exist: the two in one module would import each other.
"""

from __future__ import annotations

import inspect

from ..tasks import DetectorConfig, TaskConfigError, load_yaml_with_includes
from .base import Backend, BackendError
from .registry import backend_class, backend_takes, create_backend, require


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
        from .transformers_backend import options_from_served

        torch = require("torch", backend="transformers", extra="transformers")

        options, record = options_from_served(
            declared, options, cuda_available=torch.cuda.is_available()
        )
        options["translated_from"] = record
    if detector.model is not None:
        options.setdefault("model", detector.model)
    if concurrency is not None and backend_takes(detector.backend, "concurrency"):
        options["concurrency"] = concurrency
    params = inspect.signature(backend_class(detector.backend).__init__).parameters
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

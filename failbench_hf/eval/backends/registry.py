"""Backend names -> backend classes, imported only when asked for.

A detector YAML names its backend (``backend: openai``) and gives its ``model_args``. Each
backend needs its own optional library (``openai``, ``google-genai``, ``transformers``+``torch``,
``vllm``), and a user who installed only one of them must still be able to run it. So nothing
here imports a backend module until that backend is requested, and a missing library surfaces as
a :class:`BackendError` that names the backend and the extra to install, e.g.
``pip install failbench-hf[openai]``, instead of an ImportError from somewhere inside.

Besides the built-in names, ``"some.module:ClassName"`` loads a backend class from any module (a
plugin), and :func:`register_backend` adds a name for the rest of the process.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from .base import Backend, BackendError


@dataclass(frozen=True)
class BackendSpec:
    """Where a backend lives and which ``failbench-hf[extra]`` provides its library."""

    module: str
    class_name: str
    extra: str | None = None


_PKG = "failbench_hf.eval.backends"

_BACKENDS: dict[str, BackendSpec] = {
    "openai": BackendSpec(f"{_PKG}.openai_backend", "OpenAIBackend", "openai"),
    "gemini": BackendSpec(f"{_PKG}.gemini_backend", "GeminiBackend", "gemini"),
    "transformers": BackendSpec(
        f"{_PKG}.transformers_backend", "TransformersBackend", "transformers"
    ),
    "vllm": BackendSpec(f"{_PKG}.vllm_backend", "VLLMBackend", "vllm"),
    "baseline": BackendSpec(f"{_PKG}.baseline", "BaselineBackend", None),
}


def install_hint(extra: str | None) -> str:
    """The pip commands that install an extra (or the package itself): from the registry, and
    from a checkout of the repository (where most users of a research package stand)."""
    if not extra:
        return "pip install failbench-hf (from a checkout: pip install -e .)"
    return f"pip install failbench-hf[{extra}] (from a checkout: pip install -e '.[{extra}]')"


def require(module: str, *, backend: str, extra: str | None) -> ModuleType:
    """Import an optional library for ``backend``, or raise BackendError with the install hint.

    Backends call this in their constructor, so their own module imports without the library.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise BackendError(
            f"the {backend!r} backend needs the {module!r} library, which cannot be imported "
            f"({exc.__class__.__name__}: {exc}); install it with `{install_hint(extra)}`"
        ) from None


def register_backend(name: str, module: str, class_name: str, extra: str | None = None) -> None:
    """Add (or replace) a backend name for this process."""
    _BACKENDS[name] = BackendSpec(module, class_name, extra)


def available_backends() -> list[str]:
    """The registered backend names (their libraries may or may not be installed)."""
    return sorted(_BACKENDS)


def _spec(name: str) -> BackendSpec:
    if name in _BACKENDS:
        return _BACKENDS[name]
    if ":" in name:
        module, _, class_name = name.partition(":")
        return BackendSpec(module, class_name, None)
    raise BackendError(
        f"unknown backend {name!r}; known: {', '.join(available_backends())} "
        "(or 'package.module:ClassName')"
    )


def backend_class(name: str) -> type[Backend]:
    """The backend class for ``name``, importing its module now."""
    spec = _spec(name)
    try:
        module = importlib.import_module(spec.module)
    except ImportError as exc:
        missing = getattr(exc, "name", None) or str(exc)
        own = missing == spec.module or spec.module.startswith(f"{missing}.")
        if own:
            raise BackendError(f"backend {name!r}: module {spec.module} does not exist") from None
        raise BackendError(
            f"backend {name!r} cannot be imported because {missing!r} is missing; "
            f"install it with `{install_hint(spec.extra)}`"
        ) from None
    cls = getattr(module, spec.class_name, None)
    if not (inspect.isclass(cls) and issubclass(cls, Backend)):
        raise BackendError(
            f"backend {name!r}: {spec.module} has no Backend subclass named {spec.class_name}"
        )
    return cls


def create_backend(name: str, config: Mapping[str, Any] | None = None) -> Backend:
    """Construct backend ``name`` from keyword configuration (a detector's ``model_args``).

    An unknown configuration key becomes a BackendError that lists the accepted keys.
    """
    cls = backend_class(name)
    config = dict(config or {})
    params = init_parameters(cls)
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    if not takes_any:
        accepted = list(params)
        unknown = sorted(set(config) - set(accepted))
        if unknown:
            raise BackendError(
                f"backend {name!r} does not accept {', '.join(unknown)}; "
                f"accepted keys: {', '.join(accepted)}"
            )
    return cls(**config)


def backend_takes(name: str, option: str) -> bool:
    """Whether backend ``name``'s constructor has the keyword ``option``."""
    return option in init_parameters(backend_class(name))


def init_parameters(cls: type) -> dict[str, inspect.Parameter]:
    """The keywords ``cls(...)`` takes, by name (``self`` and ``*args`` left out).

    A constructor's ``**kwargs`` is read as passed on to the base class's (an API backend's
    ``**calls`` to :class:`.retry.ApiBackend`, which states the keys every API backend takes),
    so that one's keywords count too; a ``**kwargs`` that reaches ``object`` stays in the
    result: the class takes any key.
    """
    params: dict[str, inspect.Parameter] = {}
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        if klass is object:
            params["kwargs"] = inspect.Parameter("kwargs", inspect.Parameter.VAR_KEYWORD)
            break
        forwards = False
        for key, p in list(inspect.signature(init).parameters.items())[1:]:
            if p.kind is p.VAR_KEYWORD:
                forwards = True
            elif p.kind is not p.VAR_POSITIONAL:
                params.setdefault(key, p)
        if not forwards:
            break
    return params

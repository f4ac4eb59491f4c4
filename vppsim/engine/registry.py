"""Backend registry: name -> backend factory, with an error that lists what exists."""

from __future__ import annotations

import importlib

from vppsim.engine.backend import Backend, BackendUnavailable
from vppsim.errors import UserError

#: name -> "module:Class"; imported lazily so a missing optional backend costs nothing.
BACKENDS: dict[str, str] = {
    "numba": "vppsim.engine.numba.backend:NumbaBackend",
    "yade": "vppsim.engine.yade.backend:YadeBackend",
}

DEFAULT_BACKEND = "numba"


class UnknownBackend(UserError):
    pass


def backend_names() -> list[str]:
    return list(BACKENDS)


def get_backend(name: str, options: dict | None = None, *, require_available: bool = True) -> Backend:
    """Instantiate backend ``name`` with its spec options; raise a UserError for unknown or unavailable ones."""
    if name not in BACKENDS:
        raise UnknownBackend(
            f"unknown backend '{name}'. Available backends: {', '.join(BACKENDS)}. Set backend.name in the study "
            f"or pass --backend with one of them."
        )
    module_name, class_name = BACKENDS[name].split(":")
    backend_class = getattr(importlib.import_module(module_name), class_name)
    backend = backend_class(**(options or {}))
    if require_available:
        missing = backend.availability()
        if missing:
            raise BackendUnavailable(f"backend '{name}' is not usable on this machine: {missing}")
    return backend

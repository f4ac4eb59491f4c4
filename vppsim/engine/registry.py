"""Backend registry: name -> backend factory, with an error that lists what exists.

Each backend's options are a pydantic model (:mod:`vppsim.engine.options`); :func:`get_backend` checks them
and hands the backend's constructor only the options that were written.
"""

from __future__ import annotations

import importlib

from vppsim.engine.backend import Backend, BackendUnavailable
from vppsim.engine.options import options_model
from vppsim.errors import UserError

#: name -> "module:Class"; imported lazily so a missing optional backend costs nothing. The names are those of
#: vppsim.engine.options.BACKEND_OPTIONS (a test checks).
BACKENDS: dict[str, str] = {
    "numba": "vppsim.engine.numba.backend:NumbaBackend",
    "yade": "vppsim.engine.yade.backend:YadeBackend",
}

DEFAULT_BACKEND = "numba"


class UnknownBackend(UserError):
    pass


class BackendOptionsError(UserError):
    """Options that are not the backend's (an unknown key, a wrong type or a value out of range)."""


def backend_names() -> list[str]:
    return list(BACKENDS)


def check_options(name: str, options: dict | None) -> dict:
    """``options`` of backend ``name`` as its constructor takes them (only those written, checked by the model).

    Raises :class:`BackendOptionsError` naming each bad ``backend.options.<key>``, why, and what to write.
    """
    # The spec's rules give the messages (the same ones a study file gets, there with file and line).
    from vppsim.spec.messages import format_problems
    from vppsim.spec.rules import backend_option_problems

    options = dict(options or {})
    problems = backend_option_problems(name, options)
    if problems:
        raise BackendOptionsError(format_problems(problems))
    model = options_model(name)
    return model.model_validate(options, strict=True).model_dump(exclude_unset=True) if model else options


def check_available(backend: Backend) -> None:
    """Raise :class:`BackendUnavailable` (saying how to install it) when ``backend`` cannot run here."""
    missing = backend.availability()
    if missing:
        raise BackendUnavailable(f"backend '{backend.name}' is not usable on this machine: {missing}")


def get_backend(name: str, options: dict | None = None, *, require_available: bool = True) -> Backend:
    """Instantiate backend ``name`` with its spec options; raise a UserError for unknown or unavailable ones,
    or for options that are not that backend's."""
    if name not in BACKENDS:
        raise UnknownBackend(
            f"unknown backend '{name}'. Available backends: {', '.join(BACKENDS)}. Set backend.name in the study "
            f"or pass --backend with one of them."
        )
    constructor_options = check_options(name, options)
    module_name, class_name = BACKENDS[name].split(":")
    backend_class = getattr(importlib.import_module(module_name), class_name)
    backend = backend_class(**constructor_options)
    if require_available:
        check_available(backend)
    return backend

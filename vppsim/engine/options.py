"""Typed options of each backend: what a study may write under ``backend.options``.

One pydantic model per backend name. Unknown keys are refused (``extra="forbid"``), values are checked by type
and range, and every field says what it does. The study spec checks ``backend.options`` against the model of
``backend.name`` when it is loaded (``vppsim.spec.rules``), so a bad option is refused with its file and line;
:func:`vppsim.engine.registry.get_backend` checks again for callers that build options in code, then passes
the options that were written (``model_dump(exclude_unset=True)``) to the backend's constructor, whose own
defaults therefore stay in charge.

This module imports only pydantic (no numpy, numba or other vppsim modules), so the spec may import it
without pulling in an engine. The defaults written here are documentation and must equal the backends' own
(a test compares them).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class BackendOptions(BaseModel):
    """Base of the option models: unknown keys are errors, inf and NaN are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class NumbaOptions(BackendOptions):
    """Options of the built-in Numba engine (``vppsim.engine.numba``)."""

    parallel_threshold: int = Field(
        3000,
        ge=1,
        description=(
            "Particles from which the compiled kernels run in parallel (when numerics.threads > 1); below it the "
            "serial kernels are faster than launching parallel regions every step."
        ),
    )


class YadeOptions(BackendOptions):
    """Options of the Yade backend (``vppsim.engine.yade``): a Yade subprocess per run."""

    threads: int | None = Field(
        None, ge=0, description="Yade's -j thread count (null: numerics.threads; 0 = all cores)."
    )
    timeout: float | None = Field(
        None, gt=0, description="Seconds of wall time before the Yade process is stopped (null: no limit)."
    )
    executable: str = Field("yade", min_length=1, description="The Yade program to run (a name on PATH or a path).")
    keep_workdir: str | None = Field(
        None,
        min_length=1,
        description="Directory to keep the run's inputs, script and outputs in (null: a temporary directory).",
    )


#: backend name -> its options model; the names are those of vppsim.engine.registry.BACKENDS (a test checks).
BACKEND_OPTIONS: dict[str, type[BackendOptions]] = {
    "numba": NumbaOptions,
    "yade": YadeOptions,
}


def backend_names() -> list[str]:
    """The names a study may give as ``backend.name``."""
    return list(BACKEND_OPTIONS)


def options_model(name: str) -> type[BackendOptions] | None:
    """The options model of backend ``name``, None for a name that is no backend."""
    return BACKEND_OPTIONS.get(name)

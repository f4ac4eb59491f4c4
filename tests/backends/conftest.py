"""Fixtures of the backend cross-checks: tiny identical scenes, and a skip when Yade is not installed — except
under CI (``CI=true``), whose .ci/run installs Yade, so that a broken install fails instead of passing silently."""

from __future__ import annotations

import os

import pytest

from vppsim.engine.yade.backend import YadeBackend


#: The quick envelope without granules (no fill: a deterministic, granule-free path), a short pressurise and one
#: fast drive cycle on one thread: the backends' shared small protocol run (about 10 s in Yade). The foil spheres
#: 100 times heavier: the backends are compared like for like at the same numerics, and at physical foil masses
#: (auto, for a scene without granules) Yade takes two minutes for it.
FOIL_ONLY_OVERRIDES = (
    "numerics.mass_scaling.foil=100",
    "granules.count=none",
    "loading.ramp_time=0.004",
    "loading.hold_time=0.004",
    "loading.hold_max_time=0.008",
    "excitation.frequency=100",
    "excitation.cycles=1",
    "numerics.threads=1",
)


@pytest.fixture(scope="session")
def foil_only_overrides() -> tuple[str, ...]:
    """:data:`FOIL_ONLY_OVERRIDES` of the quick study."""
    return FOIL_ONLY_OVERRIDES


@pytest.fixture(scope="session")
def yade_backend() -> YadeBackend:
    """The Yade backend, one thread (CI has two cores and pytest may run two workers); skips without Yade."""
    backend = YadeBackend(threads=1, timeout=600)
    missing = backend.availability()
    if missing and os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"CI installs Yade, yet it is not usable: {missing}")
    if missing:
        pytest.skip(f"Yade is not usable here: {missing}")
    return backend

"""Fixtures of the backend cross-checks: tiny identical scenes, and a skip when Yade is not installed — except
under CI (``CI=true``), whose .ci/run installs Yade, so that a broken install fails instead of passing silently."""

from __future__ import annotations

import os

import pytest

from vppsim.engine.yade.backend import YadeBackend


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

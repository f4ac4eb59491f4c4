"""Fixtures of the stability suite: the session cache of hard-case runs, the seed-to-seed spread and, for the
cases without granules, the spread over time steps within 3 % of the case's.

The cases and their runner live in tests/stability/hard_cases.py, loaded by path (no package needed) and
registered as ``vppsim_tests_stability_hard_cases`` so the test modules can import it.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

_MODULE_NAME = "vppsim_tests_stability_hard_cases"


def _load_hard_cases():
    if _MODULE_NAME not in sys.modules:
        spec = importlib.util.spec_from_file_location(_MODULE_NAME, Path(__file__).resolve().parent / "hard_cases.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[_MODULE_NAME] = module
        spec.loader.exec_module(module)
    return sys.modules[_MODULE_NAME]


hard = _load_hard_cases()


#: Seeds of the seed-to-seed spread of the reference case (seed 1 is the reference case itself).
SPREAD_SEEDS: tuple[int, ...] = (2, 3)


@pytest.fixture(scope="session")
def case_runs():
    """Session cache of hard-case runs (each case and size runs once, with its twin)."""
    return hard.CaseRuns()


def _relative_spread(energies: dict) -> dict[str, Any]:
    values = np.array(list(energies.values()))
    return {"energies": energies, "relative_spread": float((values.max() - values.min()) / values.mean())}


@pytest.fixture(scope="session")
def seed_spread(case_runs):
    """A function (reduced=True) -> {"energies": {seed: E_d [J]}, "relative_spread": (max − min) / mean}: the
    steady dissipated energy of the reference case (reduced or full size) for seeds 1, 2, 3, cached per size —
    how much the granule placement alone moves E_d."""
    reference = next(case for case in hard.HARD_CASES if case.name == "reference")
    cache: dict[bool, dict[str, Any]] = {}

    def spread(reduced: bool = True) -> dict[str, Any]:
        if reduced not in cache:
            energies = {1: float(case_runs.get(reference, reduced)[0].steady_dissipated_energies().mean())}
            for seed in SPREAD_SEEDS:
                spec = hard.case_spec(reference, reduced=reduced, extra=(f"numerics.seed={seed}",))
                energies[seed] = float(hard.run_single(spec).steady_dissipated_energies().mean())
            cache[reduced] = _relative_spread(energies)
        return cache[reduced]

    return spread


#: Time-step factors of the jitter spread besides the case's own step: steps 1, 2 and 3 % shorter.
JITTER_FACTORS: tuple[float, ...] = (0.99, 0.98, 0.97)


@pytest.fixture(scope="session")
def time_step_jitter_spread(case_runs):
    """A function (case, reduced=True) -> {"energies": {factor: E_d [J]}, "relative_spread": (max − min) / mean}
    over the case's time step (its cached run, factor 1) and the step × :data:`JITTER_FACTORS` (one shared fill),
    cached per case and size. Without granules there is no placement to vary by seed; a step a few per cent
    shorter changes the integration error by as little, so this spread is what any small perturbation alone
    moves E_d by (a chaotic case) — the yardstick of the half-step change."""
    cache: dict[tuple[str, bool], dict[str, Any]] = {}

    def spread(case, reduced: bool = True) -> dict[str, Any]:
        key = (case.name, reduced)
        if key not in cache:
            energies = {1.0: float(case_runs.get(case, reduced)[0].steady_dissipated_energies().mean())}
            spec = hard.case_spec(case, reduced=reduced)
            energies.update(hard.steady_energies_near_the_time_step(spec, JITTER_FACTORS))
            cache[key] = _relative_spread(energies)
        return cache[key]

    return spread

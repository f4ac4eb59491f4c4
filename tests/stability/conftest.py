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


@pytest.fixture(scope="session")
def seed_spread(case_runs) -> dict[str, Any]:
    """Steady dissipated energy of the reduced reference case for seeds 1, 2, 3 and its relative spread
    (max − min) / mean: how much the granule placement alone moves E_d."""
    reference = next(case for case in hard.HARD_CASES if case.name == "reference")
    energies = {1: float(case_runs.get(reference)[0].steady_dissipated_energies().mean())}
    for seed in SPREAD_SEEDS:
        run = hard.run_single(hard.case_spec(reference, extra=(f"numerics.seed={seed}",)))
        energies[seed] = float(run.steady_dissipated_energies().mean())
    values = np.array(list(energies.values()))
    return {"energies": energies, "relative_spread": float((values.max() - values.min()) / values.mean())}


#: Time-step factors of the jitter spread: the case's step and steps 1, 2 and 3 % shorter.
JITTER_FACTORS: tuple[float, ...] = (1.0, 0.99, 0.98, 0.97)


@pytest.fixture(scope="session")
def time_step_jitter_spread():
    """A function (case) -> {"energies": {factor: E_d [J]}, "relative_spread": (max − min) / mean} over the case's
    time step × :data:`JITTER_FACTORS`, one shared fill, cached per case. Without granules there is no placement
    to vary by seed; a step a few per cent shorter changes the integration error by as little, so this spread is
    what any small perturbation alone moves E_d by (a chaotic case) — the yardstick of the half-step change."""
    cache: dict[str, dict[str, Any]] = {}

    def spread(case) -> dict[str, Any]:
        if case.name not in cache:
            energies = hard.steady_energies_near_the_time_step(hard.case_spec(case), JITTER_FACTORS)
            values = np.array(list(energies.values()))
            cache[case.name] = {
                "energies": energies,
                "relative_spread": float((values.max() - values.min()) / values.mean()),
            }
        return cache[case.name]

    return spread

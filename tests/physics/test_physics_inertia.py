"""Inertial number of the oscillation stage, I = γ̇ d √(ρ/p), against hand values for the studies' settings."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from vppsim.analysis.inertia import confining_pressure, inertial_number, shear_rate
from vppsim.spec.load import load_spec
from vppsim.spec.study import StudySpec

STUDIES = Path(__file__).resolve().parents[2] / "studies"


def test_table1_defaults_by_hand():
    """Table 1 defaults: γ̇ = 2π·20·1e-3/0.05 = 2.513 /s, d = 2 mm, ρ = 1050·100, p = 0.06 MPa → I = 6.65e-3."""
    spec = StudySpec()
    assert shear_rate(spec) == pytest.approx(2.0 * math.pi * 20.0 * 0.001 / 0.05, rel=1e-12)
    expected = 2.0 * math.pi * 20.0 * 0.001 / 0.05 * 0.002 * math.sqrt(1050.0 * 100.0 / 0.06e6)
    assert inertial_number(spec) == pytest.approx(expected, rel=1e-12)
    assert inertial_number(spec) == pytest.approx(6.649e-3, rel=1e-3)


def test_quick_study_is_in_the_dense_inertial_regime():
    """studies/quick.yaml (A = 0.4 mm over s_h = 20 mm, the same γ̇ as Table 1): I = 6.65e-3 at 0.06 MPa.

    Above the quasi-static bound ~1e-3 because of the mass scaling 100: without it I = 6.65e-4 (√100 less).
    """
    spec = load_spec(STUDIES / "quick.yaml")
    assert inertial_number(spec) == pytest.approx(6.649e-3, rel=1e-3)
    unscaled = load_spec(STUDIES / "quick.yaml", ["numerics.mass_scaling=1"])
    assert inertial_number(unscaled) == pytest.approx(6.649e-4, rel=1e-3)
    assert inertial_number(unscaled) < 1e-3 < inertial_number(spec)


def test_scalings_and_pressure():
    """I ∝ f (time scaling), ∝ √(mass scaling), ∝ 1/√p."""
    base = StudySpec()
    faster = StudySpec(numerics={"time_scaling": 4.0})
    heavier = StudySpec(numerics={"mass_scaling": 400.0})
    harder = StudySpec(loading={"underpressure": 0.09e6})
    assert inertial_number(faster) == pytest.approx(4.0 * inertial_number(base), rel=1e-12)
    assert inertial_number(heavier) == pytest.approx(2.0 * inertial_number(base), rel=1e-12)
    assert inertial_number(harder) == pytest.approx(inertial_number(base) * math.sqrt(0.06 / 0.09), rel=1e-12)


def test_zero_underpressure_uses_the_gravity_pressure():
    """p = 0: p_g = 0.6 ρ g s_h / 2 = 0.6·1.05e5·9.81·0.025 = 15451 Pa (Table 1); I then ignores the mass scaling."""
    spec = StudySpec(loading={"underpressure": 0.0})
    assert confining_pressure(spec) == pytest.approx(0.6 * 1050.0 * 100.0 * 9.81 * 0.025, rel=1e-12)
    assert inertial_number(spec) == pytest.approx(0.01310, rel=1e-3)
    light = StudySpec(loading={"underpressure": 0.0}, numerics={"mass_scaling": 1.0})
    assert inertial_number(light) == pytest.approx(inertial_number(spec), rel=1e-12)
    no_gravity = StudySpec(loading={"underpressure": 0.0}, stages={"fill": {"gravity_in_drive": False}})
    assert confining_pressure(no_gravity) == 0.0 and inertial_number(no_gravity) == math.inf

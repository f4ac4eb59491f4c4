"""Inertial number of the oscillation stage, I = γ̇ d √(ρ/p), against hand values for the studies' settings."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from vppsim.analysis.inertia import confining_pressure, inertial_number, shear_rate
from vppsim.scene.build import build_protocol
from vppsim.spec.load import load_spec
from vppsim.spec.study import StudySpec

STUDIES = Path(__file__).resolve().parents[2] / "studies"


def test_table1_defaults_by_hand():
    """Table 1 defaults: γ̇ = 2π·20·1e-3/0.05 = 2.513 /s, d = 2 mm, ρ = 1050, p = 0.06 MPa → I = 6.65e-4;
    granules 100 times heavier: 6.65e-3."""
    spec = StudySpec()
    assert shear_rate(spec) == pytest.approx(2.0 * math.pi * 20.0 * 0.001 / 0.05, rel=1e-12)
    expected = 2.0 * math.pi * 20.0 * 0.001 / 0.05 * 0.002 * math.sqrt(1050.0 / 0.06e6)
    assert inertial_number(spec) == pytest.approx(expected, rel=1e-12)
    assert inertial_number(spec) == pytest.approx(6.649e-4, rel=1e-3)
    assert inertial_number(spec, 100.0) == pytest.approx(6.649e-3, rel=1e-3)


def test_quick_study_is_quasi_static_at_its_defaults():
    """studies/quick.yaml (A = 0.4 mm over s_h = 20 mm, the same γ̇ as Table 1): I = 6.65e-4 at physical density,
    so auto mass scaling gives the granules S_g = (1e-3 / 6.65e-4)² = 2.26 and the drive I = 1e-3 exactly; the old
    default of 100 put it at 6.65e-3, in the dense inertial regime."""
    spec = load_spec(STUDIES / "quick.yaml")
    assert inertial_number(spec) == pytest.approx(6.649e-4, rel=1e-3)
    drive = build_protocol(spec).numerics_of("oscillate")
    assert drive.granule_mass_scaling == pytest.approx((1e-3 / inertial_number(spec)) ** 2, rel=1e-9)
    assert inertial_number(spec, drive.granule_mass_scaling) == pytest.approx(1e-3, rel=1e-9)
    assert inertial_number(spec, 100.0) == pytest.approx(6.649e-3, rel=1e-3)


def test_scalings_and_pressure():
    """I ∝ f (time scaling), ∝ √(the granules' mass scaling), ∝ 1/√p."""
    base = StudySpec()
    faster = StudySpec(numerics={"time_scaling": 4.0})
    harder = StudySpec(loading={"underpressure": 0.09e6})
    assert inertial_number(faster) == pytest.approx(4.0 * inertial_number(base), rel=1e-12)
    assert inertial_number(base, 400.0) == pytest.approx(20.0 * inertial_number(base), rel=1e-12)
    assert inertial_number(harder) == pytest.approx(inertial_number(base) * math.sqrt(0.06 / 0.09), rel=1e-12)


def test_zero_underpressure_uses_the_gravity_pressure():
    """p = 0: p_g = 0.6 ρ g s_h / 2 = 0.6·1050·9.81·0.025 = 154.5 Pa (Table 1), the physical weight's whatever
    the mass scaling; I = 2.513·0.002·√(1050/154.5) = 1.31e-2."""
    spec = StudySpec(loading={"underpressure": 0.0})
    assert confining_pressure(spec) == pytest.approx(0.6 * 1050.0 * 9.81 * 0.025, rel=1e-12)
    assert inertial_number(spec) == pytest.approx(0.01310, rel=1e-3)
    assert inertial_number(spec, 100.0) == pytest.approx(10.0 * inertial_number(spec), rel=1e-12)
    no_gravity = StudySpec(loading={"underpressure": 0.0}, stages={"fill": {"gravity_in_drive": False}})
    assert confining_pressure(no_gravity) == 0.0 and inertial_number(no_gravity) == math.inf

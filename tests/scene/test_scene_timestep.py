"""Critical time step: P-wave and sqrt(m/k) estimates against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.scene.build import build_scene
from vppsim.scene.timestep import critical_time_step, particle_time_steps, stable_time_step_limit, yade_linear_stiffness
from vppsim.spec.study import NumericsSpec

R_KF, R_KG = 0.00025, 0.001
E_KF, E_K = 200e6, 1e9


def test_table1_estimates_by_hand(table1_spec):
    scene = build_scene(table1_spec).scaled(100.0, 100.0)
    steps = critical_time_step(scene, table1_spec.numerics)
    foil_p_wave = R_KF * math.sqrt(920 * 100 / E_KF)
    granule_p_wave = R_KG * math.sqrt(1050 * 100 / E_K)
    assert steps["p_wave"] == pytest.approx(min(foil_p_wave, granule_p_wave), rel=1e-12)

    foil_mass = 4 / 3 * math.pi * R_KF**3 * 920 * 100
    link = E_KF * R_KF
    foil_granule = 2 * (E_K * R_KG) * (E_KF * R_KF) / (E_K * R_KG + E_KF * R_KF)
    # a pressure centre: four links and a contact with a granule
    assert steps["spring"] == pytest.approx(math.sqrt(foil_mass / (4 * link + foil_granule)), rel=1e-12)
    assert steps["critical"] == min(steps["p_wave"], steps["spring"]) == steps["spring"]
    assert steps["time_step"] == pytest.approx(0.3 * steps["critical"])
    assert stable_time_step_limit(scene) == steps["critical"]


def test_explicit_time_step_and_mass_scaling(make_quick_spec):
    scene = build_scene(make_quick_spec())
    explicit = critical_time_step(scene, NumericsSpec(time_step=1e-7))
    assert explicit["time_step"] == 1e-7
    heavier = critical_time_step(scene.scaled(4.0, 4.0))
    assert heavier["critical"] == pytest.approx(2 * critical_time_step(scene)["critical"], rel=1e-12)
    # per class: each particle's estimate scales with the square root of its own factor
    granule = scene.kind == 0
    by_particle = particle_time_steps(scene)["critical"]
    scaled = particle_time_steps(scene.scaled(4.0, 9.0))["critical"]
    np.testing.assert_allclose(scaled[granule], 2 * by_particle[granule], rtol=1e-12)
    np.testing.assert_allclose(scaled[~granule], 3 * by_particle[~granule], rtol=1e-12)


def test_areal_mass_rule_changes_the_limit(make_quick_spec):
    material = critical_time_step(build_scene(make_quick_spec()))
    areal = critical_time_step(build_scene(make_quick_spec(foil={"mass_rule": "areal"})))
    ratio_of_masses = (16 * R_KF**2 * 0.0005 / 3) / (4 / 3 * math.pi * R_KF**3)
    assert areal["spring"] == pytest.approx(material["spring"] * math.sqrt(ratio_of_masses), rel=1e-9)


def test_stiff_bending_springs_set_the_limit(make_quick_spec):
    scene = build_scene(make_quick_spec(foil={"bending_factor": 50.0}))
    law = scene.link_law
    foil_mass = scene.masses[0]
    rotational = math.sqrt(0.4 * foil_mass * R_KF**2 / (4 * law.bending_stiffness))
    assert critical_time_step(scene)["spring"] == pytest.approx(rotational, rel=1e-12)


def test_yade_linear_stiffness_of_equal_spheres():
    assert yade_linear_stiffness(E_K, R_KG, E_K, R_KG) == pytest.approx(E_K * R_KG)

"""Mass scaling per body class: auto S_g from the inertial number, auto S_f from the granules' step and the
envelope's axial mode, against the formulas of vppsim.scene.mass_scaling computed here by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.analysis.inertia import inertial_number
from vppsim.scene.build import build_protocol, build_scene
from vppsim.scene.mass_scaling import AXIAL_MODE_MARGIN, choose_mass_scaling, envelope_axial_mode
from vppsim.scene.scene import Motion, ParticleKind
from vppsim.scene.timestep import critical_time_step, particle_time_steps
from vppsim.spec.study import MassScalingSpec


def test_auto_granule_scaling_puts_the_drive_at_the_inertial_number_limit(make_quick_spec):
    spec = make_quick_spec(excitation={"frequency": 5.0})
    choice = choose_mass_scaling(spec, build_scene(spec), MassScalingSpec())
    assert choice.physical_inertial_number == pytest.approx(inertial_number(spec), rel=1e-12)
    assert choice.physical_inertial_number < spec.numerics.inertial_number_max  # so there is room for S_g > 1
    assert choice.granules == pytest.approx((1e-3 / choice.physical_inertial_number) ** 2, rel=1e-12)
    assert choice.inertial_number == pytest.approx(spec.numerics.inertial_number_max, rel=1e-12)
    assert choice.warnings == ()


def test_auto_granule_scaling_is_one_when_even_physical_masses_are_too_fast(make_quick_spec):
    spec = make_quick_spec(excitation={"frequency": 200.0})
    choice = choose_mass_scaling(spec, build_scene(spec), MassScalingSpec())
    assert choice.granules == 1.0 and choice.physical_inertial_number > 1e-3
    quasi_static = choice.quasi_static_frequency
    assert quasi_static == pytest.approx(200.0 * 1e-3 / choice.physical_inertial_number, rel=1e-12)
    slower = make_quick_spec(excitation={"frequency": quasi_static})
    assert inertial_number(slower) == pytest.approx(1e-3, rel=1e-9)  # the frequency named is the quasi-static one


def test_auto_foil_scaling_lifts_the_foil_step_to_the_granules(make_quick_spec):
    spec = make_quick_spec(excitation={"frequency": 5.0})
    scene = build_scene(spec)
    choice = choose_mass_scaling(spec, scene, MassScalingSpec())
    assert 1.0 < choice.foil < choice.foil_bound
    assert choice.foil_time_step == pytest.approx(choice.granule_time_step, rel=1e-12)
    # the classes' steps in the scaled scene are equal, and the scene's critical step is theirs
    scaled = scene.scaled(choice.granules, choice.foil)
    steps = particle_time_steps(scaled)["critical"]
    granule = scaled.kind == ParticleKind.GRANULE
    assert steps[granule].min() == pytest.approx(steps[~granule].min(), rel=1e-12)
    assert critical_time_step(scaled)["critical"] == pytest.approx(choice.granule_time_step, rel=1e-12)


def test_envelope_axial_mode_is_the_rod_of_the_vertical_links(make_quick_spec):
    scene = build_scene(make_quick_spec())
    ends = scene.positions[scene.lattice.links]
    delta = ends[:, 1] - ends[:, 0]
    vertical = np.abs(delta[:, 2]) > 1e-12
    # the lattice's links are along the height or around the circumference: only the vertical ones carry axial load
    assert np.all(np.abs(delta[vertical, :2]) < 1e-12)
    length = float(np.abs(delta[vertical, 2]).mean())
    foil = scene.kind != ParticleKind.GRANULE
    z = scene.positions[:, 2]
    span = z[foil & (scene.motion == Motion.DRIVEN)].min() - z[foil & (scene.motion == Motion.FIXED)].max()
    stiffness = np.count_nonzero(vertical) * scene.link_law.normal_stiffness * length**2 / span**2
    free_mass = scene.masses[foil & (scene.motion == Motion.FREE)].sum()
    assert envelope_axial_mode(scene) == pytest.approx(0.5 * math.sqrt(stiffness / free_mass), rel=1e-9)
    assert envelope_axial_mode(scene.scaled(1.0, 4.0)) == pytest.approx(0.5 * envelope_axial_mode(scene), rel=1e-12)


def test_the_axial_mode_bounds_the_foil_scaling(make_quick_spec):
    spec = make_quick_spec(excitation={"frequency": 1000.0}, numerics={"inertial_number_max": 10.0})
    scene = build_scene(spec)
    choice = choose_mass_scaling(spec, scene, MassScalingSpec())
    assert choice.foil == pytest.approx(choice.foil_bound, rel=1e-12)
    assert choice.axial_mode_frequency == pytest.approx(AXIAL_MODE_MARGIN * 1000.0, rel=1e-9)
    given = choose_mass_scaling(spec, scene, MassScalingSpec(granules=1.0, foil=2 * choice.foil_bound))
    assert given.foil == 2 * choice.foil_bound and "axial mode" in given.warnings[0]


def test_stage_numerics_of_the_protocol(make_quick_spec):
    spec = make_quick_spec(numerics={"mass_scaling": 50.0, "fill_mass_scaling": {"granules": 1, "foil": 30},
                                     "local_damping": 0.1})
    scene = build_scene(spec)
    protocol = build_protocol(spec, scene)
    fill, drive = protocol.numerics_of("fill"), protocol.numerics_of("oscillate")
    assert (drive.granule_mass_scaling, drive.foil_mass_scaling) == (50.0, 50.0)
    assert (fill.granule_mass_scaling, fill.foil_mass_scaling) == (1.0, 30.0)
    assert protocol.numerics_of("pressurise") == drive  # pressurise runs at the drive's numerics
    assert protocol.numerics_of("settle") == drive  # a registered stage too
    assert {protocol.numerics_of(name).local_damping for name in ("fill", "pressurise", "oscillate")} == {0.1}
    assert drive.time_step == pytest.approx(0.3 * critical_time_step(scene.scaled(50.0, 50.0))["critical"])
    assert fill.time_step == pytest.approx(0.3 * critical_time_step(scene.scaled(1.0, 30.0))["critical"])
    default = build_protocol(make_quick_spec())
    assert [default.numerics_of(name).local_damping for name in ("fill", "pressurise", "oscillate")] == [0.2, 0.2, 0.0]

"""build_scene, build_protocol, walls, effects and derived_quantities."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vppsim.scene.build import build_protocol, build_scene, derived_quantities
from vppsim.scene.scene import Motion, ParticleKind, WallKind


def test_table1_scene_layout(table1_spec):
    scene = build_scene(table1_spec)
    assert scene.n_foil == 9163
    assert np.all(scene.kind[:9163] != ParticleKind.GRANULE)
    assert np.all(scene.kind[9163:] == ParticleKind.GRANULE)
    assert scene.materials.young_modulus[0] == pytest.approx(200e6)
    assert scene.materials.young_modulus[1] == pytest.approx(1e9)
    np.testing.assert_array_equal(scene.material[:9163], 0)
    np.testing.assert_array_equal(scene.material[9163:], 1)
    granule_volume = 4 / 3 * np.pi * scene.radii[9163:] ** 3
    np.testing.assert_allclose(scene.masses[9163:], granule_volume * 1050)  # physical: the engine scales
    np.testing.assert_allclose(scene.masses[:9163], 4 / 3 * np.pi * 0.00025**3 * 920)
    scaled = scene.scaled(100.0, 7.0)
    np.testing.assert_allclose(scaled.masses[9163:], granule_volume * 1050 * 100)
    np.testing.assert_allclose(scaled.masses[:9163], 4 / 3 * np.pi * 0.00025**3 * 920 * 7)

    site_j = scene.lattice.site_j
    np.testing.assert_array_equal(scene.motion[:9163][site_j == 2], Motion.FIXED)
    np.testing.assert_array_equal(scene.motion[:9163][site_j >= 97], Motion.DRIVEN)
    assert np.all(scene.motion[:9163][(site_j > 2) & (site_j < 97)] == Motion.FREE)
    assert np.all(scene.motion[9163:] == Motion.FREE)
    np.testing.assert_array_equal(scene.gravity, [0.0, 0.0, -9.81])


def test_walls_sit_on_the_envelope_edges(table1_spec):
    scene = build_scene(table1_spec)
    planes = {plane.kind: plane for plane in scene.planes}
    r_kf = 0.00025
    bottom, top, membrane = planes[WallKind.BOTTOM_PLATE], planes[WallKind.TOP_PLATE], planes[WallKind.FILL_MEMBRANE]
    assert bottom.point[2] == pytest.approx(2 * 2 * r_kf - r_kf)
    np.testing.assert_array_equal(bottom.normal, [0, 0, 1])
    assert bottom.motion == Motion.FIXED
    assert top.point[2] == pytest.approx(2 * 99 * r_kf + r_kf)
    np.testing.assert_array_equal(top.normal, [0, 0, -1])
    assert top.motion == Motion.DRIVEN
    assert membrane.point[2] == top.point[2] and membrane.friction_angle == 0.0
    foil_z = scene.positions[: scene.n_foil, 2]
    assert foil_z.min() - r_kf == pytest.approx(bottom.point[2])
    assert foil_z.max() + r_kf == pytest.approx(top.point[2])
    assert scene.cylinder is None


def test_rigid_variant_has_no_foil(make_quick_spec):
    spec = make_quick_spec(geometry={"envelope": "rigid"})
    scene = build_scene(spec)
    assert scene.n_foil == 0 and scene.lattice is None and scene.link_law is None
    assert scene.cylinder.radius == spec.geometry.envelope_radius
    effects = scene.effects
    assert effects.cylinder_wall and not effects.foil_links and not effects.pressure and not effects.foil_bending
    assert {plane.kind for plane in scene.planes} == {WallKind.BOTTOM_PLATE, WallKind.TOP_PLATE, WallKind.FILL_MEMBRANE}
    with pytest.raises(ValueError, match="no particles"):
        build_scene(make_quick_spec(geometry={"envelope": "rigid"}, granules={"count": "none"}))


def test_effects_follow_the_spec(make_quick_spec):
    default = build_scene(make_quick_spec()).effects
    assert default.friction and default.pressure and default.foil_links and default.gravity
    assert default.fill_membrane and default.local_damping and default.drive and default.plane_walls
    assert not (default.hertz_mindlin or default.foil_bending or default.cylinder_wall)

    frictionless = build_scene(
        make_quick_spec(foil={"friction_angle": 0.0}, granules={"friction_angle": 0.0})
    ).effects
    assert not frictionless.friction
    assert build_scene(make_quick_spec(granules={"friction_angle": 0.0})).effects.friction

    varied = build_scene(
        make_quick_spec(
            loading={"underpressure": 0.0},
            granules={"contact_law": "hertz-mindlin"},
            foil={"bending_factor": 1.0},
            numerics={"local_damping": 0.0},
        )
    ).effects
    assert not varied.pressure and varied.hertz_mindlin and varied.foil_bending and not varied.local_damping
    assert build_scene(make_quick_spec(loading={"underpressure": -1e4})).effects.pressure

    foil_only = build_scene(make_quick_spec(granules={"count": "none"}))
    assert not foil_only.effects.gravity and not foil_only.effects.fill_membrane
    np.testing.assert_array_equal(foil_only.gravity, 0.0)
    assert WallKind.FILL_MEMBRANE not in {plane.kind for plane in foil_only.planes}


def test_protocol_applies_time_scaling(make_quick_spec):
    protocol = build_protocol(make_quick_spec(numerics={"time_scaling": 4.0}))
    assert protocol.oscillate.frequency == pytest.approx(80.0)
    assert protocol.oscillate.sample_interval == pytest.approx(1 / (200 * 80.0))
    assert protocol.pressurise.ramp_time == pytest.approx(0.0025)
    assert protocol.pressurise.hold_time == pytest.approx(0.0025)
    assert protocol.fill.quiet_time == pytest.approx(0.0025)
    assert protocol.fill.max_time == pytest.approx(0.5)
    assert protocol.oscillate.cycles == 15 and protocol.pressurise.underpressure == 0.06e6
    assert build_protocol(make_quick_spec(output={"sample_interval": 1e-3})).oscillate.sample_interval == 1e-3
    assert build_protocol(make_quick_spec(granules={"count": "none"})).fill is None


def test_protocol_membrane_matches_scene(make_quick_spec):
    spec = make_quick_spec()
    membrane = next(plane for plane in build_scene(spec).planes if plane.kind == WallKind.FILL_MEMBRANE)
    assert build_protocol(spec).fill.membrane_height == membrane.point[2]


REQUIRED_KEYS = {
    "n_kfc", "n_kfh", "s_rm", "phi", "foil_particles", "centre_particles", "foil_links", "E_kf",
    "granules_estimate", "critical_time_step", "time_step", "steps_per_cycle", "particle_steps_estimate",
}


def test_derived_quantities_table1(table1_spec):
    derived = derived_quantities(table1_spec)
    assert REQUIRED_KEYS <= derived.keys()
    assert json.loads(json.dumps(derived)) == derived
    assert (derived["n_kfc"], derived["n_kfh"], derived["foil_particles"]) == (125, 100, 9163)
    assert (derived["centre_particles"], derived["pressure_centres"], derived["foil_links"]) == (3038, 2976, 12139)
    assert derived["E_kf"] == pytest.approx(200e6)
    # auto mass scaling: I at the limit, the granules S_g = (1e-3 / I_1)^2, the foil lifted to the granules' step
    assert derived["physical_inertial_number"] == pytest.approx(6.649e-4, rel=1e-3)
    assert derived["inertial_number"] == pytest.approx(1e-3, rel=1e-9)
    assert derived["granule_mass_scaling"] == pytest.approx((1e-3 / derived["physical_inertial_number"]) ** 2)
    assert 1.0 < derived["foil_mass_scaling"] < derived["foil_mass_scaling_bound"]
    assert (derived["fill_granule_mass_scaling"], derived["warnings"]) == (1.0, "none")
    assert derived["critical_time_step"] > 3.0 * derived["physical_critical_time_step"]
    assert derived["time_step"] == pytest.approx(0.3 * derived["critical_time_step"])
    assert derived["steps_per_cycle"] == pytest.approx(1 / (20 * derived["time_step"]), abs=1)
    assert derived["oscillate_steps"] == pytest.approx(15 * derived["steps_per_cycle"], rel=1e-3)
    after_fill = 9163 + derived["granules_estimate"]
    lower_bound = (derived["pressurise_steps"] + derived["oscillate_steps"]) * after_fill
    assert derived["particle_steps_estimate"] > lower_bound
    assert derived["particle_steps_estimate"] == (
        derived["fill_steps"] * (9163 + derived["granules_seeded"]) + lower_bound
    )


def test_derived_quantities_rigid(make_quick_spec):
    derived = derived_quantities(make_quick_spec(geometry={"envelope": "rigid"}))
    assert derived["foil_particles"] == derived["foil_links"] == derived["centre_particles"] == 0
    assert derived["granules_seeded"] > derived["granules_estimate"] > 0
    json.dumps(derived)

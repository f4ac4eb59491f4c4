"""The contact law against hand-computed Yade values and the naive twin, to 1e-10 relative.

The spheres are driven kinematically: each has a mass of 1e30 kg (contact forces cannot change its velocity
or spin within round-off) and the test sets its velocity and spin before every step, so the positions follow a
prescribed path. Along a path where only a sphere's *spin* makes the contact slide, the normal never turns
and the distance never changes, so the Yade values have a closed form:

* approach along the normal: F_n = k_n u_n,
* sliding at the contact speed R_2 ω: F_s grows by k_s R_2 ω dt per step, is capped at F_n tan φ, and on
  reversal comes down by the same amount per step to −F_n tan φ,
* while capped, each step dissipates (|F_trial| − F_n tan φ) F_n tan φ / k_s (Yade's plastic dissipation).

A general path (translation with a normal that turns, both spheres spinning with a twist about the normal)
has no closed form; there the engine is compared with the naive twin step by step.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vppsim_tests_seeds import seed as suite_seed

TIME_STEP = 1.0e-7  # s
RELATIVE = 1.0e-10

# two materials that make every mixing rule matter (E, R, ν and φ all differ)
YOUNG = (2.0e9, 7.0e8)
RATIO = (0.3, 0.2)
FRICTION = (0.4, 0.6)
RADII = np.array([1.5e-3, 0.8e-3])
NORMAL = np.array([1.0, 2.0, 2.0]) / 3.0  # oblique, so every component is exercised
TANGENT = np.array([2.0, 1.0, -2.0]) / 3.0  # ⟂ NORMAL: a spin about it slides the contact, no twist


def hand_stiffness(young_a, radius_a, ratio_a, young_b, radius_b, ratio_b):
    """k_n and k_s written out once more, independently of the twin and the engine."""
    kn = 2.0 * (young_a * radius_a) * (young_b * radius_b) / (young_a * radius_a + young_b * radius_b)
    ks = 2.0 * (ratio_a * young_a * radius_a) * (ratio_b * young_b * radius_b) / (
        ratio_a * young_a * radius_a + ratio_b * young_b * radius_b
    )
    return kn, ks


def assert_vector_close(actual, expected, scale, what):
    """Relative agreement to RELATIVE, measured against the force scale of the contact (not per component)."""
    error = float(np.max(np.abs(np.asarray(actual) - np.asarray(expected))))
    assert error <= RELATIVE * scale, f"{what}: |engine − hand| = {error:.3e} > {RELATIVE:g} x {scale:.3e}"


def test_stiffnesses_by_hand(naive):
    """The mixing rules on numbers: E R = 3e6 and 5.6e5 N/m, ν E R = 9e5 and 1.12e5 N/m."""
    kn, ks = naive.yade_linear_stiffness(YOUNG[0], RADII[0], RATIO[0], YOUNG[1], RADII[1], RATIO[1])
    assert kn == pytest.approx(2.0 * 3.0e6 * 5.6e5 / 3.56e6, rel=1e-15)
    assert ks == pytest.approx(2.0 * 9.0e5 * 1.12e5 / 1.012e6, rel=1e-15)
    # equal spheres of one material: k_n = E R and k_s = ν E R
    assert naive.yade_linear_stiffness(1e9, 1e-3, 0.25, 1e9, 1e-3, 0.25) == pytest.approx((1e6, 2.5e5), rel=1e-15)


class KinematicPair:
    """Two heavy spheres driven along a prescribed path in the engine, their positions tracked by hand."""

    def __init__(self, scenes, *, hertz_mindlin=False):
        self.positions = np.array([np.zeros(3), NORMAL * (RADII.sum() + 1.0e-6)])
        scene = scenes.two_material_scene(
            self.positions,
            RADII,
            young=YOUNG,
            ratio=RATIO,
            friction_angle=FRICTION,
            masses=np.full(2, scenes.HEAVY),
            hertz_mindlin=hertz_mindlin,
        )
        self.sim = scenes.simulation(scene, TIME_STEP, skin=0.5e-3)

    def step(self, velocity, spin):
        """One engine step with the given (2, 3) velocities and spins; the hand positions move by v dt too."""
        bodies = self.sim.bodies
        bodies.velocity[:] = velocity
        bodies.angular_velocity[:] = spin
        self.sim.advance(1)
        evaluated_at = self.positions.copy()
        self.positions = self.positions + np.asarray(velocity) * TIME_STEP
        return evaluated_at

    @property
    def pair(self):
        pairs = self.sim.pairs
        assert pairs.owner.tolist() == [0] and pairs.other.tolist() == [1]
        return pairs


@pytest.mark.parametrize("hertz_mindlin", [False, True], ids=["linear", "hertz_mindlin"])
def test_loading_sliding_and_reversal_by_hand(scenes, naive, hertz_mindlin):
    """Approach to u_n ≈ 5 µm, slide past the Coulomb cap by spin, reverse past the opposite cap: every step."""
    driver = KinematicPair(scenes, hertz_mindlin=hertz_mindlin)
    kn, ks = hand_stiffness(YOUNG[0], RADII[0], RATIO[0], YOUNG[1], RADII[1], RATIO[1])
    if hertz_mindlin:
        kno, kso = naive.hertz_mindlin_coefficients(YOUNG[0], RADII[0], RATIO[0], YOUNG[1], RADII[1], RATIO[1])
    tan_phi = math.tan(min(FRICTION))
    approach_speed = 0.1  # m/s: 1e-8 m per step
    approach = np.array([np.zeros(3), -approach_speed * NORMAL])
    touched_steps = 0
    for _ in range(600):
        at = driver.step(approach, np.zeros((2, 3)))
        penetration = RADII.sum() - float(np.linalg.norm(at[1] - at[0]))
        touching = max(penetration, 0.0)
        normal_force = kno * touching**1.5 if hertz_mindlin else kn * touching
        pair = driver.pair
        assert_vector_close(driver.sim.bodies.force[0], -normal_force * NORMAL, max(normal_force, 1e-3), "approach")
        touched_steps += penetration > 0
    assert touched_steps > 400
    assert pair.penetration[0] == pytest.approx(penetration, rel=1e-9)
    # the last step moved the spheres once more: from here on they stand still at this overlap
    penetration = RADII.sum() - float(np.linalg.norm(driver.positions[1] - driver.positions[0]))
    normal_force = kno * penetration**1.5 if hertz_mindlin else kn * penetration
    shear_stiffness = kso * math.sqrt(penetration) if hertz_mindlin else ks
    limit = normal_force * tan_phi

    spin_rate = 500.0  # rad/s about TANGENT: the contact slides at R_2 ω = 0.4 m/s, 4e-8 m per step
    slide = -shear_stiffness * RADII[1] * spin_rate * TIME_STEP * np.cross(TANGENT, -NORMAL)  # -k_s v_t dt
    increment = float(np.linalg.norm(slide))
    direction = slide / increment
    shear = 0.0  # signed size of F_s along ``direction``
    dissipated = 0.0
    capped_steps = 0
    path = [+1] * 400 + [-1] * 900
    for sense in path:
        driver.step(np.zeros((2, 3)), np.array([np.zeros(3), sense * spin_rate * TANGENT]))
        trial = shear + sense * increment
        shear = max(-limit, min(limit, trial))
        if abs(trial) > limit:
            dissipated += (abs(trial) - limit) * limit / shear_stiffness
            capped_steps += 1
        pair = driver.pair
        scale = normal_force
        assert_vector_close(pair.shear_force[0], shear * direction, scale, "shear history")
        force = driver.sim.bodies.force
        assert_vector_close(force[0], -(normal_force * NORMAL + shear * direction), scale, "force")
        assert_vector_close(force[1], -force[0], scale, "third law")
        # Yade: both bodies get (R_i − u_n/2) n × f, f the force on body 1
        arm_force = np.cross(NORMAL, force[0])
        assert_vector_close(driver.sim.bodies.torque[0], (RADII[0] - 0.5 * penetration) * arm_force, scale * RADII[0], "torque 0")
        assert_vector_close(driver.sim.bodies.torque[1], (RADII[1] - 0.5 * penetration) * arm_force, scale * RADII[0], "torque 1")
    assert capped_steps > 500  # both caps were reached and slid along
    assert shear == -limit
    elastic = (0.4 * kno * penetration**2.5 if hertz_mindlin else 0.5 * kn * penetration**2) + 0.5 * limit**2 / shear_stiffness
    assert driver.sim.pairs.elastic_energy[0] == pytest.approx(elastic, rel=RELATIVE)
    assert driver.sim.friction_dissipation_per_body().sum() == pytest.approx(dissipated, rel=RELATIVE)


def test_general_path_matches_naive_twin(scenes, naive):
    """Translation that turns the normal, spins with a twist component, in and out of the cap: twin to 1e-10."""
    driver = KinematicPair(scenes)
    rng = np.random.default_rng(suite_seed(7))
    young = np.array(YOUNG)
    ratio = np.array(RATIO)
    tan_friction = np.tan(np.array(FRICTION))
    history = naive.ContactHistory()
    compared = 0
    capped = 0
    # approach fast, then wander tangentially with a slowly changing velocity and spins
    velocity = np.array([np.zeros(3), -0.1 * NORMAL])
    spin = np.zeros((2, 3))
    for step in range(1500):
        if step >= 500 and step % 100 == 0:
            tangential = rng.normal(size=3)
            tangential -= np.dot(tangential, NORMAL) * NORMAL
            carried = 0.2 * rng.normal(size=3)  # both move along: a frame velocity the law must ignore
            velocity = np.array([carried, carried + 0.3 * tangential + 0.005 * NORMAL * rng.normal()])
            spin = 300.0 * rng.normal(size=(2, 3))
        at = driver.step(velocity, spin)
        contact = naive.sphere_sphere(at, velocity, spin, RADII, young, ratio, tan_friction, 0, 1, history, TIME_STEP)
        pair = driver.pair
        if contact is None:
            assert pair.penetration[0] <= 0.0
            assert not driver.sim.bodies.force.any()
            history = naive.ContactHistory(normal=history.normal)
            continue
        scale = contact.normal_force
        assert_vector_close(pair.shear_force[0], contact.shear, scale, f"shear history at step {step}")
        assert_vector_close(driver.sim.bodies.force[0], contact.force_on_first, scale, f"force at step {step}")
        assert_vector_close(driver.sim.bodies.force[1], -contact.force_on_first, scale, f"third law at step {step}")
        assert_vector_close(driver.sim.pair_force_on_owner()[0], contact.force_on_first, scale, "recomputed force")
        assert_vector_close(driver.sim.bodies.torque[0], contact.torque_on_first, scale * RADII[0], "torque 0")
        assert_vector_close(driver.sim.bodies.torque[1], contact.torque_on_second, scale * RADII[0], "torque 1")
        compared += 1
        capped += contact.dissipation > 0.0
    print(f"compared {compared} steps in contact, {capped} capped")
    assert compared > 1000 and capped > 100  # the path is mostly in contact and slides often


def test_wall_contact_by_hand(scenes):
    """A sphere pressed into a plane of another material: k_n, k_s with the sphere radius on both sides."""
    radius, young_sphere, ratio_sphere, friction_sphere = 1.2e-3, 1.5e9, 0.3, 0.7
    young_wall, ratio_wall, friction_wall = 4.0e9, 0.15, 0.35
    wall = scenes.plane(0.0, young_modulus=young_wall, poisson_ratio=ratio_wall, friction_angle=friction_wall)
    start = np.array([[1e-3, -2e-3, radius + 1e-6]])
    scene = scenes.granular_scene(
        start, radius, young_modulus=young_sphere, poisson_ratio=ratio_sphere, friction_angle=friction_sphere, planes=[wall]
    )
    scene = dataclasses.replace(scene, masses=np.array([scenes.HEAVY]))
    sim = scenes.simulation(scene, TIME_STEP)
    kn, ks = hand_stiffness(young_sphere, radius, ratio_sphere, young_wall, radius, ratio_wall)
    assert kn == pytest.approx(2.0 * 1.8e6 * 4.8e6 / 6.6e6, rel=1e-14)
    z = start[0, 2]
    for _ in range(400):
        sim.bodies.velocity[:] = (0.0, 0.0, -0.02)
        sim.bodies.angular_velocity[:] = 0.0
        sim.advance(1)
        penetration = radius - z
        z = z + (-0.02) * TIME_STEP
        normal_force = kn * max(penetration, 0.0)
        assert_vector_close(sim.walls.force_on_particle[0, 0], (0.0, 0.0, normal_force), max(normal_force, 1e-3), "approach")
    limit = normal_force * math.tan(friction_wall)
    increment = ks * radius * 800.0 * TIME_STEP  # spin 800 rad/s about +x: contact point (-z side) moves along +y
    shear = 0.0
    for sense in [+1] * 300 + [-1] * 600:
        sim.bodies.velocity[:] = 0.0
        sim.bodies.angular_velocity[:] = (sense * 800.0, 0.0, 0.0)
        sim.advance(1)
        # relative velocity of the wall w.r.t. the sphere at the contact: −ω × (R n), n = −z: −R ω ŷ per unit ω
        shear = max(-limit, min(limit, shear + sense * increment))
        expected_shear = np.array([0.0, shear, 0.0])
        assert_vector_close(sim.walls.shear_force[0, 0], expected_shear, normal_force, "wall shear")
        assert_vector_close(
            sim.walls.force_on_particle[0, 0], (0.0, -shear, normal_force), normal_force, "wall force"
        )
    assert shear == -limit

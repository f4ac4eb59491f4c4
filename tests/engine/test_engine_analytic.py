"""Checks with known answers (ARCHITECTURE §6): head-on collision, rest on a plate, incline, free flight.

Each test prints its measured error (``pytest -s`` shows them) and asserts the tolerance of issue 3.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

GRAVITY = 9.81  # m/s^2


def crossing_time(times, values) -> float:
    """Linear interpolation of the first sign change of ``values`` (s)."""
    values = np.asarray(values)
    k = int(np.flatnonzero(np.sign(values[1:]) != np.sign(values[:-1]))[0])
    return times[k] - values[k] * (times[k + 1] - times[k]) / (values[k + 1] - values[k])


@pytest.mark.parametrize("steps_per_contact", [50, 400])
def test_head_on_collision_time_and_rebound(scenes, steps_per_contact):
    """Two equal spheres, no damping, no friction: t_c = π √(m_eff / k_n), |v| after = |v| before (1 %)."""
    radius, speed = scenes.RADIUS, 0.2
    mass = scenes.sphere_mass()
    stiffness = scenes.YOUNG * radius  # 2 (E R)^2 / (2 E R)
    contact_time = math.pi * math.sqrt(0.5 * mass / stiffness)
    dt = contact_time / steps_per_contact
    gap = 0.3 * steps_per_contact * dt * 2 * speed  # touch after a few dozen steps, not on a step boundary
    scene = scenes.granular_scene(
        np.array([[0.0, 0.0, 0.0], [2 * radius + gap, 0.0, 0.0]]),
        radius,
        friction_angle=0.0,
        velocities=np.array([[speed, 0.0, 0.0], [-speed, 0.0, 0.0]]),
    )
    assert not scene.effects.friction and not scene.effects.local_damping
    sim = scenes.simulation(scene, dt)
    times, penetration = [], []
    for step in range(3 * steps_per_contact):
        # u_n of step k (negative: the gap), at the positions x_k = x(k dt) its contact force is evaluated at
        times.append(step * dt)
        penetration.append(2 * radius - np.linalg.norm(sim.bodies.position[1] - sim.bodies.position[0]))
        sim.advance(1)
    times = np.array(times)
    start = crossing_time(times, penetration)
    after = times > start + 0.5 * contact_time
    end = crossing_time(times[after], np.array(penetration)[after])
    time_error = (end - start) / contact_time - 1.0
    rebound = sim.bodies.velocity[1, 0] - sim.bodies.velocity[0, 0]
    speed_error = rebound / (2 * speed) - 1.0
    print(f"steps/contact {steps_per_contact}: contact time error {time_error:.2e}, rebound speed error {speed_error:.2e}")
    assert abs(time_error) < 0.01
    assert abs(speed_error) < 0.01
    assert sim.pairs.penetration[0] < 0.0  # apart again
    np.testing.assert_allclose(sim.bodies.velocity[:, 1:], 0.0, atol=1e-15)  # head-on stays head-on


def test_sphere_at_rest_on_plate(scenes):
    """Under gravity with local damping the sphere settles at u_n = m g / k_n, k_n = 2 (E R)(E_w R)/(E R + E_w R)."""
    radius, young, young_wall = scenes.RADIUS, 1.0e9, 3.0e9
    mass = scenes.sphere_mass()
    stiffness = 2.0 * (young * radius) * (young_wall * radius) / (young * radius + young_wall * radius)
    expected = mass * GRAVITY / stiffness
    scene = scenes.granular_scene(
        np.array([[0.0, 0.0, radius]]),
        radius,
        young_modulus=young,
        friction_angle=0.3,
        planes=[scenes.plane(0.0, young_modulus=young_wall, friction_angle=0.3)],
        gravity=GRAVITY,
        local_damping=True,
    )
    dt = 0.1 * math.sqrt(mass / stiffness)
    sim = scenes.simulation(scene, dt, local_damping=0.3)
    sim.advance(3000)
    overlap = sim.walls.penetration[0, 0]
    error = overlap / expected - 1.0
    print(f"rest on plate: overlap {overlap:.4e} m vs m g/k_n {expected:.4e} m, error {error:.2e}")
    assert abs(error) < 0.01
    assert sim.walls.force_on_particle[0, 0, 2] == pytest.approx(mass * GRAVITY, rel=0.01)
    assert abs(sim.bodies.velocity[0, 2]) < 1e-6 * math.sqrt(GRAVITY * radius)  # at rest


class Incline:
    """A sphere on a plane tilted by θ about y (downhill = +x·cos θ − z·sin θ), friction angle φ on both."""

    def __init__(self, scenes, slope_angle, friction_angle, *, rotation_locked, local_damping=0.0):
        radius = scenes.RADIUS
        self.mass = scenes.sphere_mass()
        self.normal = np.array([math.sin(slope_angle), 0.0, math.cos(slope_angle)])
        self.downhill = np.array([math.cos(slope_angle), 0.0, -math.sin(slope_angle)])
        self.slope_angle = slope_angle
        wall = scenes.plane(0.0, normal=tuple(self.normal), friction_angle=friction_angle)
        self.stiffness = stiffness = scenes.YOUNG * radius  # k_n = E R (sphere and wall of one material)
        # start at the normal equilibrium m g cos θ / k_n, so that no normal oscillation is excited
        overlap = self.mass * GRAVITY * math.cos(slope_angle) / stiffness
        scene = scenes.granular_scene(
            (self.normal * (radius - overlap))[None, :],
            radius,
            friction_angle=friction_angle,
            planes=[wall],
            gravity=GRAVITY,
            local_damping=local_damping > 0,
        )
        self.dt = 0.05 * math.sqrt(self.mass / stiffness)
        self.sim = scenes.simulation(scene, self.dt, local_damping=local_damping)
        if rotation_locked:
            # a block: an inertia so large that no torque can turn it (finite, so the damping ledger stays finite)
            self.sim.bodies.inertia[:] = 1e30

    def along(self) -> float:
        return float(np.dot(self.sim.bodies.position[0], self.downhill))

    def speed(self) -> float:
        return float(np.dot(self.sim.bodies.velocity[0], self.downhill))

    def force_ratio(self) -> float:
        """|F_s| / F_n of the wall contact."""
        shear = np.linalg.norm(self.sim.walls.shear_force[0, 0])
        return float(shear / (self.sim.walls.penetration[0, 0] * self.stiffness))

    def acceleration(self, steps: int) -> float:
        """Mean downhill acceleration over ``steps`` (m/s^2), from the half-step velocities."""
        before = self.speed()
        self.sim.advance(steps)
        return (self.speed() - before) / (steps * self.dt)


@pytest.mark.parametrize("ratio", [0.5, 0.9])
def test_block_sticks_below_tan_phi(scenes, ratio):
    """Rotation locked (a block), tan θ = ratio · tan φ: after settling it stands still and F_s/F_n = tan θ.

    Sudden gravity would overshoot the tangential spring (up to 2 m g sin θ without damping), so the load is
    the settled state under local damping; sticking means the block then stays put without damping.
    """
    friction_angle = 0.5
    slope = math.atan(ratio * math.tan(friction_angle))
    incline = Incline(scenes, slope, friction_angle, rotation_locked=True, local_damping=0.7)
    incline.sim.advance(6000)
    incline.sim.params = incline.sim.params._replace(local_damping=0.0)
    start = incline.along()
    incline.sim.advance(4000)
    creep = incline.along() - start
    measured = incline.force_ratio()
    print(f"stick tanθ/tanφ={ratio}: F_s/F_n {measured:.6f} vs tan θ {math.tan(slope):.6f}, creep {creep:.2e} m")
    assert measured == pytest.approx(math.tan(slope), rel=0.01)
    elastic_scale = incline.mass * GRAVITY / (scenes.RATIO * incline.stiffness)  # m g / k_s
    assert abs(creep) < 0.01 * elastic_scale


@pytest.mark.parametrize("ratio", [1.2, 2.0])
def test_block_slides_above_tan_phi(scenes, ratio):
    """Rotation locked, tan θ = ratio · tan φ: F_s/F_n = tan φ and a = g (sin θ − tan φ cos θ) within 1 %."""
    friction_angle = 0.5
    slope = math.atan(ratio * math.tan(friction_angle))
    incline = Incline(scenes, slope, friction_angle, rotation_locked=True)
    incline.sim.advance(2000)
    measured = incline.acceleration(4000)
    expected = GRAVITY * (math.sin(slope) - math.tan(friction_angle) * math.cos(slope))
    print(f"slide tanθ/tanφ={ratio}: a {measured:.5f} vs {expected:.5f} m/s^2 ({measured / expected - 1:.2e})")
    assert measured == pytest.approx(expected, rel=0.01)
    assert incline.force_ratio() == pytest.approx(math.tan(friction_angle), rel=1e-3)


@pytest.mark.parametrize(
    ("ratio", "rolls"),
    [(2.0, True), (5.0, False)],
    ids=["rolls_without_slip", "rolls_and_slips"],
)
def test_free_sphere_on_incline(scenes, ratio, rolls):
    """A free sphere never sticks on a slope, it rolls; that is why the stick/slide check above locks rotation.

    Rolling without slip needs F_s = (2/7) m g sin θ ≤ F_n tan φ, i.e. tan θ ≤ (7/2) tan φ: then
    a = (5/7) g sin θ and F_s/F_n = (2/7) tan θ (mean over the ringing of the tangential spring); above, it
    slips at every step: F_s/F_n = tan φ and a = g (sin θ − tan φ cos θ).
    """
    friction_angle = 0.3
    slope = math.atan(ratio * math.tan(friction_angle))
    incline = Incline(scenes, slope, friction_angle, rotation_locked=False)
    incline.sim.advance(2000)
    before = incline.speed()
    ratios = []
    for _ in range(4000):
        incline.sim.advance(1)
        ratios.append(incline.force_ratio())
    measured = (incline.speed() - before) / (4000 * incline.dt)
    if rolls:
        expected = 5.0 / 7.0 * GRAVITY * math.sin(slope)
        expected_ratio = 2.0 / 7.0 * math.tan(slope)
        # the tangential spring, loaded suddenly, rings undamped about the rolling value: assert its mean
        tolerance = 0.01
    else:
        expected = GRAVITY * (math.sin(slope) - math.tan(friction_angle) * math.cos(slope))
        expected_ratio = math.tan(friction_angle)
        tolerance = 1e-3
        assert max(ratios) == pytest.approx(expected_ratio, rel=1e-9)  # capped at every step
    ratio_now = float(np.mean(ratios))
    print(f"free sphere tanθ/tanφ={ratio}: a {measured:.5f} vs {expected:.5f}, F_s/F_n {ratio_now:.4f} vs {expected_ratio:.4f}")
    assert measured == pytest.approx(expected, rel=0.01)
    assert ratio_now == pytest.approx(expected_ratio, rel=tolerance)


def test_free_flight_is_an_exact_parabola(scenes, naive):
    """Leapfrog under constant gravity is exact: x_n = x_0 + n dt v_{-1/2} + g dt² n (n+1)/2 to 1e-12 relative."""
    start = np.array([[0.01, -0.02, 0.5]])
    velocity = np.array([[0.3, 0.7, 2.5]])
    scene = scenes.granular_scene(start, scenes.RADIUS, gravity=GRAVITY, velocities=velocity)
    assert not scene.effects.granular_contact
    dt, n_steps = 1.0e-4, 3000
    sim = scenes.simulation(scene, dt)
    sim.advance(1000)
    sim.advance(n_steps - 1000)
    expected_position, expected_velocity = naive.free_flight(start[0], velocity[0], -GRAVITY, dt, n_steps)
    position_error = np.max(np.abs(sim.bodies.position[0] - expected_position)) / np.linalg.norm(expected_position)
    velocity_error = np.max(np.abs(sim.bodies.velocity[0] - expected_velocity)) / np.linalg.norm(expected_velocity)
    print(f"free flight: position error {position_error:.1e}, velocity error {velocity_error:.1e} (relative)")
    assert position_error < 1e-12
    assert velocity_error < 1e-12
    # the work of gravity is m g Δz exactly (the ledger's gravity work)
    mass = scene.masses[0]
    drop = expected_position[2] - start[0, 2]
    assert sim.ledger().gravity_work == pytest.approx(-mass * GRAVITY * drop, rel=1e-12)


@pytest.mark.parametrize("overlap_ratio", [1e-4, 1e-3, 1e-2])
def test_hertz_mindlin_sphere_pressed_on_a_plate(scenes, overlap_ratio):
    """A Hertz-Mindlin sphere held u_n into a plate of another material: F_n = 4/3 E* √R u_n^1.5 with
    1/E* = (1 − ν_s²)/E_s + (1 − ν_w²)/E_w (Hertz, sphere on a half-space), its stored energy 2/5 F_n u_n, and
    one sideways step from a fresh contact gives |F_s| = K_so √u_n α |v| dt, K_so = 2 √(4R) G/(2 − ν) with
    the mean shear modulus and Poisson ratio (Mindlin, as Yade's MindlinPhys), α = 2R/(2R − u_n); all to 1e-6."""
    radius = scenes.RADIUS
    young, poisson, young_wall, poisson_wall = 1.0e9, 0.25, 3.0e9, 0.35
    overlap = overlap_ratio * radius
    speed, dt = 1.0e-3, 1.0e-8  # sideways, m/s; the step moves the sphere 1e-11 m
    scene = scenes.granular_scene(
        np.array([[0.0, 0.0, radius - overlap]]),
        radius,
        young_modulus=young,
        poisson_ratio=poisson,
        friction_angle=0.5,
        planes=[scenes.plane(0.0, young_modulus=young_wall, poisson_ratio=poisson_wall, friction_angle=0.5)],
        velocities=np.array([[speed, 0.0, 0.0]]),
        hertz_mindlin=True,
    )
    scene = dataclasses.replace(scene, masses=np.array([scenes.HEAVY]))
    sim = scenes.simulation(scene, dt)
    sim.advance(1)
    e_star = 1.0 / ((1.0 - poisson**2) / young + (1.0 - poisson_wall**2) / young_wall)
    normal_force = 4.0 / 3.0 * e_star * math.sqrt(radius) * overlap**1.5
    shear_modulus = 0.5 * (young / (2.0 * (1.0 + poisson)) + young_wall / (2.0 * (1.0 + poisson_wall)))
    shear_coefficient = 2.0 * math.sqrt(4.0 * radius) * shear_modulus / (2.0 - 0.5 * (poisson + poisson_wall))
    alpha = 2.0 * radius / (2.0 * radius - overlap)
    shear_force = shear_coefficient * math.sqrt(overlap) * alpha * speed * dt
    force = sim.walls.force_on_particle[0, 0]
    print(f"Hertz on a plate, u_n/R = {overlap_ratio:g}: F_n {force[2]:.9e} vs {normal_force:.9e} N")
    assert force[2] == pytest.approx(normal_force, rel=1e-6)
    assert sim.walls.elastic_energy[0, 0] == pytest.approx(
        0.4 * normal_force * overlap + 0.5 * shear_force**2 / (shear_coefficient * math.sqrt(overlap)), rel=1e-6
    )
    assert force[0] == pytest.approx(-shear_force, rel=1e-6)  # the plate resists the sliding (force along -x)
    assert abs(force[1]) < 1e-12 * normal_force

"""The energy ledger (ARCHITECTURE §4): conservation without dissipation, closure with friction and damping.

Leapfrog keeps velocities half a step behind the positions, so the kinetic energy the ledger sees is that of
v_{n+1/2} while the elastic energy is that of x_n: the residual of a conservative run oscillates by O(dt)
during each impact and does not drift. Tolerances are relative to the energy the run has to move around:
the initial kinetic energy plus the potential energy above the floor (conservative run), or the work done by
gravity (dissipative run), as issue 3 states them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

GRAVITY = 9.81  # m/s^2


def available_energy(scene, sim) -> float:
    """Initial kinetic energy plus Σ m g (z − R) above the floor at z = 0 (J)."""
    height = scene.positions[:, 2] - scene.radii
    return sim.kinetic_energy() + float(np.sum(scene.masses * GRAVITY * height))


def worst_residual(sim, n_steps: int, every: int) -> float:
    """Largest |ledger residual| seen when sampled every ``every`` steps (J)."""
    worst = 0.0
    for _ in range(n_steps // every):
        sim.advance(every)
        worst = max(worst, abs(sim.ledger().energy_residual))
    return worst


def bouncing_run(scenes, n_granules, duration):
    """Loose frictionless granules in a box, dropped with random velocities; soft (E = 1 MPa) for a large dt."""
    young = 1.0e6
    scene = scenes.granular_box(n_granules, speed=0.1, young_modulus=young)
    assert not (scene.effects.friction or scene.effects.local_damping)
    dt = 0.05 * math.sqrt(scenes.sphere_mass() / (young * scenes.RADIUS))
    sim = scenes.simulation(scene, dt, max_overlap_ratio=0.2)
    return scene, sim, int(duration / dt)


def test_energy_conserved_without_dissipation(scenes):
    """300 granules bounce in a box for 0.1 s (30 000 steps at dt = 0.05 √(m/k_n)): |residual| < 1e-3 E."""
    scene, sim, n_steps = bouncing_run(scenes, 300, 0.1)
    scale = available_energy(scene, sim)
    worst = worst_residual(sim, n_steps, every=20) / scale
    ledger = sim.ledger()
    print(f"conservative: worst |residual| {worst:.2e} of E, gravity work {ledger.gravity_work / scale:.2f} E, "
          f"{sim.neighbour_builds} list builds")
    assert ledger.gravity_work > 0.15 * scale  # the granules really fell and bounced
    assert ledger.friction_dissipation == 0.0 and ledger.damping_dissipation == 0.0
    assert worst < 1e-3


@pytest.mark.slow
def test_energy_conserved_without_dissipation_long(scenes):
    """The long version: 500 granules for 0.5 s (150 000 steps), the pile bouncing and re-forming many times."""
    scene, sim, n_steps = bouncing_run(scenes, 500, 0.5)
    worst = worst_residual(sim, n_steps, every=20) / available_energy(scene, sim)
    print(f"conservative, long: worst |residual| {worst:.2e}")
    assert worst < 1e-3


def test_ledger_closes_while_a_column_settles(scenes):
    """The frictional `column` scene (400 granules, φ = 0.5 rad, λ = 0.3) at the production time step
    0.5 × R/√(E/ρ): |residual| < 0.5 % of the gravity work, with both dissipations booked."""
    from vppsim.scene.primitives import column_scene

    scene = column_scene(400)
    assert scene.effects.friction and scene.effects.local_damping and scene.effects.cylinder_wall
    young, density = scene.materials.young_modulus[0], scene.materials.density[0]
    dt = 0.5 * scenes.RADIUS / math.sqrt(young / density)
    sim = scenes.simulation(scene, dt, local_damping=0.3)
    worst_ratio = 0.0
    for _ in range(10):
        sim.advance(2000)
        ledger = sim.ledger()
        worst_ratio = max(worst_ratio, abs(ledger.energy_residual) / ledger.gravity_work)
    print(
        f"column: residual {ledger.energy_residual / ledger.gravity_work:.2e} of the gravity work "
        f"(worst {worst_ratio:.2e}); friction {ledger.friction_dissipation / ledger.gravity_work:.2f}, "
        f"damping {ledger.damping_dissipation / ledger.gravity_work:.2f}, kinetic {ledger.kinetic_energy / ledger.gravity_work:.2f}"
    )
    assert ledger.friction_dissipation > 0.02 * ledger.gravity_work
    assert ledger.damping_dissipation > 0.2 * ledger.gravity_work
    assert worst_ratio < 5e-3


def test_ledger_books_the_overlap_a_scene_starts_with(scenes):
    """A sphere placed 1 % into a plate, no gravity: the spring throws it off; the work-free ledger closes.

    The stored energy at t = 0 is ½ k_n u_0²; it must be in the ledger's starting balance even though no
    contact has been evaluated before the first step.
    """
    radius = scenes.RADIUS
    overlap = 0.01 * radius
    scene = scenes.granular_scene(
        np.array([[0.0, 0.0, radius - overlap]]), radius, friction_angle=0.0, planes=[scenes.plane(0.0)]
    )
    stiffness = scenes.YOUNG * radius
    dt = 0.02 * math.sqrt(scenes.sphere_mass() / stiffness)
    sim = scenes.simulation(scene, dt, max_overlap_ratio=0.5)
    initial = 0.5 * stiffness * overlap**2
    sim.advance(400)
    ledger = sim.ledger()
    assert sim.walls.penetration[0, 0] < 0.0  # it has left the plate
    print(f"initial overlap: kinetic {ledger.kinetic_energy / initial:.6f} of ½ k u², residual {ledger.energy_residual / initial:.1e}")
    assert ledger.kinetic_energy == pytest.approx(initial, rel=1e-3)
    assert abs(ledger.energy_residual) < 1e-3 * initial


def _squeezed_roller(scenes, step_fraction: float) -> tuple[float, float, float]:
    """A soft sphere (E = 1 MPa) squeezed 5 % deep between two plates, thrown sideways at 1 m/s, run for 80
    √(m/k) at ``step_fraction`` √(m/k). Returns (shear kinematics work, friction, worst |residual|), all over the
    initial kinetic energy."""
    radius = scenes.RADIUS
    young = 1.0e6
    overlap = 0.05 * radius
    planes = [
        scenes.plane(0.0, young_modulus=young, friction_angle=0.3),
        scenes.plane(2.0 * radius - 2.0 * overlap, facing_up=False, young_modulus=young, friction_angle=0.3),
    ]
    scene = scenes.granular_scene(
        np.array([[0.0, 0.0, radius - overlap]]), radius, young_modulus=young, friction_angle=0.3, planes=planes,
        velocities=np.array([[0.0, 1.0, 0.0]]),
    )
    period = math.sqrt(scenes.sphere_mass() / (young * radius))
    sim = scenes.simulation(scene, step_fraction * period, max_overlap_ratio=0.5)
    initial = sim.kinetic_energy()
    worst = 0.0
    for _ in range(200):
        sim.advance(round(0.4 / step_fraction))
        worst = max(worst, abs(sim.ledger().energy_residual))
    ledger = sim.ledger()
    return ledger.shear_kinematics_work / initial, ledger.friction_dissipation / initial, worst / initial


def test_ledger_books_the_work_of_the_shear_kinematics(scenes):
    """Friction makes the squeezed sphere roll, and Yade's ratcheting-free kinematics (the spring incremented with
    the spin at the full radius R, the force acting at R − u_n/2) put in work the springs do not see. Booked as
    ``shear_kinematics_work``, what is left of the residual is the step's: it halves with the step, and at the half
    step it is a fraction of the term (measured: term 1.67 % of the initial kinetic energy; residual 0.67 %, 0.33 %
    at 0.02, 0.01 √(m/k); left out, the residual would stay at 2.6 % whatever the step)."""
    kinematics, friction, worst = _squeezed_roller(scenes, 0.02)
    half_kinematics, _, half_worst = _squeezed_roller(scenes, 0.01)
    print(f"squeezed roller: kinematics work {kinematics:.3e}, friction {friction:.3e} of the initial kinetic energy; "
          f"worst |residual| {worst:.2e}, {half_worst:.2e} at 0.02, 0.01 sqrt(m/k)")
    assert friction > 0.1  # it slid before it rolled
    assert abs(kinematics) > 0.01 and half_kinematics == pytest.approx(kinematics, rel=0.05)
    assert half_worst < 0.6 * worst
    assert half_worst < 0.25 * abs(kinematics)

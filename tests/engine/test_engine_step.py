"""The whole compiled step against the naive twin: contacts, walls, gravity, local damping, leapfrog.

A small cluster of granules that starts packed (every sphere touches a few others, the lowest ones the
floor), thrown with random velocities and spins, with friction: contacts load, slide, part and form. The
twin (tests/engine/naive.py) evaluates every pair by brute force in plain numpy; the engine must give the
same positions, velocities, spins and forces step after step. DEM is chaotic, so round-off differences
grow; the tolerance is relative to each quantity's scale and is checked over a stretch short enough that the
growth stays far below it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vppsim_tests_seeds import seed as suite_seed

RELATIVE = 1e-10
GRAVITY = 9.81


def packed_cluster(scenes, n=27, seed=5):
    rng = np.random.default_rng(suite_seed(seed))
    radius = scenes.RADIUS * rng.uniform(1.0, 1.04, size=n)
    side = round(n ** (1 / 3))
    index = np.arange(n)
    grid = np.column_stack([index % side, (index // side) % side, index // side**2]).astype(float)
    positions = grid * 2.02 * scenes.RADIUS + rng.uniform(-0.02, 0.02, size=(n, 3)) * scenes.RADIUS
    positions[:, 2] += 0.99 * scenes.RADIUS  # the lowest layer presses into the floor
    velocities = rng.normal(size=(n, 3)) * 0.02
    # a closed box just around the cluster keeps it together: contacts persist, load, slide, part and form
    low = positions.min(axis=0) - 1.0 * scenes.RADIUS
    high = positions.max(axis=0) + 1.0 * scenes.RADIUS
    walls = [scenes.plane(0.0, young_modulus=3.0e7, poisson_ratio=0.4, friction_angle=0.3)]
    for axis in range(3):
        for bound, sense in ((low, 1.0), (high, -1.0)):
            if axis == 2 and sense > 0:
                continue  # the floor is there already
            normal = np.zeros(3)
            normal[axis] = sense
            point = np.zeros(3)
            point[axis] = bound[axis]
            walls.append(dataclasses.replace(scenes.plane(0.0, normal=tuple(normal), friction_angle=0.3), point=point))
    scene = scenes.granular_scene(
        positions,
        scenes.RADIUS,
        young_modulus=1.0e7,
        friction_angle=0.4,
        planes=walls,
        gravity=GRAVITY,
        velocities=velocities,
        local_damping=True,
    )
    return dataclasses.replace(scene, radii=radius, masses=scene.masses * (radius / scenes.RADIUS) ** 3), rng


@pytest.mark.parametrize("local_damping", [0.0, 0.4])
def test_engine_step_matches_naive_twin(scenes, naive, local_damping):
    scene, rng = packed_cluster(scenes)
    dt = 0.1 * math.sqrt(scene.masses.min() / (1.0e7 * scene.radii.max()))
    sim = scenes.simulation(scene, dt, local_damping=local_damping, max_overlap_ratio=0.3)
    spin = rng.normal(size=(scene.n_particles, 3)) * 50.0
    sim.bodies.angular_velocity[:] = spin
    materials = scene.materials
    twin = naive.NaiveSystem(
        position=scene.positions.copy(),
        velocity=sim.bodies.velocity.copy(),
        spin=spin.copy(),
        radius=scene.radii.copy(),
        mass=scene.masses.copy(),
        young=materials.young_modulus[scene.material],
        ratio=materials.poisson_ratio[scene.material],
        tan_friction=np.tan(materials.friction_angle[scene.material]),
        planes=[
            naive.NaivePlane(wall.point, wall.normal, wall.young_modulus, wall.poisson_ratio, math.tan(wall.friction_angle))
            for wall in scene.planes
        ],
        time_step=dt,
        gravity_z=-GRAVITY,
        local_damping=local_damping,
    )
    length = scene.radii.max()
    worst = dict(position=0.0, velocity=0.0, spin=0.0, force=0.0)
    contacts = []
    for step in range(150):  # the twins' round-off gap grows ~2x per 20 steps (chaos)
        sim.advance(1)
        twin.step()
        force_scale = max(float(np.abs(twin.force).max()), float(scene.masses.max()) * GRAVITY)
        contacts.append(sim.contact_count())
        errors = dict(
            position=np.abs(sim.bodies.position - twin.position).max() / length,
            velocity=np.abs(sim.bodies.velocity - twin.velocity).max() / np.abs(twin.velocity).max(),
            spin=np.abs(sim.bodies.angular_velocity - twin.spin).max() / np.abs(twin.spin).max(),
            force=np.abs(sim.bodies.force - twin.force).max() / force_scale,
        )
        for name, value in errors.items():
            worst[name] = max(worst[name], float(value))
            assert value < RELATIVE, f"{name} differs by {value:.2e} (relative) at step {step}"
    slid = twin.friction_dissipation
    print("worst relative differences: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    print(f"contacts: {min(contacts)} to {max(contacts)}, friction dissipation {slid:.2e} J")
    assert min(contacts) >= 20
    assert slid > 0.0  # contacts slid: the cap was exercised
    assert sim.ledger().friction_dissipation == pytest.approx(slid, rel=1e-9)
    assert sim.elastic_energy() == pytest.approx(twin.elastic_energy, rel=1e-9)

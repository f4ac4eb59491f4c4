"""The pair kernel over many contacts against the naive twin: one step of a packed cluster, every pair by hand.

The pair kernel runs in blocks of ``BLOCK_WIDTH`` touching pairs (gather, law, scatter; kernels/contacts.py) and in
one chunk per thread. A cluster of 216 granules of two materials, packed so that about 500 pairs touch, carries a
shear history built over a few steps of random motion; then one more step is compared pair by pair with
``naive.sphere_sphere`` fed the same positions, velocities, spins and histories. So the comparison covers
several full blocks, a partial last block and, on two chunks, a chunk boundary inside a block. One step from the
same state is not chaotic: the two differ by round-off only, on any machine and at any seed.
"""

from __future__ import annotations

import numpy as np
import pytest

from vppsim.engine.numba.kernels.contacts import BLOCK_WIDTH
from vppsim_tests_seeds import seed as suite_seed

RELATIVE = 1e-10
SIDE = 6  # granules per edge of the cluster


def packed_cluster(scenes, seed):
    """SIDE³ kinematic granules of two materials on a jittered lattice 1.99 radii apart (overlaps of 0–2 % of a
    radius), each with its own random velocity and spin, which no force changes."""
    n = SIDE**3
    positions = scenes.jittered_lattice(n, 1.99 * scenes.RADIUS, seed=seed, jitter=0.02, columns=SIDE)
    scene = scenes.two_material_scene(positions, scenes.RADIUS, masses=np.full(n, scenes.HEAVY))
    rng = np.random.default_rng(suite_seed(seed + 1))
    return scene, 1.0 * rng.normal(size=(n, 3)), 1000.0 * rng.normal(size=(n, 3))


@pytest.mark.parametrize("threads", [1, 2])
def test_pair_kernel_blocks_match_naive_twin(scenes, naive, threads):
    scene, velocity, spin = packed_cluster(scenes, seed=21)
    dt = 1.0e-7
    # parallel from 0 particles: two chunks, whose boundary falls inside a block
    sim = scenes.simulation(scene, dt, threads=threads, parallel_threshold=0, max_overlap_ratio=0.3)
    sim.bodies.velocity[:] = velocity
    sim.bodies.angular_velocity[:] = spin
    sim.advance(30)  # shear histories, some capped: the law's rotation and cap act on real histories
    bodies = sim.bodies
    position = bodies.position.copy()
    velocity = bodies.velocity.copy()
    spin = bodies.angular_velocity.copy()
    pairs = sim.pairs
    shear = pairs.shear_force.copy()
    last_normal = pairs.normal.copy()
    friction_before = sim.ledger().friction_dissipation
    per_body_before = sim.friction_dissipation_per_body()
    materials = scene.materials
    young = materials.young_modulus[scene.material]
    ratio = materials.poisson_ratio[scene.material]
    tan_friction = np.tan(materials.friction_angle[scene.material])

    force = np.zeros_like(position)
    torque = np.zeros_like(position)
    expected_shear = {}
    dissipated_per_body = np.zeros(position.shape[0])
    dissipated = 0.0
    energy = 0.0
    for p, (i, j) in enumerate(zip(pairs.owner, pairs.other)):
        history = naive.ContactHistory(shear=shear[p].copy(), normal=last_normal[p].copy())
        contact = naive.sphere_sphere(position, velocity, spin, scene.radii, young, ratio, tan_friction, i, j, history, dt)
        if contact is None:
            continue
        force[i] += contact.force_on_first
        force[j] -= contact.force_on_first
        torque[i] += contact.torque_on_first
        torque[j] += contact.torque_on_second
        expected_shear[(int(i), int(j))] = contact.shear
        dissipated += contact.dissipation
        dissipated_per_body[[i, j]] += 0.5 * contact.dissipation  # Yade books half of a contact's slip to each body
        energy += contact.elastic_energy
    sim.advance(1)

    touching = len(expected_shear)
    print(f"{touching} touching pairs of {pairs.owner.size} listed; {dissipated:.3e} J slip in the step")
    assert touching > 4 * BLOCK_WIDTH  # several full blocks and a partial one
    assert sim.pairs.chunk_start.shape[0] == threads + 1
    force_scale = float(np.abs(force).max())
    assert np.abs(bodies.force - force).max() < RELATIVE * force_scale
    assert np.abs(bodies.torque - torque).max() < RELATIVE * force_scale * scenes.RADIUS
    now = sim.pairs
    engine_shear = {
        (int(i), int(j)): now.shear_force[p] for p, (i, j) in enumerate(zip(now.owner, now.other)) if now.penetration[p] > 0
    }
    assert engine_shear.keys() == expected_shear.keys()
    shear_scale = max(float(np.abs(s).max()) for s in expected_shear.values())
    for key, value in expected_shear.items():
        assert np.abs(engine_shear[key] - value).max() < RELATIVE * shear_scale, f"shear history of pair {key}"
    assert dissipated > 0.0  # contacts slid: the cap acted in this step
    assert sim.ledger().friction_dissipation - friction_before == pytest.approx(dissipated, rel=1e-9)
    per_body = sim.friction_dissipation_per_body() - per_body_before
    assert np.abs(per_body - dissipated_per_body).max() < 1e-9 * dissipated
    assert float(now.elastic_energy.sum()) == pytest.approx(energy, rel=1e-9)

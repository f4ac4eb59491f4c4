"""The foil links against their naive twin (tests/engine/naive.py ``foil_link``), step by step.

The quick study's envelope, every foil sphere made kinematic (a mass no force can move) and given its own
random velocity and spin: every link stretches or shortens (both branches of Eq 6), shears and twists, and
its frame turns. Nothing but the links acts. Each step the engine's force and torque on every particle must
equal the twin's sums over the particle's links, and its stored energy and shear-kinematics work the twin's.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vppsim.scene.build import build_scene
from vppsim.scene.scene import EffectSet, Motion
from vppsim.spec.load import load_spec
from vppsim_tests_seeds import seed as suite_seed

RELATIVE = 1e-10
STEPS = 40  # every link stretches or shortens from the first step; the naive twin costs ~0.2 s per step


@pytest.mark.parametrize("bending", [False, True], ids=["no_bending", "bending"])
def test_foil_links_match_naive_twin(scenes, naive, bending):
    spec = load_spec("studies/quick.yaml", ["foil.bending_factor=0.5" if bending else "foil.bending_factor=0"])
    scene = build_scene(spec)
    n_foil = scene.n_foil
    effects = EffectSet(
        granular_contact=False, friction=False, gravity=False, local_damping=False, foil_links=True,
        foil_bending=bending, plane_walls=False,
    )
    # all free (the fixed and driven rows too, so that every sphere follows its velocity) and all kinematic
    scene = dataclasses.replace(
        scene,
        effects=effects,
        masses=np.full(scene.n_particles, scenes.HEAVY),
        motion=np.full(scene.n_particles, Motion.FREE, dtype=np.int8),
    )
    sim = scenes.simulation(scene, 1.0e-7)
    rng = np.random.default_rng(suite_seed(11))
    radius = scene.radii
    # about 1 % of r_kf per 100 steps: links stretch and shorten by a few per cent of their rest length
    speed = 0.01 * float(radius[:n_foil].mean()) / (100 * sim.time_step)
    velocity = np.zeros((scene.n_particles, 3))
    spin = np.zeros((scene.n_particles, 3))
    velocity[:n_foil] = speed * rng.normal(size=(n_foil, 3))
    spin[:n_foil] = (speed / float(radius[:n_foil].mean())) * rng.normal(size=(n_foil, 3))
    sim.bodies.velocity[:] = velocity
    sim.bodies.angular_velocity[:] = spin
    links = scene.lattice.links
    rest = scene.lattice.link_rest_length
    params = sim.params
    kn_tension = params.link_normal_stiffness
    kn_compression = kn_tension * params.link_compression_factor
    kr = params.link_bending_stiffness if bending else 0.0
    assert (kr > 0.0) == bending
    histories = [naive.LinkHistory() for _ in range(links.shape[0])]
    position = scene.positions.copy()
    kinematics_work = 0.0
    stretched = shortened = 0
    for step in range(STEPS):
        force = np.zeros_like(position)
        torque = np.zeros_like(position)
        energy = 0.0
        for q, (a, b) in enumerate(links):
            f, ta, tb, e, w = naive.foil_link(
                position, velocity, spin, radius, a, b, rest[q], histories[q], kn_tension, kn_compression,
                params.link_shear_stiffness, kr, sim.time_step,
            )
            force[a] += f
            force[b] -= f
            torque[a] += ta
            torque[b] += tb
            energy += e
            kinematics_work += w
        sim.advance(1)
        position = position + velocity * sim.time_step
        force_scale = float(np.abs(force).max())
        torque_scale = float(np.abs(torque).max())
        difference = np.abs(sim.bodies.force - force).max() / force_scale
        assert difference < RELATIVE, f"force differs by {difference:.2e} (relative) at step {step}"
        assert np.abs(sim.bodies.torque - torque).max() < RELATIVE * torque_scale, f"torque at step {step}"
        assert sim.link_elastic_energy() == pytest.approx(energy, rel=1e-9)
        lengths = np.linalg.norm(position[links[:, 1]] - position[links[:, 0]], axis=1)
        stretched += int(np.count_nonzero(lengths > rest))
        shortened += int(np.count_nonzero(lengths < rest))
    assert sim.ledger().shear_kinematics_work == pytest.approx(kinematics_work, rel=1e-8)
    assert stretched > 0 and shortened > 0  # both branches of Eq 6
    np.testing.assert_allclose(sim.bodies.position, position, rtol=0, atol=1e-15)  # kinematic: on the set path

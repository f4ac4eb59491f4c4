"""Wall torque arm and wall shear kinematics: one sphere pressed into a plate, Numba engine against Yade.

What Yade does with a sphere on a ``utils.wall`` (read in Yade's source, ``pkg/dem``, and checked on the
installed Yade 2023.02a by the second test):

* geometry, ``Ig2_Wall_Sphere_ScGeom::go`` (Ig2_Facet_Sphere_ScGeom.cpp): ``contactPoint`` = the sphere centre
  projected onto the wall plane (at R − u_n from the centre), ``penetrationDepth`` = R − |dist|,
  ``radius1 = radius2 = R`` (the wall "has" the sphere's radius), ``normal`` from the wall to the sphere, and
  ``precompute(..., noRatch)`` with ``noRatch = true`` by default;
* shear increment, ``ScGeom::precompute`` → ``getIncidentVel(avoidGranularRatcheting = noRatch)``: with the
  flag on, the contact point is *not* used; the relative velocity is
  ``(v2 − v1) α + ω2 × (−radius2 n) − ω1 × (radius1 n)``,
  α = (radius1 + radius2)/(radius1 + radius2 − u_n) = 2R/(2R − u_n), i.e. the branch vector has the full
  radius R; its tangential part times dt is ``shearInc``;
* force and torque, ``Law2_ScGeom_FrictPhys_CundallStrack::go`` (ElasticContactLaw.cpp): with
  ``sphericalBodies = true`` (the default, and what the 'yade' backend uses) the torque on the sphere is
  ``(radius2 − 0.5 penetrationDepth) normal × force`` (force = the force on body 1), i.e. the arm R − u_n/2,
  again not the contact point; only ``sphericalBodies = false`` calls ``applyForceAtContactPoint``, whose
  arm is the centre-to-contactPoint vector of length R − u_n.

``Ig2_Box_Sphere_ScGeom`` (boxes, not used by vppsim) differs: its contact point is the middle of the overlap
(R − u_n/2 from the centre) and it precomputes with ``avoidGranularRatcheting = false`` (branch to that point,
no α); its torque under ``sphericalBodies`` is again (R − u_n/2) n × F.

The Numba wall kernel (kernels/bodies.py) does what the default Yade wall does: arm R − u_n/2, shear velocity
with α and the full radius. The first test checks it on the engine's own output; the second runs the same
scene in Yade (one sphere + ``utils.wall``) and compares step by step, to 1e-9 relative. Both assert that the
other candidates (arm R, arm R − u_n, the contact-point branch without α) are far outside the tolerance.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess

import numpy as np
import pytest

TIME_STEP = 1.0e-7  # s
STEPS = 300  # the shear reaches the Coulomb cap after about 180 steps: both regimes are compared
RADIUS = 1.2e-3  # m
PENETRATION = 1.5e-5  # m: u_n at the start, 1.25 % of R (the candidate arms differ by ~0.6 %)
START = np.array([0.3e-3, -0.2e-3, RADIUS - PENETRATION])
VELOCITY = np.array([0.04, -0.03, -0.01])  # m/s: sliding and pressing further in
SPIN = np.array([10.0, -40.0, 300.0])  # rad/s: rolling and a twist about the wall normal
SPHERE = dict(young=1.5e9, poisson=0.3, friction=0.7)
WALL = dict(young=4.0e9, poisson=0.15, friction=0.02)  # low friction: the cap is reached within the run
HEAVY = 1.0e30  # kg: contact forces cannot change the prescribed velocity and spin
RELATIVE = 1.0e-9  # engine against Yade
EXACT = 1.0e-12  # engine against its own reported force
OUTWARD = np.array([0.0, 0.0, -1.0])  # from the sphere centre towards the plate (-(plate normal))


def press_scene(scenes):
    """One heavy sphere overlapping the plate z = 0 by PENETRATION, moving and spinning."""
    wall = scenes.plane(
        0.0, young_modulus=WALL["young"], poisson_ratio=WALL["poisson"], friction_angle=WALL["friction"]
    )
    scene = scenes.granular_scene(
        START[None, :],
        RADIUS,
        young_modulus=SPHERE["young"],
        poisson_ratio=SPHERE["poisson"],
        friction_angle=SPHERE["friction"],
        planes=[wall],
        velocities=VELOCITY[None, :],
    )
    return dataclasses.replace(scene, masses=np.array([HEAVY]))


def numba_history(scenes):
    """Per step: the centre before the step, u_n, the force of the plate on the sphere, the sphere's torque."""
    sim = scenes.simulation(press_scene(scenes), TIME_STEP)
    sim.bodies.angular_velocity[0] = SPIN
    rows = []
    for _ in range(STEPS):
        before = sim.bodies.position[0].copy()
        sim.advance(1)
        rows.append(
            dict(
                position=before,
                penetration=float(sim.walls.penetration[0, 0]),
                wall_force=sim.walls.force_on_particle[0, 0].copy(),
                force=sim.bodies.force[0].copy(),
                torque=sim.bodies.torque[0].copy(),
                shear=sim.walls.shear_force[0, 0].copy(),
            )
        )
    return rows


def stiffness():
    """Yade's FrictPhys with the sphere radius on both sides: k_n, k_s."""
    a, b = SPHERE["young"] * RADIUS, WALL["young"] * RADIUS
    sa, sb = SPHERE["poisson"] * a, WALL["poisson"] * b
    return 2.0 * a * b / (a + b), 2.0 * sa * sb / (sa + sb)


def relative_error(actual, expected) -> float:
    return float(np.linalg.norm(np.asarray(actual) - np.asarray(expected)) / np.linalg.norm(expected))


def test_numba_wall_torque_has_yades_arm_and_shear_kinematics(scenes):
    """Torque = (R − u_n/2) n_out × F from the engine's own force, every step; the first shear step by hand."""
    rows = numba_history(scenes)
    capped = 0
    for row in rows:
        u_n = row["penetration"]
        force = row["wall_force"]
        assert u_n > 0.0
        assert np.array_equal(row["force"], force)  # the plate is the only force on the sphere
        # u_n as the engine saw it: R minus the height of the centre above the plate
        assert u_n == pytest.approx(RADIUS - row["position"][2], rel=1e-12)
        moment = np.cross(OUTWARD, force)
        expected = (RADIUS - 0.5 * u_n) * moment
        assert relative_error(row["torque"], expected) <= EXACT
        # the test discriminates: the arm R, or the contact point's R − u_n, is ~u_n/2R = 0.6 % off
        for wrong_arm in (RADIUS, RADIUS - u_n):
            assert relative_error(wrong_arm * moment, expected) > 1e-3
        kn, _ = stiffness()
        capped += math.isclose(
            np.linalg.norm(row["shear"]), kn * u_n * math.tan(WALL["friction"]), rel_tol=1e-12
        )
    assert 50 < capped < STEPS - 50  # both the elastic and the sliding regime were compared

    # First step (no history): the tangential force on the sphere is −k_s dt [α v + ω × (−R n_y)]_t, with Yade's
    # n_y = +z (plate to sphere), α = 2R/(2R − u_n): the avoidGranularRatcheting velocity of Ig2_Wall_Sphere.
    kn, ks = stiffness()
    u_n = rows[0]["penetration"]
    n_y = -OUTWARD

    def tangential(v):
        return v - np.dot(v, n_y) * n_y

    alpha = 2.0 * RADIUS / (2.0 * RADIUS - u_n)
    yade_velocity = tangential(alpha * VELOCITY + np.cross(SPIN, -RADIUS * n_y))
    first = rows[0]["wall_force"]
    assert first[2] == pytest.approx(kn * u_n, rel=1e-14)
    assert relative_error(first - np.dot(first, n_y) * n_y, -ks * TIME_STEP * yade_velocity) <= EXACT
    # the contact-point kinematics (branch R − u_n to the projected centre, no α) would be off by ~1 %
    contact_point_velocity = tangential(VELOCITY + np.cross(SPIN, -(RADIUS - u_n) * n_y))
    assert relative_error(contact_point_velocity, yade_velocity) > 1e-3


YADE_SCRIPT = r"""
import json
P = json.load(open(PARAMS))
out = {}
for spherical in (True, False):
    O.reset()
    sphere_mat = O.materials.append(FrictMat(young=P["sphere"]["young"], poisson=P["sphere"]["poisson"],
                                             frictionAngle=P["sphere"]["friction"], density=1000.0))
    wall_mat = O.materials.append(FrictMat(young=P["wall"]["young"], poisson=P["wall"]["poisson"],
                                           frictionAngle=P["wall"]["friction"], density=1000.0))
    w = O.bodies.append(utils.wall(0.0, axis=2, sense=1, material=wall_mat))
    s = O.bodies.append(utils.sphere(tuple(P["start"]), P["radius"], material=sphere_mat))
    state = O.bodies[s].state
    state.mass = P["mass"]
    state.inertia = Vector3(1.0, 1.0, 1.0) * (0.4 * P["mass"] * P["radius"] ** 2)
    state.vel = Vector3(*P["velocity"])
    state.angVel = Vector3(*P["spin"])
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Wall_Aabb()]),
        InteractionLoop([Ig2_Wall_Sphere_ScGeom()], [Ip2_FrictMat_FrictMat_FrictPhys()],
                        [Law2_ScGeom_FrictPhys_CundallStrack(sphericalBodies=spherical)]),
        NewtonIntegrator(damping=0.0, gravity=(0.0, 0.0, 0.0)),
    ]
    O.dt = P["dt"]
    rows = []
    for _ in range(P["steps"]):
        before = [state.pos[k] for k in range(3)]
        O.step()
        geom = O.interactions[w, s].geom
        f, t = O.forces.f(s), O.forces.t(s)
        rows.append(dict(position=before, penetration=geom.penetrationDepth,
                         contact_point=[geom.contactPoint[k] for k in range(3)],
                         force=[f[k] for k in range(3)], torque=[t[k] for k in range(3)]))
    out["spherical" if spherical else "contact_point"] = rows
json.dump(out, open(OUTPUT, "w"))
"""


def yade_history(tmp_path):
    """The scene of press_scene in Yade (default wall geometry, then Law2 with sphericalBodies on and off)."""
    from vppsim.engine.yade.backend import YadeBackend

    missing = YadeBackend(threads=1).availability()
    if missing and os.environ.get("CI", "").lower() == "true":  # as tests/backends/conftest.py: CI has Yade
        pytest.fail(f"CI installs Yade, yet it is not usable: {missing}")
    if missing:
        pytest.skip(f"Yade is not usable here: {missing}")
    params = dict(
        sphere=SPHERE, wall=WALL, start=START.tolist(), radius=RADIUS, mass=HEAVY, velocity=VELOCITY.tolist(),
        spin=SPIN.tolist(), dt=TIME_STEP, steps=STEPS,
    )
    (tmp_path / "params.json").write_text(json.dumps(params))
    output = tmp_path / "yade.json"
    script = tmp_path / "wall_torque.py"
    script.write_text(f"PARAMS = {str(tmp_path / 'params.json')!r}\nOUTPUT = {str(output)!r}\n" + YADE_SCRIPT)
    completed = subprocess.run(
        ["yade", "-n", "-x", "-j", "1", str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert completed.returncode == 0 and output.exists(), completed.stdout[-3000:] + completed.stderr[-3000:]
    return json.loads(output.read_text())


@pytest.mark.yade
def test_numba_wall_force_and_torque_agree_with_yade(scenes, tmp_path):
    """Step by step, force and torque to 1e-9 relative; Yade's own contact point and its other torque branch."""
    yade = yade_history(tmp_path)
    numba = numba_history(scenes)
    for step, (ours, theirs, other) in enumerate(zip(numba, yade["spherical"], yade["contact_point"])):
        u_n = theirs["penetration"]
        assert np.allclose(ours["position"], theirs["position"], rtol=1e-12, atol=0.0), step
        assert ours["penetration"] == pytest.approx(u_n, rel=1e-9), step
        # Ig2_Wall_Sphere_ScGeom puts the contact point on the wall plane, under the centre (R − u_n from it)
        expected_point = np.array(theirs["position"]) * (1.0, 1.0, 0.0)
        assert np.allclose(theirs["contact_point"], expected_point, rtol=1e-15, atol=1e-20), step
        assert relative_error(ours["force"], theirs["force"]) <= RELATIVE, step
        assert relative_error(ours["torque"], theirs["torque"]) <= RELATIVE, step
        # ... yet with sphericalBodies (default) Yade's torque has the arm R − u_n/2, not that point's R − u_n
        moment = np.cross(OUTWARD, theirs["force"])
        assert relative_error((RADIUS - 0.5 * u_n) * moment, theirs["torque"]) <= RELATIVE, step
        for wrong_arm in (RADIUS, RADIUS - u_n):
            assert relative_error(wrong_arm * moment, theirs["torque"]) > 1e-3, step
        # applyForceAtContactPoint (sphericalBodies = false) is what would give R − u_n; the engine does not do it
        assert relative_error(other["force"], theirs["force"]) <= RELATIVE, step
        assert relative_error((RADIUS - u_n) * moment, other["torque"]) <= RELATIVE, step
        assert relative_error(ours["torque"], other["torque"]) > 1e-3, step

"""Effects compiled on demand (ARCHITECTURE §2): absent = free and invisible, present = its analytic force.

Which comparisons are bit-identical, and why (IEEE 754 arithmetic, no fast-math in the kernels):

* gravity on with g = −0.0 (what ``granular_scene(gravity=0)`` stores) vs off: ``a + (−0.0)`` is exactly ``a``
  for every ``a``, signed zeros included;
* friction on with φ = 0 vs off: the Coulomb cap scales the trial shear force by √(0/|F|²) = 0, so F_s is a
  (signed) zero and −(F_n n + F_s) equals −(F_n n); the torques n × f are then the same numbers too;
* local damping on with λ = 0 vs off: a (1 − 0·sign) is exactly a, and the booked damping work is m dt·0·v;
* a rigid cylinder or foil/pressure flags that never act vs none: their loops add nothing or add exact zeros.

What is *not* expected to be bit-identical: the Hertz–Mindlin law vs the linear law, or a friction angle
of 1e-300 vs 0 (then F_s is a subnormal, not zero). Those are different physics, not absent effects.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

from vppsim.engine.numba import state as engine_state
from vppsim.engine.numba.compile import ENGINE_SOURCE_DIGEST, compile_variant
from vppsim.engine.numba.kernels.pressure import pressure_chunk
from vppsim.engine.numba.step import build_advance
from vppsim.scene.scene import CylinderWall

YOUNG = 1.0e6  # soft granules: collisions last a few dozen steps of a large dt
STEPS = 1500


def time_step(scenes) -> float:
    return 0.1 * math.sqrt(scenes.sphere_mass() / (YOUNG * scenes.RADIUS))


def small_box(scenes, **options):
    """48 granules in a box, thrown at 0.3 m/s: contacts with each other and the walls within a few hundred steps."""
    settings = dict(speed=0.3, young_modulus=YOUNG, columns=4, friction_angle=0.5, local_damping=True, gravity=9.81)
    settings.update(options)
    return scenes.granular_box(48, **settings)


def run(scenes, scene, *, local_damping=0.3, threads=1):
    """Run STEPS steps in chunks, counting the contacts seen at each chunk end (``sim.contacts_seen``)."""
    sim = scenes.simulation(
        scene, time_step(scenes), local_damping=local_damping, max_overlap_ratio=0.3, threads=threads
    )
    sim.contacts_seen = 0
    for _ in range(STEPS // 100):
        sim.advance(100)
        sim.contacts_seen += sim.contact_count()
    return sim


def assert_same_run(first, second, rtol=0.0):
    """Every state and accumulator array equal (``rtol`` 0: number for number, signed zeros compare equal), or
    within ``rtol`` of its largest entry: two compiled variants may fuse different multiply-adds into FMA
    instructions (compile.KERNEL_OPTIONS; a product used twice is not fused), so their last bits differ (seen:
    8e-16 m after 1500 steps)."""
    for name in engine_state.Bodies._fields:
        a, b = getattr(first.bodies, name), getattr(second.bodies, name)
        scale = max(float(np.max(np.abs(a), initial=0.0)), float(np.max(np.abs(b), initial=0.0)))
        assert np.all(np.abs(a - b) <= rtol * scale), f"bodies.{name} differs by up to {np.max(np.abs(a - b)):.3e}"
    first_ledger, second_ledger = first.ledger()._asdict(), second.ledger()._asdict()
    scale = max(abs(value) for value in [*first_ledger.values(), *second_ledger.values()])
    for name, value in first_ledger.items():
        assert abs(value - second_ledger[name]) <= rtol * scale, (name, value, second_ledger[name])
    assert first.contact_count() == second.contact_count()
    assert first.contacts_seen == second.contacts_seen > 0  # the granules did collide: the comparison means something


def test_gravity_with_zero_g_is_gravity_off(scenes):
    without = small_box(scenes, gravity=0.0)
    assert not without.effects.gravity and without.gravity[2] == 0.0
    with_zero = scenes.with_effects(without, gravity=True)
    assert_same_run(run(scenes, without), run(scenes, with_zero))


def test_friction_with_zero_angle_is_friction_off(scenes):
    without = small_box(scenes, friction_angle=0.0)
    assert not without.effects.friction
    with_zero = scenes.with_effects(without, friction=True)
    frictionless, zero_angle = run(scenes, without), run(scenes, with_zero)
    assert_same_run(frictionless, zero_angle)
    assert not zero_angle.pairs.shear_force.any() and zero_angle.ledger().friction_dissipation == 0.0


def test_damping_with_zero_lambda_is_damping_off(scenes):
    without = small_box(scenes, local_damping=False)
    with_zero = scenes.with_effects(without, local_damping=True)
    assert_same_run(run(scenes, without, local_damping=0.0), run(scenes, with_zero, local_damping=0.0))


def test_walls_links_and_pressure_that_never_act_are_absent(scenes):
    """A cylinder 1 m away, and foil-link/pressure flags on a scene without a foil, change nothing but rounding
    (the pressure work uses each step's displacement a second time, so the position update is not fused)."""
    plain = small_box(scenes)
    far_cylinder = CylinderWall(1.0, YOUNG, 0.25, 0.5)
    busy = dataclasses.replace(
        scenes.with_effects(plain, cylinder_wall=True, foil_links=True, pressure=True), cylinder=far_cylinder
    )
    assert_same_run(run(scenes, plain), run(scenes, busy), rtol=1e-9)


def test_gravity_alone_gives_m_g(scenes):
    """One sphere, gravity only: no interaction force, Δv = g dt every step, gravity work m g |Δz| exactly."""
    scene = scenes.granular_scene(np.array([[0.0, 0.0, 1.0]]), scenes.RADIUS, gravity=9.81)
    sim = scenes.simulation(scene, 1e-4)
    sim.advance(1)
    assert not sim.bodies.force.any()
    assert sim.bodies.velocity[0, 2] / 1e-4 == pytest.approx(-9.81, rel=1e-14)
    sim.advance(999)
    drop = 1.0 - sim.bodies.position[0, 2]
    assert sim.ledger().gravity_work == pytest.approx(scene.masses[0] * 9.81 * drop, rel=1e-12)


def test_local_damping_alone_gives_cundall_force(scenes):
    """A falling sphere with local damping λ: the damped acceleration is exactly (1 − λ) g (a·v > 0), and the
    booked damping work is λ m g times the distance travelled at the mid-step velocities (v_{n−1/2} + v_{n+1/2})/2
    (which is what makes it match the change of the half-step kinetic energy): the drop less |v_N| dt/2."""
    scene = scenes.granular_scene(np.array([[0.0, 0.0, 1.0]]), scenes.RADIUS, gravity=9.81, local_damping=True)
    sim = scenes.simulation(scene, 1e-4, local_damping=0.3)
    sim.advance(1)  # from rest, v + a dt/2 has the sign of a: damped as well
    sim.advance(999)
    assert sim.bodies.velocity[0, 2] == pytest.approx(-0.7 * 9.81 * 1000 * 1e-4, rel=1e-12)
    drop = 1.0 - sim.bodies.position[0, 2]
    ledger = sim.ledger()
    mid_step_travel = drop - 0.5 * abs(sim.bodies.velocity[0, 2]) * 1e-4
    assert ledger.damping_dissipation == pytest.approx(0.3 * scene.masses[0] * 9.81 * mid_step_travel, rel=1e-12)


def flat_patch(foil_radius, columns, rows, rotation):
    """Sites (k, j) of a square net of pitch 2 r in a plane; centres at odd (k, j) with neighbours in cyclic order
    (k+1, j), (k, j+1), (k−1, j), (k, j−1), so that A_j points along the plane's normal. Returns positions (N, 3),
    centre indices (C,) and neighbour indices (C, 4)."""
    k, j = np.meshgrid(np.arange(columns), np.arange(rows), indexing="ij")
    sites = np.column_stack([k.ravel(), j.ravel()])
    index = {tuple(site): n for n, site in enumerate(sites.tolist())}
    flat = np.column_stack([2.0 * foil_radius * sites, np.zeros(len(sites))])
    positions = flat @ rotation.T + np.array([0.01, -0.02, 0.03])
    centres, neighbours = [], []
    for kk in range(1, columns - 1, 2):
        for jj in range(1, rows - 1, 2):
            centres.append(index[(kk, jj)])
            neighbours.append([index[(kk + 1, jj)], index[(kk, jj + 1)], index[(kk - 1, jj)], index[(kk, jj - 1)]])
    return positions, np.array(centres, dtype=np.int32), np.array(neighbours, dtype=np.int32)


@pytest.mark.parametrize("n_chunks", [1, 3])
def test_pressure_alone_gives_p_times_area(scenes, n_chunks):
    """Eqs 3–5 on a flat, tilted patch: each |A_j| = 16 r², Σ F = −p Σ A = −p · C · 16 r² · n̂ (1e-12); the centres
    in one chunk or cut into three, as the interaction pass cuts them between threads."""
    foil_radius, pressure = 2.5e-4, 6.0e4
    angle = 0.7
    axis = np.array([1.0, -2.0, 0.5]) / math.sqrt(5.25)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross  # Rodrigues
    positions, centres, neighbours = flat_patch(foil_radius, 9, 11, rotation)
    bodies = engine_state.make_bodies(scenes.granular_scene(positions, foil_radius))
    patch = engine_state.PressureCentres(
        centre=centres, neighbours=neighbours, area=np.zeros((len(centres), 3)), force=np.zeros((len(centres), 3))
    )
    for chunk in range(n_chunks):
        lo, hi = chunk * len(centres) // n_chunks, (chunk + 1) * len(centres) // n_chunks
        pressure_chunk(bodies, patch, lo, hi, pressure)
    normal = rotation @ np.array([0.0, 0.0, 1.0])
    cell = 16.0 * foil_radius**2
    np.testing.assert_allclose(patch.area, np.tile(cell * normal, (len(centres), 1)), rtol=0, atol=1e-12 * cell)
    total = patch.force.sum(axis=0)
    expected = -pressure * len(centres) * cell * normal
    assert np.max(np.abs(total - expected)) < 1e-12 * np.linalg.norm(expected)
    assert len(centres) == 20


def test_scenes_differing_in_values_compile_once(scenes):
    """Two scenes, same EffectSet, different E, φ, λ, g, dt, positions and velocities: one compiled loop."""
    first = small_box(scenes, seed=3)
    second = small_box(scenes, seed=4, young_modulus=2.5 * YOUNG, friction_angle=0.3, gravity=5.0, speed=0.1)
    assert first.effects == second.effects
    advance = build_advance(first.effects, False)
    scenes.simulation(first, time_step(scenes), local_damping=0.3).advance(200)
    signatures = list(advance.signatures)
    scenes.simulation(second, 0.7 * time_step(scenes), local_damping=0.1).advance(200)
    assert build_advance(second.effects, False) is advance
    assert advance.signatures == signatures and len(signatures) == 1


_CACHE_PROBE = """
import json
from vppsim.engine.numba.backend import NumbaBackend
from vppsim.engine.numba.step import build_advance
from vppsim.scene.build import build_protocol, build_scene
from vppsim.spec.load import load_spec

spec = load_spec("studies/quick.yaml", ("granules.count=20",))
sim = NumbaBackend().port(build_scene(spec), build_protocol(spec)).sim
sim.advance(1)
stats = build_advance(sim.effects, sim.parallel).stats
print(json.dumps({"hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
"""


def test_a_new_process_loads_the_time_loop_from_the_disk_cache():
    """The compiled loop of an EffectSet is compiled once per machine and source digest, not once per process:
    a second process finds it in Numba's cache (before, the loop closed over the kernels and was compiled anew,
    2-4 s per EffectSet and process)."""
    root = Path(__file__).resolve().parents[2]
    counts = [
        json.loads(subprocess.run([sys.executable, "-c", _CACHE_PROBE], cwd=root, capture_output=True, text=True,
                                  check=True).stdout.strip().splitlines()[-1])
        for _ in range(2)
    ]
    assert counts[1] == {"hits": 1, "misses": 0}, counts


def test_compiled_variants_are_named_by_their_flags_and_the_engine_sources(scenes):
    """Each EffectSet's loop has its own cache name, and every name carries the digest of the engine sources
    (Numba checks only the defining file, so an edit to a law elsewhere must change the name)."""
    effects = small_box(scenes, seed=3).effects
    other = dataclasses.replace(effects, gravity=not effects.gravity)
    names = {build_advance(e, parallel).py_func.__qualname__ for e in (effects, other) for parallel in (False, True)}
    assert len(names) == 4
    assert all(name.endswith(ENGINE_SOURCE_DIGEST) for name in names), names
    with pytest.raises(TypeError, match="bools"):
        compile_variant(lambda: None, False, threads=2)


def test_stage_numerics_scale_the_inertia_not_the_weight_and_book_the_kinetic_energy(scenes):
    """set_numerics(S_g = 25): the falling sphere's mass is 25 m, its weight stays m g, so it accelerates at g / 25
    from then on; its kinetic energy jumps 25-fold at the switch and the ledger books the jump (the residual does not
    move); the gravity work stays m g times the drop, and the residual stays the leapfrog's half-step offset (the
    kinetic energy is taken at v_{n+1/2}): below m g |v| dt."""
    scene = scenes.granular_scene(np.array([[0.0, 0.0, 1.0]]), scenes.RADIUS, gravity=9.81)
    sim = scenes.simulation(scene, 1e-4)
    sim.advance(100)
    before = sim.ledger()
    velocity = float(sim.bodies.velocity[0, 2])
    sim.set_numerics(granule_mass_scaling=25.0, foil_mass_scaling=1.0, local_damping=0.0, time_step=5e-4)
    switched = sim.ledger()
    assert sim.bodies.mass[0] == pytest.approx(25.0 * scene.masses[0], rel=1e-15)
    assert sim.bodies.inertia[0] == pytest.approx(0.4 * 25.0 * scene.masses[0] * scenes.RADIUS**2, rel=1e-15)
    assert switched.kinetic_energy == pytest.approx(25.0 * before.kinetic_energy, rel=1e-12)
    assert switched.energy_residual == pytest.approx(before.energy_residual, abs=1e-15 * switched.kinetic_energy)
    assert sim.time_step == 5e-4
    sim.advance(200)
    assert sim.bodies.velocity[0, 2] == pytest.approx(velocity - 200 * 5e-4 * 9.81 / 25.0, rel=1e-12)
    drop = 1.0 - float(sim.bodies.position[0, 2])
    assert sim.ledger().gravity_work == pytest.approx(scene.masses[0] * 9.81 * drop, rel=1e-12)
    offset = scene.masses[0] * 9.81 * abs(float(sim.bodies.velocity[0, 2])) * sim.time_step
    assert abs(sim.ledger().energy_residual) < offset < 1e-2 * sim.ledger().kinetic_energy


def test_a_serial_simulation_of_two_threads_builds_on_one_and_gives_the_one_thread_run(scenes):
    """Below the parallel threshold a simulation given two threads runs serial kernels, and its neighbour builds
    (parallel passes) run on one thread too: a second OpenMP thread woken for every build spins on after it, and two
    such runs side by side on two cores took four times as long. Its numbers are those of the one-thread run."""
    scene = small_box(scenes)
    one_thread = run(scenes, scene)
    two_threads = run(scenes, scene, threads=2)
    assert not two_threads.parallel
    assert numba.get_num_threads() == 1  # each advance sets it
    assert two_threads.neighbour_builds == one_thread.neighbour_builds > 1
    assert_same_run(one_thread, two_threads)

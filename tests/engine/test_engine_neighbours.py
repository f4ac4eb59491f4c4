"""Neighbour list, history across rebuilds, determinism, and serial vs parallel kernels.

Why a tiny-skin run must equal a huge-skin run number for number: a candidate pair that does not touch adds
exact zeros to the gather sums (x + 0.0 == x) and keeps a zero shear force; a pair that enters the list anew
starts with a zero shear force too, and rotating a zero vector gives zero whatever the stored normal. So the
list only decides which zeros are added, as long as it holds every touching pair and carries the history
of the touching ones across a rebuild: the equality below tests exactly that.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.engine.numba import state as engine_state

YOUNG = 1.0e6


def time_step(scenes) -> float:
    return 0.1 * math.sqrt(scenes.sphere_mass() / (YOUNG * scenes.RADIUS))


def frictional_box(scenes, n=96, seed=0):
    """Granules thrown into a box with gravity, friction and damping: many contacts that slide, stick and part."""
    return scenes.granular_box(
        n, seed=seed, speed=0.3, young_modulus=YOUNG, columns=4, friction_angle=0.5, local_damping=True
    )


def settling_column(scenes, n=400):
    """The frictional `column` scene (E = 1 GPa) at a small dt: ~1500 contacts from the start, sagging slowly."""
    from vppsim.scene.primitives import column_scene

    scene = column_scene(n)
    return scene, 0.2 * math.sqrt(scenes.sphere_mass() / (scene.materials.young_modulus[0] * scenes.RADIUS))


def touching_pairs(position, radius) -> set[tuple[int, int]]:
    """All (i < j) with |x_i − x_j| < r_i + r_j, by brute force over every pair."""
    distance = np.linalg.norm(position[:, None, :] - position[None, :, :], axis=-1)
    reach = radius[:, None] + radius[None, :]
    i, j = np.nonzero(np.triu(distance < reach, k=1))
    return set(zip(i.tolist(), j.tolist()))


def engine_contacts(sim) -> set[tuple[int, int]]:
    pairs = sim.pairs
    touching = pairs.penetration > 0.0
    return set(zip(pairs.owner[touching].tolist(), pairs.other[touching].tolist()))


@pytest.mark.parametrize("kind", ["box", "column"])
def test_no_contact_is_ever_dropped(scenes, kind):
    """Skins of ~1 % of the distance a granule moves between checks: at 40 checkpoints the contacts the engine
    evaluated are all the touching pairs, by brute force (a thrown box: fast; a settling column: dense)."""
    if kind == "box":
        # at least one contact a checkpoint on average (the settled pile gives 3-4 at seeds 0 and 100)
        scene, dt, skin, minimum, interval = frictional_box(scenes), time_step(scenes), 0.01 * scenes.RADIUS, 40, 250
    else:
        (scene, dt), skin, minimum, interval = settling_column(scenes), 1e-5 * scenes.RADIUS, 20_000, 100
    sim = scenes.simulation(scene, dt, local_damping=0.3, skin=skin, max_overlap_ratio=0.3)
    checked = 0
    for _ in range(40):
        sim.advance(interval - 1)
        evaluated_at = sim.bodies.position.copy()  # the next step evaluates its contacts here
        sim.advance(1)
        expected = touching_pairs(evaluated_at, scene.radii)
        assert engine_contacts(sim) == expected
        checked += len(expected)
    print(f"{kind}: {checked} contacts checked, {sim.neighbour_builds} list builds")
    assert checked > minimum and sim.neighbour_builds > 40


@pytest.mark.parametrize("skin", [1e-6, 1e-5])
def test_history_survives_rebuilds(scenes, skin):
    """Tiny skins (a rebuild every step or every few) give the very same run as a skin so large that the list
    is never rebuilt: the settling frictional column, whose contacts carry shear forces throughout."""
    scene, dt = settling_column(scenes)
    once = scenes.simulation(scene, dt, local_damping=0.3, skin=20 * scenes.RADIUS)
    often = scenes.simulation(scene, dt, local_damping=0.3, skin=skin * scenes.RADIUS)
    sheared = 0
    for _ in range(20):
        once.advance(100)
        often.advance(100)
        sheared = max(sheared, int(np.count_nonzero(np.linalg.norm(often.pairs.shear_force, axis=1))))
    print(f"skin {skin} R: {often.neighbour_builds} builds, up to {sheared} sheared contacts carried")
    assert once.neighbour_builds == 1 and often.neighbour_builds > 50
    assert sheared > 500
    for name in ("position", "velocity", "angular_velocity", "force", "torque"):
        assert np.array_equal(getattr(once.bodies, name), getattr(often.bodies, name)), name
    # a pair's slip is booked to its bodies at every rebuild (contacts.add_pair_friction), so the two runs sum the same
    # slips in other groupings: equal but for the rounding of 2000 steps' sums
    friction_once, friction_often = once.friction_dissipation_per_body(), often.friction_dissipation_per_body()
    assert friction_once.sum() > 0.0
    np.testing.assert_allclose(friction_often, friction_once, rtol=0.0, atol=1e-10 * friction_once.max())


def test_a_skin_set_mid_run_rebuilds_the_list_and_changes_no_number(scenes):
    """``Simulation.set_skin`` mid run: the run with a tiny skin switched to a huge one rebuilds its list once, then
    never again, and stays the very same run, number for number, as one at the huge skin from the start (the
    settling frictional column). A bad skin is refused."""
    scene, dt = settling_column(scenes)
    once = scenes.simulation(scene, dt, local_damping=0.3, skin=20 * scenes.RADIUS)
    switched = scenes.simulation(scene, dt, local_damping=0.3, skin=1e-5 * scenes.RADIUS)
    for sim in (once, switched):
        sim.advance(500)
    builds_before = switched.neighbour_builds
    assert builds_before > 10
    switched.set_skin(20 * scenes.RADIUS)
    assert switched.params.skin == 20 * scenes.RADIUS
    for sim in (once, switched):
        sim.advance(500)
    assert switched.neighbour_builds == builds_before + 1
    for name in ("position", "velocity", "angular_velocity", "force", "torque"):
        assert np.array_equal(getattr(once.bodies, name), getattr(switched.bodies, name)), name
    for bad in (0.0, -1e-3, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="Verlet skin"):
            switched.set_skin(bad)


def run_box(scenes, *, threads, parallel, seed=0, steps=2000):
    scene = frictional_box(scenes, seed=seed)
    sim = scenes.simulation(scene, time_step(scenes), local_damping=0.3, threads=threads, max_overlap_ratio=0.3)
    sim.parallel = parallel  # below 3000 particles Simulation picks the serial kernels; force the choice
    sim.advance(steps)
    return sim


def assert_identical(first, second):
    for name in engine_state.Bodies._fields:
        assert np.array_equal(getattr(first.bodies, name), getattr(second.bodies, name)), name
    assert first.ledger() == second.ledger()


def test_repeated_runs_are_identical(scenes):
    """One thread, run twice: the same numbers (no hidden state, no dependence on the grid or on timing)."""
    assert_identical(run_box(scenes, threads=1, parallel=False), run_box(scenes, threads=1, parallel=False))


def test_parallel_kernels_are_deterministic_and_match_serial(scenes):
    """prange kernels on 2 threads, twice: identical. Against the serial kernels: the same to round-off.

    Every parallel loop writes only its own slots (pairs their history and their chunk's layer of the
    interaction sums, particles their own rows), the layers are added in chunk order and the only reductions
    are maxima: so a thread count gives one result. Another thread count cuts the pairs into other chunks,
    which only regroups the sums; over a few steps (before the chaos of the packing grows round-off) the
    two agree to 1e-9 of the box's size and speeds.
    """
    parallel = run_box(scenes, threads=2, parallel=True)
    again = run_box(scenes, threads=2, parallel=True)
    assert_identical(parallel, again)
    serial = run_box(scenes, threads=1, parallel=False, steps=50)
    parallel = run_box(scenes, threads=2, parallel=True, steps=50)
    scale = 10 * scenes.RADIUS
    assert np.allclose(serial.bodies.position, parallel.bodies.position, rtol=0.0, atol=1e-9 * scale)
    speed = float(np.abs(serial.bodies.velocity).max())
    assert speed > 0.0
    assert np.allclose(serial.bodies.velocity, parallel.bodies.velocity, rtol=0.0, atol=1e-9 * speed)


def test_neighbour_list_is_a_sorted_half_list(scenes):
    """Rows by owner i, each sorted by j > i, holding exactly the pairs within reach at the last build."""
    scene = frictional_box(scenes)
    sim = scenes.simulation(scene, time_step(scenes), local_damping=0.3, max_overlap_ratio=0.3)
    sim.advance(500)
    pairs = sim.pairs
    n = scene.n_particles
    for i in range(n):
        row = pairs.other[pairs.row_start[i] : pairs.row_start[i + 1]]
        assert np.all(row > i) and np.all(np.diff(row) > 0)
        assert np.all(pairs.owner[pairs.row_start[i] : pairs.row_start[i + 1]] == i)
    # the candidates are exactly the pairs within r_i + r_j + skin at the last build
    reference = sim.bodies.reference_position
    distance = np.linalg.norm(reference[pairs.owner] - reference[pairs.other], axis=1)
    assert np.all(distance < 2 * scenes.RADIUS + sim.params.skin)
    within = np.linalg.norm(reference[:, None] - reference[None, :], axis=-1) < 2 * scenes.RADIUS + sim.params.skin
    assert pairs.other.shape[0] == int(np.count_nonzero(np.triu(within, k=1)))


def test_a_list_of_mixed_radii_is_the_brute_force_half_list(scenes):
    """With radii that differ (the cells are r_min + r_max + skin wide, so a small particle searches one cell either
    side and a large one two) the list is still exactly the pairs within r_i + r_j + skin, the shear history of a pair
    present in the old list is carried, and a new pair starts without one."""
    from vppsim.engine.numba.neighbours import build_pairs

    sim = scenes.simulation(frictional_box(scenes, n=160, seed=3), time_step(scenes), local_damping=0.3,
                            max_overlap_ratio=0.3)
    sim.advance(400)
    b = sim.bodies
    old = sim.pairs
    assert np.count_nonzero(np.any(old.shear_force != 0.0, axis=1)) > 0  # a history to carry
    b.radius[::3] *= 0.5
    pairs = build_pairs(b, sim.materials, sim.links.partners, sim.params.skin, False, old)
    reach = b.radius[:, None] + b.radius[None, :] + sim.params.skin
    within = np.linalg.norm(b.position[:, None] - b.position[None, :], axis=-1) < reach
    owner, other = np.nonzero(np.triu(within, k=1))
    assert np.array_equal(pairs.owner, owner) and np.array_equal(pairs.other, other)
    old_rows = {(int(i), int(j)): q for q, (i, j) in enumerate(zip(old.owner, old.other))}
    for p, key in enumerate(zip(owner.tolist(), other.tolist())):
        expected = old.shear_force[old_rows[key]] if key in old_rows else np.zeros(3)
        assert np.array_equal(pairs.shear_force[p], expected), key


@pytest.mark.parametrize("row_capacity", [0, 1, 3])
def test_rows_longer_than_their_room_are_found_by_a_second_search(scenes, row_capacity):
    """A search with room for fewer pairs a row than the longest row holds gives the very list a search with room
    to spare gives (its second search, sized by the longest row), in a dense packing of two radii."""
    from vppsim.engine.numba.neighbours import _build

    scene, dt = settling_column(scenes)
    sim = scenes.simulation(scene, dt, local_damping=0.3)
    sim.advance(10)
    b = sim.bodies
    b.radius[::4] *= 0.4
    args = (b.position, b.radius, b.motion, sim.links.partners, sim.params.skin)
    roomy = _build(*args, 64)
    assert 3 < int(np.diff(roomy[0]).max()) < 64
    tight = _build(*args, row_capacity)
    for expected, got in zip(roomy, tight):
        assert np.array_equal(expected, got)


@pytest.mark.parametrize("n_chunks", [1, 2, 3, 8])
def test_pair_chunks_cover_the_list_in_runs_of_equal_cost(n_chunks):
    """The pair kernel's chunks (balanced at each build) are consecutive runs that cover every pair once, and each
    costs the n-th part of the list to within one pair (a touching pair costs 1, another NON_TOUCHING_COST)."""
    from vppsim.engine.numba.kernels.contacts import NON_TOUCHING_COST, balanced_chunks

    rng = np.random.default_rng(7)
    # a list whose first third touches densely, as a packing under gravity does at its bottom
    penetration = np.where(rng.random(3000) < np.linspace(0.9, 0.2, 3000), 1e-6, -1.0)
    bounds = balanced_chunks(penetration, n_chunks)
    assert bounds.shape == (n_chunks + 1,) and bounds[0] == 0 and bounds[-1] == penetration.shape[0]
    assert np.all(np.diff(bounds) >= 0)
    cost = np.where(penetration > 0.0, 1.0, NON_TOUCHING_COST)
    chunk_costs = np.array([cost[lo:hi].sum() for lo, hi in zip(bounds[:-1], bounds[1:])])
    assert np.all(np.abs(chunk_costs - cost.sum() / n_chunks) <= 1.0)
    assert np.array_equal(balanced_chunks(np.zeros(0), n_chunks), np.zeros(n_chunks + 1, dtype=np.int64))


def test_near_pairs_are_the_pairs_that_can_touch(scenes):
    """The near pairs of each chunk (contacts.make_near_pairs) are its pairs that touch, hold a history (u_n > 0
    at their last evaluation) or lie within the margin, in list order; serial and parallel alike."""
    from vppsim.engine.numba.kernels.contacts import balanced_chunks, make_near_pairs

    sim = scenes.simulation(frictional_box(scenes), time_step(scenes), local_damping=0.3, max_overlap_ratio=0.3)
    sim.advance(600)
    b = sim.bodies
    margin = 0.05 * scenes.RADIUS
    gap = np.linalg.norm(b.position[sim.pairs.other] - b.position[sim.pairs.owner], axis=1) - 2 * scenes.RADIUS
    expected = (gap < margin) | (sim.pairs.penetration > 0.0)
    assert 0 < np.count_nonzero(sim.pairs.penetration > 0.0) < np.count_nonzero(expected) < expected.shape[0]
    for n_chunks, parallel in ((1, False), (3, True)):
        pairs = sim.pairs._replace(chunk_start=balanced_chunks(sim.pairs.penetration, n_chunks))
        near = np.full(pairs.other.shape[0], -1, dtype=np.int64)
        near_end = np.empty(n_chunks, dtype=np.int64)
        make_near_pairs(parallel)(b, pairs, near, near_end, margin)
        for chunk in range(n_chunks):
            lo, hi = pairs.chunk_start[chunk], pairs.chunk_start[chunk + 1]
            assert np.array_equal(near[lo : near_end[chunk]], lo + np.flatnonzero(expected[lo:hi]))


def test_near_pairs_follow_the_bodies_within_a_call(scenes):
    """A skin so large that the list is never rebuilt, and one call of 2000 steps: the very same run as 2000 calls
    of one step each, whose near pairs are gathered afresh at every step. Within the long call they are gathered
    again whenever the bodies may have closed their margin (the thrown box moves a margin in a few dozen steps),
    so no contact is missed."""
    scene, dt = frictional_box(scenes), time_step(scenes)
    whole = scenes.simulation(scene, dt, local_damping=0.3, skin=20 * scenes.RADIUS, max_overlap_ratio=0.3)
    stepped = scenes.simulation(scene, dt, local_damping=0.3, skin=20 * scenes.RADIUS, max_overlap_ratio=0.3)
    whole.advance(2000)
    contact_steps = 0  # contacts summed over the steps
    for _ in range(2000):
        stepped.advance(1)
        contact_steps += stepped.contact_count()
    print(f"{contact_steps} contact-steps")
    assert whole.neighbour_builds == stepped.neighbour_builds == 1
    assert contact_steps > 2_000
    assert_identical(whole, stepped)

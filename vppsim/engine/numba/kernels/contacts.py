"""Sphere-sphere contacts over the half neighbour list: Yade's linear Cundall-Strack law or Hertz-Mindlin."""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from vppsim.engine.numba.compile import compile_variant
from vppsim.engine.numba.kernels.flat import flat_index
from vppsim.engine.numba.laws import (
    contact_coefficients,
    contact_force,
    relative_motion,
    rotate_shear,
    shear_kinematics_work,
    tangential_velocity,
)


@numba.njit(cache=True)
def pair_coefficients(hertz, owner, other, radius, material, young, ratio, tan_friction):
    """Per-pair constants of the contact law, computed when the neighbour list is built: the normal and shear
    coefficients (:func:`laws.contact_coefficients`) and tan φ = min of the two materials'. Shapes (P,)."""
    n_pairs = owner.shape[0]
    normal_coefficient = np.empty(n_pairs)
    shear_coefficient = np.empty(n_pairs)
    pair_tan = np.empty(n_pairs)
    for p in range(n_pairs):
        i = owner[p]
        j = other[p]
        ma = material[i]
        mb = material[j]
        ri = radius[i]
        rj = radius[j]
        normal_coefficient[p], shear_coefficient[p] = contact_coefficients(
            hertz, young[ma], ratio[ma], ri, young[mb], ratio[mb], rj, ri * rj / (ri + rj)
        )
        pair_tan[p] = min(tan_friction[ma], tan_friction[mb])
    return normal_coefficient, shear_coefficient, pair_tan


#: Cost of a listed pair that does not touch, relative to one that does (a load and a distance test against the
#: whole law). Measured on the settled column, one thread: its two halves by pair count, with 6 806 and 5 078
#: touching pairs of 14 234 each, took 458 and 341 us, so a non-touching pair costs next to nothing. 0.1 is a
#: chosen upper estimate (its load and distance test), not a fitted value.
NON_TOUCHING_COST = 0.1


@numba.njit(inline="always", cache=True)
def _pair_cost(penetration):
    """A listed pair's cost in the pair kernel: 1 if it touches (``penetration`` > 0), else
    :data:`NON_TOUCHING_COST`."""
    return 1.0 if penetration > 0.0 else NON_TOUCHING_COST


@numba.njit(cache=True)
def balanced_chunks(penetration, n_chunks):
    """Bounds (n_chunks+1,) of ``n_chunks`` runs of consecutive pairs of about equal cost (:func:`_pair_cost`, from
    the penetration carried into a new list). Cut by pair count, the chunks of a packing under gravity differ by a
    third in their touching pairs (the column)."""
    n_pairs = penetration.shape[0]
    total = 0.0
    for p in range(n_pairs):
        total += _pair_cost(penetration[p])
    bounds = np.empty(n_chunks + 1, dtype=np.int64)
    bounds[0] = 0
    chunk = 1
    cost = 0.0
    for p in range(n_pairs):
        while chunk < n_chunks and cost >= total * chunk / n_chunks:
            bounds[chunk] = p
            chunk += 1
        cost += _pair_cost(penetration[p])
    while chunk <= n_chunks:
        bounds[chunk] = n_pairs
        chunk += 1
    return bounds


#: Slots of a body's row in the interaction sums (Simulation.interaction_sums): force and torque of the step's
#: contacts and links. What they dissipate and put in goes elsewhere: a pair's slip into its own ledger
#: (``Pairs.friction_dissipation``, added to its bodies' by :func:`add_pair_friction`), a wall contact's straight
#: to its particle, and the shear-kinematics work, which the ledger needs only in total, into each chunk's sum.
FORCE_X, FORCE_Y, FORCE_Z, TORQUE_X, TORQUE_Y, TORQUE_Z = range(6)
SUM_SLOTS = 6


@numba.njit(inline="always", cache=True)
def add_to_row(out, a, fx, fy, fz, tx, ty, tz):
    """Add a force and a torque to body a's row of a layer of the interaction sums, ``out`` its flat view (N * 6,)."""
    out[flat_index(a, SUM_SLOTS, FORCE_X)] += fx
    out[flat_index(a, SUM_SLOTS, FORCE_Y)] += fy
    out[flat_index(a, SUM_SLOTS, FORCE_Z)] += fz
    out[flat_index(a, SUM_SLOTS, TORQUE_X)] += tx
    out[flat_index(a, SUM_SLOTS, TORQUE_Y)] += ty
    out[flat_index(a, SUM_SLOTS, TORQUE_Z)] += tz


#: Interactions (touching pairs, or links) per block of the pair and link kernels: a block is a flat array of rows of
#: this many numbers (row r, column e at ``cell(r, e)``). Its gathered inputs and its results (:data:`BLOCK_ROWS`
#: rows, 22 KiB) stay in the L1 cache between a kernel's three loops. Flat, not 2-D: the law's loop reads some rows of a
#: block and writes others, and LLVM vectorises it only where it can tell the rows apart; 2-D, they lie a run-time
#: row stride apart, which it must check at run time, and whether it then vectorised the loop turned on unrelated
#: code around it (seen here: the link law ran scalar, and the link kernel 2.4x slower, after an edit of the
#: kernel's indexing elsewhere). Flat, they lie a constant 64 numbers apart.
BLOCK_WIDTH = 64


@numba.njit(inline="always", cache=True)
def cell(row, e):
    """Index of row ``row``, column ``e`` (the block's e-th interaction) in a flat block."""
    return flat_index(row, BLOCK_WIDTH, e)

# Rows of a block. The first ones the pair and link blocks share: the relative motion (:func:`gather_relative_motion`),
# a pair's shear history with the normal it was last turned to (:func:`gather_motion`; a link's law reads its own
# history in place, kernels/links.py), and the law's results for the scatter (:func:`store_interaction`,
# :func:`scatter_interaction`): the new normal and shear history, the force on the first body (i of a pair, a of a
# link), n x F, the two torque arms and the shear-kinematics work.
(
    VELOCITY_X, VELOCITY_Y, VELOCITY_Z, SPIN_SUM_X, SPIN_SUM_Y, SPIN_SUM_Z, SPIN_ARM_X, SPIN_ARM_Y, SPIN_ARM_Z,
    HISTORY_X, HISTORY_Y, HISTORY_Z, OLD_NORMAL_X, OLD_NORMAL_Y, OLD_NORMAL_Z,
    NORMAL_X, NORMAL_Y, NORMAL_Z, SHEAR_X, SHEAR_Y, SHEAR_Z, FORCE_ON_FIRST_X, FORCE_ON_FIRST_Y, FORCE_ON_FIRST_Z,
    CROSS_X, CROSS_Y, CROSS_Z, ARM_FIRST, ARM_SECOND, WORK,
) = range(30)
SHARED_ROWS = 30
# Then a pair's own: what the gather loop loads besides (the branch vector, the radii, the law's constants) and
# what the law gives its scatter besides.
(
    BRANCH_X, BRANCH_Y, BRANCH_Z, DISTANCE_SQ, RADIUS_I, RADIUS_J, NORMAL_COEFF, SHEAR_COEFF, TAN_FRICTION,
    OVERLAP, OVERLAP_RATIO, ENERGY, SLIP,
) = range(SHARED_ROWS, SHARED_ROWS + 13)
BLOCK_ROWS = SHARED_ROWS + 13


@numba.njit(inline="always", cache=True)
def load_rows(block, row, e, source, q):
    """Copy row q (3 numbers) of ``source``, the flat view of a (·, 3) array, into column ``e`` of the block's rows
    ``row``, ``row + 1``, ``row + 2``."""
    for d in range(3):
        block[cell(row + d, e)] = source[flat_index(q, 3, d)]


@numba.njit(inline="always", cache=True)
def store_rows(target, q, block, row, e):
    """Copy column ``e`` of the block's rows ``row`` to ``row + 2`` into row q of ``target``, the flat view of a
    (·, 3) array."""
    for d in range(3):
        target[flat_index(q, 3, d)] = block[cell(row + d, e)]


@numba.njit(inline="always", cache=True)
def gather_relative_motion(block, e, velocity, spin, a, b, radius_a, radius_b):
    """Load bodies a and b's relative motion (:func:`laws.relative_motion`: each body's velocity and spin once) into
    column ``e`` of the block's motion rows (``velocity``, ``spin``: flat views, kernels/flat.py); returns ω_b − ω_a
    (a link's bending)."""
    dvx, dvy, dvz, sx, sy, sz, wx, wy, wz, dwx, dwy, dwz = relative_motion(velocity, spin, a, b, radius_a, radius_b)
    block[cell(VELOCITY_X, e)] = dvx
    block[cell(VELOCITY_Y, e)] = dvy
    block[cell(VELOCITY_Z, e)] = dvz
    block[cell(SPIN_SUM_X, e)] = sx
    block[cell(SPIN_SUM_Y, e)] = sy
    block[cell(SPIN_SUM_Z, e)] = sz
    block[cell(SPIN_ARM_X, e)] = wx
    block[cell(SPIN_ARM_Y, e)] = wy
    block[cell(SPIN_ARM_Z, e)] = wz
    return dwx, dwy, dwz


@numba.njit(inline="always", cache=True)
def gather_motion(block, e, velocity, spin, a, b, radius_a, radius_b, shear, last_normal, q):
    """:func:`gather_relative_motion`, and interaction q's shear history and last normal into column ``e`` of the
    block's history rows (a pair: its index is indirect, so the law cannot load them itself)."""
    gather_relative_motion(block, e, velocity, spin, a, b, radius_a, radius_b)
    load_rows(block, HISTORY_X, e, shear, q)
    load_rows(block, OLD_NORMAL_X, e, last_normal, q)


@numba.njit(inline="always", cache=True)
def rotated_shear_and_slip_velocity(block, e, hx, hy, hz, ox, oy, oz, nx, ny, nz, alpha, dt):
    """For column ``e`` of a block: the shear history (hx, hy, hz) carried from the old normal (ox, oy, oz) to the new
    one (ScGeom::precompute: the frame's turn, then its twist by the mean spin), and the tangential velocity the
    spring sees (laws.tangential_velocity, Yade's avoidGranularRatcheting: translation x ``alpha``). Returns
    (rotated history x, y, z, tangential velocity x, y, z, v_b − v_a x, y, z, ω_a + ω_b x, y, z, twist angle)."""
    dvx = block[cell(VELOCITY_X, e)]
    dvy = block[cell(VELOCITY_Y, e)]
    dvz = block[cell(VELOCITY_Z, e)]
    sx = block[cell(SPIN_SUM_X, e)]
    sy = block[cell(SPIN_SUM_Y, e)]
    sz = block[cell(SPIN_SUM_Z, e)]
    twist = 0.5 * dt * (ox * sx + oy * sy + oz * sz)
    rotated_x, rotated_y, rotated_z = rotate_shear(hx, hy, hz, ox, oy, oz, nx, ny, nz, twist)
    # relative velocity of body 2 w.r.t. body 1 at the contact (c1 = R1 n, c2 = -R2 n)
    tx, ty, tz = tangential_velocity(
        dvx, dvy, dvz, block[cell(SPIN_ARM_X, e)], block[cell(SPIN_ARM_Y, e)], block[cell(SPIN_ARM_Z, e)],
        nx, ny, nz, alpha,
    )
    return rotated_x, rotated_y, rotated_z, tx, ty, tz, dvx, dvy, dvz, sx, sy, sz, twist


@numba.njit(inline="always", cache=True)
def store_interaction(block, e, nx, ny, nz, fsx, fsy, fsz, normal_force, arm_first, arm_second, work):
    """Put an interaction's results into column ``e`` of the block's shared rows: the normal, the new shear force
    (the history), the force on the first body -(F_n n + F_s), n x F (the torque on either body is its arm
    R - u_n/2 times this, Yade's sphericalBodies), the two arms and the shear-kinematics work."""
    fx = -(normal_force * nx + fsx)
    fy = -(normal_force * ny + fsy)
    fz = -(normal_force * nz + fsz)
    block[cell(NORMAL_X, e)] = nx
    block[cell(NORMAL_Y, e)] = ny
    block[cell(NORMAL_Z, e)] = nz
    block[cell(SHEAR_X, e)] = fsx
    block[cell(SHEAR_Y, e)] = fsy
    block[cell(SHEAR_Z, e)] = fsz
    block[cell(FORCE_ON_FIRST_X, e)] = fx
    block[cell(FORCE_ON_FIRST_Y, e)] = fy
    block[cell(FORCE_ON_FIRST_Z, e)] = fz
    block[cell(CROSS_X, e)] = ny * fz - nz * fy
    block[cell(CROSS_Y, e)] = nz * fx - nx * fz
    block[cell(CROSS_Z, e)] = nx * fy - ny * fx
    block[cell(ARM_FIRST, e)] = arm_first
    block[cell(ARM_SECOND, e)] = arm_second
    block[cell(WORK, e)] = work


@numba.njit(inline="always", cache=True)
def scatter_interaction(block, e, a, b, out, with_moment, mx, my, mz):
    """Add the force and torques of column ``e`` of a block to bodies a's and b's rows of the layer ``out`` (a flat
    view, kernels/flat.py); returns its shear-kinematics work, for the chunk's total. ``with_moment`` (a constant): a
    foil link, whose bending moment (mx, my, mz) is taken from a's torque and added to b's."""
    fx = block[cell(FORCE_ON_FIRST_X, e)]
    fy = block[cell(FORCE_ON_FIRST_Y, e)]
    fz = block[cell(FORCE_ON_FIRST_Z, e)]
    cx = block[cell(CROSS_X, e)]
    cy = block[cell(CROSS_Y, e)]
    cz = block[cell(CROSS_Z, e)]
    arm_a = block[cell(ARM_FIRST, e)]
    arm_b = block[cell(ARM_SECOND, e)]
    if with_moment:
        add_to_row(out, a, fx, fy, fz, arm_a * cx - mx, arm_a * cy - my, arm_a * cz - mz)
        add_to_row(out, b, -fx, -fy, -fz, arm_b * cx + mx, arm_b * cy + my, arm_b * cz + mz)
    else:
        add_to_row(out, a, fx, fy, fz, arm_a * cx, arm_a * cy, arm_a * cz)
        add_to_row(out, b, -fx, -fy, -fz, arm_b * cx, arm_b * cy, arm_b * cz)
    return block[cell(WORK, e)]


@numba.njit(inline="always", cache=True)
def _gather_touching(
    friction, position, velocity, spin, radius, owner, other, normal_coefficient, shear_coefficient, tan_friction,
    shear, last_normal, penetration, elastic, near, k, hi, block, listed,
):
    """Load the touching pairs among ``near[k:hi]`` (pair indices, :func:`make_near_pairs`; until ``hi`` or a full
    block) into ``block``'s input rows and their indices into ``listed``; a pair that just separated loses its history
    here. ``position``, ``velocity``, ``spin``, ``shear`` and ``last_normal`` are flat views (kernels/flat.py).
    Returns (pairs in the block, the next entry of ``near`` to look at)."""
    n = 0
    while k < hi and n < BLOCK_WIDTH:
        # unsigned pair and body indices: no fix-up for negative indices at every access (kernels/flat.py)
        p = np.uint64(near[k])
        i = np.uint64(owner[p])
        j = np.uint64(other[p])
        dx = position[flat_index(j, 3, 0)] - position[flat_index(i, 3, 0)]
        dy = position[flat_index(j, 3, 1)] - position[flat_index(i, 3, 1)]
        dz = position[flat_index(j, 3, 2)] - position[flat_index(i, 3, 2)]
        ri = radius[i]
        rj = radius[j]
        touch = ri + rj
        dist_sq = dx * dx + dy * dy + dz * dz
        if dist_sq >= touch * touch:
            # most listed pairs do not touch: no write unless the pair just separated
            if penetration[p] > 0.0:
                # Yade erases a separated interaction: its shear history is gone.
                penetration[p] = -1.0
                shear[flat_index(p, 3, 0)] = 0.0
                shear[flat_index(p, 3, 1)] = 0.0
                shear[flat_index(p, 3, 2)] = 0.0
                elastic[p] = 0.0
            k += 1
            continue
        listed[n] = p
        block[cell(BRANCH_X, n)] = dx
        block[cell(BRANCH_Y, n)] = dy
        block[cell(BRANCH_Z, n)] = dz
        block[cell(DISTANCE_SQ, n)] = dist_sq
        block[cell(RADIUS_I, n)] = ri
        block[cell(RADIUS_J, n)] = rj
        block[cell(NORMAL_COEFF, n)] = normal_coefficient[p]
        block[cell(SHEAR_COEFF, n)] = shear_coefficient[p]
        block[cell(TAN_FRICTION, n)] = tan_friction[p]
        if friction:
            gather_motion(block, n, velocity, spin, i, j, ri, rj, shear, last_normal, p)
        n += 1
        k += 1
    return n, k


@numba.njit(inline="always", cache=True)
def _pair_law(hertz_mindlin, friction, block, n, dt):
    """The contact law for the ``n`` touching pairs of ``block``, from its input rows to its result rows. No
    indirect access and no loop-carried value, so LLVM runs it on vectors of pairs (AVX2: four at a time, AVX-512:
    eight), the block being flat (:data:`BLOCK_WIDTH`)."""
    for e in range(n):
        dist = math.sqrt(block[cell(DISTANCE_SQ, e)])
        inv_dist = 1.0 / dist
        nx = block[cell(BRANCH_X, e)] * inv_dist
        ny = block[cell(BRANCH_Y, e)] * inv_dist
        nz = block[cell(BRANCH_Z, e)] * inv_dist
        ri = block[cell(RADIUS_I, e)]
        rj = block[cell(RADIUS_J, e)]
        touch = ri + rj
        un = touch - dist
        alpha = touch * inv_dist
        rotated_x = 0.0
        rotated_y = 0.0
        rotated_z = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        dvx = dvy = dvz = sx = sy = sz = 0.0
        if friction:
            rotated_x, rotated_y, rotated_z, tx, ty, tz, dvx, dvy, dvz, sx, sy, sz, _ = rotated_shear_and_slip_velocity(
                block, e, block[cell(HISTORY_X, e)], block[cell(HISTORY_Y, e)], block[cell(HISTORY_Z, e)],
                block[cell(OLD_NORMAL_X, e)], block[cell(OLD_NORMAL_Y, e)], block[cell(OLD_NORMAL_Z, e)],
                nx, ny, nz, alpha, dt,
            )
        normal_force, fsx, fsy, fsz, slip, energy = contact_force(
            hertz_mindlin, friction, un,
            block[cell(NORMAL_COEFF, e)], block[cell(SHEAR_COEFF, e)], block[cell(TAN_FRICTION, e)],
            rotated_x, rotated_y, rotated_z, tx, ty, tz, dt,
        )
        work = 0.0
        if friction:
            work = shear_kinematics_work(
                alpha, un, dvx, dvy, dvz, sx, sy, sz, nx, ny, nz,
                rotated_x, rotated_y, rotated_z, fsx, fsy, fsz, dt,
            )
        store_interaction(block, e, nx, ny, nz, fsx, fsy, fsz, normal_force, ri - 0.5 * un, rj - 0.5 * un, work)
        block[cell(OVERLAP, e)] = un
        block[cell(OVERLAP_RATIO, e)] = un / min(ri, rj)
        block[cell(ENERGY, e)] = energy
        block[cell(SLIP, e)] = slip


@numba.njit(inline="always", cache=True)
def _scatter(
    block, n, listed, owner, other, penetration, shear, last_normal, elastic, pair_friction, out, store_energy,
    largest, work,
):
    """Write the block's pairs' history, add their slip to their own ledger ``pair_friction`` and their forces and
    torques to both bodies' rows of the layer ``out``, in pair order (``shear``, ``last_normal`` and ``out`` flat
    views, kernels/flat.py). Returns the larger of ``largest`` and the block's largest overlap ratio, and ``work``
    plus the block's shear-kinematics work."""
    for e in range(n):
        q = np.uint64(listed[e])
        i = np.uint64(owner[q])
        j = np.uint64(other[q])
        penetration[q] = block[cell(OVERLAP, e)]
        largest = max(largest, block[cell(OVERLAP_RATIO, e)])
        if store_energy:
            elastic[q] = block[cell(ENERGY, e)]
        store_rows(shear, q, block, SHEAR_X, e)
        store_rows(last_normal, q, block, NORMAL_X, e)
        pair_friction[q] += block[cell(SLIP, e)]
        work += scatter_interaction(block, e, i, j, out, False, 0.0, 0.0, 0.0)
    return largest, work


@functools.lru_cache(maxsize=None)
def make_pair_chunk(friction: bool, hertz_mindlin: bool):
    """Return ``pair_chunk(bodies, pairs, near, out, lo, hi, dt, store_energy) -> (largest overlap ratio,
    shear-kinematics work [J])`` for the given effects (EffectSet fields), compiled on its own: the interaction pass
    (kernels/interactions.py) calls it for each chunk.

    The pairs ``near[lo:hi]`` (one chunk's near pairs, :func:`make_near_pairs`: every pair of the chunk that can
    touch in this step, in list order): each touching pair's force and torque are added to both bodies' rows of the
    layer ``out``, a flat view (N * 6,) (kernels/flat.py; Newton's third law: one evaluation per pair), its slip to
    its own ledger ``pairs.friction_dissipation``, its history (shear force, normal) and u_n written, and its stored
    energy when ``store_energy`` (a state function, read only between calls: the time loop asks for it on a call's
    last step).
    Returns the chunk's largest overlap ratio u_n / min(r_i, r_j) and its pairs' shear-kinematics work, summed in
    pair order.

    The chunk runs in blocks of up to :data:`BLOCK_WIDTH` touching pairs: a scalar loop gathers their inputs (the
    indirect loads), the law runs on them as vectors, and a scalar loop scatters the results (the indirect adds),
    in pair order as before, so the forces, torques and histories are bit for bit those of a single loop (the
    stored energy and the shear-kinematics work may differ in the last bit: LLVM fuses their products otherwise).
    In a single loop the gathers and scatters keep LLVM from vectorising the law. Measured on the settled column,
    one thread, the kernel alone (best of 15 interleaved windows): one loop 946 us, blocks 732 us, of which the
    gather 408, the law 143 and the scatter 181. In the column's whole step the gain does not show (side by side
    with the single loop, 16 rounds: 1.02×): its gathers and scatters are bound by memory latency. On the Table-1
    drive the pairs are 1.15× faster alone. A branch-free gather (every pair's geometry stored, the count advanced
    by the touch test) was slower: 1051 us.
    """
    FRICTION = friction
    HERTZ_MINDLIN = hertz_mindlin

    def pair_chunk(bodies, pairs, near, out, lo, hi, dt, store_energy):
        position = bodies.position.reshape(-1)
        velocity = bodies.velocity.reshape(-1)
        spin = bodies.angular_velocity.reshape(-1)
        radius = bodies.radius
        owner = pairs.owner
        other = pairs.other
        normal_coefficient = pairs.normal_coefficient
        shear_coefficient = pairs.shear_coefficient
        tan_friction = pairs.tan_friction
        shear = pairs.shear_force.reshape(-1)
        last_normal = pairs.normal.reshape(-1)
        penetration = pairs.penetration
        elastic = pairs.elastic_energy
        pair_friction = pairs.friction_dissipation
        chunk_max = 0.0
        chunk_work = 0.0
        block = np.empty(BLOCK_ROWS * BLOCK_WIDTH)
        listed = np.empty(BLOCK_WIDTH, dtype=np.int64)
        k = lo
        while k < hi:
            n, k = _gather_touching(
                FRICTION, position, velocity, spin, radius, owner, other, normal_coefficient, shear_coefficient,
                tan_friction, shear, last_normal, penetration, elastic, near, k, hi, block, listed,
            )
            _pair_law(HERTZ_MINDLIN, FRICTION, block, n, dt)
            chunk_max, chunk_work = _scatter(
                block, n, listed, owner, other, penetration, shear, last_normal, elastic, pair_friction, out,
                store_energy, chunk_max, chunk_work,
            )
        return chunk_max, chunk_work

    return compile_variant(pair_chunk, False, friction=friction, hertz_mindlin=hertz_mindlin)


@numba.njit(cache=True)
def add_pair_friction(owner, other, pair_friction, body_friction):
    """Add each pair's slip dissipation (``pair_friction`` (P,) J) to its two bodies' (``body_friction`` (N,) J),
    half each, in pair order. The simulation books the pairs' slip to the bodies this way before each rebuild of the
    list (so the same sums in the same order, however the steps are cut into calls), and adds it to a copy where a
    per-body figure is read (``Simulation.friction_dissipation_per_body``)."""
    for p in range(pair_friction.shape[0]):
        dissipated = pair_friction[p]
        if dissipated != 0.0:
            half = 0.5 * dissipated
            body_friction[owner[p]] += half
            body_friction[other[p]] += half


#: Smallest margin of the near pairs, as a fraction of the Verlet skin (see :func:`make_near_pairs`): the margin of a
#: call's first gathering, and the floor of the later ones.
NEAR_MARGIN_FLOOR = 0.01

#: The margin of each later gathering is what the bodies, at the speed they had since the one before, would use up in
#: this many steps (at most the skin): a slow packing gets a thin margin, so few pairs that do not touch, and a fast
#: one a wide margin, so few gatherings. Measured on the bench column (its fastest granule moves about 1e-9 m a step)
#: and the Table-1 drive (4e-8 m): a fixed margin of 0.02 skin gave 1.11x and 0.96x (one thread, side by side with
#: the whole list), 0.1 skin 1.03x and 1.02x.
NEAR_GATHER_STEPS = 50

#: The near pairs are gathered anew once the bodies may have closed this fraction of the margin (a margin against
#: rounding: a gap computed at the gathering is left positive by the bound).
NEAR_MARGIN_USED = 0.9


@functools.lru_cache(maxsize=None)
def make_near_pairs(parallel: bool):
    """Return ``near_pairs(bodies, pairs, near, near_end, margin)``: for each chunk ``c`` of the pair list, the
    indices of its pairs that touch or hold a history (u_n > 0 at their last evaluation) or whose gap is below
    ``margin`` [m] now, in list order, into ``near[chunk_start[c]:near_end[c]]`` (``near`` (P,) int64, ``near_end``
    (chunks,) int64).

    Why: a Verlet list holds every pair within the skin, and in a dense packing most of them do not touch: the
    bench column lists 28 468 pairs of which 12 000 touch, and its pair kernel took 640-681 us a step over the list
    against 409-411 us over the touching pairs alone (session 15). Between gatherings the bodies move by at
    most the sum over steps of the largest speed times dt (the time loop keeps it); while twice that stays below
    the margin, a pair left out cannot close its gap, so the pair kernel over the near pairs adds the same forces in
    the same order as over the whole list: the results are the same to the last bit.
    """

    def near_pairs(bodies, pairs, near, near_end, margin):
        position = bodies.position.reshape(-1)
        radius = bodies.radius
        owner = pairs.owner
        other = pairs.other
        penetration = pairs.penetration
        chunk_start = pairs.chunk_start
        for chunk in numba.prange(near_end.shape[0]):
            k = chunk_start[chunk]
            for p in range(chunk_start[chunk], chunk_start[chunk + 1]):
                i = np.uint64(owner[p])
                j = np.uint64(other[p])
                dx = position[flat_index(j, 3, 0)] - position[flat_index(i, 3, 0)]
                dy = position[flat_index(j, 3, 1)] - position[flat_index(i, 3, 1)]
                dz = position[flat_index(j, 3, 2)] - position[flat_index(i, 3, 2)]
                reach = radius[i] + radius[j] + margin
                # no branch: about half the pairs are near, in no order a predictor learns
                near[k] = p
                k += (dx * dx + dy * dy + dz * dz < reach * reach) | (penetration[p] > 0.0)
            near_end[chunk] = k

    return compile_variant(near_pairs, parallel)

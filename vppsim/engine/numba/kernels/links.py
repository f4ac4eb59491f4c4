"""Foil links: bonded neighbours of the envelope net (Yade CohFrictPhys-like, unbreakable).

Normal force k_n (L0 - d), with k_n·α when the link is shorter than its rest length 2 r_kf (Eq 6); shear
force updated incrementally like a contact but never capped; optional bending springs k_r.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from vppsim.engine.numba.compile import compile_variant
from vppsim.engine.numba.kernels.contacts import (
    BLOCK_WIDTH,
    FORCE_ON_FIRST_X,
    SHARED_ROWS,
    SHEAR_X,
    SHEAR_Y,
    SHEAR_Z,
    cell,
    gather_relative_motion,
    rotated_shear_and_slip_velocity,
    scatter_interaction,
    store_interaction,
    store_rows,
)
from vppsim.engine.numba.kernels.flat import flat_index
from vppsim.engine.numba.laws import rotate_shear, shear_kinematics_work


# Rows of a block: the rows it shares with the pair blocks (kernels/contacts.py: relative motion, the law's
# results), then a link's own inputs and results. A link's history (shear force, normal, bending moment) and rest
# length are not in the block: links ``lo + e`` lie one after another, so the law reads and writes them in their
# own arrays, as vectors (a pair's index is indirect, so its gather loads them).
(
    BRANCH_X, BRANCH_Y, BRANCH_Z, RADIUS_A, RADIUS_B, SPIN_DIFF_X, SPIN_DIFF_Y, SPIN_DIFF_Z,
    MOMENT_X, MOMENT_Y, MOMENT_Z, STIFFNESS, OVERLAP,
) = range(SHARED_ROWS, SHARED_ROWS + 13)
BLOCK_ROWS = SHARED_ROWS + 13


@numba.njit(inline="always", cache=True)
def _gather_links(bending, position, velocity, spin, radius, first, second, lo, n, block):
    """Load links ``lo:lo+n``'s geometry and relative motion into ``block``'s input rows (the (·, 3) arrays as flat
    views, kernels/flat.py)."""
    for e in range(n):
        # unsigned link and body indices: Numba then indexes without its fix-up for negative indices (a shift, a mask
        # and an add per access; measured in the links' former two-pass kernel: 51 -> 47 ns a link, best of 41 windows)
        q = np.uint64(lo + e)
        a = np.uint64(first[q])
        b = np.uint64(second[q])
        ra = radius[a]
        rb = radius[b]
        block[cell(BRANCH_X, e)] = position[flat_index(b, 3, 0)] - position[flat_index(a, 3, 0)]
        block[cell(BRANCH_Y, e)] = position[flat_index(b, 3, 1)] - position[flat_index(a, 3, 1)]
        block[cell(BRANCH_Z, e)] = position[flat_index(b, 3, 2)] - position[flat_index(a, 3, 2)]
        block[cell(RADIUS_A, e)] = ra
        block[cell(RADIUS_B, e)] = rb
        dwx, dwy, dwz = gather_relative_motion(block, e, velocity, spin, a, b, ra, rb)
        if bending:
            block[cell(SPIN_DIFF_X, e)] = dwx
            block[cell(SPIN_DIFF_Y, e)] = dwy
            block[cell(SPIN_DIFF_Z, e)] = dwz


@numba.njit(inline="always", cache=True)
def _link_law(bending, block, n, lo, rest, shear, moment, last_normal, dt, kn_tension, kn_compression, ks, kr):
    """The link law for links ``lo:lo+n``, from ``block``'s input rows to its result rows; each link's history (the
    flat views ``shear``, ``moment``, ``last_normal``) read and written in place. Vectorised by LLVM like the pair
    law (no indirect access, no loop-carried value)."""
    for e in range(n):
        q = np.uint64(lo + e)
        dx = block[cell(BRANCH_X, e)]
        dy = block[cell(BRANCH_Y, e)]
        dz = block[cell(BRANCH_Z, e)]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        inv_dist = 1.0 / dist
        nx = dx * inv_dist
        ny = dy * inv_dist
        nz = dz * inv_dist
        ra = block[cell(RADIUS_A, e)]
        rb = block[cell(RADIUS_B, e)]
        alpha = (ra + rb) * inv_dist
        un = rest[q] - dist
        kn = kn_compression if un > 0.0 else kn_tension
        normal_force = kn * un
        ox = last_normal[flat_index(q, 3, 0)]
        oy = last_normal[flat_index(q, 3, 1)]
        oz = last_normal[flat_index(q, 3, 2)]
        if ox == 0.0 and oy == 0.0 and oz == 0.0:
            ox = nx
            oy = ny
            oz = nz
        rotated_x, rotated_y, rotated_z, tx, ty, tz, dvx, dvy, dvz, sx, sy, sz, twist = rotated_shear_and_slip_velocity(
            block, e, shear[flat_index(q, 3, 0)], shear[flat_index(q, 3, 1)], shear[flat_index(q, 3, 2)],
            ox, oy, oz, nx, ny, nz, alpha, dt,
        )
        fsx = rotated_x - ks * tx * dt
        fsy = rotated_y - ks * ty * dt
        fsz = rotated_z - ks * tz * dt
        # the contact point sits half the geometric overlap inside each radius (outside for a stretched link)
        geometric_overlap = ra + rb - dist
        work = shear_kinematics_work(
            alpha, geometric_overlap, dvx, dvy, dvz, sx, sy, sz, nx, ny, nz,
            rotated_x, rotated_y, rotated_z, fsx, fsy, fsz, dt,
        )
        store_interaction(
            block, e, nx, ny, nz, fsx, fsy, fsz, normal_force, ra - 0.5 * geometric_overlap,
            rb - 0.5 * geometric_overlap, work,
        )
        shear[flat_index(q, 3, 0)] = fsx
        shear[flat_index(q, 3, 1)] = fsy
        shear[flat_index(q, 3, 2)] = fsz
        last_normal[flat_index(q, 3, 0)] = nx
        last_normal[flat_index(q, 3, 1)] = ny
        last_normal[flat_index(q, 3, 2)] = nz
        block[cell(STIFFNESS, e)] = kn
        block[cell(OVERLAP, e)] = un
        if bending:
            # incremental bending moment from the tangential relative spin, carried with the frame
            mx, my, mz = rotate_shear(
                moment[flat_index(q, 3, 0)], moment[flat_index(q, 3, 1)], moment[flat_index(q, 3, 2)],
                ox, oy, oz, nx, ny, nz, twist,
            )
            dwx = block[cell(SPIN_DIFF_X, e)]
            dwy = block[cell(SPIN_DIFF_Y, e)]
            dwz = block[cell(SPIN_DIFF_Z, e)]
            wn = dwx * nx + dwy * ny + dwz * nz
            mx -= kr * (dwx - wn * nx) * dt
            my -= kr * (dwy - wn * ny) * dt
            mz -= kr * (dwz - wn * nz) * dt
            moment[flat_index(q, 3, 0)] = mx
            moment[flat_index(q, 3, 1)] = my
            moment[flat_index(q, 3, 2)] = mz
            block[cell(MOMENT_X, e)] = mx
            block[cell(MOMENT_Y, e)] = my
            block[cell(MOMENT_Z, e)] = mz


@functools.lru_cache(maxsize=None)
def make_link_chunk(foil_bending: bool):
    """Return ``link_chunk(bodies, links, params, out, lo, hi, store_outputs) -> shear-kinematics work [J]`` for the
    given effect (the EffectSet field), compiled on its own: the interaction pass (kernels/interactions.py) calls it
    for each chunk.

    Links ``lo:hi``: each link's force and torque are added to both particles' rows of the layer ``out`` (its flat
    view (N * 6,), kernels/flat.py), its shear-kinematics work to the chunk's total (summed in link order, returned),
    and the link's own history written; its outputs (force on the first particle, stored energy) when
    ``store_outputs`` (read only between calls: the time loop asks for them on a call's last step). The chunk runs
    in blocks of ``contacts.BLOCK_WIDTH`` links: gathered, computed as vectors, scattered (the pair chunks' scheme).
    """
    FOIL_BENDING = foil_bending

    def link_chunk(bodies, links, params, out, lo, hi, store_outputs):
        position = bodies.position.reshape(-1)
        velocity = bodies.velocity.reshape(-1)
        spin = bodies.angular_velocity.reshape(-1)
        radius = bodies.radius
        first = links.first
        second = links.second
        rest = links.rest_length
        shear = links.shear_force.reshape(-1)
        moment = links.bending_moment.reshape(-1)
        last_normal = links.normal.reshape(-1)
        force_out = links.force_on_first.reshape(-1)
        elastic = links.elastic_energy
        dt = params.time_step
        kn_tension = params.link_normal_stiffness
        kn_compression = params.link_normal_stiffness * params.link_compression_factor  # Eq 6
        ks = params.link_shear_stiffness
        half_compliance = 0.5 / ks if ks > 0.0 else 0.0  # a scene without foil links has k_s = 0
        kr = params.link_bending_stiffness
        block = np.empty(BLOCK_ROWS * BLOCK_WIDTH)
        chunk_work = 0.0
        for start in range(lo, hi, BLOCK_WIDTH):
            n = min(BLOCK_WIDTH, hi - start)
            _gather_links(FOIL_BENDING, position, velocity, spin, radius, first, second, start, n, block)
            _link_law(
                FOIL_BENDING, block, n, start, rest, shear, moment, last_normal, dt, kn_tension, kn_compression, ks, kr
            )
            for e in range(n):
                q = np.uint64(start + e)
                a = np.uint64(first[q])
                b = np.uint64(second[q])
                mx = 0.0
                my = 0.0
                mz = 0.0
                if FOIL_BENDING:
                    mx = block[cell(MOMENT_X, e)]
                    my = block[cell(MOMENT_Y, e)]
                    mz = block[cell(MOMENT_Z, e)]
                chunk_work += scatter_interaction(block, e, a, b, out, True, mx, my, mz)
                if store_outputs:
                    store_rows(force_out, q, block, FORCE_ON_FIRST_X, e)
                    kn = block[cell(STIFFNESS, e)]
                    un = block[cell(OVERLAP, e)]
                    fsx = block[cell(SHEAR_X, e)]
                    fsy = block[cell(SHEAR_Y, e)]
                    fsz = block[cell(SHEAR_Z, e)]
                    energy = 0.5 * kn * un * un + half_compliance * (fsx * fsx + fsy * fsy + fsz * fsz)
                    if FOIL_BENDING:
                        energy += 0.5 * (mx * mx + my * my + mz * mz) / kr
                    elastic[q] = energy
        return chunk_work

    return compile_variant(link_chunk, False, foil_bending=foil_bending)

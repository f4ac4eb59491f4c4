"""Sphere-sphere contacts over the half neighbour list: Yade's linear Cundall-Strack law or Hertz-Mindlin."""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from vppsim.engine.numba.compile import compile_variant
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


@numba.njit(cache=True)
def balanced_chunks(penetration, n_chunks):
    """Bounds (n_chunks+1,) of ``n_chunks`` runs of consecutive pairs of about equal cost, the touching pairs
    (``penetration`` > 0, as carried into a new list) counted 1 and the others :data:`NON_TOUCHING_COST`. Cut by
    pair count, the chunks of a packing under gravity differ by a third in their touching pairs (the column)."""
    n_pairs = penetration.shape[0]
    total = 0.0
    for p in range(n_pairs):
        total += 1.0 if penetration[p] > 0.0 else NON_TOUCHING_COST
    bounds = np.empty(n_chunks + 1, dtype=np.int64)
    bounds[0] = 0
    chunk = 1
    cost = 0.0
    for p in range(n_pairs):
        while chunk < n_chunks and cost >= total * chunk / n_chunks:
            bounds[chunk] = p
            chunk += 1
        cost += 1.0 if penetration[p] > 0.0 else NON_TOUCHING_COST
    while chunk <= n_chunks:
        bounds[chunk] = n_pairs
        chunk += 1
    return bounds


#: Slots of a body's row in the interaction sums (Simulation.interaction_sums): force, torque, friction dissipation
#: and shear-kinematics work of the step's contacts, each body's share.
FORCE_X, FORCE_Y, FORCE_Z, TORQUE_X, TORQUE_Y, TORQUE_Z, SLIP, KINEMATICS = range(8)
SUM_SLOTS = 8


@numba.njit(inline="always", cache=True)
def add_to_row(out, a, fx, fy, fz, tx, ty, tz, slip, work):
    """Add a force, a torque, a slip dissipation and a shear-kinematics work to body a's row of a layer ``out``
    (N, 8) of the interaction sums."""
    out[a, FORCE_X] += fx
    out[a, FORCE_Y] += fy
    out[a, FORCE_Z] += fz
    out[a, TORQUE_X] += tx
    out[a, TORQUE_Y] += ty
    out[a, TORQUE_Z] += tz
    out[a, SLIP] += slip
    out[a, KINEMATICS] += work


@functools.lru_cache(maxsize=None)
def make_pair_kernel(friction: bool, hertz_mindlin: bool, parallel: bool = True):
    """Return ``pair_forces(bodies, pairs, sums, dt, store_energy) -> max overlap ratio`` for the given effects
    (EffectSet fields).

    The pairs are cut into ``sums.shape[0]`` chunks of consecutive pairs, one per thread, at ``pairs.chunk_start``
    (:func:`balanced_chunks`, fixed between list builds). A chunk adds
    each touching pair's force, torque, slip and shear-kinematics work to both bodies' rows in its own layer
    ``sums[chunk]`` (Newton's third law: one evaluation per pair, no gather); the body kernel adds the layers
    in chunk order. Writes never race and every sum has a fixed order, so a thread count gives one result.
    Per pair only the history (shear force, normal) and u_n are written, and the stored energy when
    ``store_energy`` (a state function, read only between calls: the time loop asks for it on a call's last step).
    """
    FRICTION = friction
    HERTZ_MINDLIN = hertz_mindlin

    def pair_forces(bodies, pairs, sums, dt, store_energy):
        position = bodies.position
        velocity = bodies.velocity
        spin = bodies.angular_velocity
        radius = bodies.radius
        owner = pairs.owner
        other = pairs.other
        normal_coefficient = pairs.normal_coefficient
        shear_coefficient = pairs.shear_coefficient
        tan_friction = pairs.tan_friction
        shear = pairs.shear_force
        last_normal = pairs.normal
        penetration = pairs.penetration
        elastic = pairs.elastic_energy
        chunk_start = pairs.chunk_start
        n_chunks = sums.shape[0]
        max_overlap = 0.0
        for chunk in numba.prange(n_chunks):
            out = sums[chunk]
            chunk_max = 0.0
            for p in range(chunk_start[chunk], chunk_start[chunk + 1]):
                # unsigned body indices: no fix-up for negative indices at every access (see the link kernel)
                i = np.uint64(owner[p])
                j = np.uint64(other[p])
                dx = position[j, 0] - position[i, 0]
                dy = position[j, 1] - position[i, 1]
                dz = position[j, 2] - position[i, 2]
                ri = radius[i]
                rj = radius[j]
                touch = ri + rj
                dist_sq = dx * dx + dy * dy + dz * dz
                if dist_sq >= touch * touch:
                    # most listed pairs do not touch: no square root, and no write unless the pair just separated
                    if penetration[p] > 0.0:
                        # Yade erases a separated interaction: its shear history is gone.
                        penetration[p] = -1.0
                        shear[p, 0] = 0.0
                        shear[p, 1] = 0.0
                        shear[p, 2] = 0.0
                        elastic[p] = 0.0
                    continue
                dist = math.sqrt(dist_sq)
                inv_dist = 1.0 / dist
                nx = dx * inv_dist
                ny = dy * inv_dist
                nz = dz * inv_dist
                un = touch - dist
                penetration[p] = un
                chunk_max = max(chunk_max, un / min(ri, rj))
                rotated_x = 0.0
                rotated_y = 0.0
                rotated_z = 0.0
                tx = 0.0
                ty = 0.0
                tz = 0.0
                alpha = touch * inv_dist
                dvx = dvy = dvz = sx = sy = sz = 0.0
                if FRICTION:
                    dvx, dvy, dvz, sx, sy, sz, wx, wy, wz, _, _, _ = relative_motion(velocity, spin, i, j, ri, rj)
                    # ScGeom::precompute: rotate the history with the frame (Yade)
                    ox = last_normal[p, 0]
                    oy = last_normal[p, 1]
                    oz = last_normal[p, 2]
                    twist = 0.5 * dt * (ox * sx + oy * sy + oz * sz)
                    rotated_x, rotated_y, rotated_z = rotate_shear(
                        shear[p, 0], shear[p, 1], shear[p, 2], ox, oy, oz, nx, ny, nz, twist
                    )
                    # relative velocity of body 2 w.r.t. body 1 at the contact (c1 = R1 n, c2 = -R2 n)
                    # Yade's avoidGranularRatcheting (on by default): translation scaled by (R1+R2)/(R1+R2-u_n)
                    tx, ty, tz = tangential_velocity(dvx, dvy, dvz, wx, wy, wz, nx, ny, nz, alpha)
                normal_force, fsx, fsy, fsz, slip, energy = contact_force(
                    HERTZ_MINDLIN, FRICTION, un, normal_coefficient[p], shear_coefficient[p], tan_friction[p],
                    rotated_x, rotated_y, rotated_z, tx, ty, tz, dt,
                )
                shear[p, 0] = fsx
                shear[p, 1] = fsy
                shear[p, 2] = fsz
                last_normal[p, 0] = nx
                last_normal[p, 1] = ny
                last_normal[p, 2] = nz
                if store_energy:
                    elastic[p] = energy
                fx = -(normal_force * nx + fsx)
                fy = -(normal_force * ny + fsy)
                fz = -(normal_force * nz + fsz)
                # n x F; the torque on either body is its arm R - u_n/2 times this (Yade's sphericalBodies)
                cx = ny * fz - nz * fy
                cy = nz * fx - nx * fz
                cz = nx * fy - ny * fx
                arm_i = ri - 0.5 * un
                arm_j = rj - 0.5 * un
                work_each = 0.0
                if FRICTION:
                    work_each = 0.5 * shear_kinematics_work(
                        alpha, un, dvx, dvy, dvz, sx, sy, sz, nx, ny, nz,
                        rotated_x, rotated_y, rotated_z, fsx, fsy, fsz, dt,
                    )
                slip_each = 0.5 * slip
                add_to_row(out, i, fx, fy, fz, arm_i * cx, arm_i * cy, arm_i * cz, slip_each, work_each)
                add_to_row(out, j, -fx, -fy, -fz, arm_j * cx, arm_j * cy, arm_j * cz, slip_each, work_each)
            max_overlap = max(max_overlap, chunk_max)
        return max_overlap

    return compile_variant(pair_forces, parallel, friction=friction, hertz_mindlin=hertz_mindlin)

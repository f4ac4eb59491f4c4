"""Per-particle kernel: the sum of all interaction forces and Yade's leapfrog integration.

The pair, link and wall kernels add each interaction once to its bodies, in per-chunk layers of the interaction
sums (one chunk per thread, fixed bounds: no write races); here each particle adds its rows of the layers in chunk
order. Every sum thus has a fixed order, so results do not depend on scheduling.
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from vppsim.engine.numba.compile import compile_variant
from vppsim.engine.numba.kernels.contacts import (
    FORCE_X,
    FORCE_Y,
    FORCE_Z,
    SUM_SLOTS,
    TORQUE_X,
    TORQUE_Y,
    TORQUE_Z,
)
from vppsim.engine.numba.kernels.flat import flat_index

FREE = 0
FIXED = 1
DRIVEN = 2


@numba.njit(inline="always", cache=True)
def _damp(acceleration, velocity, dt, damped_down, damped_up):
    """Yade's Cundall local damping of one component: a (1 - λ sign(a (v + a dt/2))), with the two factors 1 - λ
    (``damped_down``) and 1 + λ (``damped_up``) computed once per call of the pass.

    The factor selected, not computed from the sign: the same value to the last bit (λ·1, λ·(-1) and λ·0 are exact,
    so 1 - λ·sign is 1 - λ, 1 + λ or 1; a NaN product selects 1, as its sign 0 did), one multiplication a component
    instead of three operations on the critical path. Branch-free: the sign of the product is random from component
    to component, so branches on it mispredict. Measured on the bench column, the body pass in its steps (the
    interaction pass before each; this and the sign's form alternated on one state, 20 rounds of 100 steps):
    168 -> 153 µs on one thread (1.09x, quartiles 1.09-1.10), 101 -> 92 µs on two (1.08x)."""
    product = acceleration * (velocity + 0.5 * dt * acceleration)
    # two selects, each its own statement: nested, Numba's if-else made branches (vucomisd and jumps, seen in the asm)
    factor = damped_down if product > 0.0 else 1.0
    factor = damped_up if product < 0.0 else factor
    return acceleration * factor


@functools.lru_cache(maxsize=None)
def make_body_kernel(
    granular_contact: bool,
    foil_links: bool,
    pressure: bool,
    plane_walls: bool,
    cylinder_wall: bool,
    fill_tube: bool,
    gravity: bool,
    local_damping: bool,
    drive: bool,
    parallel: bool = True,
):
    """Return ``advance_bodies(bodies, sums, centres, params, gravity_z, drive_velocity, store_outputs) -> (largest
    squared displacement since the last neighbour-list build, largest squared speed of a free body)`` for the given
    effects (each flag is the EffectSet field of that name; the speed is computed with granular contact only, for
    the near pairs of contacts.make_near_pairs, else 0).

    ``sums`` (chunks, N, 6) holds what the pair, link and wall kernels added per chunk (kernels/contacts.py); each
    body adds its rows in chunk order and clears them. Each body's force and torque are read only between calls
    and written when ``store_outputs`` (the time loop asks on a call's last step).
    """
    # a scene with none of these has no interaction sums to add
    INTERACTIONS = granular_contact or foil_links or plane_walls or cylinder_wall or fill_tube
    GRANULAR_CONTACT = granular_contact
    PRESSURE = pressure
    GRAVITY = gravity
    LOCAL_DAMPING = local_damping
    DRIVE = drive

    def advance_bodies(bodies, sums, centres, params, gravity_z, drive_velocity, store_outputs):
        # every (rows, width) array as its flat view, indexed by flat_index (kernels/flat.py)
        n_bodies = bodies.position.shape[0]
        position = bodies.position.reshape(-1)
        velocity = bodies.velocity.reshape(-1)
        spin = bodies.angular_velocity.reshape(-1)
        force = bodies.force.reshape(-1)
        torque = bodies.torque.reshape(-1)
        mass = bodies.mass
        inertia = bodies.inertia
        weight_ratio = bodies.weight_ratio
        motion = bodies.motion
        centre_index = bodies.centre_index
        reference = bodies.reference_position.reshape(-1)
        damping_dissipation = bodies.damping_dissipation
        drive_work = bodies.drive_work
        pressure_work = bodies.pressure_work
        gravity_work = bodies.gravity_work
        n_chunks = sums.shape[0]
        layers = sums.reshape(-1)
        centre_force = centres.force.reshape(-1)
        dt = params.time_step
        damped_down = 1.0 - params.local_damping  # the damping factors (_damp)
        damped_up = 1.0 + params.local_damping
        max_shift_sq = 0.0
        max_speed_sq = 0.0
        for body in numba.prange(n_bodies):
            a = np.uint64(body)  # unsigned: no fix-up for negative indices at every access (kernels/flat.py)
            fx = 0.0
            fy = 0.0
            fz = 0.0
            tx = 0.0
            ty = 0.0
            tz = 0.0
            if INTERACTIONS:
                # the pair, link and wall kernels' layers, in chunk order, each cleared for the next step; indexed
                # element by element: a row view and its slice assignment cost as much again (measured: 120 against
                # 59 us a step for 10 949 bodies, one layer)
                for chunk in range(n_chunks):
                    row = np.uint64(chunk * n_bodies) + a  # body a's row of layer ``chunk``
                    fx += layers[flat_index(row, SUM_SLOTS, FORCE_X)]
                    fy += layers[flat_index(row, SUM_SLOTS, FORCE_Y)]
                    fz += layers[flat_index(row, SUM_SLOTS, FORCE_Z)]
                    tx += layers[flat_index(row, SUM_SLOTS, TORQUE_X)]
                    ty += layers[flat_index(row, SUM_SLOTS, TORQUE_Y)]
                    tz += layers[flat_index(row, SUM_SLOTS, TORQUE_Z)]
                    for slot in range(SUM_SLOTS):
                        layers[flat_index(row, SUM_SLOTS, slot)] = 0.0
            pfx = 0.0
            pfy = 0.0
            pfz = 0.0
            centre = -1
            if PRESSURE:
                centre = centre_index[a]
                if centre >= 0:
                    pfx = centre_force[flat_index(centre, 3, 0)]
                    pfy = centre_force[flat_index(centre, 3, 1)]
                    pfz = centre_force[flat_index(centre, 3, 2)]
            fx += pfx
            fy += pfy
            fz += pfz
            if store_outputs:
                force[flat_index(a, 3, 0)] = fx
                force[flat_index(a, 3, 1)] = fy
                force[flat_index(a, 3, 2)] = fz
                torque[flat_index(a, 3, 0)] = tx
                torque[flat_index(a, 3, 1)] = ty
                torque[flat_index(a, 3, 2)] = tz
            # each value read once into a local and the position's new value kept for the shift below: LLVM cannot
            # tell the arrays apart, so it reads a value again after every store in between (measured, the Table-1
            # drive's body pass alone on one thread, best of 9 windows of 200 calls: 76 -> 70 and 73 -> 67 us)
            px = position[flat_index(a, 3, 0)]
            py = position[flat_index(a, 3, 1)]
            pz = position[flat_index(a, 3, 2)]
            state = motion[a]
            if state == FREE:
                m = mass[a]
                inv_m = 1.0 / m
                ax = fx * inv_m
                ay = fy * inv_m
                az = fz * inv_m
                ratio = 1.0
                if GRAVITY:
                    ratio = weight_ratio[a]
                    az += gravity_z * ratio  # the weight is the physical mass x g
                vx0 = velocity[flat_index(a, 3, 0)]
                vy0 = velocity[flat_index(a, 3, 1)]
                vz0 = velocity[flat_index(a, 3, 2)]
                inertia_a = inertia[a]
                inv_i = 1.0 / inertia_a
                bx = tx * inv_i
                by = ty * inv_i
                bz = tz * inv_i
                wx0 = spin[flat_index(a, 3, 0)]
                wy0 = spin[flat_index(a, 3, 1)]
                wz0 = spin[flat_index(a, 3, 2)]
                if LOCAL_DAMPING:
                    dax = _damp(ax, vx0, dt, damped_down, damped_up)
                    day = _damp(ay, vy0, dt, damped_down, damped_up)
                    daz = _damp(az, vz0, dt, damped_down, damped_up)
                    dbx = _damp(bx, wx0, dt, damped_down, damped_up)
                    dby = _damp(by, wy0, dt, damped_down, damped_up)
                    dbz = _damp(bz, wz0, dt, damped_down, damped_up)
                    # work of the damping force over the step, m (a - a_damped)·v_mean dt, and of its torque
                    vmx = vx0 + 0.5 * dt * dax
                    vmy = vy0 + 0.5 * dt * day
                    vmz = vz0 + 0.5 * dt * daz
                    translational = m * dt * ((ax - dax) * vmx + (ay - day) * vmy + (az - daz) * vmz)
                    rotational = inertia_a * dt * (
                        (bx - dbx) * (wx0 + 0.5 * dt * dbx)
                        + (by - dby) * (wy0 + 0.5 * dt * dby)
                        + (bz - dbz) * (wz0 + 0.5 * dt * dbz)
                    )
                    damping_dissipation[a] = damping_dissipation[a] + translational + rotational
                    ax = dax
                    ay = day
                    az = daz
                    bx = dbx
                    by = dby
                    bz = dbz
                vx = vx0 + dt * ax
                vy = vy0 + dt * ay
                vz = vz0 + dt * az
                velocity[flat_index(a, 3, 0)] = vx
                velocity[flat_index(a, 3, 1)] = vy
                velocity[flat_index(a, 3, 2)] = vz
                dxs = vx * dt
                dys = vy * dt
                dzs = vz * dt
                px += dxs
                py += dys
                pz += dzs
                position[flat_index(a, 3, 0)] = px
                position[flat_index(a, 3, 1)] = py
                position[flat_index(a, 3, 2)] = pz
                if GRANULAR_CONTACT:
                    max_speed_sq = max(max_speed_sq, vx * vx + vy * vy + vz * vz)
                if GRAVITY:
                    gravity_work[a] += m * ratio * gravity_z * dzs
                if PRESSURE and centre >= 0:
                    pressure_work[a] += pfx * dxs + pfy * dys + pfz * dzs
                spin[flat_index(a, 3, 0)] = wx0 + dt * bx
                spin[flat_index(a, 3, 1)] = wy0 + dt * by
                spin[flat_index(a, 3, 2)] = wz0 + dt * bz
            elif state == DRIVEN:
                if DRIVE:
                    velocity[flat_index(a, 3, 2)] = drive_velocity
                    dzs = drive_velocity * dt
                    pz += dzs
                    position[flat_index(a, 3, 2)] = pz
                    # the drive holds the body on its path against all interaction forces
                    drive_work[a] -= fz * dzs
                    if PRESSURE and centre >= 0:
                        # pressure on a driven centre: the drive works against it (balance of its work)
                        pressure_work[a] += pfz * dzs
            sx = px - reference[flat_index(a, 3, 0)]
            sy = py - reference[flat_index(a, 3, 1)]
            sz = pz - reference[flat_index(a, 3, 2)]
            max_shift_sq = max(max_shift_sq, sx * sx + sy * sy + sz * sz)
        return max_shift_sq, max_speed_sq

    return compile_variant(
        advance_bodies,
        parallel,
        granular_contact=granular_contact,
        foil_links=foil_links,
        pressure=pressure,
        plane_walls=plane_walls,
        cylinder_wall=cylinder_wall,
        fill_tube=fill_tube,
        gravity=gravity,
        local_damping=local_damping,
        drive=drive,
    )

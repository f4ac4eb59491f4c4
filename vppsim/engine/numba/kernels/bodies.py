"""Per-particle kernel: wall contacts, the sum of all interaction forces, and Yade's leapfrog integration.

The pair and link kernels add each interaction once to both bodies, in per-chunk layers of the interaction sums
(one chunk per thread, fixed bounds: no write races); here each particle adds its rows of the layers in chunk
order. Every sum thus has a fixed order, so results do not depend on scheduling.
"""

from __future__ import annotations

import functools
import math

import numba

from vppsim.engine.numba.compile import compile_variant
from vppsim.engine.numba.kernels.contacts import (
    FORCE_X,
    FORCE_Y,
    FORCE_Z,
    KINEMATICS,
    SLIP,
    SUM_SLOTS,
    TORQUE_X,
    TORQUE_Y,
    TORQUE_Z,
)
from vppsim.engine.numba.laws import contact_coefficients, contact_force, rotate_shear, shear_kinematics_work

FREE = 0
FIXED = 1
DRIVEN = 2
GRANULE = 0


@numba.njit(inline="always", cache=True)
def _damp(acceleration, velocity, dt, damping):
    """Yade's Cundall local damping of one component: a (1 - λ sign(a (v + a dt/2))).

    Branch-free: the sign of the product is random from component to component, so branches on it mispredict."""
    product = acceleration * (velocity + 0.5 * dt * acceleration)
    sign = (product > 0.0) - (product < 0.0)
    return acceleration * (1.0 - damping * sign)


@functools.lru_cache(maxsize=None)
def make_body_kernel(
    granular_contact: bool,
    foil_links: bool,
    pressure: bool,
    plane_walls: bool,
    cylinder_wall: bool,
    fill_tube: bool,
    fill_membrane: bool,
    friction: bool,
    hertz_mindlin: bool,
    gravity: bool,
    local_damping: bool,
    drive: bool,
    parallel: bool = True,
):
    """Return ``advance_bodies(bodies, materials, sums, centres, walls, params, gravity_z, drive_velocity,
    membrane_height, store_outputs)`` for the given effects (each flag is the EffectSet field of that name).

    ``sums`` (chunks, N, 8) holds what the pair and link kernels added per chunk (kernels/contacts.py); each body
    adds its rows in chunk order and clears them. Returns the largest squared displacement since the last neighbour-list
    build and the largest wall overlap ratio. The outputs — each body's force and torque, each wall contact's force
    and stored energy — are read only between calls and written when ``store_outputs`` (the time loop asks on a
    call's last step); a wall contact that opens or is switched off clears its slots whenever that happens.
    """
    GRANULAR_CONTACT = granular_contact
    FOIL_LINKS = foil_links
    PRESSURE = pressure
    PLANE_WALLS = plane_walls
    CYLINDER = cylinder_wall or fill_tube  # the fill tube is a cylinder wall that touches granules only
    FILL_MEMBRANE = fill_membrane
    FRICTION = friction
    HERTZ_MINDLIN = hertz_mindlin
    GRAVITY = gravity
    LOCAL_DAMPING = local_damping
    DRIVE = drive

    def advance_bodies(
        bodies, materials, sums, centres, walls, params, gravity_z, drive_velocity, membrane_height, store_outputs
    ):
        position = bodies.position
        velocity = bodies.velocity
        spin = bodies.angular_velocity
        force = bodies.force
        torque = bodies.torque
        radius = bodies.radius
        mass = bodies.mass
        inertia = bodies.inertia
        weight_ratio = bodies.weight_ratio
        material = bodies.material
        motion = bodies.motion
        kind = bodies.kind
        centre_index = bodies.centre_index
        entered = bodies.entered
        reference = bodies.reference_position
        friction_dissipation = bodies.friction_dissipation
        damping_dissipation = bodies.damping_dissipation
        drive_work = bodies.drive_work
        pressure_work = bodies.pressure_work
        gravity_work = bodies.gravity_work
        kinematics_work_of_body = bodies.shear_kinematics_work
        young = materials.young_modulus
        ratio = materials.poisson_ratio
        tan_friction = materials.tan_friction
        n_chunks = sums.shape[0]
        centre_force = centres.force
        wall_point = walls.point
        wall_normal = walls.normal
        wall_motion = walls.motion
        wall_active = walls.active
        wall_is_membrane = walls.is_membrane
        wall_young = walls.young_modulus
        wall_ratio = walls.poisson_ratio
        wall_tan = walls.tan_friction
        wall_shear = walls.shear_force
        wall_last_normal = walls.contact_normal
        wall_force = walls.force_on_particle
        wall_penetration = walls.penetration
        wall_elastic = walls.elastic_energy
        cyl = walls.cylinder
        candidate_start = walls.candidate_start
        candidate_wall = walls.candidate_wall
        n_planes = wall_point.shape[0]
        dt = params.time_step
        lam = params.local_damping
        max_shift_sq = 0.0
        max_wall_overlap = 0.0
        for a in numba.prange(position.shape[0]):
            fx = 0.0
            fy = 0.0
            fz = 0.0
            tx = 0.0
            ty = 0.0
            tz = 0.0
            ra = radius[a]
            extra_work = 0.0  # shear kinematics work of this body's contacts and links, half of each
            if GRANULAR_CONTACT or FOIL_LINKS:
                # the pair and link kernels' layers, in chunk order, each cleared for the next step; indexed
                # element by element: a row view and its slice assignment cost as much again (measured: 120 against
                # 59 us a step for 10 949 bodies, one layer)
                slip = 0.0
                for chunk in range(n_chunks):
                    fx += sums[chunk, a, FORCE_X]
                    fy += sums[chunk, a, FORCE_Y]
                    fz += sums[chunk, a, FORCE_Z]
                    tx += sums[chunk, a, TORQUE_X]
                    ty += sums[chunk, a, TORQUE_Y]
                    tz += sums[chunk, a, TORQUE_Z]
                    slip += sums[chunk, a, SLIP]
                    extra_work += sums[chunk, a, KINEMATICS]
                    for slot in range(SUM_SLOTS):
                        sums[chunk, a, slot] = 0.0
                friction_dissipation[a] += slip
            pfx = 0.0
            pfy = 0.0
            pfz = 0.0
            if PRESSURE:
                c = centre_index[a]
                if c >= 0:
                    pfx = centre_force[c, 0]
                    pfy = centre_force[c, 1]
                    pfz = centre_force[c, 2]
            plate_fz = 0.0  # force of driven plates on this particle (z), for the drive work
            if PLANE_WALLS or CYLINDER:
                ma = material[a]
                if FILL_MEMBRANE:
                    if kind[a] == GRANULE and entered[a] == 0 and position[a, 2] + ra <= membrane_height:
                        entered[a] = 1
                # only the walls within reach at the last list build (kernels/walls.py); the rest cannot touch
                for k in range(candidate_start[a], candidate_start[a + 1]):
                    w = candidate_wall[k]
                    if w < n_planes:
                        if not PLANE_WALLS:
                            continue
                        if wall_active[w] == 0 or (wall_is_membrane[w] != 0 and entered[a] == 0):
                            if wall_penetration[a, w] <= 0.0:
                                continue  # slots already zero
                            wall_force[a, w, 0] = 0.0
                            wall_force[a, w, 1] = 0.0
                            wall_force[a, w, 2] = 0.0
                            wall_shear[a, w, 0] = 0.0
                            wall_shear[a, w, 1] = 0.0
                            wall_shear[a, w, 2] = 0.0
                            wall_penetration[a, w] = -1.0
                            wall_elastic[a, w] = 0.0
                            continue
                        gap = (
                            (position[a, 0] - wall_point[w, 0]) * wall_normal[w, 0]
                            + (position[a, 1] - wall_point[w, 1]) * wall_normal[w, 1]
                            + (position[a, 2] - wall_point[w, 2]) * wall_normal[w, 2]
                        )
                        nx = -wall_normal[w, 0]
                        ny = -wall_normal[w, 1]
                        nz = -wall_normal[w, 2]
                        e_wall = wall_young[w]
                        nu_wall = wall_ratio[w]
                        tan_wall = wall_tan[w]
                        wall_vz = drive_velocity if (DRIVE and wall_motion[w] == DRIVEN) else 0.0
                    else:
                        if not CYLINDER or (cyl[4] != 0.0 and kind[a] != GRANULE):
                            continue
                        rxy = math.sqrt(position[a, 0] ** 2 + position[a, 1] ** 2)
                        gap = cyl[0] - rxy
                        if rxy > 0.0:
                            nx = position[a, 0] / rxy
                            ny = position[a, 1] / rxy
                        else:
                            nx = 1.0
                            ny = 0.0
                        nz = 0.0
                        e_wall = cyl[1]
                        nu_wall = cyl[2]
                        tan_wall = cyl[3]
                        wall_vz = 0.0
                    un = ra - gap
                    if un <= 0.0:
                        was_touching = wall_penetration[a, w] > 0.0
                        wall_penetration[a, w] = un
                        if not was_touching:
                            continue  # slots already zero
                        wall_force[a, w, 0] = 0.0
                        wall_force[a, w, 1] = 0.0
                        wall_force[a, w, 2] = 0.0
                        wall_shear[a, w, 0] = 0.0
                        wall_shear[a, w, 1] = 0.0
                        wall_shear[a, w, 2] = 0.0
                        wall_elastic[a, w] = 0.0
                        continue
                    max_wall_overlap = max(max_wall_overlap, un / ra)
                    # the linear law: the sphere radius on both sides (Yade's convention); Hertz: a sphere on a
                    # flat, R* = R (the cylinder's curvature, R_c >> R, is neglected)
                    normal_coefficient, shear_coefficient = contact_coefficients(
                        HERTZ_MINDLIN, young[ma], ratio[ma], ra, e_wall, nu_wall, ra, ra
                    )
                    rotated_x = 0.0
                    rotated_y = 0.0
                    rotated_z = 0.0
                    vtx = 0.0
                    vty = 0.0
                    vtz = 0.0
                    alpha = 1.0
                    if FRICTION:
                        # Yade's Ig2_Wall_Sphere_ScGeom avoids ratcheting too: translation x 2R/(2R - u_n)
                        alpha = 2.0 * ra / (2.0 * ra - un)
                        ox = wall_last_normal[a, w, 0]
                        oy = wall_last_normal[a, w, 1]
                        oz = wall_last_normal[a, w, 2]
                        twist = 0.5 * dt * (ox * spin[a, 0] + oy * spin[a, 1] + oz * spin[a, 2])
                        rotated_x, rotated_y, rotated_z = rotate_shear(
                            wall_shear[a, w, 0], wall_shear[a, w, 1], wall_shear[a, w, 2], ox, oy, oz, nx, ny, nz, twist
                        )
                        vx = -alpha * velocity[a, 0] - ra * (spin[a, 1] * nz - spin[a, 2] * ny)
                        vy = -alpha * velocity[a, 1] - ra * (spin[a, 2] * nx - spin[a, 0] * nz)
                        vz = alpha * (wall_vz - velocity[a, 2]) - ra * (spin[a, 0] * ny - spin[a, 1] * nx)
                        vn = vx * nx + vy * ny + vz * nz
                        vtx = vx - vn * nx
                        vty = vy - vn * ny
                        vtz = vz - vn * nz
                    normal_force, fsx, fsy, fsz, slip_wall, energy = contact_force(
                        HERTZ_MINDLIN, FRICTION, un, normal_coefficient, shear_coefficient, min(tan_friction[ma], tan_wall),
                        rotated_x, rotated_y, rotated_z, vtx, vty, vtz, dt,
                    )
                    if FRICTION:
                        friction_dissipation[a] += slip_wall
                        # the particle is body a, the wall body b (velocity wall_vz along z, no spin); the whole
                        # work goes to the particle (a wall is not a body)
                        extra_work += shear_kinematics_work(
                            alpha, un, -velocity[a, 0], -velocity[a, 1], wall_vz - velocity[a, 2],
                            spin[a, 0], spin[a, 1], spin[a, 2], nx, ny, nz,
                            rotated_x, rotated_y, rotated_z, fsx, fsy, fsz, dt,
                        )
                    wall_shear[a, w, 0] = fsx
                    wall_shear[a, w, 1] = fsy
                    wall_shear[a, w, 2] = fsz
                    wall_last_normal[a, w, 0] = nx
                    wall_last_normal[a, w, 1] = ny
                    wall_last_normal[a, w, 2] = nz
                    wfx = -(normal_force * nx + fsx)
                    wfy = -(normal_force * ny + fsy)
                    wfz = -(normal_force * nz + fsz)
                    wall_penetration[a, w] = un
                    if store_outputs:
                        wall_force[a, w, 0] = wfx
                        wall_force[a, w, 1] = wfy
                        wall_force[a, w, 2] = wfz
                        wall_elastic[a, w] = energy
                    arm = ra - 0.5 * un
                    fx += wfx
                    fy += wfy
                    fz += wfz
                    tx += arm * (ny * wfz - nz * wfy)
                    ty += arm * (nz * wfx - nx * wfz)
                    tz += arm * (nx * wfy - ny * wfx)
                    if DRIVE and w < n_planes and wall_motion[w] == DRIVEN:
                        plate_fz += wfz
            kinematics_work_of_body[a] += extra_work
            fx += pfx
            fy += pfy
            fz += pfz
            if store_outputs:
                force[a, 0] = fx
                force[a, 1] = fy
                force[a, 2] = fz
                torque[a, 0] = tx
                torque[a, 1] = ty
                torque[a, 2] = tz
            state = motion[a]
            if state == FREE:
                inv_m = 1.0 / mass[a]
                ax = fx * inv_m
                ay = fy * inv_m
                az = fz * inv_m
                if GRAVITY:
                    az += gravity_z * weight_ratio[a]  # the weight is the physical mass x g
                vx0 = velocity[a, 0]
                vy0 = velocity[a, 1]
                vz0 = velocity[a, 2]
                if LOCAL_DAMPING:
                    dax = _damp(ax, vx0, dt, lam)
                    day = _damp(ay, vy0, dt, lam)
                    daz = _damp(az, vz0, dt, lam)
                    # work of the damping force over the step, m (a - a_damped)·v_mean dt
                    vmx = vx0 + 0.5 * dt * dax
                    vmy = vy0 + 0.5 * dt * day
                    vmz = vz0 + 0.5 * dt * daz
                    damping_dissipation[a] += mass[a] * dt * ((ax - dax) * vmx + (ay - day) * vmy + (az - daz) * vmz)
                    ax = dax
                    ay = day
                    az = daz
                vx = vx0 + dt * ax
                vy = vy0 + dt * ay
                vz = vz0 + dt * az
                velocity[a, 0] = vx
                velocity[a, 1] = vy
                velocity[a, 2] = vz
                dxs = vx * dt
                dys = vy * dt
                dzs = vz * dt
                position[a, 0] += dxs
                position[a, 1] += dys
                position[a, 2] += dzs
                if GRAVITY:
                    gravity_work[a] += mass[a] * weight_ratio[a] * gravity_z * dzs
                if PRESSURE:
                    pressure_work[a] += pfx * dxs + pfy * dys + pfz * dzs
                inv_i = 1.0 / inertia[a]
                bx = tx * inv_i
                by = ty * inv_i
                bz = tz * inv_i
                if LOCAL_DAMPING:
                    wx0 = spin[a, 0]
                    wy0 = spin[a, 1]
                    wz0 = spin[a, 2]
                    dbx = _damp(bx, wx0, dt, lam)
                    dby = _damp(by, wy0, dt, lam)
                    dbz = _damp(bz, wz0, dt, lam)
                    damping_dissipation[a] += inertia[a] * dt * (
                        (bx - dbx) * (wx0 + 0.5 * dt * dbx)
                        + (by - dby) * (wy0 + 0.5 * dt * dby)
                        + (bz - dbz) * (wz0 + 0.5 * dt * dbz)
                    )
                    bx = dbx
                    by = dby
                    bz = dbz
                spin[a, 0] += dt * bx
                spin[a, 1] += dt * by
                spin[a, 2] += dt * bz
            elif state == DRIVEN:
                if DRIVE:
                    velocity[a, 2] = drive_velocity
                    dzs = drive_velocity * dt
                    position[a, 2] += dzs
                    # the drive holds the body on its path against all interaction forces
                    drive_work[a] -= fz * dzs
                    if PRESSURE:
                        # pressure on a driven centre: the drive works against it (balance of its work)
                        pressure_work[a] += pfz * dzs
            if DRIVE and plate_fz != 0.0:
                drive_work[a] += plate_fz * drive_velocity * dt
            sx = position[a, 0] - reference[a, 0]
            sy = position[a, 1] - reference[a, 1]
            sz = position[a, 2] - reference[a, 2]
            max_shift_sq = max(max_shift_sq, sx * sx + sy * sy + sz * sz)
        return max_shift_sq, max_wall_overlap

    return compile_variant(
        advance_bodies,
        parallel,
        granular_contact=granular_contact,
        foil_links=foil_links,
        pressure=pressure,
        plane_walls=plane_walls,
        cylinder_wall=cylinder_wall,
        fill_tube=fill_tube,
        fill_membrane=fill_membrane,
        friction=friction,
        hertz_mindlin=hertz_mindlin,
        gravity=gravity,
        local_damping=local_damping,
        drive=drive,
    )

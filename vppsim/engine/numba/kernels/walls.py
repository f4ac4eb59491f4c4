"""Particle-wall contacts in their own pass, over the particle-wall list built with the neighbour list.

A particle is a candidate of a wall when its gap to the wall at the build is below its radius plus the skin.
The list stays valid while no particle and no wall has moved more than half the skin since the build (the body
kernel reports the particles' largest shift, the time loop the walls'): a gap then shrinks by less than the skin,
so a particle left out cannot reach its wall. The list holds only the particles with a candidate, and each
candidate carries the contact law's constants (k_n, k_s, tan φ), computed at the build, not every step.

The wall pass adds each contact's force and torque to the particle's row of the interaction sums
(kernels/contacts.py), like a pair, its slip dissipation straight to the particle's ledger (a particle is in one
chunk) and its shear-kinematics work to the chunk's total; the body kernel then integrates.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from vppsim.engine.numba.compile import compile_variant
from vppsim.engine.numba.kernels.contacts import add_to_row
from vppsim.engine.numba.laws import contact_coefficients, contact_force, rotate_shear, shear_kinematics_work

GRANULE = 0  # ParticleKind.GRANULE
DRIVEN = 2  # Motion.DRIVEN


@numba.njit(cache=True)
def wall_candidates(
    position, radius, kind, material, young, ratio, tan_friction, point, normal, wall_young, wall_ratio, wall_tan,
    cylinder, skin, hertz,
):
    """The particle-wall list: ``(particle (M,) int32, start (M+1,) int64, wall (K,) int32, normal_coefficient (K,),
    shear_coefficient (K,), tan_friction (K,))``. The M particles that may touch a wall, in index order; particle
    ``particle[m]``'s candidate walls are ``wall[start[m]:start[m+1]]`` (plane walls 0..W-1, the cylinder W), each
    with the contact law's constants (:func:`laws.contact_coefficients`: the linear law takes the sphere's radius on
    both sides, Yade's convention; Hertz a sphere on a flat, R* = R, the cylinder's curvature R_c >> R neglected) and
    tan φ, the smaller of the two materials'.

    The test is the wall kernel's own gap (signed distance to a plane along its normal; the cylinder's radius less the
    distance from the axis) against radius + skin, so a particle on the far side of a plane, which that kernel
    treats as overlapping it, is a candidate too. A cylinder of radius 0 (none, or the fill tube taken away) has no
    candidates; the fill tube (``cylinder[4]`` = 1) touches granules only."""
    n = position.shape[0]
    n_planes = point.shape[0]
    particle = np.empty(n, dtype=np.int32)
    start = np.zeros(n + 1, dtype=np.int64)
    wall = np.empty(n * (n_planes + 1), dtype=np.int32)
    count = 0
    m = 0
    for a in range(n):
        reach = radius[a] + skin
        first = count
        for w in range(n_planes):
            gap = (
                (position[a, 0] - point[w, 0]) * normal[w, 0]
                + (position[a, 1] - point[w, 1]) * normal[w, 1]
                + (position[a, 2] - point[w, 2]) * normal[w, 2]
            )
            if gap < reach:
                wall[count] = w
                count += 1
        touches_cylinder = cylinder[4] == 0.0 or kind[a] == GRANULE
        if (
            cylinder[0] > 0.0
            and touches_cylinder
            and cylinder[0] - math.sqrt(position[a, 0] ** 2 + position[a, 1] ** 2) < reach
        ):
            wall[count] = n_planes
            count += 1
        if count > first:
            particle[m] = a
            m += 1
            start[m] = count
    normal_coefficient = np.empty(count)
    shear_coefficient = np.empty(count)
    pair_tan = np.empty(count)
    for k in range(m):
        a = particle[k]
        ma = material[a]
        ra = radius[a]
        for c in range(start[k], start[k + 1]):
            w = wall[c]
            if w < n_planes:
                e_wall, nu_wall, tan_wall = wall_young[w], wall_ratio[w], wall_tan[w]
            else:
                e_wall, nu_wall, tan_wall = cylinder[1], cylinder[2], cylinder[3]
            normal_coefficient[c], shear_coefficient[c] = contact_coefficients(
                hertz, young[ma], ratio[ma], ra, e_wall, nu_wall, ra, ra
            )
            pair_tan[c] = min(tan_friction[ma], tan_wall)
    return (
        particle[:m].copy(), start[: m + 1].copy(), wall[:count].copy(), normal_coefficient, shear_coefficient, pair_tan
    )


@numba.njit(inline="always", cache=True)
def _clear_contact(force, shear, elastic, a, w):
    """Zero the force, shear history and stored energy of particle a's contact with wall w (it opened, or its
    wall is switched off)."""
    for d in range(3):
        force[a, w, d] = 0.0
        shear[a, w, d] = 0.0
    elastic[a, w] = 0.0


@functools.lru_cache(maxsize=None)
def make_wall_chunk(
    plane_walls: bool, cylinder_wall: bool, fill_tube: bool, friction: bool, hertz_mindlin: bool, drive: bool
):
    """Return ``wall_chunk(bodies, walls, params, out, lo, hi, drive_velocity, store_outputs) -> (largest overlap
    ratio, shear-kinematics work [J])`` for the given effects (EffectSet fields), compiled on its own: the interaction
    pass (kernels/interactions.py) calls it for each chunk.

    The wall contacts of the particle-wall list's particles ``lo:hi``: each touching contact's force and torque are
    added to its particle's row of the layer ``out`` (its flat view (N * 6,), kernels/flat.py) and its slip to the
    particle's ``friction_dissipation``, in candidate order (a particle is in one chunk, so no writes race), and its
    shear-kinematics work to the chunk's total. Each contact keeps its shear history and u_n; its force and stored
    energy (read only between calls) are written when ``store_outputs``. A contact that opens, or whose wall is
    switched off (a plane not active, the membrane for a particle that has not passed it: foil spheres never do),
    clears its slots whenever that happens. A driven plate's force on a particle does work on it: the drive's, booked
    in that particle's ``drive_work``.
    """
    PLANE_WALLS = plane_walls
    CYLINDER = cylinder_wall or fill_tube  # the fill tube is a cylinder wall that touches granules only
    FRICTION = friction
    HERTZ_MINDLIN = hertz_mindlin
    DRIVE = drive

    def wall_chunk(bodies, walls, params, out, lo, hi, drive_velocity, store_outputs):
        position = bodies.position
        velocity = bodies.velocity
        spin = bodies.angular_velocity
        radius = bodies.radius
        entered = bodies.entered
        drive_work = bodies.drive_work
        friction_dissipation = bodies.friction_dissipation
        wall_point = walls.point
        wall_normal = walls.normal
        wall_motion = walls.motion
        wall_active = walls.active
        wall_is_membrane = walls.is_membrane
        wall_shear = walls.shear_force
        wall_last_normal = walls.contact_normal
        wall_force = walls.force_on_particle
        wall_penetration = walls.penetration
        wall_elastic = walls.elastic_energy
        cyl = walls.cylinder
        wall_particle = walls.candidate_particle
        candidate_start = walls.candidate_start
        candidate_wall = walls.candidate_wall
        normal_coefficient = walls.candidate_normal_coefficient
        shear_coefficient = walls.candidate_shear_coefficient
        candidate_tan = walls.candidate_tan_friction
        dt = params.time_step
        n_planes = wall_point.shape[0]
        chunk_max = 0.0
        chunk_work = 0.0
        for m in range(lo, hi):
            a = wall_particle[m]
            ra = radius[a]
            plate_fz = 0.0  # force of driven plates on this particle (z), for the drive work
            for k in range(candidate_start[m], candidate_start[m + 1]):
                w = candidate_wall[k]
                if w < n_planes:
                    if not PLANE_WALLS:
                        continue
                    if wall_active[w] == 0 or (wall_is_membrane[w] != 0 and entered[a] == 0):
                        if wall_penetration[a, w] > 0.0:  # else the slots are already zero
                            _clear_contact(wall_force, wall_shear, wall_elastic, a, w)
                            wall_penetration[a, w] = -1.0
                        continue
                    gap = (
                        (position[a, 0] - wall_point[w, 0]) * wall_normal[w, 0]
                        + (position[a, 1] - wall_point[w, 1]) * wall_normal[w, 1]
                        + (position[a, 2] - wall_point[w, 2]) * wall_normal[w, 2]
                    )
                    nx = -wall_normal[w, 0]
                    ny = -wall_normal[w, 1]
                    nz = -wall_normal[w, 2]
                    wall_vz = drive_velocity if (DRIVE and wall_motion[w] == DRIVEN) else 0.0
                else:
                    if not CYLINDER:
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
                    wall_vz = 0.0
                un = ra - gap
                if un <= 0.0:
                    if wall_penetration[a, w] > 0.0:  # else the slots are already zero
                        _clear_contact(wall_force, wall_shear, wall_elastic, a, w)
                    wall_penetration[a, w] = un
                    continue
                chunk_max = max(chunk_max, un / ra)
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
                normal_force, fsx, fsy, fsz, slip, energy = contact_force(
                    HERTZ_MINDLIN, FRICTION, un, normal_coefficient[k], shear_coefficient[k], candidate_tan[k],
                    rotated_x, rotated_y, rotated_z, vtx, vty, vtz, dt,
                )
                work = 0.0
                if FRICTION:
                    # the particle is body a, the wall body b (velocity wall_vz along z, no spin); the whole
                    # work goes to the particle (a wall is not a body)
                    work = shear_kinematics_work(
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
                add_to_row(
                    out, a, wfx, wfy, wfz,
                    arm * (ny * wfz - nz * wfy), arm * (nz * wfx - nx * wfz), arm * (nx * wfy - ny * wfx),
                )
                if slip != 0.0:  # a ledger never holds -0.0, so adding a zero would leave it as it is
                    friction_dissipation[a] += slip
                chunk_work += work
                if DRIVE and w < n_planes and wall_motion[w] == DRIVEN:
                    plate_fz += wfz
            if DRIVE and plate_fz != 0.0:
                drive_work[a] += plate_fz * drive_velocity * dt
        return chunk_max, chunk_work

    return compile_variant(
        wall_chunk,
        False,
        plane_walls=plane_walls,
        cylinder_wall=cylinder_wall,
        fill_tube=fill_tube,
        friction=friction,
        hertz_mindlin=hertz_mindlin,
        drive=drive,
    )


@numba.njit(cache=True)
def pass_membrane(kind, entered, position, radius, membrane_height):
    """Mark each granule whose top is at or below the one-way fill membrane (``membrane_height`` [m]) as having
    passed it (``entered`` = 1, for good): the membrane then holds it inside, and the fill counts it."""
    for a in range(position.shape[0]):
        if kind[a] == GRANULE and entered[a] == 0 and position[a, 2] + radius[a] <= membrane_height:
            entered[a] = 1

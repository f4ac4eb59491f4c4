"""Contact laws as small inlined Numba functions shared by the pair, wall and link kernels.

Conventions follow Yade (ScGeom + FrictPhys + Law2_ScGeom_FrictPhys_CundallStrack): ``n`` points from body 1
to body 2, ``u_n`` > 0 is the penetration depth, the force returned acts on body 1 (body 2 gets its negative),
and the shear force is the incrementally updated history ``F_s`` (the force on body 1 is -(F_n n + F_s)).
"""

from __future__ import annotations

import math

import numba

from vppsim.engine.numba.kernels.flat import flat_index


@numba.njit(inline="always", cache=True)
def linear_stiffness(young_a, radius_a, ratio_a, young_b, radius_b, ratio_b):
    """Yade FrictPhys: k_n = 2 (E_a R_a)(E_b R_b)/(E_a R_a + E_b R_b); k_s likewise with ν E R (ν = k_s/k_n)."""
    stiff_a = young_a * radius_a
    stiff_b = young_b * radius_b
    kn = 2.0 * stiff_a * stiff_b / (stiff_a + stiff_b)
    shear_a = ratio_a * stiff_a
    shear_b = ratio_b * stiff_b
    ks = 2.0 * shear_a * shear_b / (shear_a + shear_b)
    return kn, ks


@numba.njit(inline="always", cache=True)
def hertz_coefficients(young_a, poisson_a, young_b, poisson_b, hertz_radius):
    """Yade Ip2_FrictMat_FrictMat_MindlinPhys: F_n = K_no u_n^1.5, k_s = K_so sqrt(u_n), with the effective
    radius R* = ``hertz_radius`` (R_a R_b / (R_a + R_b) for a pair, R for a sphere on a plane)."""
    e_star = young_a * young_b / ((1.0 - poisson_a**2) * young_b + (1.0 - poisson_b**2) * young_a)
    g_mean = 0.5 * (young_a / (2.0 * (1.0 + poisson_a)) + young_b / (2.0 * (1.0 + poisson_b)))
    poisson_mean = 0.5 * (poisson_a + poisson_b)
    kno = 4.0 / 3.0 * e_star * math.sqrt(hertz_radius)
    kso = 2.0 * math.sqrt(4.0 * hertz_radius) * g_mean / (2.0 - poisson_mean)
    return kno, kso


@numba.njit(inline="always", cache=True)
def contact_coefficients(hertz, young_a, ratio_a, radius_a, young_b, ratio_b, radius_b, hertz_radius):
    """The normal and shear coefficients of the contact law: (k_n, k_s) of the linear law, (K_no, K_so) of
    Hertz-Mindlin (``hertz``). The linear law takes the two radii (a wall gets the sphere's, Yade's
    convention), Hertz-Mindlin the effective radius R*."""
    if hertz:
        return hertz_coefficients(young_a, ratio_a, young_b, ratio_b, hertz_radius)
    return linear_stiffness(young_a, radius_a, ratio_a, young_b, radius_b, ratio_b)


@numba.njit(inline="always", cache=True)
def contact_force(hertz, friction, overlap, normal_coefficient, shear_coefficient, tan_friction, fx, fy, fz, vx, vy, vz, dt):
    """One step of the contact law for a touching contact (u_n = ``overlap`` > 0), used by pairs and walls alike.

    Normal slot: linear F_n = k_n u_n, or Hertz F_n = K_no u_n^1.5 (the shear stiffness then K_so sqrt(u_n)).
    Tangential slot (``friction``): the rotated shear history ``f*`` incremented by -k_s v_t dt (``v*``: the
    tangential velocity the spring sees) and capped at F_n tan φ; without friction the shear force is 0.
    Returns (F_n, F_s x, y, z, slip dissipation [J], elastic energy [J])."""
    if hertz:
        root = math.sqrt(overlap)
        normal_force = normal_coefficient * overlap * root
        ks = shear_coefficient * root
        energy = 0.4 * normal_force * overlap
    else:
        normal_force = normal_coefficient * overlap
        ks = shear_coefficient
        energy = 0.5 * normal_force * overlap
    if not friction:
        return normal_force, 0.0, 0.0, 0.0, 0.0, energy
    fx -= ks * vx * dt
    fy -= ks * vy * dt
    fz -= ks * vz * dt
    fx, fy, fz, slip = coulomb_cap(fx, fy, fz, normal_force, tan_friction, ks)
    energy += 0.5 * (fx * fx + fy * fy + fz * fz) / ks
    return normal_force, fx, fy, fz, slip, energy


@numba.njit(inline="always", cache=True)
def rotate_shear(fx, fy, fz, old_x, old_y, old_z, nx, ny, nz, twist_angle):
    """Yade ScGeom::rotate: carry the shear force with the contact frame (normal change, then twist)."""
    ax = old_y * nz - old_z * ny
    ay = old_z * nx - old_x * nz
    az = old_x * ny - old_y * nx
    gx = fx - (fy * az - fz * ay)
    gy = fy - (fz * ax - fx * az)
    gz = fz - (fx * ay - fy * ax)
    tx = twist_angle * old_x
    ty = twist_angle * old_y
    tz = twist_angle * old_z
    return (
        gx - (gy * tz - gz * ty),
        gy - (gz * tx - gx * tz),
        gz - (gx * ty - gy * tx),
    )


@numba.njit(inline="always", cache=True)
def coulomb_cap(fx, fy, fz, normal_force, tan_friction, ks):
    """Cap |F_s| at |F_n| tan φ; return the capped force and Yade's plastic dissipation ((trial-F_s)/k_s)·F_s."""
    max_sq = (normal_force * tan_friction) ** 2
    f_sq = fx * fx + fy * fy + fz * fz
    if f_sq <= max_sq:
        return fx, fy, fz, 0.0
    ratio = math.sqrt(max_sq / f_sq)
    cx = fx * ratio
    cy = fy * ratio
    cz = fz * ratio
    dissipation = ((fx - cx) * cx + (fy - cy) * cy + (fz - cz) * cz) / ks
    if dissipation < 0.0:
        dissipation = 0.0
    return cx, cy, cz, dissipation


@numba.njit(inline="always", cache=True)
def shear_kinematics_work(alpha, overlap, dvx, dvy, dvz, wx, wy, wz, nx, ny, nz, old_x, old_y, old_z, fx, fy, fz, dt):
    """Work [J] the shear force of a contact puts into the bodies over a step beyond what its spring books.

    The spring is incremented with Yade's ratcheting-free velocity (:func:`tangential_velocity`: translation x
    alpha, spin at the full radii) while the force acts at the contact point, u_n / 2 inside each radius (the
    torque arm). The bodies gain F̄_s · v_contact dt and the spring (with its slip) takes F̄_s · v_spring dt, so
    the model puts in F̄_s · (v_contact − v_spring) dt, v_contact − v_spring = (1 − alpha) dv + (u_n / 2) w × n,
    with dv = v_b − v_a the relative velocity and w = ω_a + ω_b the summed spin (a wall: its velocity, no spin).
    F̄_s is the mean of the rotated old shear force (old_*) and the new one (f*)."""
    ca = 1.0 - alpha
    half = 0.5 * overlap
    ux = ca * dvx + half * (wy * nz - wz * ny)
    uy = ca * dvy + half * (wz * nx - wx * nz)
    uz = ca * dvz + half * (wx * ny - wy * nx)
    return 0.5 * ((old_x + fx) * ux + (old_y + fy) * uy + (old_z + fz) * uz) * dt


@numba.njit(inline="always", cache=True)
def tangential_velocity(dvx, dvy, dvz, wx, wy, wz, nx, ny, nz, alpha):
    """Tangential velocity of body b relative to body a at their contact (Yade ScGeom::getIncidentVel with
    avoidGranularRatcheting: the translational part scaled by alpha = (R_a + R_b)/(R_a + R_b - u_n)), from the
    relative velocity dv = v_b - v_a and the radius-weighted spin w = R_a ω_a + R_b ω_b (a wall: R_a ω_a).

    v = alpha dv - w × n, then without its normal part (one cross product, not two). The kernels load each
    body's velocity and spin once and pass the differences and sums here and to :func:`shear_kinematics_work`."""
    vx = alpha * dvx - (wy * nz - wz * ny)
    vy = alpha * dvy - (wz * nx - wx * nz)
    vz = alpha * dvz - (wx * ny - wy * nx)
    vn = vx * nx + vy * ny + vz * nz
    return vx - vn * nx, vy - vn * ny, vz - vn * nz


@numba.njit(inline="always", cache=True)
def relative_motion(velocity, spin, a, b, radius_a, radius_b):
    """Each body's velocity and spin loaded once, for the frame rotation, the spring, the shear-kinematics work
    and a link's bending: returns v_b − v_a, ω_a + ω_b, R_a ω_a + R_b ω_b and ω_b − ω_a (x, y, z each; what a
    kernel does not use is compiled out). ``velocity``, ``spin``: the flat views (3 N,) of the (N, 3) arrays
    (kernels/flat.py)."""
    wax = spin[flat_index(a, 3, 0)]
    way = spin[flat_index(a, 3, 1)]
    waz = spin[flat_index(a, 3, 2)]
    wbx = spin[flat_index(b, 3, 0)]
    wby = spin[flat_index(b, 3, 1)]
    wbz = spin[flat_index(b, 3, 2)]
    return (
        velocity[flat_index(b, 3, 0)] - velocity[flat_index(a, 3, 0)],
        velocity[flat_index(b, 3, 1)] - velocity[flat_index(a, 3, 1)],
        velocity[flat_index(b, 3, 2)] - velocity[flat_index(a, 3, 2)],
        wax + wbx, way + wby, waz + wbz,
        radius_a * wax + radius_b * wbx, radius_a * way + radius_b * wby, radius_a * waz + radius_b * wbz,
        wbx - wax, wby - way, wbz - waz,
    )

"""Sphere-sphere contacts over the half neighbour list: Yade's linear Cundall-Strack law or Hertz-Mindlin."""

from __future__ import annotations

import functools
import math

import numba

from vppsim.engine.numba.compile import compile_variant
from vppsim.engine.numba.laws import (
    coulomb_cap,
    hertz_coefficients,
    linear_stiffness,
    rotate_shear,
    shear_kinematics_work,
    tangential_velocity,
)


@functools.lru_cache(maxsize=None)
def make_pair_kernel(friction: bool, hertz_mindlin: bool, parallel: bool = True):
    """Return ``pair_forces(bodies, materials, pairs, dt) -> max overlap ratio`` for the given flags.

    One prange over pairs; each pair writes only its own slots (history and outputs), so no races.
    """
    FRICTION = friction
    HERTZ = hertz_mindlin

    def pair_forces(bodies, materials, pairs, dt):
        position = bodies.position
        velocity = bodies.velocity
        spin = bodies.angular_velocity
        radius = bodies.radius
        material = bodies.material
        young = materials.young_modulus
        ratio = materials.poisson_ratio
        tan_friction = materials.tan_friction
        owner = pairs.owner
        other = pairs.other
        shear = pairs.shear_force
        last_normal = pairs.normal
        force_out = pairs.force_on_owner
        arm_out = pairs.torque_arm
        penetration = pairs.penetration
        elastic = pairs.elastic_energy
        dissipation = pairs.dissipation
        kinematics_work = pairs.kinematics_work
        max_overlap = 0.0
        for p in numba.prange(owner.shape[0]):
            i = owner[p]
            j = other[p]
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            dz = position[j, 2] - position[i, 2]
            touch = radius[i] + radius[j]
            dist_sq = dx * dx + dy * dy + dz * dz
            if dist_sq >= touch * touch:
                was_touching = penetration[p] > 0.0
                penetration[p] = touch - math.sqrt(dist_sq)
                if not was_touching:
                    continue  # slots already zero: skip the writes (most list pairs are not touching)
                # Yade erases a separated interaction: its shear history is gone.
                shear[p, 0] = 0.0
                shear[p, 1] = 0.0
                shear[p, 2] = 0.0
                force_out[p, 0] = 0.0
                force_out[p, 1] = 0.0
                force_out[p, 2] = 0.0
                arm_out[p, 0] = 0.0
                arm_out[p, 1] = 0.0
                arm_out[p, 2] = 0.0
                elastic[p] = 0.0
                dissipation[p] = 0.0
                kinematics_work[p] = 0.0
                continue
            dist = math.sqrt(dist_sq)
            nx = dx / dist
            ny = dy / dist
            nz = dz / dist
            un = touch - dist
            penetration[p] = un
            ratio_ij = un / min(radius[i], radius[j])
            max_overlap = max(max_overlap, ratio_ij)
            ma = material[i]
            mb = material[j]
            if HERTZ:
                kno, kso = hertz_coefficients(young[ma], radius[i], ratio[ma], young[mb], radius[j], ratio[mb])
                root = math.sqrt(un)
                normal_force = kno * un * root
                ks = kso * root
                energy = 0.4 * kno * un * un * root
            else:
                kn, ks = linear_stiffness(young[ma], radius[i], ratio[ma], young[mb], radius[j], ratio[mb])
                normal_force = kn * un
                energy = 0.5 * kn * un * un
            fsx = 0.0
            fsy = 0.0
            fsz = 0.0
            slip = 0.0
            extra_work = 0.0
            if FRICTION:
                # ScGeom::precompute: rotate the history with the frame, then add -k_s v_t dt (Yade).
                ox = last_normal[p, 0]
                oy = last_normal[p, 1]
                oz = last_normal[p, 2]
                twist = 0.5 * dt * (
                    ox * (spin[i, 0] + spin[j, 0]) + oy * (spin[i, 1] + spin[j, 1]) + oz * (spin[i, 2] + spin[j, 2])
                )
                fsx, fsy, fsz = rotate_shear(shear[p, 0], shear[p, 1], shear[p, 2], ox, oy, oz, nx, ny, nz, twist)
                ri = radius[i]
                rj = radius[j]
                # relative velocity of body 2 w.r.t. body 1 at the contact (c1 = R1 n, c2 = -R2 n)
                # Yade's avoidGranularRatcheting (on by default): translation scaled by (R1+R2)/(R1+R2-u_n)
                tx, ty, tz = tangential_velocity(velocity, spin, i, j, ri, rj, nx, ny, nz, touch / dist)
                rotated_x = fsx
                rotated_y = fsy
                rotated_z = fsz
                fsx -= ks * tx * dt
                fsy -= ks * ty * dt
                fsz -= ks * tz * dt
                tan_phi = min(tan_friction[ma], tan_friction[mb])
                fsx, fsy, fsz, slip = coulomb_cap(fsx, fsy, fsz, normal_force, tan_phi, ks)
                extra_work = shear_kinematics_work(
                    velocity, spin, i, j, nx, ny, nz, touch / dist, un, rotated_x, rotated_y, rotated_z, fsx, fsy, fsz, dt
                )
                energy += 0.5 * (fsx * fsx + fsy * fsy + fsz * fsz) / ks
            shear[p, 0] = fsx
            shear[p, 1] = fsy
            shear[p, 2] = fsz
            last_normal[p, 0] = nx
            last_normal[p, 1] = ny
            last_normal[p, 2] = nz
            fx = -(normal_force * nx + fsx)
            fy = -(normal_force * ny + fsy)
            fz = -(normal_force * nz + fsz)
            force_out[p, 0] = fx
            force_out[p, 1] = fy
            force_out[p, 2] = fz
            arm_out[p, 0] = ny * fz - nz * fy
            arm_out[p, 1] = nz * fx - nx * fz
            arm_out[p, 2] = nx * fy - ny * fx
            elastic[p] = energy
            dissipation[p] = slip
            kinematics_work[p] = extra_work
        return max_overlap

    return compile_variant(pair_forces, parallel, friction=friction, hertz=hertz_mindlin)


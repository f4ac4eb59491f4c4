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
from vppsim.engine.numba.kernels.contacts import add_to_row
from vppsim.engine.numba.laws import relative_motion, rotate_shear, shear_kinematics_work, tangential_velocity


@functools.lru_cache(maxsize=None)
def make_link_kernel(foil_bending: bool, parallel: bool = True):
    """Return ``link_forces(bodies, links, sums, params, store_outputs)``.

    Like the pair kernel, the links are cut into ``sums.shape[0]`` fixed chunks; a chunk adds each link's
    force, torque and shear-kinematics work to both particles' rows in its layer ``sums[chunk]`` and writes the
    link's own history; no writes race. The outputs (force on the first particle, stored energy) are written
    when ``store_outputs``: they are read only between calls, and the time loop asks for them on a call's last step.
    """
    FOIL_BENDING = foil_bending

    def link_forces(bodies, links, sums, params, store_outputs):
        position = bodies.position
        velocity = bodies.velocity
        spin = bodies.angular_velocity
        radius = bodies.radius
        first = links.first
        second = links.second
        rest = links.rest_length
        shear = links.shear_force
        moment = links.bending_moment
        last_normal = links.normal
        force_out = links.force_on_first
        elastic = links.elastic_energy
        dt = params.time_step
        kn_tension = params.link_normal_stiffness
        kn_compression = params.link_normal_stiffness * params.link_compression_factor  # Eq 6
        ks = params.link_shear_stiffness
        half_compliance = 0.5 / ks if ks > 0.0 else 0.0  # a scene without foil links has k_s = 0
        kr = params.link_bending_stiffness
        n_links = first.shape[0]
        n_chunks = sums.shape[0]
        geometry = links.geometry
        for chunk in numba.prange(n_chunks):
            out = sums[chunk]
            lo = chunk * n_links // n_chunks
            hi = (chunk + 1) * n_links // n_chunks
            # Two passes: the square root and the division of every link first, then the forces. In one pass each
            # link's long chain of dependent operations starts with them, and the core cannot overlap one link with
            # the next; split, the forces pass starts from loaded numbers (measured on the Table 1 drive's 12 139
            # links, one thread, same process: 62 -> 46 ns a link, best of 25 interleaved windows).
            for q in range(lo, hi):
                # unsigned body indices: Numba then indexes without its fix-up for negative indices (a shift, a mask
                # and an add per access; measured with the split below: 51 -> 47 ns a link, best of 41 windows)
                a = np.uint64(first[q])
                b = np.uint64(second[q])
                dx = position[b, 0] - position[a, 0]
                dy = position[b, 1] - position[a, 1]
                dz = position[b, 2] - position[a, 2]
                dist = math.sqrt(dx * dx + dy * dy + dz * dz)
                inv_dist = 1.0 / dist
                geometry[q, 0] = dx * inv_dist
                geometry[q, 1] = dy * inv_dist
                geometry[q, 2] = dz * inv_dist
                geometry[q, 3] = dist
                geometry[q, 4] = inv_dist
            for q in range(lo, hi):
                a = np.uint64(first[q])
                b = np.uint64(second[q])
                nx = geometry[q, 0]
                ny = geometry[q, 1]
                nz = geometry[q, 2]
                dist = geometry[q, 3]
                inv_dist = geometry[q, 4]
                ra = radius[a]
                rb = radius[b]
                alpha = (ra + rb) * inv_dist
                un = rest[q] - dist
                kn = kn_compression if un > 0.0 else kn_tension
                normal_force = kn * un
                ox = last_normal[q, 0]
                oy = last_normal[q, 1]
                oz = last_normal[q, 2]
                if ox == 0.0 and oy == 0.0 and oz == 0.0:
                    ox = nx
                    oy = ny
                    oz = nz
                dvx, dvy, dvz, sx, sy, sz, wx, wy, wz, dwx, dwy, dwz = relative_motion(velocity, spin, a, b, ra, rb)
                twist = 0.5 * dt * (ox * sx + oy * sy + oz * sz)
                fsx, fsy, fsz = rotate_shear(shear[q, 0], shear[q, 1], shear[q, 2], ox, oy, oz, nx, ny, nz, twist)
                # Yade's avoidGranularRatcheting, as for contacts: translation scaled by (R1+R2)/(R1+R2-u_n) = (R1+R2)/d
                tx, ty, tz = tangential_velocity(dvx, dvy, dvz, wx, wy, wz, nx, ny, nz, alpha)
                rotated_x = fsx
                rotated_y = fsy
                rotated_z = fsz
                fsx -= ks * tx * dt
                fsy -= ks * ty * dt
                fsz -= ks * tz * dt
                # the contact point sits half the geometric overlap inside each radius (outside for a stretched link)
                geometric_overlap = ra + rb - dist
                work_each = 0.5 * shear_kinematics_work(
                    alpha, geometric_overlap, dvx, dvy, dvz, sx, sy, sz, nx, ny, nz,
                    rotated_x, rotated_y, rotated_z, fsx, fsy, fsz, dt,
                )
                shear[q, 0] = fsx
                shear[q, 1] = fsy
                shear[q, 2] = fsz
                last_normal[q, 0] = nx
                last_normal[q, 1] = ny
                last_normal[q, 2] = nz
                fx = -(normal_force * nx + fsx)
                fy = -(normal_force * ny + fsy)
                fz = -(normal_force * nz + fsz)
                if store_outputs:
                    force_out[q, 0] = fx
                    force_out[q, 1] = fy
                    force_out[q, 2] = fz
                arm_a = ra - 0.5 * geometric_overlap
                arm_b = rb - 0.5 * geometric_overlap
                cx = ny * fz - nz * fy
                cy = nz * fx - nx * fz
                cz = nx * fy - ny * fx
                mx = 0.0
                my = 0.0
                mz = 0.0
                if FOIL_BENDING:
                    # incremental bending moment from the tangential relative spin, carried with the frame
                    mx, my, mz = rotate_shear(moment[q, 0], moment[q, 1], moment[q, 2], ox, oy, oz, nx, ny, nz, twist)
                    wn = dwx * nx + dwy * ny + dwz * nz
                    mx -= kr * (dwx - wn * nx) * dt
                    my -= kr * (dwy - wn * ny) * dt
                    mz -= kr * (dwz - wn * nz) * dt
                    moment[q, 0] = mx
                    moment[q, 1] = my
                    moment[q, 2] = mz
                add_to_row(out, a, fx, fy, fz, arm_a * cx - mx, arm_a * cy - my, arm_a * cz - mz, 0.0, work_each)
                add_to_row(out, b, -fx, -fy, -fz, arm_b * cx + mx, arm_b * cy + my, arm_b * cz + mz, 0.0, work_each)
                if store_outputs:
                    energy = 0.5 * kn * un * un + half_compliance * (fsx * fsx + fsy * fsy + fsz * fsz)
                    if FOIL_BENDING:
                        energy += 0.5 * (mx * mx + my * my + mz * mz) / kr
                    elastic[q] = energy

    return compile_variant(link_forces, parallel, foil_bending=foil_bending)

"""Pressure boundary condition by tributary areas (paper Eqs 3–5), recomputed every step."""

from __future__ import annotations

import numba

from vppsim.engine.numba.compile import KERNEL_OPTIONS


@numba.njit(cache=True, **KERNEL_OPTIONS)
def pressure_chunk(bodies, centres, lo, hi, pressure):
    """F_j = -p A_j on the centre spheres j of centres ``lo:hi``, A_j = Σ_i (P_i - S_j) × (P_{(i+1)%4} - S_j)
    (Eqs 3, 4); compiled on its own: the interaction pass (kernels/interactions.py) calls it for each chunk of the
    centres (``centres``: state.PressureCentres, ``bodies``: state.Bodies).

    ``neighbours`` are ordered so that A_j points outward, hence an underpressure p > 0 pushes the foil inward
    (Eq 5 with the sign of the underpressure). Writes only those centres' rows of ``area`` and ``force``.
    """
    position = bodies.position
    centre = centres.centre
    neighbours = centres.neighbours
    area = centres.area
    force = centres.force
    for c in range(lo, hi):
        s = centre[c]
        sx = position[s, 0]
        sy = position[s, 1]
        sz = position[s, 2]
        ax = 0.0
        ay = 0.0
        az = 0.0
        for k in range(4):
            p = neighbours[c, k]
            q = neighbours[c, (k + 1) % 4]
            ux = position[p, 0] - sx
            uy = position[p, 1] - sy
            uz = position[p, 2] - sz
            vx = position[q, 0] - sx
            vy = position[q, 1] - sy
            vz = position[q, 2] - sz
            ax += uy * vz - uz * vy  # Eq 3
            ay += uz * vx - ux * vz
            az += ux * vy - uy * vx
        area[c, 0] = ax  # Eq 4
        area[c, 1] = ay
        area[c, 2] = az
        force[c, 0] = -pressure * ax  # Eq 5
        force[c, 1] = -pressure * ay
        force[c, 2] = -pressure * az

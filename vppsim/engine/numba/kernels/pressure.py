"""Pressure boundary condition by tributary areas (paper Eqs 3–5), recomputed every step."""

from __future__ import annotations

import numba

from vppsim.engine.numba.compile import KERNEL_OPTIONS
from vppsim.engine.numba.kernels.flat import flat_index


@numba.njit(cache=True, **KERNEL_OPTIONS)
def pressure_chunk(bodies, centres, lo, hi, pressure):
    """F_j = -p A_j on the centre spheres j of centres ``lo:hi``, A_j = Σ_i (P_i - S_j) × (P_{(i+1)%4} - S_j)
    (Eqs 3, 4); compiled on its own: the interaction pass (kernels/interactions.py) calls it for each chunk of the
    centres (``centres``: state.PressureCentres, ``bodies``: state.Bodies).

    ``neighbours`` are ordered so that A_j points outward, hence an underpressure p > 0 pushes the foil inward
    (Eq 5 with the sign of the underpressure). Writes only those centres' rows of ``area`` and ``force``.
    """
    # the (rows, width) arrays as flat views, indexed by flat_index (kernels/flat.py)
    position = bodies.position.reshape(-1)
    centre = centres.centre
    neighbours = centres.neighbours.reshape(-1)
    area = centres.area.reshape(-1)
    force = centres.force.reshape(-1)
    for c in range(lo, hi):
        s = centre[c]
        sx = position[flat_index(s, 3, 0)]
        sy = position[flat_index(s, 3, 1)]
        sz = position[flat_index(s, 3, 2)]
        ax = 0.0
        ay = 0.0
        az = 0.0
        for k in range(4):
            p = neighbours[flat_index(c, 4, k)]
            q = neighbours[flat_index(c, 4, (k + 1) % 4)]
            ux = position[flat_index(p, 3, 0)] - sx
            uy = position[flat_index(p, 3, 1)] - sy
            uz = position[flat_index(p, 3, 2)] - sz
            vx = position[flat_index(q, 3, 0)] - sx
            vy = position[flat_index(q, 3, 1)] - sy
            vz = position[flat_index(q, 3, 2)] - sz
            ax += uy * vz - uz * vy  # Eq 3
            ay += uz * vx - ux * vz
            az += ux * vy - uy * vx
        area[flat_index(c, 3, 0)] = ax  # Eq 4
        area[flat_index(c, 3, 1)] = ay
        area[flat_index(c, 3, 2)] = az
        force[flat_index(c, 3, 0)] = -pressure * ax  # Eq 5
        force[flat_index(c, 3, 1)] = -pressure * ay
        force[flat_index(c, 3, 2)] = -pressure * az

"""Which walls each particle may touch before the next neighbour-list build (the particle-wall list).

A particle is a candidate of a wall when its gap to the wall at the build is below its radius plus the skin.
The list stays valid while no particle and no wall has moved more than half the skin since the build (the body
kernel reports the particles' largest shift, the time loop the walls'): a gap then shrinks by less than the skin,
so a particle left out cannot reach its wall. The body kernel visits only a particle's candidates, instead of
every wall for every particle.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def wall_candidates(position, radius, point, normal, cylinder, skin):
    """CSR of each particle's candidate walls: (start (N+1,) int64, wall (K,) int32), plane walls 0..W-1 and the
    cylinder as W. The test is the body kernel's own gap (signed distance to a plane along its normal; the
    cylinder's radius less the distance from the axis) against radius + skin, so a particle on the far side of a
    plane, which that kernel treats as overlapping it, is a candidate too. A cylinder of radius 0 (none, or the
    fill tube taken away) has no candidates."""
    n = position.shape[0]
    n_planes = point.shape[0]
    start = np.zeros(n + 1, dtype=np.int64)
    wall = np.empty(n * (n_planes + 1), dtype=np.int32)
    count = 0
    for a in range(n):
        reach = radius[a] + skin
        for w in range(n_planes):
            gap = (
                (position[a, 0] - point[w, 0]) * normal[w, 0]
                + (position[a, 1] - point[w, 1]) * normal[w, 1]
                + (position[a, 2] - point[w, 2]) * normal[w, 2]
            )
            if gap < reach:
                wall[count] = w
                count += 1
        if cylinder[0] > 0.0 and cylinder[0] - math.sqrt(position[a, 0] ** 2 + position[a, 1] ** 2) < reach:
            wall[count] = n_planes
            count += 1
        start[a + 1] = count
    return start, wall[:count].copy()

"""Neighbour search: a cell list builds a Verlet half list (i < j) within r_i + r_j + skin.

The list is rebuilt when a particle has moved more than skin/2 since the last build; buffers are sized by a
count pass, so no pair is ever dropped. Shear history survives a rebuild by matching (i, j) in the old rows.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from vppsim.engine.numba.kernels.contacts import pair_coefficients
from vppsim.engine.numba.state import Pairs

FREE = 0


@numba.njit(cache=True)
def _cell_grid(position, cell_size, max_cells):
    """Cell coordinates of every particle on a grid covering the bounding box (capped in total cells)."""
    n = position.shape[0]
    low = np.empty(3)
    high = np.empty(3)
    for d in range(3):
        low[d] = position[:, d].min()
        high[d] = position[:, d].max()
    size = cell_size
    while True:
        # count cells in floating point: for a scattered (diverging) cloud the int64 product would overflow
        total = 1.0
        for d in range(3):
            total *= math.floor((high[d] - low[d]) / size) + 1.0
        if total <= max_cells:
            break
        size *= 1.26
    dims = np.empty(3, dtype=np.int64)
    for d in range(3):
        dims[d] = max(1, int(math.floor((high[d] - low[d]) / size)) + 1)
    cell = np.empty(n, dtype=np.int64)
    coords = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for d in range(3):
            c = int(math.floor((position[i, d] - low[d]) / size))
            coords[i, d] = min(max(c, 0), dims[d] - 1)
        cell[i] = (coords[i, 0] * dims[1] + coords[i, 1]) * dims[2] + coords[i, 2]
    return cell, coords, dims


@numba.njit(cache=True)
def _counting_sort(keys, n_keys):
    """Stable grouping of indices by integer key: (start (n_keys+1,), members)."""
    start = np.zeros(n_keys + 1, dtype=np.int64)
    for k in keys:
        start[k + 1] += 1
    for k in range(n_keys):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    members = np.empty(keys.shape[0], dtype=np.int64)
    for idx in range(keys.shape[0]):
        k = keys[idx]
        members[fill[k]] = idx
        fill[k] += 1
    return start, members


@numba.njit(inline="always", cache=True)
def _excluded(i, j, motion, partners):
    if motion[i] != FREE and motion[j] != FREE:
        return True  # neither can move: the contact changes no motion
    for k in range(partners.shape[1]):
        if partners[i, k] == j:
            return True  # bonded neighbours interact through their link only
    return False


@numba.njit(parallel=True, cache=True)
def _count_and_fill(position, radius, motion, partners, skin, cell_start, cell_members, coords, dims, row_start, other, fill):
    n = position.shape[0]
    for i in numba.prange(n):
        count = 0
        base = row_start[i] if fill else 0
        for ox in range(-1, 2):
            cx = coords[i, 0] + ox
            if cx < 0 or cx >= dims[0]:
                continue
            for oy in range(-1, 2):
                cy = coords[i, 1] + oy
                if cy < 0 or cy >= dims[1]:
                    continue
                for oz in range(-1, 2):
                    cz = coords[i, 2] + oz
                    if cz < 0 or cz >= dims[2]:
                        continue
                    c = (cx * dims[1] + cy) * dims[2] + cz
                    for m in range(cell_start[c], cell_start[c + 1]):
                        j = cell_members[m]
                        if j <= i:
                            continue
                        dx = position[j, 0] - position[i, 0]
                        dy = position[j, 1] - position[i, 1]
                        dz = position[j, 2] - position[i, 2]
                        reach = radius[i] + radius[j] + skin
                        if dx * dx + dy * dy + dz * dz >= reach * reach:
                            continue
                        if _excluded(i, j, motion, partners):
                            continue
                        if fill:
                            other[base + count] = j
                        count += 1
        if fill:
            # sort the row by j (rows are short): a deterministic order independent of the grid
            lo = row_start[i]
            hi = row_start[i + 1]
            for a in range(lo + 1, hi):
                value = other[a]
                b = a - 1
                while b >= lo and other[b] > value:
                    other[b + 1] = other[b]
                    b -= 1
                other[b + 1] = value
        else:
            row_start[i + 1] = count


@numba.njit(parallel=True, cache=True)
def _carry_history(
    row_start, other, old_row_start, old_other, old_shear, old_normal, old_penetration, shear, normal, penetration
):
    """Copy the history of pairs present in both lists (rows sorted by j: merge walk): shear force, normal, and
    the last penetration (the pair kernel uses it to know whether a separating pair still holds a history)."""
    n = row_start.shape[0] - 1
    for i in numba.prange(n):
        q = old_row_start[i]
        q_end = old_row_start[i + 1]
        for p in range(row_start[i], row_start[i + 1]):
            j = other[p]
            while q < q_end and old_other[q] < j:
                q += 1
            if q < q_end and old_other[q] == j:
                for d in range(3):
                    shear[p, d] = old_shear[q, d]
                    normal[p, d] = old_normal[q, d]
                penetration[p] = old_penetration[q]


@numba.njit(cache=True)
def _build(position, radius, motion, partners, skin):
    n = position.shape[0]
    reach = 2.0 * radius.max() + skin
    cell, coords, dims = _cell_grid(position, reach, max(27, 8 * n))
    n_cells = dims[0] * dims[1] * dims[2]
    cell_start, cell_members = _counting_sort(cell, n_cells)
    row_start = np.zeros(n + 1, dtype=np.int64)
    dummy = np.empty(0, dtype=np.int32)
    _count_and_fill(position, radius, motion, partners, skin, cell_start, cell_members, coords, dims, row_start, dummy, False)
    for i in range(n):
        row_start[i + 1] += row_start[i]
    other = np.empty(row_start[n], dtype=np.int32)
    _count_and_fill(position, radius, motion, partners, skin, cell_start, cell_members, coords, dims, row_start, other, True)
    owner = np.empty(row_start[n], dtype=np.int32)
    for i in range(n):
        for p in range(row_start[i], row_start[i + 1]):
            owner[p] = i
    return row_start, other, owner


def empty_pairs(n_particles: int) -> Pairs:
    """A list with no pairs (scenes without granular contact)."""
    zero3 = np.zeros((0, 3))
    return Pairs(
        row_start=np.zeros(n_particles + 1, dtype=np.int64),
        other=np.zeros(0, dtype=np.int32),
        owner=np.zeros(0, dtype=np.int32),
        normal_coefficient=np.zeros(0),
        shear_coefficient=np.zeros(0),
        tan_friction=np.zeros(0),
        shear_force=zero3,
        normal=zero3.copy(),
        penetration=np.zeros(0),
        elastic_energy=np.zeros(0),
        chunk_start=np.zeros(2, dtype=np.int64),
    )


def history_pairs(n_particles: int, owner, other, shear_force, normal, penetration) -> Pairs:
    """A list that holds only the history of the given pairs (P,) (owner < other, sorted by owner, then other:
    the order of a built list), for :func:`build_pairs` to carry into the next list (a saved state restored)."""
    owner = np.asarray(owner, dtype=np.int32)
    row_start = np.zeros(n_particles + 1, dtype=np.int64)
    np.cumsum(np.bincount(owner, minlength=n_particles), out=row_start[1:])
    n_pairs = owner.shape[0]
    return Pairs(
        row_start=row_start,
        other=np.asarray(other, dtype=np.int32),
        owner=owner,
        normal_coefficient=np.zeros(n_pairs),
        shear_coefficient=np.zeros(n_pairs),
        tan_friction=np.zeros(n_pairs),
        shear_force=np.array(shear_force, dtype=float).reshape(n_pairs, 3),
        normal=np.array(normal, dtype=float).reshape(n_pairs, 3),
        penetration=np.array(penetration, dtype=float),
        elastic_energy=np.zeros(n_pairs),
        chunk_start=np.array([0, n_pairs], dtype=np.int64),
    )


def build_pairs(bodies, materials, partners, skin: float, hertz: bool, previous: Pairs | None = None) -> Pairs:
    """Build the Verlet half list for the bodies' current positions (``bodies``: state.Bodies), with the contact
    law's per-pair constants (``hertz``: Hertz-Mindlin coefficients, else linear stiffnesses), carrying shear
    history from ``previous``."""
    radius = bodies.radius
    row_start, other, owner = _build(bodies.position, radius, bodies.motion, partners, skin)
    normal_coefficient, shear_coefficient, tan_friction = pair_coefficients(
        hertz, owner, other, radius, bodies.material, materials.young_modulus, materials.poisson_ratio,
        materials.tan_friction,
    )
    n_pairs = other.shape[0]
    shear = np.zeros((n_pairs, 3))
    normal = np.zeros((n_pairs, 3))
    penetration = np.full(n_pairs, -1.0)
    if previous is not None and previous.other.shape[0]:
        _carry_history(
            row_start,
            other,
            previous.row_start,
            previous.other,
            previous.shear_force,
            previous.normal,
            previous.penetration,
            shear,
            normal,
            penetration,
        )
    return Pairs(
        row_start=row_start,
        other=other,
        owner=owner,
        normal_coefficient=normal_coefficient,
        shear_coefficient=shear_coefficient,
        tan_friction=tan_friction,
        shear_force=shear,
        normal=normal,
        penetration=penetration,
        elastic_energy=np.zeros(n_pairs),
        chunk_start=np.array([0, n_pairs], dtype=np.int64),
    )

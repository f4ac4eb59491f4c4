"""Neighbour search: a cell list builds a Verlet half list (i < j) within r_i + r_j + skin.

The list is rebuilt when a particle has moved more than skin/2 since the last build; one search fills rows
with room for the previous list's longest and a quarter more, and a row that outgrows it sends the search round
once more with room for it, so no pair is ever dropped. Shear history survives a rebuild by matching (i, j) in the
old rows.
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
    """Cell coordinates of every particle on a grid covering the bounding box, of cells ``cell_size`` m wide or
    wider (capped at ``max_cells`` cells in total): (cell (N,), coords (N, 3), dims (3,), the cells' width [m])."""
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
    return cell, coords, dims, size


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
def _search(
    position, radius, motion, partners, skin, cell_start, cell_members, coords, dims, cell_size, found, row_length
):
    """Every i's partners j > i within r_i + r_j + skin: the first ``found.shape[1]`` of them into ``found[i]`` (in
    the cells' order), how many there are in all into ``row_length[i]``. Particle i searches the cells within
    r_i + r_max + skin of its own, ``ceil(that / cell_size)`` either side along each axis: one for the smallest
    particles when the cells are r_min + r_max + skin wide, two for larger ones."""
    n = position.shape[0]
    capacity = found.shape[1]
    largest = radius.max()
    for i in numba.prange(n):
        count = 0
        # two particles in cells k apart along an axis are more than (k - 1) cell widths apart
        span = int(math.ceil((radius[i] + largest + skin) / cell_size))
        for ox in range(-span, span + 1):
            cx = coords[i, 0] + ox
            if cx < 0 or cx >= dims[0]:
                continue
            for oy in range(-span, span + 1):
                cy = coords[i, 1] + oy
                if cy < 0 or cy >= dims[1]:
                    continue
                # the cells along z of one (x, y) column are consecutive in the grid's order, so their members are
                # one run of cell_members: one loop over a strip of cells, not one per cell
                column = (cx * dims[1] + cy) * dims[2]
                first = column + max(coords[i, 2] - span, 0)
                last = column + min(coords[i, 2] + span, dims[2] - 1)
                for m in range(cell_start[first], cell_start[last + 1]):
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
                    if count < capacity:
                        found[i, count] = j
                    count += 1
        row_length[i] = count


@numba.njit(parallel=True, cache=True)
def _gather_rows(found, row_start, other):
    """Row i of the list, ``other[row_start[i]:row_start[i + 1]]``, from ``found[i]``, sorted by j (rows are short):
    an order independent of the grid."""
    n = row_start.shape[0] - 1
    for i in numba.prange(n):
        lo = row_start[i]
        hi = row_start[i + 1]
        for a in range(lo, hi):
            value = found[i, a - lo]
            b = a - 1
            while b >= lo and other[b] > value:
                other[b + 1] = other[b]
                b -= 1
            other[b + 1] = value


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
def _build(position, radius, motion, partners, skin, row_capacity):
    """The half list (row_start (N+1,), other (P,), owner (P,)) in one search when no row holds more than
    ``row_capacity`` pairs; a longer row is found by a second search with room for it."""
    n = position.shape[0]
    # cells as wide as the reach of the smallest particle to the largest: the many small foil spheres then search
    # their 27 neighbour cells of a grid 1.3 mm wide, not of one 2.05 mm wide (the Table-1 scene), and the few granules
    # two cells either side; a scene of one size searches 27 cells of 2 r + skin, as with one reach for all
    reach = (radius.min() + radius.max()) + skin
    cell, coords, dims, size = _cell_grid(position, reach, max(27, 8 * n))
    n_cells = dims[0] * dims[1] * dims[2]
    cell_start, cell_members = _counting_sort(cell, n_cells)
    found = np.empty((n, row_capacity), dtype=np.int32)
    row_length = np.zeros(n, dtype=np.int64)
    _search(position, radius, motion, partners, skin, cell_start, cell_members, coords, dims, size, found, row_length)
    longest = 0
    for i in range(n):
        longest = max(longest, row_length[i])
    if longest > row_capacity:
        found = np.empty((n, longest), dtype=np.int32)
        _search(
            position, radius, motion, partners, skin, cell_start, cell_members, coords, dims, size, found, row_length
        )
    row_start = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        row_start[i + 1] = row_start[i] + row_length[i]
    other = np.empty(row_start[n], dtype=np.int32)
    _gather_rows(found, row_start, other)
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
        friction_dissipation=np.zeros(0),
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
        friction_dissipation=np.zeros(n_pairs),
        chunk_start=np.array([0, n_pairs], dtype=np.int64),
    )


#: Room per row of a list built without an earlier one (the longest rows: 9 in the settled bench column, skin
#: 0.1 r; 7 in the Table-1 drive).
FIRST_ROW_CAPACITY = 16


def row_capacity(previous: Pairs | None) -> int:
    """Room per row for the next search: the longest row of the ``previous`` list and a quarter more (rows change
    little between builds; one that outgrows it costs a second search, not a pair)."""
    if previous is None or previous.row_start.shape[0] < 2:
        return FIRST_ROW_CAPACITY
    longest = int(np.diff(previous.row_start).max())
    return max(FIRST_ROW_CAPACITY, longest + longest // 4 + 1)


def build_pairs(bodies, materials, partners, skin: float, hertz: bool, previous: Pairs | None = None) -> Pairs:
    """Build the Verlet half list for the bodies' current positions (``bodies``: state.Bodies), with the contact
    law's per-pair constants (``hertz``: Hertz-Mindlin coefficients, else linear stiffnesses), carrying shear
    history from ``previous`` (whose slip the caller has booked to the bodies: contacts.add_pair_friction)."""
    radius = bodies.radius
    row_start, other, owner = _build(bodies.position, radius, bodies.motion, partners, skin, row_capacity(previous))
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
        friction_dissipation=np.zeros(n_pairs),
        chunk_start=np.array([0, n_pairs], dtype=np.int64),
    )

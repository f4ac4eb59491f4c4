"""Flat, unsigned indexing of the engine's row arrays inside the hot kernels.

The pair, link, pressure, body and near-pair kernels take each (rows, width) array of the state (positions,
velocities, spins (N, 3), contact histories (P, 3), the interaction sums (chunks, N, 6)) as its flat view,
``array.reshape(-1)`` (the same memory, no copy), and address element [row, column] as ``flat_index(row, width,
column)``; the wall pass, over a few hundred particles, indexes its own arrays 2-D and only its layer of the sums
flat. Why: indexed as 2-D, every access multiplies
the row by the array's row stride, a run-time value (Numba cannot know that a row holds three numbers), and keeps
that stride in a register or on the stack; and a signed index gets Numba's fix-up for negative indices (a shift, a
mask and an add). With an unsigned row and a constant width and column the address is one shift-and-add, and the
link kernel's gather loop lost its spills to the stack (about 100 instructions a link before, 65 after). Measured
on the Table-1 drive's 12 139 foil links, hand-written copies of the link kernel alone on one thread (15 interleaved
rounds, medians): 2-D with unsigned link indices 1.135x, flat 1.17x the kernel before. The whole step, side by side
with the 2-D kernels (``benchmarks/compare_trees.py``, 10 rounds): the Table-1 drive 1.12x on one thread and 1.17x
on two, the bench column 1.00x and 1.06x; the trajectories are the same to the last bit.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(inline="always", cache=True)
def flat_index(row, width, column):
    """Index of element [``row``, ``column``] of a C-contiguous (rows, ``width``) array in its flat view, unsigned
    (``row`` a non-negative integer; ``width`` and ``column`` constants, which LLVM folds)."""
    return np.uint64(row) * np.uint64(width) + np.uint64(column)

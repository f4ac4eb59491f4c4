"""vppsim.engine.numba: the built-in DEM engine (structure-of-arrays state, compiled multi-step loop).

Threading layer: OpenMP first, then TBB, then Numba's workqueue, unless the user chose one with
NUMBA_THREADING_LAYER or NUMBA_THREADING_LAYER_PRIORITY. On the 2-core development machine the settled
column runs 1.87x faster on two threads than on one with OpenMP and 1.68-1.71x with TBB (`vppsim bench`,
best of 5 windows): the engine launches two short parallel regions per step, and GNU OpenMP's fork-join is
cheaper. GNU OpenMP is not fork-safe; vppsim's own worker processes are spawned, never forked. Numba reads
the priority at the first parallel launch, and every kernel lives below this package, so this runs first.
"""

import os

import numba

if "NUMBA_THREADING_LAYER" not in os.environ and "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ:
    numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]

"""Wall time of one neighbour-list build on the Table-1 drive state (the `table1-drive` bench scene).

    PYTHONPATH=<tree> python benchmarks/neighbour_build.py [--builds 40] [--threads 1,2]

Builds the list (``neighbours.build_pairs``: the search, the law's per-pair constants and the shear history carried
from the current list) of the saved Table-1 drive state ``--builds`` times on each thread count and prints the best
and the median [ms] and the pairs listed. The drive rebuilds about every 400 steps at the default skin (0.8 r_min;
every ~90 at 0.2) while the bench's windows, which start where its amplitude ramps in, rebuild rarely, so the build
is timed here on its own. To compare two trees, run this for each in turn, a few times alternating (the machine
drifts from minute to minute): in session 18, medians on two threads 7.0-7.3 ms at 51c68d1 and 2.8-3.2 ms at
872c9da, on one 12.8-14.2 and 4.1-5.1 ms (at the skin of 0.2 r_min of then).
"""

from __future__ import annotations

import argparse
import statistics
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--builds", type=int, default=40, help="timed builds per thread count")
    parser.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    args = parser.parse_args()

    import numba

    from vppsim.bench import table1_drive
    from vppsim.engine.numba.neighbours import build_pairs

    sim = table1_drive(2)
    bodies = sim.bodies

    def build():
        return build_pairs(bodies, sim.materials, sim.links.partners, sim.params.skin, sim.effects.hertz_mindlin,
                           sim.pairs)

    for threads in (int(t) for t in args.threads.split(",")):
        numba.set_num_threads(threads)
        pairs = build()  # compiled (or loaded) and warmed outside the timed builds
        walls = []
        for _ in range(args.builds):
            start = time.perf_counter()
            build()
            walls.append(time.perf_counter() - start)
        best, median = min(walls) * 1e3, statistics.median(walls) * 1e3
        print(f"{threads} thread(s): build best {best:.2f} ms, median {median:.2f} ms ({pairs.other.shape[0]} pairs, "
              f"{bodies.radius.shape[0]} bodies)")


if __name__ == "__main__":
    main()

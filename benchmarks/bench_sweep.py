"""Sweep benchmark: 4 reduced runs on 1 worker process, then on 2, and the parallel efficiency.

    .venv/bin/python benchmarks/bench_sweep.py [--size tiny|reduced] [--workers 2]

Efficiency = T(1 worker) / (workers x T(workers)): 1.0 when the runs spread perfectly over the workers. Both
timings are of whole sweeps (worker start-up, imports and Numba cache loading included) that run all 4 points
(``force``), after a warm-up sweep that fills every worker's Numba cache slot, so compilation is not timed.
'tiny' is the sweep tests' study (:mod:`vppsim.sweep.tiny_study`, about 6 s a run in a warm process, so
start-up weighs in); 'reduced' is studies/quick.yaml with 2 drive cycles (about 20 s a run on an idle core).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from vppsim.sweep import run_sweep
from vppsim.sweep.tiny_study import TINY_OVERRIDES

REPOSITORY = Path(__file__).resolve().parents[1]
QUICK_STUDY = REPOSITORY / "studies" / "quick.yaml"

#: studies/quick.yaml with 2 drive cycles instead of 5.
REDUCED_OVERRIDES = ("excitation.cycles=2",)

#: The 4 runs [Pa].
UNDERPRESSURE_AXIS = "loading.underpressure=20e3,40e3,60e3,80e3"


def timed_sweep(items: list[str], workers: int, results_root: Path) -> float:
    """Wall time [s] of a forced sweep of ``items`` on ``workers`` local processes; fails if a run failed."""
    started = time.perf_counter()
    summary = run_sweep(
        QUICK_STUDY, items, workers=workers, results_root=results_root, force=True, show_progress=False
    )
    elapsed = time.perf_counter() - started
    if summary.failed:
        raise SystemExit(f"{len(summary.failed)} run(s) failed: {[row.note for row in summary.failed]}")
    return elapsed


def main(arguments: list[str] | None = None) -> float:
    """Run the benchmark, print the timings and the efficiency, and return the efficiency."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=("tiny", "reduced"), default="reduced")
    parser.add_argument("--workers", type=int, default=2)
    options = parser.parse_args(arguments)
    overrides = TINY_OVERRIDES if options.size == "tiny" else REDUCED_OVERRIDES
    items = [*overrides, UNDERPRESSURE_AXIS]
    with tempfile.TemporaryDirectory(prefix="vppsim-bench-sweep-") as scratch:
        root = Path(scratch)
        timed_sweep([*TINY_OVERRIDES, "loading.underpressure=20e3,40e3"], options.workers, root / "warm-up")
        serial = timed_sweep(items, 1, root / "serial")
        parallel = timed_sweep(items, options.workers, root / "parallel")
    efficiency = serial / (options.workers * parallel)
    print(f"sweep of 4 {options.size} runs: 1 worker {serial:.1f} s, {options.workers} workers {parallel:.1f} s")
    print(f"speed-up {serial / parallel:.2f}, parallel efficiency {efficiency:.2f}")
    return efficiency


if __name__ == "__main__":
    main(sys.argv[1:])

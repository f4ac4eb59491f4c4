"""Step rate of the real drive (or the fill) at several Verlet skins, in paired windows in one process.

    python benchmarks/skin_pairs.py [--scene table1-drive|table1-fill|quick-drive] [--skins 0.2,0.5,0.8]
        [--window 5000] [--rounds 12] [--threads 2] [--fill-steps 100000]

Copies one state once per skin (``numerics.neighbour_skin``: a fraction of the smallest radius) and advances the
copies in turn, one window each (the order reversed every round), so that every skin samples the same spells of a
noisy machine. A skin changes no force, only where the list builds fall. Scenes:

- ``table1-drive``: the bench's saved Table-1 drive state (``vppsim.bench.table1_drive``) with the drive at full
  amplitude (its one-cycle ramp skipped), where the builds come every ~90 steps at 0.2 r_min;
- ``table1-fill``: the Table-1 fill, ``--fill-steps`` steps from its start;
- ``quick-drive``: ``studies/quick.yaml`` run through its pressurise stage, then its drive at full amplitude.

Prints per skin the median and best µs per step, the builds per window, the pairs listed at the end, and the median
and quartiles of the paired ratios (the first skin's window time over this skin's: above 1, this skin is faster).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time


def start_state(scene: str, threads: int, fill_steps: int):
    """The Simulation every skin's copy starts from."""
    from vppsim import bench
    from vppsim.engine import driver

    if scene == "table1-drive":
        sim = bench.table1_drive(threads)
        sim.controls.drive_time_origin = sim.time - sim.controls.drive_ramp_time
        return sim
    if scene == "table1-fill":
        port, run = bench.study_run(bench.STUDIES / "paper_table1.yaml", [], threads)
        driver.FillStage().begin(run)
        port.sim.advance(fill_steps)
        return port.sim
    if scene == "quick-drive":
        port, run = bench.study_run(bench.STUDIES / "quick.yaml", [], threads)
        run.run(until="pressurise")
        run.apply_numerics("oscillate")
        driver.OscillateStage().begin(run)
        sim = port.sim
        sim.controls.drive_time_origin = sim.time - sim.controls.drive_ramp_time
        return sim
    raise SystemExit(f"unknown scene {scene!r}: table1-drive, table1-fill or quick-drive")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="table1-drive")
    parser.add_argument("--skins", default="0.2,0.5,0.8", help="comma-separated skins, fractions of r_min")
    parser.add_argument("--window", type=int, default=5000, help="steps per window")
    parser.add_argument("--rounds", type=int, default=12, help="windows per skin")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--fill-steps", type=int, default=100_000, help="table1-fill: steps run before the windows")
    args = parser.parse_args()

    start = start_state(args.scene, args.threads, args.fill_steps)
    smallest_radius = float(start.bodies.radius.min())
    skins = [float(value) for value in args.skins.split(",")]
    simulations = {}
    for skin in skins:
        sim = copy.deepcopy(start)
        sim.set_skin(skin * smallest_radius)
        simulations[skin] = sim
    step_times = {skin: [] for skin in skins}
    builds = {skin: [] for skin in skins}
    for round_number in range(args.rounds):
        for skin in skins if round_number % 2 == 0 else skins[::-1]:
            sim = simulations[skin]
            builds_before = sim.neighbour_builds
            began = time.perf_counter()
            sim.advance(args.window)
            step_times[skin].append((time.perf_counter() - began) / args.window)
            builds[skin].append(sim.neighbour_builds - builds_before)
    print(f"{args.scene}: {start.bodies.radius.shape[0]} bodies, {args.rounds} windows of {args.window} steps per skin")
    first = step_times[skins[0]]
    for skin in skins:
        ratios = [a / b for a, b in zip(first, step_times[skin])]
        low, _, high = statistics.quantiles(ratios, n=4)
        print(f"skin {skin:g} r_min: median {statistics.median(step_times[skin]) * 1e6:.1f} us/step, best "
              f"{min(step_times[skin]) * 1e6:.1f}; {statistics.mean(builds[skin]):.1f} builds a window; "
              f"{simulations[skin].pairs.other.shape[0]} pairs listed; paired ratio {skins[0]:g}/{skin:g} median "
              f"{statistics.median(ratios):.3f} (quartiles {low:.3f}-{high:.3f})")


if __name__ == "__main__":
    main()

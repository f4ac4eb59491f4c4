"""Are this machine's cores equal, and do they slow each other down? Each thread of a parallel region timed on its
own, on plain arithmetic and on the bench scenes' steps, part by part.

    python benchmarks/core_balance.py [--rounds 10] [--threads 2] [--scenes column,table1-drive]

The engine splits every pass into one run per thread, fixed in advance (so its sums do not depend on timing), and
a pass ends when its slowest thread does. On the 2-core KVM machine of sessions 17-23 one core often ran 15-25 %
slower than the other for minutes, on arithmetic alone, and which one changed from process to process: two threads
then reach at most about twice the slower core's speed over the faster's, whatever the engine does. This script
shows whether that is happening here:

* ``arithmetic``: every thread runs the same loop of independent multiply-adds (no memory traffic), first on each
  CPU alone (the others idle), then on all at once; a core whose speed drops when the other runs shares something
  with it (execution units, power, the host's scheduling); from the two, per round, the most a statically split
  loop can gain from the extra threads in that spell (threads x the faster CPU alone over the slowest thread at
  once) and what a split balanced to each thread's speed could (the sum of the threads' speeds at once);
* the scenes (``column``, ``table1-drive``: vppsim/bench.py): each chunk of the interaction pass timed part by part
  (its pairs, links, pressure centres, wall contacts), then the body pass, as in a step; ``alone``: one thread runs
  the chunks in turn, and the body pass; ``at once``: every thread its chunk, as the engine runs them; ``swapped``:
  every thread the other's chunk, so a slow thread (not a heavy chunk) stays slow. A chunk's time at once over its
  time alone is what running beside the other threads costs it (shared caches, memory bandwidth), apart from any
  imbalance between the chunks. The modes take turns on one state, which moves on without new near pairs or
  neighbour lists: these are timings of the same work, not a simulation.

Each thread reads its core's cycle counter before and after its share; the counts are converted to seconds against
``time.perf_counter``. Reported: the best and the median over the rounds of 100 repeats each (the arithmetic), the
median over the rounds (the scenes).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

import vppsim.engine.numba  # noqa: F401  (the engine's threading layer, OpenMP first)
from vppsim import bench
from vppsim.engine.numba.kernels.bodies import make_body_kernel
from vppsim.engine.numba.kernels.contacts import make_near_pairs, make_pair_chunk
from vppsim.engine.numba.kernels.links import make_link_chunk
from vppsim.engine.numba.kernels.pressure import pressure_chunk
from vppsim.engine.numba.kernels.walls import make_wall_chunk
from vppsim.engine.numba.step import _subset

REPEATS = 100
ARITHMETIC_ROUNDS = 50_000  # multiply-add rounds per repeat: about 0.1 ms


@intrinsic
def cycle_counter(typingctx):
    """The core's cycle counter (LLVM's readcyclecounter: the TSC on x86), as an unsigned 64-bit count."""

    def codegen(context, builder, signature, args):
        import llvmlite.ir as ir

        function = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=ir.FunctionType(ir.IntType(64), []))
        return builder.call(function, [])

    return types.uint64(), codegen


@numba.njit
def _multiply_adds(n):
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 1.0
    x = 1.0000001
    y = 1e-9
    for _ in range(n):
        a0 = a0 * x + y
        a1 = a1 * x + y
        a2 = a2 * x + y
        a3 = a3 * x + y
        a4 = a4 * x + y
        a5 = a5 * x + y
        a6 = a6 * x + y
        a7 = a7 * x + y
    return a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7


@numba.njit(parallel=True)
def _arithmetic(repeats, n, counts, checksum):
    """Every thread's cycles over ``repeats`` loops of ``n`` multiply-add rounds, into ``counts[thread]``."""
    for _ in range(repeats):
        for thread in numba.prange(counts.shape[0]):
            began = cycle_counter()
            checksum[thread] += _multiply_adds(n)
            counts[thread] += cycle_counter() - began


def _arithmetic_alone(seconds: float, threads: int) -> np.ndarray:
    """The arithmetic loop on one thread, run on each of the first ``threads`` CPUs of this process in turn, the
    others idle [s per repeat], shape (threads,)."""
    allowed = os.sched_getaffinity(0)
    cpus = sorted(allowed)[:threads]
    numba.set_num_threads(1)
    counts = np.zeros(1, dtype=np.uint64)
    checksum = np.zeros(1)
    per_cpu = np.empty(len(cpus))
    try:
        for index, cpu in enumerate(cpus):
            os.sched_setaffinity(0, {cpu})  # this thread only: the one that runs a single-threaded prange
            counts[:] = 0
            _arithmetic(REPEATS, ARITHMETIC_ROUNDS, counts, checksum)
            per_cpu[index] = counts[0] * seconds / REPEATS
    finally:
        os.sched_setaffinity(0, allowed)
        numba.set_num_threads(threads)
    return per_cpu


PARTS = ("pairs", "links", "pressure", "walls")


def _scene_step(effects):
    """A step of a scene, timed part by part: each chunk's pairs, links, pressure and wall contacts (the interaction
    pass of kernels/interactions.py, each part only where the scene has it), then the body pass."""
    flags = dataclasses.asdict(effects)
    GRANULAR_CONTACT = effects.granular_contact
    FOIL_LINKS = effects.foil_links
    PRESSURE = effects.pressure
    WALLS = effects.plane_walls or effects.cylinder_wall or effects.fill_tube
    pair_chunk = make_pair_chunk(effects.friction, effects.hertz_mindlin)
    link_chunk = make_link_chunk(effects.foil_bending)
    wall_chunk = make_wall_chunk(effects.plane_walls, effects.cylinder_wall, effects.fill_tube, effects.friction,
                                 effects.hertz_mindlin, effects.drive)
    advance_bodies = make_body_kernel(**_subset(flags, make_body_kernel), parallel=True)

    @numba.njit(parallel=True)
    def scene_step(repeats, bodies, pairs, near, near_end, sums, links, centres, walls, params, gravity_z, pressure,
                   counts, body_counts, shift):
        """``counts[thread, part]``: cycles of each thread's parts; ``body_counts[0]``: the body passes'."""
        n_chunks = sums.shape[0]
        n_links = links.first.shape[0]
        n_centres = centres.centre.shape[0]
        n_wall_particles = walls.candidate_particle.shape[0]
        for _ in range(repeats):
            for thread in numba.prange(n_chunks):
                chunk = (thread + shift) % n_chunks
                out = sums[chunk].reshape(-1)
                began = cycle_counter()
                if GRANULAR_CONTACT:
                    pair_chunk(bodies, pairs, near, out, pairs.chunk_start[chunk], near_end[chunk], params.time_step,
                               False)
                after_pairs = cycle_counter()
                if FOIL_LINKS:
                    link_chunk(bodies, links, params, out, chunk * n_links // n_chunks,
                               (chunk + 1) * n_links // n_chunks, False)
                after_links = cycle_counter()
                if PRESSURE:
                    pressure_chunk(bodies, centres, chunk * n_centres // n_chunks, (chunk + 1) * n_centres // n_chunks,
                                   pressure)
                after_pressure = cycle_counter()
                if WALLS:
                    wall_chunk(bodies, walls, params, out, chunk * n_wall_particles // n_chunks,
                               (chunk + 1) * n_wall_particles // n_chunks, 0.0, False)
                counts[thread, 0] += after_pairs - began
                counts[thread, 1] += after_links - after_pairs
                counts[thread, 2] += after_pressure - after_links
                counts[thread, 3] += cycle_counter() - after_pressure
            before_bodies = cycle_counter()
            advance_bodies(bodies, sums, centres, params, gravity_z, 0.0, False)
            body_counts[0] += cycle_counter() - before_bodies

    return scene_step


def _scene_state(scene: str, threads: int) -> tuple:
    """The bench scene's simulation after 20 steps, as the arguments of a scene step (its near pairs gathered)."""
    sim = bench.column_simulation(bench.settled_column(), threads) if scene == "column" else bench.table1_drive(threads)
    sim.advance(20)
    pairs, sums = sim._chunked_pairs(), sim._interaction_sums()
    near = np.empty(pairs.other.shape[0], dtype=np.int64)
    near_end = np.empty(sums.shape[0], dtype=np.int64)
    make_near_pairs(True)(sim.bodies, pairs, near, near_end, 0.01 * sim.params.skin)
    return sim.effects, (sim.bodies, pairs, near, near_end, sums, sim.links, sim.centres, sim.walls, sim.params,
                         sim.controls.gravity_z, sim.controls.pressure)


def _time_scene(scene: str, threads: int, rounds: int, seconds: float) -> None:
    """Each chunk's parts alone (one thread runs the chunks in turn), at once (``threads`` threads) and at once
    with the chunks swapped between the threads, rounds interleaved; medians over the rounds [µs per step]."""
    effects, state = _scene_state(scene, threads)
    scene_step = _scene_step(effects)
    modes = (("at once", threads, 0), ("alone", 1, 0), ("at once, swapped", threads, 1))
    per_mode = {label: ([], []) for label, _, _ in modes}
    for _ in range(rounds):
        for label, mode_threads, shift in modes:
            numba.set_num_threads(mode_threads)
            counts = np.zeros((threads, len(PARTS)), dtype=np.uint64)
            body_counts = np.zeros(1, dtype=np.uint64)
            scene_step(REPEATS, *state, counts, body_counts, shift)
            per_mode[label][0].append(counts * seconds / REPEATS * 1e6)
            per_mode[label][1].append(body_counts[0] * seconds / REPEATS * 1e6)
    numba.set_num_threads(threads)
    alone = np.median(np.array(per_mode["alone"][0]), axis=0)
    for label, _, shift in modes:
        parts = np.median(np.array(per_mode[label][0]), axis=0)
        for thread in range(threads):
            chunk = (thread + shift) % threads
            spelled = ", ".join(f"{name} {parts[thread, k]:6.1f}" for k, name in enumerate(PARTS))
            slower = parts[thread].sum() / alone[chunk].sum()
            print(f"{scene} {label:17s} chunk {chunk} (thread {thread}): {spelled} = {parts[thread].sum():6.1f} µs"
                  f" ({slower:.2f}x alone)")
        print(f"{scene} {label:17s} body pass {np.median(per_mode[label][1]):6.1f} µs")


def _seconds_per_count() -> float:
    @numba.njit
    def read():
        return cycle_counter()

    read()
    began, counted = time.perf_counter(), read()
    time.sleep(0.2)
    return (time.perf_counter() - began) / float(read() - counted)


def _report(label: str, per_round: np.ndarray, unit: str = "thread") -> None:
    """One line per thread (or CPU): best and median over the rounds [µs per repeat]."""
    for index in range(per_round.shape[1]):
        times = per_round[:, index] * 1e6
        print(f"{label:32s} {unit} {index}: best {times.min():7.1f} µs, median {np.median(times):7.1f} µs")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--scenes", default="column,table1-drive", help="comma-separated: column, table1-drive")
    args = parser.parse_args()
    numba.set_num_threads(args.threads)
    seconds = _seconds_per_count()

    counts = np.zeros(args.threads, dtype=np.uint64)
    checksum = np.zeros(args.threads)
    rounds, alone, ceilings, balanced = [], [], [], []
    for _ in range(args.rounds):
        alone.append(_arithmetic_alone(seconds, args.threads))
        counts[:] = 0
        _arithmetic(REPEATS, ARITHMETIC_ROUNDS, counts, checksum)
        rounds.append(counts * seconds / REPEATS)
        # a statically split loop of this arithmetic on all threads, over the same loop on the faster CPU alone
        ceilings.append(args.threads * alone[-1].min() / rounds[-1].max())
        # the same work shared in proportion to each thread's speed (a dynamic schedule at no cost)
        balanced.append(alone[-1].min() * np.sum(1.0 / rounds[-1]))
    _report("arithmetic, each CPU alone", np.array(alone), unit="CPU   ")
    _report("arithmetic, all at once", np.array(rounds))
    print(f"{'static split over one thread':32s} median {np.median(ceilings):.2f}x "
          f"(rounds {min(ceilings):.2f}-{max(ceilings):.2f}x; {args.threads} would be equal, uncontended cores)")
    print(f"{'balanced split over one thread':32s} median {np.median(balanced):.2f}x "
          f"(rounds {min(balanced):.2f}-{max(balanced):.2f}x)")

    for scene in args.scenes.split(","):
        _time_scene(scene, args.threads, args.rounds, seconds)


if __name__ == "__main__":
    main()

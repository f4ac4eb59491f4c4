"""Throughput benchmarks (``vppsim bench``): particle-steps per second, measured side by side in one process.

Scenes:

* ``column`` — 10 000 granules (r = 1 mm, Table 1 material) poured into a rigid cylinder on a plate
  (``benchmarks/make_column.py``), a random frictional packing at rest;
* ``quick`` — the whole protocol of studies/quick.yaml; each stage's rate is reported;
* ``table1`` — the Table 1 damper (9163 foil spheres + granules), timed over the first steps of filling;
* ``table1-drive`` — the Table 1 damper filled and pressurised (``benchmarks/make_table1_drive.py``), in its drive:
  the stage that takes most of a Table-1 run, with the drive's numerics (mass scaling, no damping).

Timings are wall-clock and noisy; compare only entries of one run (ratios), never against fixed limits. Each
entry is the best of ``repeats`` timed windows, taken in turn across the entries (a slow spell of a shared
machine then hits one window of each entry, and the best window is the one it missed).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from pathlib import Path

import numpy as np

from vppsim.engine.numba.simulation import Simulation
from vppsim.scene.primitives import poured_column_scene
from vppsim.scene.scene import Scene

STUDIES = Path(__file__).resolve().parent.parent / "studies"

#: The Table 1 damper's state at the end of its hold (positions, velocities, spins, link and contact histories;
#: foil first), written by benchmarks/make_table1_drive.py with the engine of a8be0e5.
TABLE1_DRIVE = Path(__file__).resolve().parent / "data" / "table1_drive.npz"

#: Drive steps run before timing the Table 1 drive: the first list build and the drive's first motion (the
#: drive's numerics change the masses the saved velocities met) stay out of the timed windows.
DRIVE_WARMUP_STEPS = 1_000

#: Column settling before timing (the poured packing is at rest; this builds the shear history).
SETTLE_STEPS = 2_000
#: Cundall's λ of the column, in its settling and in its timed windows alike. At 0.2 (the windows' until session 14)
#: the settled column came apart within its window: its touching pairs fell from 1.19 to 0.11 per granule within
#: 750 steps (its overlaps are nanometres, and the packing rattles them open), so the windows timed mostly pairs that
#: do not touch; at 0.7 they stay at 1.2 (tests/cli/test_cli_bench.py).
COLUMN_DAMPING = 0.7
COLUMN_TIME_STEP = 3.0e-7  # s, 0.3 of the P-wave estimate of 1 mm granules of 1 GPa, 1050 kg/m³


@dataclasses.dataclass
class BenchEntry:
    scene: str
    backend: str
    threads: int
    particles: int
    steps: int
    wall_time: float
    particle_steps_per_second: float
    note: str = ""

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _simulation(scene: Scene, threads: int, parallel: bool | None = None) -> Simulation:
    sim = Simulation(
        scene, time_step=COLUMN_TIME_STEP, local_damping=COLUMN_DAMPING, skin=0.1 * float(scene.radii.min()),
        threads=threads,
    )
    if parallel is not None:
        sim.parallel = parallel
    return sim


#: Timed windows per entry; the entry reports the fastest.
REPEATS = 3


def _time_steps(sim: Simulation, steps: int) -> float:
    sim.advance(10)  # compile (or load from cache) and warm up outside the timed window
    start = time.perf_counter()
    sim.advance(steps)
    return time.perf_counter() - start


def _best_times(simulations: list[Simulation], steps: int, repeats: int) -> tuple[list[float], list[Simulation]]:
    """Shortest wall time [s] of ``steps`` steps of each simulation over ``repeats`` rounds, one window of each
    simulation per round, and each simulation's state at the end of its last window. Every window starts from a
    copy of the simulation as given, so all windows of an entry do the same work (a packing's contacts open and
    close as it evolves, and the cost with them)."""
    best = [float("inf")] * len(simulations)
    ends: list[Simulation] = list(simulations)
    for _ in range(repeats):
        for k, sim in enumerate(simulations):
            window = copy.deepcopy(sim)
            best[k] = min(best[k], _time_steps(window, steps))
            ends[k] = window
    return best, ends


def touching_pairs_per_particle(sim: Simulation) -> float:
    """Touching particle pairs of ``sim``'s neighbour list per particle (wall contacts not counted)."""
    return np.count_nonzero(sim.pairs.penetration > 0.0) / sim.bodies.radius.shape[0]


def settled_column() -> Simulation:
    """The poured column after a short run at the Table-1 density (contact history built, not timed)."""
    sim = Simulation(poured_column_scene(), time_step=COLUMN_TIME_STEP, local_damping=COLUMN_DAMPING, skin=0.1e-3)
    sim.advance(SETTLE_STEPS)
    return sim


def column_simulation(settled: Simulation, threads: int, **effect_changes: bool) -> Simulation:
    """The settled column (:func:`settled_column`) as a bench entry on ``threads`` threads (parallel kernels from 2),
    at the bench's numerics, with the EffectSet fields in ``effect_changes`` switched; its first list build carries
    the settled shear history over."""
    scene = dataclasses.replace(settled.scene, positions=settled.bodies.position.copy())
    scene = dataclasses.replace(scene, effects=dataclasses.replace(scene.effects, **effect_changes))
    sim = _simulation(scene, threads, parallel=threads > 1)
    # the history, not the settling's slip: that is in the settled simulation's ledger, not this one's
    sim.pairs = settled.pairs._replace(friction_dissipation=np.zeros_like(settled.pairs.friction_dissipation))
    return sim


#: A window whose packing ends with fewer than this fraction of its touching pairs timed a looser packing than the
#: scene's (the bench's own column keeps its 1.2 per granule within a fifth through 1000 steps:
#: tests/cli/test_cli_bench.py).
HELD_FRACTION = 0.8


def packing_note(start: float, end: float) -> str:
    """How the column's packing held over a window, from its touching pairs per granule at the start and the end;
    says how many it lost when they fell below :data:`HELD_FRACTION` (the rate then times a looser packing than the
    scene's)."""
    note = f"{start:.2f} -> {end:.2f} touching pairs per granule over the window"
    if end < HELD_FRACTION * start:
        note += f" (it lost {100.0 * (1.0 - end / start):.0f} % of them: a looser packing than the scene's)"
    return note


#: The column's effect variants (label, EffectSet fields switched), each timed on one thread from the settled
#: packing with its history, as the column's own entries: where the packing holds, the difference in rate is that
#: effect's cost. Without an effect the packing need not hold (without the cylinder, the damping or friction its
#: nanometre overlaps open within a window, and open contacts cost less than touching ones), so each entry's note
#: gives the touching pairs per granule at the window's start and end (:func:`packing_note`).
EFFECT_VARIANTS: dict[str, dict[str, bool]] = {
    "all effects": {},
    "without friction": {"friction": False},
    "without local damping": {"local_damping": False},
    "without gravity": {"gravity": False},
    "without the cylinder wall": {"cylinder_wall": False},
}


def bench_column(threads_list: list[int], steps: int, effects: bool = True, repeats: int = REPEATS) -> list[BenchEntry]:
    """Rates of the settled column for each thread count, then (``effects``) of each of :data:`EFFECT_VARIANTS` on
    one thread, all timed in turn; each note says how the packing held over the window."""
    settled = settled_column()
    variants = [(threads, "", {}) for threads in threads_list]
    if effects:
        variants += [(1, f"{label}; ", changes) for label, changes in EFFECT_VARIANTS.items()]
    simulations = [column_simulation(settled, threads, **changes) for threads, _, changes in variants]
    n_particles = settled.scene.n_particles
    start = touching_pairs_per_particle(settled)
    walls, ends = _best_times(simulations, steps, repeats)
    return [
        BenchEntry(
            "column", "numba", threads, n_particles, steps, wall, steps * n_particles / wall,
            note=prefix + packing_note(start, touching_pairs_per_particle(end)),
        )
        for (threads, prefix, _), wall, end in zip(variants, walls, ends)
    ]


def study_run(study: Path, overrides: list[str], threads: int):
    """A fresh Numba engine port of ``study`` (with the ``field=value`` ``overrides``) on ``threads`` threads and its
    protocol run, not yet started: ``(port, run)``."""
    from vppsim.engine import driver
    from vppsim.engine.backend import scene_geometry
    from vppsim.engine.numba.backend import NumbaBackend
    from vppsim.scene.build import build_protocol, build_scene
    from vppsim.spec.load import load_spec

    spec = load_spec(study, [*overrides, f"numerics.threads={threads}"])
    scene, protocol = build_scene(spec), build_protocol(spec)
    port = NumbaBackend().port(scene, protocol)
    return port, driver.ProtocolRun(port, dataclasses.asdict(protocol), scene_geometry(scene))


def bench_study(name: str, study: Path, overrides: list[str], threads: int, steps: int | None) -> list[BenchEntry]:
    """Per-stage rates of a study's protocol (``steps`` None: the whole protocol; else the first fill steps)."""
    from vppsim.engine import driver

    port, run = study_run(study, overrides, threads)
    scene = port.scene
    if steps is not None:
        driver.FillStage().begin(run)  # the fill stage's effects and loads, as the driver sets them
        wall = _time_steps(port.sim, steps)
        return [
            BenchEntry(name, "numba", threads, scene.n_particles, steps, wall, steps * scene.n_particles / wall, "fill")
        ]
    start = time.perf_counter()
    completed, failure = run.run()
    result = port.result(run, start, completed=completed, failure=failure)
    after_fill = port.particle_count()
    entries = []
    for stage in result.stages:
        if stage.steps == 0:
            continue
        particles = scene.n_particles if stage.name == "fill" else after_fill
        rate = stage.steps * particles / stage.wall_time
        entries.append(BenchEntry(name, "numba", threads, particles, stage.steps, stage.wall_time, rate, stage.name))
    return entries


def _first_particles(scene: Scene, positions: np.ndarray) -> Scene:
    """``scene`` with only its first len(``positions``) particles, placed at ``positions`` (N, 3) m, at rest."""
    n = positions.shape[0]
    per_particle = {name: getattr(scene, name)[:n] for name in ("radii", "masses", "material", "kind", "motion")}
    return dataclasses.replace(scene, positions=np.array(positions), velocities=None, **per_particle)


def table1_drive(threads: int, overrides: tuple[str, ...] = ()) -> Simulation:
    """The Table 1 damper at the end of its hold, set up for the drive as the driver does it (effects, loads, the
    drive's numerics; ``overrides``: further ``field=value`` settings of the study), after
    :data:`DRIVE_WARMUP_STEPS` drive steps (not timed).

    The saved state restores every particle's position, velocity and spin, the foil links' shear forces and the
    shear history of the touching contacts. The study's granules are all alike, so the saved packing's granules
    are the study's first ones."""
    from vppsim.engine import driver
    from vppsim.engine.backend import scene_geometry
    from vppsim.engine.numba.backend import NumbaBackend
    from vppsim.engine.numba.neighbours import history_pairs
    from vppsim.scene.build import build_protocol, build_scene
    from vppsim.spec.load import load_spec

    spec = load_spec(STUDIES / "paper_table1.yaml", [f"numerics.threads={threads}", *overrides])
    study_scene = build_scene(spec)
    protocol = build_protocol(spec, study_scene)
    with np.load(TABLE1_DRIVE) as saved:
        state = {name: saved[name] for name in saved.files}
    scene = _first_particles(study_scene, state["positions"])
    port = NumbaBackend().port(scene, protocol)
    sim = port.sim
    sim.bodies.entered[:] = 1  # every saved granule is inside the envelope
    port.end_fill()
    run = driver.ProtocolRun(port, dataclasses.asdict(protocol), scene_geometry(scene))
    run.apply_numerics("oscillate")
    driver.OscillateStage().begin(run)
    underpressure = float(state["underpressure"])
    port.set_loads(pressure=underpressure, pressure_target=underpressure, pressure_rate=0.0)
    sim.bodies.velocity[:] = state["velocities"]
    sim.bodies.angular_velocity[:] = state["angular_velocities"]
    sim.links.shear_force[:] = state["link_shear_force"]
    sim.links.normal[:] = state["link_normal"]
    walls = sim.walls
    particle, slot = state["wall_particle"], state["wall_slot"]
    walls.shear_force[particle, slot] = state["wall_shear_force"]
    walls.contact_normal[particle, slot] = state["wall_contact_normal"]
    walls.penetration[particle, slot] = state["wall_penetration"]
    # the first neighbour-list build carries this history over (as in the column)
    sim.pairs = history_pairs(
        scene.n_particles, state["pair_owner"], state["pair_other"], state["pair_shear_force"], state["pair_normal"],
        state["pair_penetration"],
    )
    port.advance(DRIVE_WARMUP_STEPS)
    return sim


def bench_table1_drive(threads_list: list[int], steps: int, repeats: int = REPEATS) -> list[BenchEntry]:
    """Rates of the Table 1 drive for each thread count (the best of ``repeats`` windows from the same state)."""
    simulations = [table1_drive(threads) for threads in threads_list]
    walls, ends = _best_times(simulations, steps, repeats)
    return [
        BenchEntry(
            "table1-drive", "numba", threads, sim.bodies.radius.shape[0], steps, wall,
            steps * sim.bodies.radius.shape[0] / wall,
            note=f"drive, time step {sim.time_step:.3g} s, {sim.contact_count()} -> {end.contact_count()} contacts "
            "over the window",
        )
        for threads, sim, wall, end in zip(threads_list, simulations, walls, ends)
    ]


def run_benchmarks(scenes: list[str], threads_list: list[int], steps: int, repeats: int = REPEATS) -> list[BenchEntry]:
    """All requested benchmark entries, in one process (so their ratios are meaningful); ``repeats`` timed
    windows per column entry."""
    entries: list[BenchEntry] = []
    for scene in scenes:
        if scene == "column":
            entries += bench_column(threads_list, steps, repeats=repeats)
        elif scene == "quick":
            entries += bench_study("quick", STUDIES / "quick.yaml", [], max(threads_list), None)
        elif scene == "table1":
            for threads in threads_list:
                entries += bench_study("table1", STUDIES / "paper_table1.yaml", [], threads, steps)
        elif scene == "table1-drive":
            entries += bench_table1_drive(threads_list, steps, repeats)
        else:
            raise ValueError(f"unknown benchmark scene {scene!r}; choose from column, quick, table1, table1-drive")
    return entries


def speedup(entries: list[BenchEntry], scene: str = "column") -> float | None:
    """Rate on the most threads over the rate on one thread, for entries of ``scene`` with all effects."""
    rates = {
        e.threads: e.particle_steps_per_second
        for e in entries
        if e.scene == scene and not e.note.startswith(("all", "without"))
    }
    if 1 in rates and len(rates) > 1:
        return rates[max(rates)] / rates[1]
    return None


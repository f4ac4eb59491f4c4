"""Yade's own step rate on a vppsim benchmark scene, for ``vppsim bench --backends numba,yade``.

The scene goes through the same Yade script as a run (mode ``bench``): the same materials, walls and engines,
energy tracking on, but no Python hooks (the column has no pressure, membrane or drive). Yade times
``O.run(steps)`` itself after a warm-up, so its start-up, the scene construction and the collider's first
sort are not counted.

The column's rigid cylinder, which a run refuses (see :mod:`vppsim.engine.yade.backend`), is built here from
facets: a polygonal tube costs Yade about what a cylinder would, and a step rate does not need the exact wall.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from vppsim.engine.yade.backend import run_yade, write_inputs
from vppsim.scene.primitives import column_scene
from vppsim.scene.timestep import critical_time_step

#: Benchmark scenes Yade can run.
SCENES = ("column",)

#: Steps run before the timed window (collider set-up, first contacts).
WARMUP_STEPS = 50

#: Facets around the column's cylinder (a 64-gon: its flats lie within 0.12 % of the radius).
CYLINDER_SEGMENTS = 64

#: Local damping of the column, as in the Numba column benchmark.
COLUMN_LOCAL_DAMPING = 0.2


def benchmark_yade(
    scene_name: str, threads: int, steps: int, *, granules: int = 10_000, timeout: float | None = 3600.0
) -> dict:
    """Yade's rate on ``scene_name`` with ``threads`` OpenMP threads over ``steps`` timed steps.

    ``granules``: size of the column (the benchmark's is 10 000; tests use a small one).

    Returns the keys of the Numba bench entries: scene, backend ('yade'), threads, particles, steps,
    wall_time (s, inside Yade), particle_steps_per_second, note. Raises ValueError for a scene Yade cannot run.
    """
    if scene_name not in SCENES:
        raise ValueError(f"the Yade benchmark runs the scene(s) {', '.join(SCENES)}, not '{scene_name}'")
    scene = column_scene(granules)
    time_step = 0.3 * critical_time_step(scene)["p_wave"]
    config = {
        "mode": "bench",
        "time_step": time_step,
        "protocol": None,
        "numerics": {"local_damping": COLUMN_LOCAL_DAMPING, "max_overlap_ratio": 1.0},
        "bench": {"steps": int(steps), "warmup_steps": WARMUP_STEPS, "cylinder_segments": CYLINDER_SEGMENTS},
    }
    with tempfile.TemporaryDirectory(prefix="vppsim-yade-bench-") as name:
        workdir = Path(name)
        script = write_inputs(workdir, scene, config)
        run_yade(script, workdir, threads=threads, timeout=timeout)
        measured = json.loads((workdir / "bench.json").read_text())
    wall_time = float(measured["wall_time"])
    particles = int(measured["particles"])
    return {
        "scene": scene_name,
        "backend": "yade",
        "threads": int(measured["threads"]),
        "particles": particles,
        "steps": int(steps),
        "wall_time": wall_time,
        "particle_steps_per_second": particles * steps / wall_time,
        "note": f"Yade {measured['yade_version']}, O.run timed inside Yade; cylinder as {CYLINDER_SEGMENTS} facets",
    }

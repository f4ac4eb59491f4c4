"""The 'yade' backend: runs a Scene through the Protocol in Yade DEM (the paper's own framework).

The backend writes the Scene's arrays (``scene.npz``) and the protocol and parameters (``run.json``) into a
temporary work directory, copies the Yade-side script (:mod:`vppsim.engine.yade.script_template`, a plain
Python file run by Yade's interpreter, which cannot import vppsim: the engine port) and the protocol driver
(:mod:`vppsim.engine.driver`, numpy only, the same module the Numba backend runs) next to them, runs
``yade -n -x -j <threads> script.py`` as a subprocess, and reads the histories the script recorded
(``outputs.npz``: histories and a summary) back into a :class:`~vppsim.engine.result.RunResult` of the run.nc schema.

What is reproduced, and how, is described in the script's docstring. Effects Yade cannot reproduce identically
are refused with :class:`~vppsim.engine.backend.UnsupportedEffect` before anything runs:

* ``hertz_mindlin``: Yade's MindlinPhys law differs in details (shear stiffness update, damping options) from
  the Numba engine's Hertz-Mindlin kernel, so it would not be the same model;
* ``cylinder_wall``: Yade has no rigid cylinder whose inside is the contact side; facets would make a polygon,
  a different wall;
* plane walls that are not axis-aligned (Yade's ``Wall`` is a plane normal to x, y or z).

Filling a foil envelope is reproduced: the scene's fill tube (a granules-only cylinder of radius s_rm + r_kf
continuing the envelope upward, removed after filling) gets the Numba engine's contact law, applied to the
granules from Python every step (see :func:`fill_tube_record`).

The numerics follow the Numba backend's: the engine starts with the first integrating stage's
(:func:`~vppsim.engine.backend.first_numerics`) and the driver gives each stage its own (masses = physical x
the class's factor, local damping, time step: ``YadePort.set_numerics``); the weight is the physical mass x g in
every stage (a permanent force on each free sphere, not Newton's gravity, which would act on the scaled mass).

Energy terms come from Yade's ``O.energy`` where Yade books them and are accumulated by the script otherwise;
see :class:`YadePort` in the script for the mapping. The damping dissipation is Yade's own estimate
(dt λ Σ|F_i||v_i| per component, the weight included in F), which differs from the Numba engine's exact work of
the damping force by O(dt); the residual of the ledger shows that difference.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import importlib.resources
import json
import math
import os
import shutil
import subprocess
import tempfile
import threading
import time as wallclock
from pathlib import Path
from typing import Any

import numpy as np

from vppsim.sources import engine_version
from vppsim.engine.backend import (
    Capabilities, CheckpointSink, StageProgress, UnsupportedEffect, check_time_steps, first_numerics,
)
from vppsim.engine import driver
from vppsim.engine.result import RunResult
from vppsim.scene.protocol import Protocol
from vppsim.scene.scene import EffectSet, ParticleKind, Scene

INSTALL_COMMAND = "apt-get install -y yade"

#: Effects the Yade script reproduces exactly as the Numba engine computes them (EffectSet field names).
SUPPORTED_EFFECTS: frozenset[str] = frozenset(
    {
        "granular_contact",
        "friction",
        "gravity",
        "local_damping",
        "foil_links",
        "foil_bending",
        "pressure",
        "plane_walls",
        "fill_membrane",
        "fill_tube",
        "drive",
    }
)

#: Lines of Yade's output quoted in an error message.
LOG_TAIL_LINES = 40

PROGRESS_PREFIX = "VPPSIM_PROGRESS "

#: The line the script prints after writing ``partial_outputs.npz``.
CHECKPOINT_LINE = "VPPSIM_CHECKPOINT"


class YadeRunFailed(RuntimeError):
    """The Yade subprocess failed or timed out; the message quotes the tail of its log."""


@functools.lru_cache(maxsize=None)
def yade_version(executable: str = "yade") -> str | None:
    """Version string of the Yade on PATH (e.g. '2023.02a'), None when it is missing or does not start."""
    path = shutil.which(executable)
    if path is None:
        return None
    try:
        completed = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return None
    for line in completed.stdout.splitlines():
        if line.startswith("Yade version:"):
            return line.split(":", 1)[1].strip()
    return None


def _plane_record(plane) -> dict[str, Any]:
    """A plane wall as the script needs it; raises UnsupportedEffect for a plane Yade's Wall cannot represent."""
    normal = np.asarray(plane.normal, dtype=float)
    axis = int(np.argmax(np.abs(normal)))
    if not math.isclose(abs(normal[axis]), 1.0, abs_tol=1e-12):
        raise UnsupportedEffect(
            f"backend 'yade' represents plane walls by Yade's axis-aligned Wall; the {plane.kind.name.lower()} has "
            f"the normal {normal.tolist()}, which is not along x, y or z. Use the 'numba' backend for inclined walls."
        )
    return {
        "kind": int(plane.kind),
        "axis": axis,
        "sense": 1 if normal[axis] > 0 else -1,
        "point": [float(c) for c in plane.point],
        "motion": int(plane.motion),
        "young_modulus": float(plane.young_modulus),
        "poisson_ratio": float(plane.poisson_ratio),
        "friction_angle": float(plane.friction_angle),
    }


def fill_tube_record(scene: Scene) -> dict[str, float] | None:
    """The scene's fill tube as the script needs it (radius [m], the granule material's Young modulus [Pa],
    Poisson ratio and the tangent of its friction angle), None when the scene has none."""
    tube = scene.fill_tube
    if tube is None:
        return None
    return {
        "radius": float(tube.radius),
        "young_modulus": float(tube.young_modulus),
        "poisson_ratio": float(tube.poisson_ratio),
        "tan_friction": float(math.tan(tube.friction_angle)),
    }


def write_inputs(workdir: Path, scene: Scene, config: dict[str, Any]) -> Path:
    """Write ``scene.npz``, ``run.json`` and ``script.py`` into ``workdir``; returns the script's path.

    ``config`` holds the mode-specific entries (mode, time_step, protocol, bench, restart_directory); the
    scene-derived ones are added here. The protocol driver and the module of every registered stage the protocol
    names that is not built in are copied next to the script (``stage_modules`` lists them).
    """
    n = scene.n_particles
    lattice = scene.lattice
    law = scene.link_law
    velocities = np.zeros((n, 3)) if scene.velocities is None else np.asarray(scene.velocities, dtype=float)
    np.savez(
        workdir / "scene.npz",
        positions=np.asarray(scene.positions, dtype=float),
        radii=np.asarray(scene.radii, dtype=float),
        masses=np.asarray(scene.masses, dtype=float),
        material=np.asarray(scene.material, dtype=np.int32),
        kind=np.asarray(scene.kind, dtype=np.int8),
        motion=np.asarray(scene.motion, dtype=np.int8),
        velocities=velocities,
        material_young_modulus=np.asarray(scene.materials.young_modulus, dtype=float),
        material_poisson_ratio=np.asarray(scene.materials.poisson_ratio, dtype=float),
        material_friction_angle=np.asarray(scene.materials.friction_angle, dtype=float),
        links=np.zeros((0, 2), np.int32) if lattice is None else np.asarray(lattice.links, dtype=np.int32),
        link_rest_length=np.zeros(0) if lattice is None else np.asarray(lattice.link_rest_length, dtype=float),
        centres=np.zeros(0, np.int32) if lattice is None else np.asarray(lattice.centres, dtype=np.int32),
        centre_neighbours=(
            np.zeros((0, 4), np.int32) if lattice is None else np.asarray(lattice.centre_neighbours, dtype=np.int32)
        ),
    )
    cylinder = scene.cylinder
    shutil.copyfile(driver.__file__, workdir / "driver.py")
    stage_modules = []
    for index, source in enumerate(driver.stage_modules((config.get("protocol") or {}).get("stages") or ())):
        stage_modules.append(str(workdir / f"stage_{index}.py"))
        shutil.copyfile(source, stage_modules[-1])
    full_config = {
        "restart_directory": None,
        **config,
        "stage_modules": stage_modules,
        "fill_tube": fill_tube_record(scene),
        "effects": dataclasses.asdict(scene.effects),
        "planes": [_plane_record(plane) for plane in scene.planes],
        "cylinder": None if cylinder is None else dataclasses.asdict(cylinder),
        "gravity": [float(g) for g in scene.gravity],
        "link_law": {
            "normal_stiffness": 0.0 if law is None else float(law.normal_stiffness),
            "shear_stiffness": 0.0 if law is None else float(law.shear_stiffness),
            "compression_factor": 1.0 if law is None else float(law.compression_factor),
            "bending_stiffness": 0.0 if law is None else float(law.bending_stiffness),
        },
    }
    (workdir / "run.json").write_text(json.dumps(full_config, indent=1))
    script = workdir / "script.py"
    script.write_text(importlib.resources.files("vppsim.engine.yade").joinpath("script_template.py").read_text())
    return script


class _ProgressRelay:
    """Turns the script's ``VPPSIM_PROGRESS <stage> <done> <total>`` lines into StageProgress calls."""

    def __init__(self, progress: StageProgress | None) -> None:
        self.progress = progress
        self.stage: str | None = None

    def line(self, text: str) -> None:
        if self.progress is None:
            return
        stage, done, total = text[len(PROGRESS_PREFIX):].split()
        if stage != self.stage:
            self.close()
            self.progress.start_stage(stage, float(total), "s")
            self.stage = stage
        self.progress.advance_to(float(done))

    def close(self) -> None:
        if self.progress is not None and self.stage is not None:
            self.progress.end_stage()
        self.stage = None


def run_yade(
    script: Path,
    workdir: Path,
    *,
    threads: int,
    executable: str = "yade",
    timeout: float | None = None,
    progress: StageProgress | None = None,
    on_checkpoint=None,
) -> list[str]:
    """Run ``yade -n -x -j threads script`` in ``workdir``; returns its log lines. Raises YadeRunFailed.

    ``on_checkpoint`` (no arguments) is called each time the script reports partial outputs.
    """
    command = [executable, "-n", "-x", "-j", str(threads), str(script)]
    environment = {**os.environ, "VPPSIM_YADE_WORKDIR": str(workdir), "OMP_NUM_THREADS": str(threads)}
    log: collections.deque[str] = collections.deque(maxlen=LOG_TAIL_LINES)
    relay = _ProgressRelay(progress)
    process = subprocess.Popen(
        command, cwd=workdir, env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
    )
    timed_out = threading.Event()

    def kill_on_timeout() -> None:
        timed_out.set()
        process.kill()

    timer = threading.Timer(timeout, kill_on_timeout) if timeout else None
    if timer is not None:
        timer.start()
    try:
        assert process.stdout is not None
        for line in process.stdout:
            line = line.rstrip("\n")
            if line.startswith(PROGRESS_PREFIX):
                relay.line(line)
            elif line == CHECKPOINT_LINE:
                if on_checkpoint is not None:
                    on_checkpoint()
            else:
                log.append(line)
        code = process.wait()
    finally:
        if timer is not None:
            timer.cancel()
        relay.close()
    tail = "\n".join(log)
    if timed_out.is_set():
        raise YadeRunFailed(f"Yade did not finish within {timeout:.0f} s and was stopped. Last lines of its log:\n{tail}")
    if code != 0:
        raise YadeRunFailed(f"Yade exited with status {code} running {script}. Last lines of its log:\n{tail}")
    return list(log)


class YadeBackend:
    """Yade DEM as a vppsim backend (a reference for the Numba engine on identical scenes).

    Options: ``threads`` (Yade's -j; default numerics.threads, 0 = all cores), ``timeout`` (s of wall time
    before the Yade process is stopped; default none), ``executable`` (default 'yade'), ``keep_workdir``
    (a directory path: keep the inputs, script and outputs there instead of a temporary directory).
    """

    name = "yade"

    def __init__(
        self,
        threads: int | None = None,
        timeout: float | None = None,
        executable: str = "yade",
        keep_workdir: str | None = None,
    ) -> None:
        self.threads = threads
        self.timeout = timeout
        self.executable = executable
        self.keep_workdir = keep_workdir

    def capabilities(self) -> Capabilities:
        return Capabilities(
            effects=SUPPORTED_EFFECTS,
            notes=(
                "Yade DEM subprocess: linear Cundall-Strack contacts (FrictPhys), CohFrictPhys foil links (Eq 6 "
                "by a per-step stiffness switch), axis-aligned plate walls, the fill tube as a Python-side law; "
                "no Hertz-Mindlin, no rigid cylinder wall"
            ),
        )

    def availability(self) -> str | None:
        if shutil.which(self.executable) is None:
            return f"the '{self.executable}' program (Yade DEM) is not on PATH. Install it with: {INSTALL_COMMAND}"
        if yade_version(self.executable) is None:
            return (
                f"'{self.executable} --version' did not run or did not print a Yade version. Reinstall Yade with: "
                f"{INSTALL_COMMAND}"
            )
        return None

    def resolve_threads(self, protocol: Protocol) -> int:
        threads = self.threads if self.threads is not None else protocol.numerics.threads
        return threads if threads > 0 else (os.cpu_count() or 1)

    def run(
        self,
        scene: Scene,
        protocol: Protocol,
        *,
        progress: StageProgress | None = None,
        checkpoint: CheckpointSink | None = None,
        restart: Path | None = None,
    ) -> RunResult:
        """Run ``scene`` through ``protocol`` in Yade.

        ``checkpoint`` receives the partial result (``completed`` False) the script writes when the driver asks
        for one (see the script's docstring); ``restart`` is the driver's restart directory (Yade's O.save and the
        script's own state go there), from whose newest checkpoint the run resumes.
        """
        self.capabilities().check(self.name, scene.effects)
        steps = check_time_steps(scene, protocol)
        # the run's time_step attributes are the drive's, as the Numba backend's; the engine starts with the
        # first integrating stage's numerics (physical masses, no damping and this step when the protocol sets none)
        time_step, limit = steps.get("oscillate", steps.get("all"))
        start_numerics = first_numerics(protocol)
        threads = self.resolve_threads(protocol)
        config = {"mode": "run", "time_step": time_step if start_numerics is None else start_numerics.time_step,
                  "first_numerics": None if start_numerics is None else dataclasses.asdict(start_numerics),
                  "protocol": dataclasses.asdict(protocol), "numerics": dataclasses.asdict(protocol.numerics),
                  "restart_directory": None if restart is None else str(Path(restart).resolve())}
        start = wallclock.perf_counter()
        with self._workdir() as workdir:
            script = write_inputs(workdir, scene, config)

            def hand_over_partial() -> None:
                if checkpoint is not None:
                    checkpoint(self._read_result(workdir, "partial_", protocol, time_step, limit, start))

            run_yade(script, workdir, threads=threads, executable=self.executable, timeout=self.timeout,
                     progress=progress, on_checkpoint=hand_over_partial)
            return self._read_result(workdir, "", protocol, time_step, limit, start)

    def _read_result(
        self, workdir: Path, prefix: str, protocol: Protocol, time_step: float, limit: float, start: float
    ) -> RunResult:
        """The RunResult of ``<prefix>outputs.npz`` in ``workdir``."""
        with np.load(workdir / f"{prefix}outputs.npz") as stored:
            histories = dict(stored)
        summary = json.loads(histories.pop("summary").item())
        attrs = {
            "backend": self.name,
            "engine_version": engine_version(),
            "yade_version": summary["yade_version"],
            "time_step": time_step,
            "time_step_limit": limit,
            "threads": int(summary["threads"]),
            "wall_time": wallclock.perf_counter() - start,
            "yade_wall_time": float(summary["wall_time"]),
            "particle_steps": int(summary["particle_steps"]),
            "drive_frequency": protocol.oscillate.frequency,
            "drive_amplitude": protocol.oscillate.amplitude,
            "drive_ramp_cycles": protocol.oscillate.ramp_cycles,
        }
        if summary["resumed_from"] is not None:
            resumed = summary["resumed_from"]
            attrs["resumed_from"] = f"{resumed['checkpoint']} ({resumed['stage']}, t = {resumed['time']:.6g} s)"
        return RunResult.from_driver(
            histories, summary["stages"], attrs, stage_names=tuple(summary["stage_names"]),
            warnings=summary.get("warnings", []), completed=bool(summary["completed"]), failure=summary["failure"],
        )

    @contextlib.contextmanager
    def _workdir(self):
        """The work directory of one run: ``keep_workdir`` when given, else a temporary one removed afterwards."""
        if self.keep_workdir is not None:
            path = Path(self.keep_workdir)
            path.mkdir(parents=True, exist_ok=True)
            yield path
            return
        with tempfile.TemporaryDirectory(prefix="vppsim-yade-") as name:
            yield Path(name)

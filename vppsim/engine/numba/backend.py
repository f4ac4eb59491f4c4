"""The built-in Numba backend: the protocol driver (:mod:`vppsim.engine.driver`) on a Simulation.

:class:`NumbaPort` is the engine port of the driver: it advances the Simulation in compiled chunks, switches
the compiled step with the stage's effects (each stage compiles only the effects it uses), and reads the
ledger and observables between chunks. Stages, sampling, stop criteria and checkpoints are the driver's.
"""

from __future__ import annotations

import dataclasses
import time as wallclock
from pathlib import Path

import numba
import numpy as np

from vppsim.sources import engine_version
from vppsim.engine import driver
from vppsim.engine.backend import (
    Capabilities, CheckpointSink, StageProgress, check_time_steps, first_numerics, scene_geometry,
)
from vppsim.engine.numba.simulation import PARALLEL_THRESHOLD, Simulation, SimulationUnstable
from vppsim.engine.result import RunResult
from vppsim.scene.protocol import Protocol
from vppsim.scene.scene import EffectSet, Motion, ParticleKind, Scene, WallKind


class NumbaBackend:
    """The default backend: vppsim's own compiled DEM engine."""

    name = "numba"

    def __init__(self, parallel_threshold: int = PARALLEL_THRESHOLD) -> None:
        """``parallel_threshold``: particles from which the kernels run in parallel (the spec's options are
        checked against :mod:`vppsim.engine.options` before they get here)."""
        self.parallel_threshold = parallel_threshold

    def capabilities(self) -> Capabilities:
        return Capabilities(
            effects=frozenset(f.name for f in dataclasses.fields(EffectSet)),
            notes="all effects; linear Cundall-Strack (Yade FrictPhys) or Hertz-Mindlin contacts",
        )

    def availability(self) -> str | None:
        return None

    def port(self, scene: Scene, protocol: Protocol) -> NumbaPort:
        """A fresh engine port of ``scene`` with the protocol's numerics (the time step checked)."""
        return NumbaPort(scene, protocol, self.parallel_threshold)

    def run(
        self,
        scene: Scene,
        protocol: Protocol,
        *,
        progress: StageProgress | None = None,
        checkpoint: CheckpointSink | None = None,
        restart: Path | None = None,
    ) -> RunResult:
        """Run ``scene`` through ``protocol``; with ``restart`` (a directory), write restart checkpoints there and
        resume from the newest one it already holds."""
        port = self.port(scene, protocol)
        start = wallclock.perf_counter()
        run = driver.ProtocolRun(
            port,
            dataclasses.asdict(protocol),
            scene_geometry(scene),
            progress=progress,
            on_partial=(lambda: checkpoint(port.result(run, start, completed=False))) if checkpoint else None,
            restart_directory=None if restart is None else str(restart),
            restart_interval=protocol.restart_interval,
        )
        completed, failure = run.run()
        return port.result(run, start, completed=completed, failure=failure)


class NumbaPort:
    """The driver's engine port on a :class:`Simulation` (see :class:`vppsim.engine.driver.EnginePort`)."""

    def __init__(self, scene: Scene, protocol: Protocol, parallel_threshold: int = PARALLEL_THRESHOLD) -> None:
        numerics = protocol.numerics
        steps = check_time_steps(scene, protocol)
        drive_step, self.time_step_limit = steps.get("oscillate", steps.get("all"))
        self.scene = scene
        self.scene_effects = dataclasses.asdict(scene.effects)
        start = first_numerics(protocol)
        self.sim = Simulation(
            scene,
            time_step=drive_step if start is None else start.time_step,
            local_damping=0.0,
            skin=numerics.neighbour_skin * float(scene.radii.min()),
            max_overlap_ratio=numerics.max_overlap_ratio,
            threads=numerics.threads,
            parallel_threshold=parallel_threshold,
        )
        if start is not None:
            self.set_numerics(**dataclasses.asdict(start))
        oscillate = protocol.oscillate
        self.attrs = {
            "backend": "numba",
            "engine_version": engine_version(),
            "numba_version": numba.__version__,
            "time_step": drive_step,
            "time_step_limit": self.time_step_limit,
            "threads": self.sim.threads,
            "parallel_kernels": int(self.sim.parallel),
            "drive_frequency": oscillate.frequency,
            "drive_amplitude": oscillate.amplitude,
            "drive_ramp_cycles": oscillate.ramp_cycles,
        }
        self._planes = {p.kind: i for i, p in enumerate(scene.planes)}

    # -- the run ---------------------------------------------------------------------------------------
    def result(self, run: driver.ProtocolRun, start: float, *, completed: bool, failure: str = "") -> RunResult:
        """The RunResult of ``run`` so far (``start``: its perf_counter at the beginning)."""
        attrs = dict(self.attrs)
        attrs.update(
            wall_time=wallclock.perf_counter() - start,
            particle_steps=self.sim.particle_steps,
            neighbour_builds=self.sim.neighbour_builds,
        )
        if run.resumed_from is not None:
            attrs["resumed_from"] = f"{run.resumed_from['checkpoint']} ({run.resumed_from['stage']}, t = " \
                                    f"{run.resumed_from['time']:.6g} s)"
        return RunResult.from_driver(
            run.recorder.arrays(), run.recorder.stages, attrs, stage_names=driver.stage_names(),
            snapshots=run.recorder.snapshots, warnings=run.recorder.warnings, completed=completed, failure=failure,
        )

    # -- the port --------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.sim.time

    @property
    def time_step(self) -> float:
        return self.sim.time_step

    @property
    def steps(self) -> int:
        return self.sim.steps

    def particle_count(self) -> int:
        return int(self.sim.bodies.radius.shape[0])

    def advance(self, steps: int) -> None:
        try:
            self.sim.advance(steps)
        except SimulationUnstable as error:
            raise driver.RunStopped(str(error)) from error

    def loads(self) -> dict[str, float]:
        return dict(vars(self.sim.controls))

    def set_loads(self, **changes: float) -> None:
        for name, value in changes.items():
            setattr(self.sim.controls, name, value)

    def _damped(self) -> bool:
        """The compiled step damps only where the scene allows it and the stage's λ is not 0."""
        return self.scene.effects.local_damping and self.sim.params.local_damping > 0.0

    def set_effects(self, **flags: bool) -> None:
        self.sim.set_effects(dataclasses.replace(self.scene.effects, **flags, local_damping=self._damped()))

    def set_numerics(self, granule_mass_scaling: float, foil_mass_scaling: float, local_damping: float,
                     time_step: float) -> None:
        self.sim.set_numerics(granule_mass_scaling, foil_mass_scaling, local_damping, time_step)
        self.sim.set_effects(dataclasses.replace(self.sim.effects, local_damping=self._damped()))

    def unbalanced_force(self) -> float:
        return self.sim.unbalanced_force()

    def set_top_plate(self, on: bool) -> None:
        if WallKind.TOP_PLATE in self._planes:
            self.sim.set_wall_active(self._planes[WallKind.TOP_PLATE], on)

    def end_fill(self) -> int:
        sim = self.sim
        outside = (sim.bodies.kind == ParticleKind.GRANULE) & (sim.bodies.entered == 0)
        removed = sim.remove_particles(outside)
        if self.scene.fill_tube is not None:
            sim.remove_cylinder()
        if WallKind.FILL_MEMBRANE in self._planes:
            sim.set_wall_active(self._planes[WallKind.FILL_MEMBRANE], False)
        self.set_top_plate(True)
        return removed

    def ledger(self) -> dict[str, float]:
        return self.sim.ledger()._asdict()

    def particles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        b = self.sim.bodies
        return b.position, b.radius, b.kind == ParticleKind.GRANULE

    def drive_reaction(self) -> float:
        return self.sim.drive_reaction()

    def fixed_reaction(self) -> float:
        return self.sim.fixed_reaction()

    def contacts(self) -> tuple[int, float]:
        return self.sim.contact_count(), self.sim.max_overlap_ratio_now()

    def top_plate_z(self) -> float:
        sim = self.sim
        if WallKind.TOP_PLATE in self._planes:
            return float(sim.walls.point[self._planes[WallKind.TOP_PLATE], 2])
        driven = sim.bodies.motion == Motion.DRIVEN
        return float(sim.bodies.position[driven, 2].mean()) if driven.any() else 0.0

    def granule_count(self) -> int:
        return int(np.count_nonzero(self.sim.bodies.kind == ParticleKind.GRANULE))

    def entered_granules(self) -> int:
        return int(self.sim.bodies.entered.sum())

    def granule_kinetic_energy(self) -> float:
        b = self.sim.bodies
        granules = b.kind == ParticleKind.GRANULE
        # einsum, not np.dot: see Simulation.kinetic_energy
        return float(0.5 * np.einsum("i,ij,ij->", b.mass[granules], b.velocity[granules], b.velocity[granules]))

    def snapshot(self) -> dict:
        """The particle state now: positions, velocities, radii, kinds, per-particle friction work, contacts."""
        sim = self.sim
        b = sim.bodies
        contacts = np.zeros(b.radius.shape[0], dtype=np.int32)
        if sim.effects.granular_contact and sim.pairs.other.size:
            touching = sim.pairs.penetration > 0.0
            np.add.at(contacts, sim.pairs.owner[touching], 1)
            np.add.at(contacts, sim.pairs.other[touching], 1)
        contacts += np.count_nonzero(sim.walls.penetration > 0.0, axis=1).astype(np.int32)
        return {
            "time": sim.time,
            "positions": b.position.copy(),
            "velocities": b.velocity.copy(),
            "radii": b.radius.copy(),
            "kind": b.kind.copy(),
            "friction_dissipation": sim.friction_dissipation_per_body(),
            "contact_count": contacts,
        }

    def save(self, directory: str) -> None:
        self.sim.save_state(directory)

    def load(self, directory: str) -> None:
        self.sim.load_state(directory)

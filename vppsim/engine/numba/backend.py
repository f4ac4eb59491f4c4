"""The built-in Numba backend: runs the paper's stages (Fig. 6) on a Simulation and records the histories.

Stages: build (t = 0 sample) → fill (gravity, one-way membrane, until no granule enters for the quiet time
and the granules are calm; the granules still above the membrane are then removed and the top plate put on)
→ pressurise (ramp the underpressure, hold to equilibrium) → oscillate (x = A sin 2πft on the top rings and
the top plate, N cycles). Each stage compiles only the effects it uses.
"""

from __future__ import annotations

import dataclasses
import math
import time as wallclock

import numba
import numpy as np

from vppsim import __version__
from vppsim.engine.backend import Capabilities, CheckpointSink, StageProgress, choose_time_step
from vppsim.engine.numba.recorder import HistoryRecorder
from vppsim.engine.numba.simulation import PARALLEL_THRESHOLD, Simulation, SimulationUnstable
from vppsim.engine.result import STAGE_NAMES, RunResult, StageRecord
from vppsim.errors import UserError
from vppsim.scene.protocol import Protocol
from vppsim.scene.scene import EffectSet, ParticleKind, Scene, WallKind

#: Seconds of wall time between checkpoints handed to the store.
CHECKPOINT_INTERVAL = 20.0


class NumbaBackend:
    """The default backend: vppsim's own compiled DEM engine."""

    name = "numba"

    def __init__(self, **options) -> None:
        unknown = set(options) - {"parallel_threshold"}
        if unknown:
            raise UserError(
                f"unknown option(s) {sorted(unknown)} for backend 'numba'; it accepts: parallel_threshold "
                f"(particles above which kernels run in parallel)."
            )
        self.options = options

    def capabilities(self) -> Capabilities:
        return Capabilities(
            effects=frozenset(f.name for f in dataclasses.fields(EffectSet)),
            notes="all effects; linear Cundall-Strack (Yade FrictPhys) or Hertz-Mindlin contacts",
        )

    def availability(self) -> str | None:
        return None

    def run(
        self,
        scene: Scene,
        protocol: Protocol,
        *,
        progress: StageProgress | None = None,
        checkpoint: CheckpointSink | None = None,
    ) -> RunResult:
        return StageRunner(scene, protocol, progress, checkpoint, self.options).run()


class StageRunner:
    """One run of the protocol: owns the Simulation, the recorder and the stage bookkeeping."""

    def __init__(self, scene, protocol, progress, checkpoint, options) -> None:
        numerics = protocol.numerics
        self.time_step, self.time_step_limit = choose_time_step(scene, protocol)
        self.scene = scene
        self.protocol = protocol
        self.progress = progress
        self.checkpoint = checkpoint
        skin = numerics.neighbour_skin * float(scene.radii.min())
        self.sim = Simulation(
            scene,
            time_step=self.time_step,
            local_damping=numerics.local_damping,
            skin=skin,
            max_overlap_ratio=numerics.max_overlap_ratio,
            threads=numerics.threads,
            parallel_threshold=int(options.get("parallel_threshold", PARALLEL_THRESHOLD)),
        )
        oscillate = protocol.oscillate
        self.recorder = HistoryRecorder(
            self.sim,
            {
                "backend": "numba",
                "engine_version": __version__,
                "numba_version": numba.__version__,
                "time_step": self.time_step,
                "time_step_limit": self.time_step_limit,
                "threads": self.sim.threads,
                "parallel_kernels": int(self.sim.parallel),
                "drive_frequency": oscillate.frequency,
                "drive_amplitude": oscillate.amplitude,
            },
        )
        self.planes = {p.kind: i for i, p in enumerate(scene.planes)}
        self.pressure = 0.0
        self._wall_start = wallclock.perf_counter()
        self._last_checkpoint = self._wall_start

    # -- helpers ---------------------------------------------------------------------------------------
    def _effects(self, **changes) -> EffectSet:
        return dataclasses.replace(self.scene.effects, **changes)

    def _run_for(self, duration: float, stage: str, sample_interval: float, stop=None, snapshots: int = 0) -> float:
        """Advance ``duration`` s (or until ``stop()`` is true at a sample), sampling every ``sample_interval``
        and taking ``snapshots`` particle snapshots evenly over the duration."""
        dt = self.time_step
        steps_per_sample = max(1, int(round(sample_interval / dt)))
        total_steps = int(math.ceil(duration / dt - 1e-9))
        snapshot_steps = {int(round(total_steps * (k + 1) / snapshots)) for k in range(snapshots)} if snapshots else set()
        done = 0
        while done < total_steps:
            chunk = min(steps_per_sample, total_steps - done)
            upcoming = [s for s in snapshot_steps if done < s < done + chunk]
            if upcoming:
                chunk = min(upcoming) - done
            self.sim.advance(chunk)
            done += chunk
            self.pressure = self.sim.controls.pressure
            self.recorder.sample(stage, self.pressure)
            if done in snapshot_steps:
                self.recorder.snapshot()
            if self.progress is not None:
                self.progress.advance_to(done * dt)
            self._maybe_checkpoint()
            if stop is not None and stop():
                break
        return done * dt

    def _maybe_checkpoint(self, force: bool = False) -> None:
        now = wallclock.perf_counter()
        if self.checkpoint is not None and (force or now - self._last_checkpoint > CHECKPOINT_INTERVAL):
            self.checkpoint(self._result(completed=False))
            self._last_checkpoint = now

    def _result(self, completed: bool, failure: str = "") -> RunResult:
        result = self.recorder.result(completed=completed, failure=failure)
        result.attrs["wall_time"] = wallclock.perf_counter() - self._wall_start
        result.attrs["particle_steps"] = self.sim.particle_steps
        result.attrs["neighbour_builds"] = self.sim.neighbour_builds
        return result

    def _stage(self, name: str, body) -> None:
        start_wall = wallclock.perf_counter()
        start_steps = self.sim.steps
        start_time = self.sim.time
        note = body()
        if self.progress is not None:
            self.progress.end_stage()
        self.recorder.stages.append(
            StageRecord(
                name=name,
                steps=self.sim.steps - start_steps,
                simulated_time=self.sim.time - start_time,
                wall_time=wallclock.perf_counter() - start_wall,
                note=note,
            )
        )
        self._maybe_checkpoint(force=True)

    # -- the stages ------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        """All stages of the protocol; the result (incomplete, with the failure, if the runtime guard tripped)."""
        return self.run_stages(STAGE_NAMES)

    def run_stages(self, stages: tuple[str, ...]) -> RunResult:
        """Run ``stages`` (consecutive names of :data:`STAGE_NAMES`, in order; the fill is skipped when the
        protocol has none) and return the result so far: completed once the oscillate stage has run."""
        bodies = {"fill": self._fill, "pressurise": self._pressurise, "oscillate": self._oscillate}
        try:
            for name in stages:
                if name == "build":
                    self.recorder.sample("build", 0.0)
                    self.recorder.stages.append(
                        StageRecord("build", 0, 0.0, 0.0, f"{self.scene.n_particles} particles")
                    )
                elif name != "fill" or self.protocol.fill is not None:
                    self._stage(name, bodies[name])
        except SimulationUnstable as error:
            self.recorder.sample(STAGE_NAMES[self.recorder.stage[-1]], self.pressure)
            return self._result(completed=False, failure=str(error))
        return self._result(completed=STAGE_NAMES[-1] in stages)

    def _granules_calm(self, threshold_per_granule: float) -> bool:
        granules = self.sim.bodies.kind == ParticleKind.GRANULE
        n = int(granules.sum())
        if n == 0:
            return True
        b = self.sim.bodies
        v_sq = np.einsum("ij,ij->i", b.velocity[granules], b.velocity[granules])
        return float(0.5 * np.dot(b.mass[granules], v_sq)) < threshold_per_granule * n

    def start_fill(self) -> bool:
        """Set up the fill stage: gravity, the one-way membrane, no top plate, the fill tube (foil envelopes).

        Returns whether a fill tube was put up.
        """
        fill = self.protocol.fill
        sim = self.sim
        lattice = self.scene.lattice
        fill_tube = lattice is not None
        if fill_tube:
            # Granules seeded above the envelope need lateral support while they pour in: a rigid tube that
            # continues the envelope upward and touches granules only (inside the envelope the foil is closer).
            granule = int(self.scene.material[self.scene.kind == ParticleKind.GRANULE][0])
            table = self.scene.materials
            sim.walls.cylinder[:] = (
                lattice.s_rm + float(self.scene.radii[0]),
                table.young_modulus[granule],
                table.poisson_ratio[granule],
                math.tan(table.friction_angle[granule]),
                1.0,
            )
        sim.set_effects(
            self._effects(
                gravity=True,
                fill_membrane=True,
                pressure=False,
                drive=False,
                cylinder_wall=self.scene.effects.cylinder_wall or fill_tube,
            )
        )
        sim.controls.gravity_z = -self.protocol.gravity
        sim.controls.membrane_height = fill.membrane_height
        if WallKind.TOP_PLATE in self.planes:
            sim.set_wall_active(self.planes[WallKind.TOP_PLATE], False)
        return fill_tube

    def _fill(self) -> str:
        fill = self.protocol.fill
        sim = self.sim
        fill_tube = self.start_fill()
        quiet_since = [0.0, -1]
        sample_interval = min(self.protocol.oscillate.sample_interval * 10, fill.quiet_time / 10)

        def full() -> bool:
            entered = int(sim.bodies.entered.sum())
            if entered != quiet_since[1]:
                quiet_since[:] = [sim.time, entered]
                return False
            return sim.time - quiet_since[0] >= fill.quiet_time and self._granules_calm(fill.kinetic_energy_per_granule)

        if self.progress is not None:
            self.progress.start_stage("fill", fill.max_time, "s")
        self._run_for(fill.max_time, "fill", sample_interval, stop=full)
        reached = full()
        outside = (sim.bodies.kind == ParticleKind.GRANULE) & (sim.bodies.entered == 0)
        removed = sim.remove_particles(outside)
        if fill_tube:
            sim.remove_cylinder()
        if WallKind.FILL_MEMBRANE in self.planes:
            sim.set_wall_active(self.planes[WallKind.FILL_MEMBRANE], False)
        if WallKind.TOP_PLATE in self.planes:
            sim.set_wall_active(self.planes[WallKind.TOP_PLATE], True)
        self.recorder.top_plate_height = self.recorder.top_plate_z()
        self.recorder.sample("fill", 0.0)
        kept = int(np.count_nonzero(sim.bodies.kind == ParticleKind.GRANULE))
        criterion = "full (no granule entered for the quiet time, granules calm)" if reached else "stopped at max_time"
        return f"{kept} granules inside, {removed} removed above the membrane; {criterion}"

    def _stage_effects(self, **changes) -> EffectSet:
        gravity = self.protocol.gravity_in_drive and self.protocol.gravity > 0 and self.scene.effects.gravity
        return self._effects(gravity=gravity, fill_membrane=False, **changes)

    def _pressurise(self) -> str:
        stage = self.protocol.pressurise
        sim = self.sim
        sim.set_effects(self._stage_effects(drive=False))
        sim.controls.gravity_z = -self.protocol.gravity if sim.effects.gravity else 0.0
        target = stage.underpressure if self.scene.effects.pressure else 0.0
        sample_interval = self.protocol.oscillate.sample_interval * 4
        if self.progress is not None:
            self.progress.start_stage("pressurise", stage.ramp_time + stage.hold_max_time, "s")
        if stage.ramp_time > 0 and target != 0.0:
            sim.controls.pressure = 0.0
            sim.controls.pressure_target = target
            sim.controls.pressure_rate = target / stage.ramp_time
            self._run_for(stage.ramp_time, "pressurise", sample_interval)
        sim.controls.pressure = target
        sim.controls.pressure_target = target
        sim.controls.pressure_rate = 0.0
        self.pressure = target
        held = self._run_for(stage.hold_time, "pressurise", sample_interval)

        def equilibrium() -> bool:
            return sim.kinetic_energy() < stage.hold_kinetic_energy_ratio * max(sim.elastic_energy(), 1e-300)

        if not equilibrium() and stage.hold_max_time > stage.hold_time:
            held += self._run_for(stage.hold_max_time - stage.hold_time, "pressurise", sample_interval, stop=equilibrium)
        reached = "equilibrium reached" if equilibrium() else "hold_max_time reached before equilibrium"
        return f"p = {target:.6g} Pa, held {held:.4g} s; {reached}"

    def _oscillate(self) -> str:
        stage = self.protocol.oscillate
        sim = self.sim
        sim.set_effects(self._stage_effects(drive=True))
        sim.controls.gravity_z = -self.protocol.gravity if sim.effects.gravity else 0.0
        sim.controls.drive_amplitude = stage.amplitude
        sim.controls.drive_omega = 2.0 * math.pi * stage.frequency
        sim.controls.drive_time_origin = sim.time
        self.recorder.displacement_origin = self.recorder.top_plate_z()
        self.recorder.sample("oscillate", self.pressure)
        duration = stage.cycles / stage.frequency
        if self.progress is not None:
            self.progress.start_stage("oscillate", duration, "s")
        self._run_for(duration, "oscillate", stage.sample_interval, snapshots=stage.snapshot_frames)
        return f"{stage.cycles} cycles, A = {stage.amplitude:.4g} m, f = {stage.frequency:.4g} Hz"

"""Samples a running Simulation into the run.nc histories (numpy, between compiled chunks)."""

from __future__ import annotations

import math

import numpy as np

from vppsim.engine.numba.simulation import Simulation
from vppsim.engine.result import HISTORY_VARIABLES, STAGE_CODES, RunResult, Snapshot, StageRecord
from vppsim.scene.envelope import tributary_area_vectors
from vppsim.scene.scene import Motion, ParticleKind, WallKind


class HistoryRecorder:
    """Collects one row of every history variable per sample; ``result()`` packs them into a RunResult."""

    def __init__(self, simulation: Simulation, attrs: dict) -> None:
        self.simulation = simulation
        self.attrs = attrs
        self.time: list[float] = []
        self.stage: list[int] = []
        self.rows: dict[str, list[float]] = {name: [] for name in HISTORY_VARIABLES}
        self.stages: list[StageRecord] = []
        self.snapshots: list[Snapshot] = []
        scene = simulation.scene
        self._lattice = scene.lattice
        self._foil = np.flatnonzero(scene.kind != ParticleKind.GRANULE)
        self._plate_rows = [i for i, p in enumerate(scene.planes) if p.kind == WallKind.TOP_PLATE]
        self._bottom = [p.point[2] for p in scene.planes if p.kind == WallKind.BOTTOM_PLATE]
        self.displacement_origin = 0.0
        self.top_plate_height = math.nan

    # -- derived observables ---------------------------------------------------------------------------
    def top_plate_z(self) -> float:
        sim = self.simulation
        if self._plate_rows:
            return float(sim.walls.point[self._plate_rows[0], 2])
        driven = sim.bodies.motion == Motion.DRIVEN
        return float(sim.bodies.position[driven, 2].mean()) if driven.any() else 0.0

    def envelope_volume(self) -> float:
        """Volume enclosed by the envelope (m³): ½ Σ_j (S_j · A_j) over the centres, in the xy-plane.

        The divergence theorem with the horizontal position field (x, y, 0) turns the enclosed volume into a sum
        over the lateral surface alone, so the open ends need no caps. The rigid envelope gives π R² h.
        """
        sim = self.simulation
        if self._lattice is None:
            cylinder = sim.scene.cylinder
            height = self.top_plate_z() - (self._bottom[0] if self._bottom else 0.0)
            return math.pi * cylinder.radius**2 * height if cylinder is not None else math.nan
        position = sim.bodies.position
        centres = self._lattice.centres
        areas = tributary_area_vectors(position, centres, self._lattice.centre_neighbours)
        s = position[centres]
        return float(0.5 * np.sum(s[:, 0] * areas[:, 0] + s[:, 1] * areas[:, 1]))

    def escaped_granules(self) -> int:
        """Granules whose centre is outside the envelope's radial extent, below the bottom plate or above the top."""
        sim = self.simulation
        b = sim.bodies
        granules = b.kind == ParticleKind.GRANULE
        if not granules.any():
            return 0
        pos = b.position[granules]
        radial = np.hypot(pos[:, 0], pos[:, 1])
        if self._foil.size:
            foil = b.position[self._foil]
            limit = float(np.hypot(foil[:, 0], foil[:, 1]).max()) + float(b.radius[self._foil].max())
        elif sim.scene.cylinder is not None:
            limit = sim.scene.cylinder.radius
        else:
            limit = math.inf  # no lateral boundary: nothing to escape from sideways
        outside = radial > limit
        if self._bottom:
            outside |= pos[:, 2] < self._bottom[0]
        if math.isfinite(self.top_plate_height):
            outside |= pos[:, 2] > self.top_plate_z()
        return int(np.count_nonzero(outside))

    # -- recording -------------------------------------------------------------------------------------
    def sample(self, stage: str, underpressure: float) -> None:
        """Record one row; a second sample at the same instant (a stage boundary) replaces the first."""
        sim = self.simulation
        if self.time and self.time[-1] == sim.time:
            self.time.pop()
            self.stage.pop()
            for values in self.rows.values():
                values.pop()
        ledger = sim.ledger()
        self.time.append(sim.time)
        self.stage.append(STAGE_CODES[stage])
        row = self.rows
        row["displacement"].append(self.top_plate_z() - self.displacement_origin if stage == "oscillate" else 0.0)
        row["force"].append(sim.drive_reaction())
        row["underpressure"].append(underpressure)
        row["envelope_volume"].append(self.envelope_volume())
        row["contacts"].append(sim.contact_count())
        row["max_overlap_ratio"].append(sim.max_overlap_ratio_now())
        row["escaped_granules"].append(self.escaped_granules())
        for name in (
            "kinetic_energy",
            "elastic_energy",
            "friction_dissipation",
            "damping_dissipation",
            "gravity_work",
            "pressure_work",
            "drive_work",
            "energy_residual",
        ):
            row[name].append(getattr(ledger, name))

    def snapshot(self) -> None:
        """Keep a copy of the particle state now (positions, velocities, per-particle friction work, contacts)."""
        sim = self.simulation
        b = sim.bodies
        contacts = np.zeros(b.radius.shape[0], dtype=np.int32)
        if sim.effects.granular_contact and sim.pairs.other.size:
            touching = sim.pairs.penetration > 0.0
            np.add.at(contacts, sim.pairs.owner[touching], 1)
            np.add.at(contacts, sim.pairs.other[touching], 1)
        contacts += np.count_nonzero(sim.walls.penetration > 0.0, axis=1).astype(np.int32)
        self.snapshots.append(
            Snapshot(
                time=sim.time,
                positions=b.position.copy(),
                velocities=b.velocity.copy(),
                radii=b.radius.copy(),
                kind=b.kind.copy(),
                friction_dissipation=b.friction_dissipation.copy(),
                contact_count=contacts,
            )
        )

    def result(self, *, completed: bool = True, failure: str = "") -> RunResult:
        return RunResult(
            time=np.asarray(self.time, dtype=np.float64),
            series={name: np.asarray(values, dtype=np.float64) for name, values in self.rows.items()},
            stage=np.asarray(self.stage, dtype=np.int8),
            attrs=dict(self.attrs),
            stages=list(self.stages),
            snapshots=list(self.snapshots),
            completed=completed,
            failure=failure,
        )

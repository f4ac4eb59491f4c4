"""What a backend returns: time histories of one run, in plain numpy (the store turns them into netCDF)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

#: Stage codes of the ``stage`` history (CF flag_values / flag_meanings in run.nc).
STAGE_NAMES: tuple[str, ...] = ("build", "fill", "pressurise", "oscillate")
STAGE_CODES: dict[str, int] = {name: code for code, name in enumerate(STAGE_NAMES)}

#: Scalar histories every backend records, name -> (units, long name). Names are a public interface of run.nc.
HISTORY_VARIABLES: dict[str, tuple[str, str]] = {
    "displacement": ("m", "vertical displacement of the top plate from its position at the start of the drive"),
    "force": ("N", "reaction force of the damper on the drive (positive resists upward motion)"),
    "underpressure": ("Pa", "underpressure applied to the envelope"),
    "envelope_volume": ("m3", "volume enclosed by the envelope"),
    "contacts": ("1", "number of active contacts"),
    "max_overlap_ratio": ("1", "largest overlap divided by the smaller radius"),
    "escaped_granules": ("1", "granules outside the envelope"),
    "kinetic_energy": ("J", "kinetic energy of free bodies (translation and rotation)"),
    "elastic_energy": ("J", "elastic energy stored in contacts and foil links"),
    "friction_dissipation": ("J", "cumulative energy dissipated by contact friction"),
    "damping_dissipation": ("J", "cumulative energy dissipated by local damping"),
    "gravity_work": ("J", "cumulative work of gravity"),
    "pressure_work": ("J", "cumulative work of the pressure forces"),
    "drive_work": ("J", "cumulative work done by the drive on the driven bodies"),
    "energy_residual": ("J", "work in minus stored and dissipated energy (ledger closure error)"),
}


@dataclasses.dataclass
class Snapshot:
    """Particle state at one instant. Arrays have shape (N,) or (N, 3)."""

    time: float
    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    kind: np.ndarray
    friction_dissipation: np.ndarray  # J per particle, cumulative
    contact_count: np.ndarray


@dataclasses.dataclass
class StageRecord:
    name: str
    steps: int
    simulated_time: float  # s
    wall_time: float  # s
    note: str = ""


@dataclasses.dataclass
class RunResult:
    """Histories of one run.

    ``time`` (T,) s; ``series[name]`` (T,) for every name of :data:`HISTORY_VARIABLES`; ``stage`` (T,) int8 codes
    of :data:`STAGE_NAMES`. ``attrs`` holds at least backend, time_step, threads, wall_time, particle_steps.
    ``completed`` is False for a run stopped by the runtime guard (``failure`` then says why).
    """

    time: np.ndarray
    series: dict[str, np.ndarray]
    stage: np.ndarray
    attrs: dict[str, Any]
    stages: list[StageRecord] = dataclasses.field(default_factory=list)
    snapshots: list[Snapshot] = dataclasses.field(default_factory=list)
    completed: bool = True
    failure: str = ""

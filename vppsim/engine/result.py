"""What a backend returns: time histories of one run, in plain numpy (the store turns them into netCDF)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from vppsim.engine.driver import BUILT_IN_STAGES, HISTORY_NAMES

#: Stage codes of the ``stage`` history of the built-in stages (CF flag_values / flag_meanings in run.nc); a
#: registered stage gets the next code (``RunResult.stage_names``).
STAGE_NAMES: tuple[str, ...] = BUILT_IN_STAGES
STAGE_CODES: dict[str, int] = {name: code for code, name in enumerate(STAGE_NAMES)}

_UNITS_AND_LONG_NAMES: dict[str, tuple[str, str]] = {
    "displacement": ("m", "vertical displacement of the top plate from its position at the start of the drive"),
    "force": ("N", "reaction force of the damper on the drive (positive resists upward motion)"),
    "force_fixed": (
        "N",
        "force of the damper on its fixed side (fixed rings, bottom plate, rigid cylinder) along +z; equal to "
        "force in a quasi-static drive, weight aside",
    ),
    "underpressure": ("Pa", "underpressure applied to the envelope"),
    "envelope_volume": ("m3", "volume enclosed by the envelope"),
    "contacts": ("1", "number of active contacts"),
    "max_overlap_ratio": ("1", "largest overlap divided by the smaller radius"),
    "escaped_granules": ("1", "granules outside the envelope"),
    "kinetic_energy": ("J", "kinetic energy of free bodies (translation and rotation)"),
    "elastic_energy": ("J", "elastic energy stored in contacts and foil links"),
    "link_elastic_energy": ("J", "elastic energy stored in the foil links (part of elastic_energy)"),
    "friction_dissipation": ("J", "cumulative energy dissipated by contact friction"),
    "damping_dissipation": ("J", "cumulative energy dissipated by local damping"),
    "gravity_work": ("J", "cumulative work of gravity"),
    "pressure_work": ("J", "cumulative work of the pressure forces"),
    "drive_work": ("J", "cumulative work done by the drive on the driven bodies"),
    "shear_kinematics_work": (
        "J",
        "cumulative work the shear forces put in beyond their springs' share (Yade's ratcheting-free contact "
        "kinematics); NaN where the engine does not book it",
    ),
    "energy_residual": ("J", "work in minus stored and dissipated energy (ledger closure error)"),
}

#: Scalar histories every backend records, name -> (units, long name), in the driver's order
#: (:data:`vppsim.engine.driver.HISTORY_NAMES`, where the names are declared). A public interface of run.nc.
HISTORY_VARIABLES: dict[str, tuple[str, str]] = {name: _UNITS_AND_LONG_NAMES[name] for name in HISTORY_NAMES}

#: Histories that run.nc files of older vppsim versions lack (read back as NaN).
LATER_HISTORIES: frozenset[str] = frozenset({"force_fixed", "link_elastic_energy", "shear_kinematics_work"})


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
    stage_names: tuple[str, ...] = STAGE_NAMES  # the meaning of each stage code, in code order

    @classmethod
    def from_driver(
        cls,
        arrays: dict[str, np.ndarray],
        stages: list[dict[str, Any]],
        attrs: dict[str, Any],
        *,
        stage_names: tuple[str, ...],
        snapshots: list[dict[str, Any]] = (),
        warnings: list[str] = (),
        completed: bool,
        failure: str,
    ) -> RunResult:
        """The result of a run of :class:`vppsim.engine.driver.ProtocolRun`: its recorder's ``arrays()``, stage
        records, snapshots (dicts) and warnings (the ``warnings`` attribute, one per line), in whichever process
        the driver ran."""
        if warnings:
            attrs = {**attrs, "warnings": "\n".join(warnings)}
        return cls(
            time=np.asarray(arrays["time"], dtype=np.float64),
            series={name: np.asarray(arrays[name], dtype=np.float64) for name in HISTORY_NAMES},
            stage=np.asarray(arrays["stage"], dtype=np.int8),
            attrs=attrs,
            stages=[StageRecord(**record) for record in stages],
            snapshots=[Snapshot(**snapshot) for snapshot in snapshots],
            completed=completed,
            failure=failure,
            stage_names=tuple(stage_names),
        )

"""The stage protocol of a run (paper §3, Fig. 6), as plain frozen dataclasses in SI units.

Built from the spec by :func:`vppsim.scene.build.build_protocol`; consumed by the backends. Times are already
divided by the spec's time scaling, frequencies multiplied by it.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class FillStage:
    """Granules fall under gravity through the one-way membrane at ``membrane_height`` until full."""

    membrane_height: float  # m, z of the one-way plane (top of the envelope)
    quiet_time: float  # s without a granule entering, with low kinetic energy, means "full"
    kinetic_energy_per_granule: float  # J
    max_time: float  # s


@dataclasses.dataclass(frozen=True)
class PressuriseStage:
    """Ramp the underpressure from 0 to ``underpressure``, then hold to equilibrium."""

    underpressure: float  # Pa, > 0 pushes the foil inward
    ramp_time: float  # s (0 = step)
    hold_time: float  # s, minimum hold
    hold_kinetic_energy_ratio: float  # hold ends when E_kin < ratio * E_elastic (after hold_time)
    hold_max_time: float  # s


@dataclasses.dataclass(frozen=True)
class OscillateStage:
    """x(t) = amplitude sin(2 pi frequency t) of the top rings and top plate, for ``cycles`` cycles."""

    amplitude: float  # m
    frequency: float  # Hz (time scaling applied)
    cycles: int
    sample_interval: float  # s between recorded samples
    snapshot_frames: int = 0  # particle snapshots spread evenly over the drive (plus one at each stage end)


@dataclasses.dataclass(frozen=True)
class Numerics:
    time_step_safety: float
    time_step: float | None  # explicit step, s
    force_time_step: bool
    local_damping: float
    neighbour_skin: float  # fraction of the smallest radius
    threads: int  # 0 = all cores
    max_overlap_ratio: float


@dataclasses.dataclass(frozen=True)
class Protocol:
    """All stages of one run. ``fill`` is None for scenes without granules."""

    fill: FillStage | None
    pressurise: PressuriseStage
    oscillate: OscillateStage
    gravity: float  # m/s^2 while filling (acts along -z)
    gravity_in_drive: bool
    numerics: Numerics
    #: The stage names in order (vppsim.engine.driver.STAGES; the built-in ones by default)
    stages: tuple[str, ...] = ("build", "fill", "pressurise", "oscillate")
    #: {stage name: {parameter: value}} of the registered stages that are not built in (spec stages.options)
    stage_options: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    #: s of wall time between restart checkpoints within a stage (one is written at every stage end too)
    restart_interval: float = 120.0
    #: the factor every mass carries (numerics.mass_scaling): after the fill, gravity acts on the physical mass
    mass_scaling: float = 1.0

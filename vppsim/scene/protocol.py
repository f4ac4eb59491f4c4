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
    hold_unbalanced_force: float  # hold ends when the unbalanced force <= this (after hold_time)
    hold_max_time: float  # s


@dataclasses.dataclass(frozen=True)
class OscillateStage:
    """x(t) = amplitude sin(2 pi frequency t) of the top rings and top plate, for ``cycles`` cycles."""

    amplitude: float  # m
    frequency: float  # Hz (time scaling applied)
    cycles: int
    sample_interval: float  # s between recorded samples
    snapshot_frames: int = 0  # particle snapshots spread evenly over the drive (plus one at each stage end)
    ramp_cycles: float = 0.0  # the amplitude ramps in as (1 - cos(pi t / T_r)) / 2 over this many cycles


@dataclasses.dataclass(frozen=True)
class StageNumerics:
    """What one stage integrates with: the mass scaling per body class (inertia only), Cundall's local damping
    λ and the time step [s]."""

    granule_mass_scaling: float
    foil_mass_scaling: float
    local_damping: float
    time_step: float


def uniform_stage_numerics(
    time_step: float, local_damping: float = 0.0, granule_mass_scaling: float = 1.0, foil_mass_scaling: float = 1.0
) -> dict[str, StageNumerics]:
    """``Protocol.stage_numerics`` with the same numerics in the fill, pressurise and oscillate stages (for
    protocols built by hand)."""
    numerics = StageNumerics(float(granule_mass_scaling), float(foil_mass_scaling), float(local_damping),
                             float(time_step))
    return {name: numerics for name in ("fill", "pressurise", "oscillate")}


@dataclasses.dataclass(frozen=True)
class Numerics:
    time_step_safety: float
    time_step: float | None  # explicit step, s
    force_time_step: bool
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
    #: {stage name: StageNumerics} of "fill", "pressurise" and "oscillate"; a registered stage takes the drive's
    #: ("oscillate"). Empty: physical masses, no damping, the engine's own step (scenes built by hand).
    stage_numerics: dict[str, StageNumerics] = dataclasses.field(default_factory=dict)
    #: sentences the run must warn of before it starts (the mass scaling's choice; run.log, run.nc)
    warnings: tuple[str, ...] = ()

    def numerics_of(self, stage: str) -> StageNumerics | None:
        """The numerics stage ``stage`` runs with (registered stages: the drive's), or None when none are set."""
        if not self.stage_numerics:
            return None
        return self.stage_numerics.get(stage, self.stage_numerics["oscillate"])

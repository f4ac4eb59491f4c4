"""The study spec: pydantic v2 models of a VPP damper simulation (SI units throughout).

Defaults are Table 1 of the founding paper (Chodkiewicz, Lengiewicz, Zalewski). Every value the paper leaves
open carries ``CHOICE`` in its description, saying what we picked and why.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from vppsim.spec.errors import SpecError, SpecWarning


class _Section(BaseModel):
    """Base of every section: unknown keys are errors, assignments are validated, inf and NaN are refused."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class GeometrySpec(_Section):
    """Envelope geometry (paper §3, Eqs 7–10)."""

    envelope_radius: float = Field(0.01, gt=0, description="s_r, radius of the damper [m] (Table 1: 0.01).")
    envelope_height: float = Field(0.05, gt=0, description="s_h, height of the damper [m] (Table 1: 0.05).")
    foil_sphere_radius: float = Field(
        0.00025, gt=0, description="r_kf, radius of the spheres that build the envelope [m] (Table 1: 0.00025)."
    )
    foil_thickness: float = Field(
        0.0005,
        gt=0,
        description="t_f, foil thickness [m]. CHOICE: the paper gives none; 2 r_kf is the Eq 1 limit t_f >= 2 r_kf.",
    )
    envelope: Literal["foil", "rigid"] = Field(
        "foil", description="'foil': the paper's sphere-net envelope; 'rigid': a rigid cylinder wall of radius s_r."
    )


class FoilSpec(_Section):
    """Foil material (Eqs 1, 2, 6)."""

    young_modulus: float = Field(100e6, gt=0, description="E_f, Young modulus of the foil [Pa] (Table 1: 100 MPa).")
    poisson_ratio: float = Field(
        0.25, gt=0, le=1, description="nu_f (Table 1: 0.25); used as Yade's k_s/k_n ratio of the links and contacts."
    )
    density: float = Field(
        920.0, gt=0, description="Foil density [kg/m^3]. CHOICE: 920, low-density polyethylene foil."
    )
    mass_rule: Literal["material", "areal"] = Field(
        "material",
        description=(
            "How foil sphere masses are set. 'material': sphere volume x density. 'areal': the spheres carry the "
            "foil's areal mass rho_f t_f (a 16 r_kf^2 cell holds three spheres). CHOICE: 'material'."
        ),
    )
    friction_angle: float = Field(
        0.3, ge=0, lt=1.5707963, description="Foil friction angle [rad]. CHOICE: 0.3 rad (tan = 0.31)."
    )
    compression_factor: float = Field(
        1.0, gt=0, le=1, description="alpha of Eq 6: k_n x alpha for links shorter than 2 r_kf (1 = off)."
    )
    modulus_rule: Literal["paper", "membrane-equivalent"] = Field(
        "paper",
        description="'paper': E_kf by Eq 2. 'membrane-equivalent': E_kf rescaled so the net has the foil's membrane stiffness.",
    )
    bending_factor: float = Field(
        0.0, ge=0, description="alpha_r: link bending stiffness k_r = r_kf^2 k_s alpha_r (0 = no bending springs)."
    )


class GranulesSpec(_Section):
    """The granular filling (Table 1)."""

    radius: float = Field(0.001, gt=0, description="r_kg, granule radius [m] (Table 1: 0.001).")
    radius_spread: float = Field(
        0.0, ge=0, lt=0.5, description="Relative half-width of a uniform radius distribution (0 = monodisperse)."
    )
    young_modulus: float = Field(1.0e9, gt=0, description="E_k [Pa] (Table 1: 1.0 GPa).")
    poisson_ratio: float = Field(0.25, gt=0, le=1, description="nu_k (Table 1: 0.25), Yade's k_s/k_n.")
    density: float = Field(1050.0, gt=0, description="Granule density [kg/m^3]. CHOICE: 1050, polystyrene-like.")
    friction_angle: float = Field(
        0.5, ge=0, lt=1.5707963, description="Granule friction angle [rad]. CHOICE: 0.5 rad (tan = 0.55)."
    )
    count: int | Literal["fill", "none"] = Field(
        "fill",
        description="Number of granules seeded, 'fill' (enough to fill the envelope until full) or 'none' (foil only).",
    )
    contact_law: Literal["linear", "hertz-mindlin"] = Field(
        "linear", description="'linear': Yade's Cundall-Strack FrictPhys law (the paper's). 'hertz-mindlin': nonlinear."
    )

    @field_validator("count")
    @classmethod
    def _count_positive(cls, count: int | str) -> int | str:
        if isinstance(count, int) and count < 1:
            raise ValueError("a granule count must be at least 1; write 'none' for an envelope without granules")
        return count


class LoadingSpec(_Section):
    """Pressure boundary condition (Eqs 3–5)."""

    underpressure: float = Field(
        0.06e6,
        ge=-1.0e6,
        le=1.0e6,
        description="p = p_atm - p_inside [Pa]; > 0 pushes the foil onto the granules. Negative = overpressure.",
    )
    ramp_time: float = Field(
        0.01, ge=0, description="Time to ramp p from 0 to its value [s] (0 = a pressure step). CHOICE: 0.01 s."
    )
    hold_time: float = Field(0.01, ge=0, description="Minimum hold at full pressure before the drive [s].")
    hold_unbalanced_force: float = Field(
        1e-2,
        gt=0,
        description=(
            "Hold ends (after hold_time) when the unbalanced force, the mean resultant force on the free bodies "
            "over the mean interaction force (Yade's unbalancedForce, weight included), is at most this. "
            "CHOICE: 1e-2."
        ),
    )
    hold_max_time: float = Field(
        0.05, gt=0, description="Give up waiting for equilibrium after this long [s]; a warning in run.log and run.nc."
    )


class ExcitationSpec(_Section):
    """Sinusoidal kinematic drive of the top rings and the top plate: x(t) = A sin(2 pi f t)."""

    amplitude: float = Field(
        0.001, gt=0, description="A [m]. CHOICE: 1 mm (2 % of s_h), as in VPP damper experiments."
    )
    frequency: float = Field(
        20.0,
        gt=0,
        description="f [Hz]. CHOICE: 20 Hz, already a time scaling of the ~1 Hz tests; see numerics.time_scaling.",
    )
    cycles: int = Field(15, ge=1, description="Number of drive cycles (paper: 15).")
    ramp_cycles: float = Field(
        1.0,
        ge=0,
        description=(
            "The amplitude ramps in smoothly, A (1 - cos(pi t / T_r)) / 2, over this many cycles (0 = a velocity "
            "jump of A omega at the start); cycles inside the ramp are not steady. CHOICE: 1."
        ),
    )
    waveform: Literal["sine"] = Field("sine", description="Drive waveform.")
    driven_rows: int = Field(3, ge=1, description="Top envelope rows moved with the top plate (paper: 3).")
    fixed_rows: int = Field(1, ge=1, description="Bottom envelope rows held fixed (paper: 1).")


class FillStageSpec(_Section):
    """Stage 3: granules fall through the one-way membrane until no more can enter."""

    quiet_time: float = Field(
        0.01, gt=0, description="Full when no granule entered for this long [s] and kinetic energy is low."
    )
    kinetic_energy_per_granule: float = Field(
        1e-9, gt=0, description="Kinetic-energy threshold per granule for 'settled' [J]."
    )
    max_time: float = Field(0.5, gt=0, description="Give up filling after this long [s].")
    gravity: float = Field(9.81, ge=0, description="Gravitational acceleration during filling [m/s^2].")
    gravity_in_drive: bool = Field(True, description="Keep gravity on after filling.")


class StagesSpec(_Section):
    """Settings of the simulation stages that need more than a few values (paper Fig. 6)."""

    fill: FillStageSpec = Field(default_factory=FillStageSpec)
    order: list[str] | None = Field(
        None,
        description=(
            "The stages in order; default build, fill, pressurise, oscillate. A stage registered with "
            "vppsim.engine.driver.register_stage may be named among them (after build); the built-in ones keep "
            "their order."
        ),
    )
    options: dict[str, dict[str, float]] = Field(
        default_factory=dict, description="Parameters of the registered stages named in 'order', by stage name."
    )


def _per_class(value: Any) -> Any:
    """A scalar (or 'auto') stands for the same factor of every body class."""
    if isinstance(value, (int, float, str)) and not isinstance(value, bool):
        return {"granules": value, "foil": value}
    return value


class MassScalingSpec(_Section):
    """Mass scaling per body class: every mass of the class x the factor (inertia only; the weight stays the
    physical mass x g). 'auto' lets vppsim choose it (see numerics.mass_scaling)."""

    granules: float | Literal["auto"] = Field(
        "auto",
        description=(
            "S_g. 'auto': the largest factor with the drive's inertial number I = gamma_dot d sqrt(rho S_g / p) <= "
            "numerics.inertial_number_max (at least 1; a warning names the quasi-static frequency when even 1 "
            "exceeds it)."
        ),
    )
    foil: float | Literal["auto"] = Field(
        "auto",
        description=(
            "S_f. 'auto': the smallest factor that lifts the foil spheres' critical step to the granules', bounded "
            "so that the envelope's lowest axial mode stays above 10 x the drive frequency."
        ),
    )

    @field_validator("granules", "foil")
    @classmethod
    def _at_least_one(cls, factor: float | str) -> float | str:
        if not isinstance(factor, str) and factor < 1.0:
            raise ValueError("a mass scaling factor must be at least 1 (1 = physical masses), or 'auto'")
        return factor


class LocalDampingSpec(_Section):
    """Yade's Cundall local damping lambda per stage (0 = off; the drive's loop must be friction's, not this)."""

    fill: float = Field(0.2, ge=0, lt=1, description="While the granules pour in. CHOICE: 0.2 (Yade's usual).")
    pressurise: float = Field(
        0.2, ge=0, lt=1, description="Ramp and hold, to reach equilibrium before the drive. CHOICE: 0.2."
    )
    oscillate: float = Field(
        0.0,
        ge=0,
        lt=1,
        description=(
            "The drive (and registered stages). CHOICE: 0, off: damping in the drive dissipated half the loop "
            "(README 'Accuracy and cost')."
        ),
    )


class NumericsSpec(_Section):
    """Integration and engine settings."""

    time_step_safety: float = Field(
        0.3, gt=0, le=1.0, description="Time step = this x the critical step (P-wave and sqrt(m/k) estimates)."
    )
    time_step: float | None = Field(None, gt=0, description="Explicit time step [s]; overrides the safety factor.")
    force_time_step: bool = Field(False, description="Allow a time step above the stability limit.")
    local_damping: LocalDampingSpec = Field(
        default_factory=LocalDampingSpec,
        description="Cundall local damping per stage: {fill, pressurise, oscillate}; a number sets every stage.",
    )
    mass_scaling: MassScalingSpec = Field(
        default_factory=MassScalingSpec,
        description=(
            "Mass scaling of the pressurise and drive stages per body class: {granules: S_g, foil: S_f}; a number "
            "or 'auto' sets both. Inertia only: gravity acts on the physical masses in every stage. CHOICE: auto "
            "for both (vppsim show prints the factors chosen, I and the time step)."
        ),
    )
    fill_mass_scaling: MassScalingSpec | None = Field(
        default_factory=lambda: MassScalingSpec(granules=1.0, foil="auto"),
        description=(
            "Mass scaling of the fill stage ({granules, foil}, a number or 'auto'; null = the drive's). The switch "
            "to the drive's happens with the packing at rest, its kinetic-energy change booked in the ledger. "
            "CHOICE: physical granules (the weight is physical, so heavier granules would only fall slower and "
            "trip the fill's time-based criteria early) and auto foil: the packing is the same whatever the "
            "drive's scaling."
        ),
    )
    inertial_number_max: float = Field(
        1.0e-3,
        gt=0,
        description="Largest inertial number of the drive that auto mass scaling allows (quasi-static below ~1e-3).",
    )
    time_scaling: float = Field(
        1.0, gt=0, description="Protocol speed-up: drive frequency x this, ramp and hold times / this."
    )
    neighbour_skin: float = Field(
        0.8,
        gt=0,
        le=2,
        description=(
            "Verlet skin as a fraction of the smallest radius (numerics only: every contact is found at any skin). "
            "A wider skin rebuilds the neighbour list less often but lists more pairs that do not touch; 0.8 was chosen "
            "from paired timings of the Table-1 drive and fill and the quick study's drive (README, Design, The skin, "
            "with the ratios); at 1.0 and more the foil lattice's diagonal neighbours (0.83 r_kf apart) fill the list."
        ),
    )
    threads: int = Field(
        0,
        ge=0,
        description=(
            "Engine threads (0 = all cores). Runs started side by side on the same cores should share them out "
            "(threads adding up to the cores, as vppsim sweep does) or run with OMP_WAIT_POLICY=passive: two "
            "10 000-granule runs of all cores each, side by side on a 2-core machine, ran 4x slower each (README, "
            "Still open). On the Numba engine a scene below backend.options.parallel_threshold runs on one thread."
        ),
    )
    seed: int = Field(1, ge=0, description="Seed of the granule placement.")
    max_overlap_ratio: float = Field(
        0.25,
        gt=0,
        lt=1,
        description=(
            "Runtime guard: stop when an overlap exceeds this fraction of the smaller radius. The soft foil spheres "
            "(E_kf) of the driven rings pressing the outer granules reach 12.6 % of r_kf in sound runs (Table 1 at "
            "0.06 MPa); a diverging run passes 25 % within a few steps."
        ),
    )

    @field_validator("mass_scaling", "fill_mass_scaling", mode="before")
    @classmethod
    def _mass_scaling_shorthand(cls, value: Any) -> Any:
        return _per_class(value)

    @field_validator("local_damping", mode="before")
    @classmethod
    def _damping_shorthand(cls, value: Any) -> Any:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return {"fill": value, "pressurise": value, "oscillate": value}
        return value


class OutputSpec(_Section):
    """What a run records."""

    sample_interval: float | None = Field(
        None, gt=0, description="Time between recorded samples [s]; default: 200 samples per drive cycle."
    )
    snapshot_frames: int = Field(0, ge=0, description="Number of particle snapshots over the run (0 = none).")
    restart_interval: float = Field(
        120.0,
        gt=0,
        description=(
            "Wall-clock seconds between restart checkpoints within a stage (one is written at every stage end too); "
            "a killed run resumes from the last one."
        ),
    )


class BackendSpec(_Section):
    """Which engine runs the study."""

    name: str = Field("numba", description="Engine backend: 'numba' (built in) or 'yade'.")
    options: dict[str, Any] = Field(
        default_factory=dict,
        description=(
            "Options of the named backend, checked against its model in vppsim.engine.options: numba: "
            "parallel_threshold; yade: threads, timeout, executable, keep_workdir."
        ),
    )


class SweepAxis(_Section):
    """One swept field and the values it takes."""

    field: str = Field(..., description="Dotted path of a single spec value, e.g. loading.underpressure.")
    values: list[Any] = Field(..., min_length=1, description="Values the field takes, each valid for that field.")


class SweepSpec(_Section):
    """A family of runs that differ in a few fields."""

    axes: list[SweepAxis] = Field(default_factory=list, description="The swept fields.")
    combine: Literal["grid", "zip"] = Field(
        "grid", description="'grid': every combination of the axes' values; 'zip': the i-th value of every axis."
    )


class StudySpec(_Section):
    """A whole study: one VPP damper simulation (or a sweep of them)."""

    name: str = Field("study", pattern=r"^[A-Za-z0-9_.-]+$", description="Study name, used for results/<name>/.")
    description: str = ""
    geometry: GeometrySpec = Field(default_factory=GeometrySpec)
    foil: FoilSpec = Field(default_factory=FoilSpec)
    granules: GranulesSpec = Field(default_factory=GranulesSpec)
    loading: LoadingSpec = Field(default_factory=LoadingSpec)
    excitation: ExcitationSpec = Field(default_factory=ExcitationSpec)
    stages: StagesSpec = Field(default_factory=StagesSpec)
    numerics: NumericsSpec = Field(default_factory=NumericsSpec)
    output: OutputSpec = Field(default_factory=OutputSpec)
    backend: BackendSpec = Field(default_factory=BackendSpec)
    sweep: SweepSpec | None = Field(None, description="Optional: run a family of variants of this study.")

    @model_validator(mode="after")
    def _cross_field_rules(self) -> StudySpec:
        """Apply the rules that involve several fields (vppsim.spec.rules): warn, or raise SpecError.

        SpecError is not a ValueError, so pydantic lets it through unchanged with its field paths; the loader
        adds file locations.
        """
        # Imported here: the rules resolve sweep paths against the models of this module.
        from vppsim.spec.messages import format_problems
        from vppsim.spec.rules import check_rules

        findings = check_rules(self)
        for finding in findings:
            if finding.severity == "warning":
                warnings.warn(SpecWarning(format_problems([finding.problem]), finding.problem), stacklevel=2)
        errors = tuple(finding.problem for finding in findings if finding.severity == "error")
        if errors:
            raise SpecError(format_problems(errors), errors)
        return self

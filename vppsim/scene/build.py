"""Spec → Scene and Protocol, and the derived numbers ``vppsim show`` prints.

Particle order: the foil spheres first (the paper's loop order, see :mod:`vppsim.scene.envelope`), granules
after. Materials: index 0 the foil (E_kf of Eq 2, or the membrane-equivalent value), index 1 the granules.
The table's foil density is the density the foil spheres really have, mass / sphere volume: ρ_f × mass
scaling for ``mass_rule: material``, the areal-mass equivalent for ``areal``; so a backend that builds
spheres from a density (Yade) reproduces the masses.

Eq 1 (t_f ≥ 2 r_kf) and the fit of granules and rows are checked when the spec is validated (vppsim.spec.rules);
the builders here raise ValueError only as a last guard.
"""

from __future__ import annotations

import math

import numpy as np

from vppsim.engine import driver
from vppsim.errors import UserError
from vppsim.scene.envelope import (
    build_envelope,
    foil_link_law,
    foil_sphere_mass,
    foil_sphere_modulus,
    lattice_dimensions,
)
from vppsim.scene.granules import fill_volume, granules_that_fit, seed_granules
from vppsim.scene.mass_scaling import MassScalingChoice, choose_mass_scaling
from vppsim.scene.protocol import FillStage, Numerics, OscillateStage, PressuriseStage, Protocol, StageNumerics
from vppsim.scene.scene import CylinderWall, EffectSet, MaterialTable, Motion, ParticleKind, Scene
from vppsim.scene.timestep import critical_time_step
from vppsim.scene.walls import bottom_plate_height, build_cylinder, build_planes, top_plate_height
from vppsim.spec.study import StudySpec

FOIL_MATERIAL = 0
GRANULE_MATERIAL = 1
SAMPLES_PER_CYCLE = 200  # default output.sample_interval = 1 / (200 f)


def _uses_foil(spec: StudySpec) -> bool:
    return spec.geometry.envelope == "foil"


def _effects(spec: StudySpec, has_granules: bool, has_particles: bool) -> EffectSet:
    """The effects the spec calls for (see ARCHITECTURE §2)."""
    foil = _uses_foil(spec)
    angles = [spec.foil.friction_angle]  # the foil net's, or the rigid cylinder's, which stands in for it
    if has_granules:
        angles.append(spec.granules.friction_angle)
    filling = has_granules and spec.stages.fill.gravity > 0.0
    return EffectSet(
        granular_contact=has_particles,
        friction=any(angle > 0.0 for angle in angles),
        hertz_mindlin=spec.granules.contact_law == "hertz-mindlin",
        gravity=filling,
        local_damping=max(spec.numerics.local_damping.model_dump().values()) > 0.0,
        foil_links=foil,
        foil_bending=foil and spec.foil.bending_factor > 0.0,
        pressure=foil and spec.loading.underpressure != 0.0,
        plane_walls=True,
        cylinder_wall=not foil,
        fill_tube=foil and has_granules,
        fill_membrane=has_granules,
        drive=True,
    )


def build_scene(spec: StudySpec) -> Scene:
    """The Scene of ``spec``: foil envelope (or rigid cylinder), seeded granules, walls, materials, effects.

    Raises ValueError when the scene would be empty (rigid envelope without granules) or the rows do not fit.
    """
    dimensions = lattice_dimensions(spec.geometry)
    foil = _uses_foil(spec)
    foil_modulus = foil_sphere_modulus(spec.foil, spec.geometry)
    foil_mass = foil_sphere_mass(spec.foil, spec.geometry)
    foil_radius = spec.geometry.foil_sphere_radius

    if foil:
        envelope = build_envelope(spec.geometry, spec.excitation.fixed_rows, spec.excitation.driven_rows)
        foil_positions, foil_kind, lattice = envelope.positions, envelope.kind, envelope.lattice
        foil_motion = np.full(envelope.n_particles, Motion.FREE, dtype=np.int8)
        foil_motion[np.isin(lattice.site_j, lattice.fixed_rows)] = Motion.FIXED
        foil_motion[np.isin(lattice.site_j, lattice.driven_rows)] = Motion.DRIVEN
        link_law = foil_link_law(spec.foil, spec.geometry)
    else:
        foil_positions, foil_kind, foil_motion = np.empty((0, 3)), np.empty(0, np.int8), np.empty(0, np.int8)
        lattice, link_law = None, None
    n_foil = foil_positions.shape[0]

    seeding = seed_granules(spec, dimensions)
    n_granules = seeding.n_granules
    if n_foil + n_granules == 0:
        raise ValueError("the scene has no particles: a rigid envelope with granules.count = 'none'")

    granule_density = spec.granules.density
    radii = np.concatenate([np.full(n_foil, foil_radius), seeding.radii])
    masses = np.concatenate(
        [np.full(n_foil, foil_mass), 4.0 / 3.0 * math.pi * seeding.radii**3 * granule_density]
    )
    materials = MaterialTable(
        names=("foil", "granule"),
        young_modulus=np.array([foil_modulus, spec.granules.young_modulus]),
        poisson_ratio=np.array([spec.foil.poisson_ratio, spec.granules.poisson_ratio]),
        friction_angle=np.array([spec.foil.friction_angle, spec.granules.friction_angle]),
        density=np.array([foil_mass / (4.0 / 3.0 * math.pi * foil_radius**3), granule_density]),
    )
    effects = _effects(spec, has_granules=n_granules > 0, has_particles=True)
    fill_tube = None
    if effects.fill_tube:
        # radius s_rm + r_kf: the envelope's outer centre radius continued upward; the granules' own material
        fill_tube = CylinderWall(
            radius=lattice.s_rm + foil_radius,
            young_modulus=float(materials.young_modulus[GRANULE_MATERIAL]),
            poisson_ratio=float(materials.poisson_ratio[GRANULE_MATERIAL]),
            friction_angle=float(materials.friction_angle[GRANULE_MATERIAL]),
        )
    gravity = np.array([0.0, 0.0, -spec.stages.fill.gravity]) if effects.gravity else np.zeros(3)
    return Scene(
        positions=np.concatenate([foil_positions, seeding.positions]),
        radii=radii,
        masses=masses,
        material=np.concatenate(
            [np.full(n_foil, FOIL_MATERIAL), np.full(n_granules, GRANULE_MATERIAL)]
        ).astype(np.int32),
        kind=np.concatenate([foil_kind, np.full(n_granules, ParticleKind.GRANULE)]).astype(np.int8),
        motion=np.concatenate([foil_motion, np.full(n_granules, Motion.FREE)]).astype(np.int8),
        materials=materials,
        planes=build_planes(spec, dimensions, with_membrane=n_granules > 0),
        cylinder=build_cylinder(spec),
        gravity=gravity,
        effects=effects,
        lattice=lattice,
        link_law=link_law,
        fill_tube=fill_tube,
    )


def _stage_order(spec: StudySpec) -> tuple[str, ...]:
    """The stage order of ``spec`` (stages.order), checked against the registered stages of the driver."""
    order = tuple(spec.stages.order or driver.BUILT_IN_STAGES)
    problems = [f"stages.order: unknown stage '{name}' (registered: {', '.join(driver.STAGES)})"
                for name in order if name not in driver.STAGES]
    built_in = tuple(name for name in order if name in driver.BUILT_IN_STAGES)
    if built_in != driver.BUILT_IN_STAGES or order[0] != "build" or len(set(order)) != len(order):
        problems.append(f"stages.order: {list(order)} must start with build and hold each of "
                        f"{', '.join(driver.BUILT_IN_STAGES)} once, in that order")
    for name, parameters in spec.stages.options.items():
        if name not in order or name in driver.BUILT_IN_STAGES:
            problems.append(f"stages.options.{name}: not a registered stage of stages.order (built-in stages take "
                            f"their parameters from their own sections)")
        elif name in driver.STAGES:
            unknown = sorted(set(parameters) - set(driver.STAGES[name].parameters))
            if unknown:
                problems.append(f"stages.options.{name}: unknown parameter(s) {unknown}; the stage takes "
                                f"{sorted(driver.STAGES[name].parameters)}")
    if problems:
        raise UserError("; ".join(problems) + ". Fix the study's stages section.")
    return order


def stage_numerics(spec: StudySpec, scene: Scene) -> tuple[dict[str, StageNumerics], dict[str, MassScalingChoice]]:
    """The numerics of the fill, pressurise and oscillate stages, and the mass-scaling choices behind them
    ({"fill": ..., "drive": ...}). Pressurise and oscillate share the drive's masses (the switch from the fill's
    happens at rest); each stage has its own local damping; the time step is numerics.time_step, or the safety
    factor × the critical step of the scene at the stage's masses."""
    numerics = spec.numerics
    drive = choose_mass_scaling(spec, scene, numerics.mass_scaling)
    fill = drive if numerics.fill_mass_scaling is None else choose_mass_scaling(spec, scene, numerics.fill_mass_scaling)

    def of(choice: MassScalingChoice, damping: float) -> StageNumerics:
        steps = critical_time_step(scene.scaled(choice.granules, choice.foil), numerics)
        return StageNumerics(choice.granules, choice.foil, damping, steps["time_step"])

    damping = numerics.local_damping
    return (
        {"fill": of(fill, damping.fill), "pressurise": of(drive, damping.pressurise),
         "oscillate": of(drive, damping.oscillate)},
        {"fill": fill, "drive": drive},
    )


def build_protocol(spec: StudySpec, scene: Scene | None = None) -> Protocol:
    """The stage protocol of ``spec`` with the time scaling s applied; ``scene`` (default: built from ``spec``)
    sets the stages' numerics (:func:`stage_numerics`).

    Drive frequency × s; ramp, hold, hold-max and fill quiet times ÷ s. The fill give-up time is not scaled
    (granules fall under gravity, which the scaling does not speed up). Sample interval: output.sample_interval,
    default 1 / (200 f) with the scaled f. ``fill`` is None when no granules are seeded.
    """
    scene = scene if scene is not None else build_scene(spec)
    numerics_by_stage, choices = stage_numerics(spec, scene)
    scaling = spec.numerics.time_scaling
    frequency = spec.excitation.frequency * scaling
    fill_spec = spec.stages.fill
    has_granules = spec.granules.count != "none" and spec.granules.count != 0
    fill = None
    if has_granules:
        fill = FillStage(
            membrane_height=top_plate_height(lattice_dimensions(spec.geometry)),
            quiet_time=fill_spec.quiet_time / scaling,
            kinetic_energy_per_granule=fill_spec.kinetic_energy_per_granule,
            max_time=fill_spec.max_time,
        )
    loading = spec.loading
    numerics = spec.numerics
    sample_interval = spec.output.sample_interval
    return Protocol(
        fill=fill,
        pressurise=PressuriseStage(
            underpressure=loading.underpressure,
            ramp_time=loading.ramp_time / scaling,
            hold_time=loading.hold_time / scaling,
            hold_unbalanced_force=loading.hold_unbalanced_force,
            hold_max_time=loading.hold_max_time / scaling,
        ),
        oscillate=OscillateStage(
            amplitude=spec.excitation.amplitude,
            frequency=frequency,
            cycles=spec.excitation.cycles,
            sample_interval=sample_interval if sample_interval is not None else 1.0 / (SAMPLES_PER_CYCLE * frequency),
            snapshot_frames=spec.output.snapshot_frames,
            ramp_cycles=spec.excitation.ramp_cycles,
        ),
        gravity=fill_spec.gravity,
        gravity_in_drive=fill_spec.gravity_in_drive,
        numerics=Numerics(
            time_step_safety=numerics.time_step_safety,
            time_step=numerics.time_step,
            force_time_step=numerics.force_time_step,
            neighbour_skin=numerics.neighbour_skin,
            threads=numerics.threads,
            max_overlap_ratio=numerics.max_overlap_ratio,
        ),
        restart_interval=spec.output.restart_interval,
        stage_numerics=numerics_by_stage,
        warnings=tuple(dict.fromkeys(choices["fill"].warnings + choices["drive"].warnings)),
        stages=_stage_order(spec),
        stage_options={name: dict(parameters) for name, parameters in spec.stages.options.items()},
    )


def _fill_time_estimate(scene: Scene, protocol: Protocol) -> float:
    """Seconds of the fill stage: the highest granule's fall to the bottom plate plus the quiet time, at most the
    fill give-up time; 0 without a fill stage. The weight is the physical one and the inertia S_g times it, so
    the granules fall at g / S_g."""
    if protocol.fill is None:
        return 0.0
    granule_heights = scene.positions[scene.kind == ParticleKind.GRANULE, 2]
    bottom = min(plane.point[2] for plane in scene.planes)
    if protocol.gravity <= 0.0:
        return protocol.fill.max_time
    fill = protocol.numerics_of("fill")
    acceleration = protocol.gravity / fill.granule_mass_scaling
    fall = math.sqrt(2.0 * (granule_heights.max() - bottom) / acceleration)
    return min(fall + protocol.fill.quiet_time, protocol.fill.max_time)


def derived_quantities(spec: StudySpec) -> dict[str, int | float | str]:
    """Numbers derived from ``spec`` (JSON-serialisable), as printed by ``vppsim show``.

    Lattice: n_kfc, n_kfh, s_rm [m], phi [rad], foil_particles, centre_particles (k, j both odd),
    pressure_centres (centres with four neighbours), foil_links, E_kf [Pa], link_normal_stiffness [N/m],
    foil_sphere_mass [kg, physical]. Granules: granules_seeded, granules_estimate (those that fit), fill_volume
    [m³]. Mass scaling (:mod:`vppsim.scene.mass_scaling`): granule_mass_scaling S_g and foil_mass_scaling S_f of
    the drive, fill_granule_mass_scaling and fill_foil_mass_scaling, inertial_number of the drive at S_g and
    physical_inertial_number, quasi_static_frequency [Hz] (where physical masses give I = inertial_number_max),
    axial_mode_frequency [Hz] at S_f and foil_mass_scaling_bound. Time [s]:
    p_wave_time_step, spring_time_step, critical_time_step at the drive's masses, physical_critical_time_step,
    time_step (pressurise and drive) and fill_time_step, steps_per_cycle. Cost: fill_steps, pressurise_steps,
    oscillate_steps and particle_steps_estimate = fill_steps × (foil + seeded granules) + (pressurise_steps +
    oscillate_steps) × (foil + min(seeded, granules_estimate)). The fill time is the highest granule's fall to
    the bottom plate at g / S_g plus the quiet time (at most the give-up time); pressurising counts ramp +
    minimum hold (the equilibrium criterion may extend it up to hold_max_time); oscillating counts cycles / f.
    All with the time scaling applied. warnings: what the mass scaling's choice warns of ("none" when nothing).
    """
    dimensions = lattice_dimensions(spec.geometry)
    scene = build_scene(spec)
    numerics_by_stage, choices = stage_numerics(spec, scene)
    protocol = build_protocol(spec, scene)
    drive, fill = protocol.numerics_of("oscillate"), protocol.numerics_of("fill")
    steps = critical_time_step(scene.scaled(drive.granule_mass_scaling, drive.foil_mass_scaling), spec.numerics)
    time_step = drive.time_step
    granules_estimate = granules_that_fit(spec, dimensions) if scene.n_granules > 0 else 0
    lattice = scene.lattice
    pressurise_time = protocol.pressurise.ramp_time + protocol.pressurise.hold_time
    oscillate_time = protocol.oscillate.cycles / protocol.oscillate.frequency
    fill_steps = math.ceil(_fill_time_estimate(scene, protocol) / fill.time_step)
    pressurise_steps = math.ceil(pressurise_time / time_step)
    oscillate_steps = math.ceil(oscillate_time / time_step)
    after_fill_particles = scene.n_foil + min(scene.n_granules, granules_estimate)
    return {
        "envelope": spec.geometry.envelope,
        "n_kfc": dimensions.n_kfc,
        "n_kfh": dimensions.n_kfh,
        "s_rm": dimensions.s_rm,
        "phi": dimensions.phi,
        "foil_particles": scene.n_foil,
        "centre_particles": int(np.count_nonzero(scene.kind == ParticleKind.FOIL_CENTRE)),
        "pressure_centres": int(lattice.centres.shape[0]) if lattice is not None else 0,
        "foil_links": int(lattice.links.shape[0]) if lattice is not None else 0,
        "E_kf": float(scene.materials.young_modulus[FOIL_MATERIAL]),
        "link_normal_stiffness": scene.link_law.normal_stiffness if scene.link_law is not None else 0.0,
        "foil_sphere_mass": float(scene.masses[0]) if scene.n_foil > 0 else 0.0,
        "granules_seeded": scene.n_granules,
        "granules_estimate": granules_estimate,
        "fill_volume": fill_volume(spec, dimensions),
        "bottom_plate_z": bottom_plate_height(dimensions),
        "top_plate_z": top_plate_height(dimensions),
        "granule_mass_scaling": drive.granule_mass_scaling,
        "foil_mass_scaling": drive.foil_mass_scaling,
        "fill_granule_mass_scaling": fill.granule_mass_scaling,
        "fill_foil_mass_scaling": fill.foil_mass_scaling,
        "inertial_number": choices["drive"].inertial_number,
        "physical_inertial_number": choices["drive"].physical_inertial_number,
        "quasi_static_frequency": choices["drive"].quasi_static_frequency,
        "axial_mode_frequency": choices["drive"].axial_mode_frequency,
        "foil_mass_scaling_bound": choices["drive"].foil_bound,
        "p_wave_time_step": steps["p_wave"],
        "spring_time_step": steps["spring"],
        "critical_time_step": steps["critical"],
        "physical_critical_time_step": critical_time_step(scene)["critical"],
        "time_step": time_step,
        "fill_time_step": fill.time_step,
        "steps_per_cycle": math.ceil(1.0 / (protocol.oscillate.frequency * time_step)),
        "fill_steps": fill_steps,
        "pressurise_steps": pressurise_steps,
        "oscillate_steps": oscillate_steps,
        "particle_steps_estimate": fill_steps * scene.n_particles
        + (pressurise_steps + oscillate_steps) * after_fill_particles,
        "warnings": "; ".join(protocol.warnings) or "none",
    }

"""Mass scaling changes inertia only: a frictionless granular column at rest under mass scaling 100 puts its
physical weight on the bottom plate (within 1e-3), not a hundred times it.

The column is a stack of granules exactly above each other on the plate: frictionless, so no wall or neighbour
carries any of the weight, and aligned, so no granule has anywhere to slide (Cundall's local damping acts on the
force a body feels; a frictionless granule coasting sideways feels none and would never come to rest)."""

from __future__ import annotations

import dataclasses

import numpy as np

from vppsim.engine import driver
from vppsim.engine.backend import scene_geometry
from vppsim.engine.numba.backend import NumbaBackend
from vppsim.scene.primitives import granular_scene, plane
from vppsim.scene.protocol import Numerics, OscillateStage, PressuriseStage, Protocol, uniform_stage_numerics
from vppsim.scene.timestep import critical_time_step

RADIUS = 1.0e-3  # m
DENSITY = 1050.0  # kg/m^3, physical
MASS_SCALING = 100.0
GRAVITY = 9.81  # m/s^2
GRANULES = 8


def stack_protocol(scene, hold_time: float) -> Protocol:
    """No fill; the pressurise stage's hold (no pressure on a scene without a foil) as the time to settle, the
    masses of ``scene`` (physical) x MASS_SCALING."""
    time_step = 0.3 * critical_time_step(scene.scaled(MASS_SCALING, MASS_SCALING))["critical"]
    return Protocol(
        fill=None,
        pressurise=PressuriseStage(underpressure=0.0, ramp_time=0.0, hold_time=hold_time,
                                   hold_unbalanced_force=0.0, hold_max_time=hold_time),
        oscillate=OscillateStage(amplitude=0.0, frequency=10.0, cycles=1, sample_interval=1e-3),
        gravity=GRAVITY,
        gravity_in_drive=True,
        numerics=Numerics(time_step_safety=0.3, time_step=None, force_time_step=False, neighbour_skin=0.2, threads=1,
                          max_overlap_ratio=0.05),
        stage_numerics=uniform_stage_numerics(time_step, local_damping=0.2, granule_mass_scaling=MASS_SCALING,
                                              foil_mass_scaling=MASS_SCALING),
    )


def test_a_column_at_rest_under_mass_scaling_weighs_its_physical_weight():
    heights = RADIUS * (1.0 + 2.0 * np.arange(GRANULES))
    positions = np.column_stack([np.zeros(GRANULES), np.zeros(GRANULES), heights])
    bottom = plane(0.0, friction_angle=0.0)
    scene = granular_scene(positions, RADIUS, friction_angle=0.0, density=DENSITY, planes=[bottom],
                           gravity=GRAVITY, local_damping=True)
    protocol = stack_protocol(scene, hold_time=0.3)
    port = NumbaBackend().port(scene, protocol)
    run = driver.ProtocolRun(port, dataclasses.asdict(protocol), scene_geometry(scene))
    completed, failure = run.run(until="pressurise")
    assert not failure

    sim = port.sim
    assert np.allclose(sim.bodies.mass, MASS_SCALING * scene.masses, rtol=1e-15)  # the inertia is scaled
    physical_weight = float(scene.masses.sum()) * GRAVITY
    on_plate = float(sim.walls.force_on_particle[:, 0, 2].sum())  # the plate pushes the stack up
    assert np.abs(sim.bodies.position[:, :2]).max() == 0.0  # the stack stayed a stack
    assert abs(on_plate - physical_weight) <= 1e-3 * physical_weight, on_plate / physical_weight
    # the fixed side's history records the same: the stack presses the plate down by its weight
    assert abs(run.recorder.rows["force_fixed"][-1] + physical_weight) <= 1e-3 * physical_weight
    assert abs(sim.fixed_reaction() + on_plate) <= 1e-12 * physical_weight
    # the gravity work books the physical weight too: W x (the stack's settlement), within the same 1e-3
    settlement = float(np.sum(positions[:, 2] - sim.bodies.position[:, 2]))
    gravity_work = float(sim.bodies.gravity_work.sum())
    assert abs(gravity_work - physical_weight / GRANULES * settlement) <= 1e-3 * abs(gravity_work)

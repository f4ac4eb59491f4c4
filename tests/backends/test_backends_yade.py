"""The 'yade' backend against the Numba engine on identical small scenes, and its refusals.

Agreement tolerance 1 %: both backends integrate the same laws with the same time step (the Numba kernels
include Yade's avoidGranularRatcheting factor (R_a + R_b)/(R_a + R_b - u_n) on the translational relative
velocity, and 2R/(2R - u_n) at walls), so on these deterministic (non-chaotic) paths they differ only by
rounding and by where each books an energy term (Yade's damping and gravity works are its own estimates).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from vppsim.engine.backend import UnsupportedEffect
from vppsim.engine.numba.simulation import Simulation
from vppsim.engine.registry import get_backend
from vppsim.engine.result import HISTORY_VARIABLES, STAGE_CODES
from vppsim.engine.yade.backend import INSTALL_COMMAND, YadeBackend
from vppsim.scene.build import build_protocol, build_scene
from vppsim.scene.primitives import granular_scene, plane
from vppsim.scene.protocol import Numerics, OscillateStage, PressuriseStage, Protocol, uniform_stage_numerics
from vppsim.scene.scene import Motion, ParticleKind
from vppsim.spec.study import StudySpec

RADIUS = 1.0e-3  # m
CONTACT_ANGLE = math.radians(60.0)  # between the contact normal and the drive axis z
AMPLITUDE = 20.0e-6  # m: peak overlap u_n = A cos(60°) = 1 % of R
FREQUENCY = 100.0  # Hz
TIME_STEP = 1.0e-6  # s
SAMPLE_INTERVAL = 2.0e-5  # s


def relative_difference(reference: np.ndarray, other: np.ndarray) -> float:
    """max |other - reference| over max |reference|."""
    return float(np.max(np.abs(other - reference)) / np.max(np.abs(reference)))


def single_contact_scene():
    """A driven sphere below a free sphere of 10^12 times its mass, touching along a normal 60° from z.

    The heavy sphere stands in for a fixed one (the Numba engine pairs no two kinematic bodies). Driven up by
    A sin(ωt), the contact is loaded with u_t/u_n = tan 60° = 1.73: k_s u_t = 0.43 k_n u_n exceeds
    tan(0.3) k_n u_n = 0.31 k_n u_n, so it slides while loading, sticks and reverses while unloading, and
    opens in the lower half cycle.
    """
    normal = np.array([math.sin(CONTACT_ANGLE), 0.0, math.cos(CONTACT_ANGLE)])
    positions = np.array([-2.0 * RADIUS * normal, [0.0, 0.0, 0.0]])
    scene = granular_scene(positions, RADIUS, friction_angle=0.3, motion=np.array([Motion.DRIVEN, Motion.FREE]))
    scene.masses[1] *= 1.0e12
    return scene


def drive_protocol(amplitude: float, frequency: float, sample_interval: float, time_step: float) -> Protocol:
    """No fill, no pressure, one drive cycle (no amplitude ramp); physical masses, no damping, no gravity."""
    return Protocol(
        fill=None,
        pressurise=PressuriseStage(
            underpressure=0.0, ramp_time=0.0, hold_time=0.0, hold_unbalanced_force=1e-2, hold_max_time=0.0
        ),
        oscillate=OscillateStage(amplitude=amplitude, frequency=frequency, cycles=1, sample_interval=sample_interval),
        gravity=0.0,
        gravity_in_drive=False,
        stage_numerics=uniform_stage_numerics(time_step),
        numerics=Numerics(
            time_step_safety=0.3,
            time_step=time_step,
            force_time_step=False,
            neighbour_skin=0.5,
            threads=1,
            max_overlap_ratio=0.05,
        ),
    )


def numba_drive_histories(scene, protocol: Protocol) -> dict[str, np.ndarray]:
    """One drive cycle on the Numba Simulation, sampled like the backends: reaction force and ledger terms."""
    oscillate = protocol.oscillate
    dt = protocol.numerics.time_step
    simulation = Simulation(scene, time_step=dt, local_damping=0.0, skin=0.5 * RADIUS, threads=1)
    simulation.controls.drive_amplitude = oscillate.amplitude
    simulation.controls.drive_omega = 2.0 * math.pi * oscillate.frequency
    steps_per_sample = int(round(oscillate.sample_interval / dt))
    samples = int(round(1.0 / (oscillate.frequency * dt))) // steps_per_sample
    rows = {"force": [], "elastic_energy": [], "friction_dissipation": [], "drive_work": []}
    for sample in range(samples + 1):
        if sample:
            simulation.advance(steps_per_sample)
        ledger = simulation.ledger()
        rows["force"].append(simulation.drive_reaction())
        for name in ("elastic_energy", "friction_dissipation", "drive_work"):
            rows[name].append(getattr(ledger, name))
    return {name: np.asarray(values) for name, values in rows.items()}


@pytest.mark.yade
def test_single_contact_loading_sliding_reversal_agrees_with_numba(yade_backend):
    scene = single_contact_scene()
    protocol = drive_protocol(AMPLITUDE, FREQUENCY, SAMPLE_INTERVAL, TIME_STEP)
    numba = numba_drive_histories(scene, protocol)
    yade = yade_backend.run(scene, protocol)

    assert yade.completed, yade.failure
    assert set(yade.series) == set(HISTORY_VARIABLES)
    drive = yade.stage == STAGE_CODES["oscillate"]
    assert np.count_nonzero(drive) == numba["force"].shape[0]
    force = yade.series["force"][drive]
    # the path really loads, slides, reverses and opens
    peak = int(np.argmax(numba["force"]))
    assert numba["force"][peak] > 5.0
    assert numba["friction_dissipation"][-1] > 0.1 * numba["elastic_energy"][peak]
    assert np.all(numba["force"][-50:] == 0.0)
    assert relative_difference(numba["force"], force) < 0.01
    assert relative_difference(numba["elastic_energy"], yade.series["elastic_energy"][drive]) < 0.01
    assert relative_difference(numba["friction_dissipation"], yade.series["friction_dissipation"][drive]) < 0.01


@pytest.mark.yade
def test_free_sphere_bouncing_on_a_plate_agrees_with_numba(yade_backend):
    """Gravity, local damping, a wall contact with friction and spin: the ledger terms of both backends.

    Yade books the damping work as dt λ Σ|F_i||v_i| (half-step velocities), the Numba engine as the exact work
    of the damping force; they differ by O(dt), here 0.6 %.
    """
    scene = granular_scene(
        [[0.0, 0.0, 1.05 * RADIUS]], RADIUS, friction_angle=0.3, planes=[plane(0.0)], gravity=9.81,
        local_damping=True, velocities=np.array([[0.05, 0.0, -0.1]]),
    )
    dt, duration = 2.0e-7, 4.0e-3
    protocol = drive_protocol(1e-9, 1e4, SAMPLE_INTERVAL, dt)
    protocol = dataclasses.replace(
        protocol,
        pressurise=PressuriseStage(0.0, 0.0, duration, 1e-30, duration),
        gravity=9.81,
        gravity_in_drive=True,
        stage_numerics=uniform_stage_numerics(dt, local_damping=0.2),
    )
    simulation = Simulation(scene, time_step=dt, local_damping=0.2, skin=0.5 * RADIUS, threads=1)
    simulation.controls.gravity_z = -9.81
    names = ("kinetic_energy", "friction_dissipation", "damping_dissipation", "gravity_work")
    steps_per_sample = 4 * int(round(SAMPLE_INTERVAL / dt))  # the backends sample pressurise at 4 intervals
    numba = {name: [] for name in names}
    total_steps = math.ceil(duration / dt - 1e-9)
    for done in range(0, total_steps, steps_per_sample):
        simulation.advance(min(steps_per_sample, total_steps - done))
        ledger = simulation.ledger()
        for name in names:
            numba[name].append(getattr(ledger, name))
    yade = yade_backend.run(scene, protocol)

    assert yade.completed, yade.failure
    # the hold's last sample is replaced by the drive's first, taken at the same instant
    hold = np.flatnonzero(yade.stage == STAGE_CODES["pressurise"])
    hold = np.append(hold, hold[-1] + 1)
    assert numba["friction_dissipation"][-1] > 0.0
    for name in names:
        assert relative_difference(np.asarray(numba[name]), yade.series[name][hold]) < 0.01, name


def foil_inflation_spec() -> StudySpec:
    """A short foil envelope (111 spheres), no granules, ends held, inflated by a 2 kPa overpressure."""
    return StudySpec(
        geometry=dict(envelope_radius=0.004, envelope_height=0.008, foil_sphere_radius=0.0005, foil_thickness=0.001),
        granules=dict(count="none"),
        loading=dict(underpressure=-2000.0, ramp_time=0.002, hold_time=0.004, hold_max_time=0.004),
        excitation=dict(cycles=1, frequency=2000.0, amplitude=1e-7),
    )


@pytest.mark.yade
def test_foil_only_inflation_agrees_with_numba(yade_backend):
    spec = foil_inflation_spec()
    scene = build_scene(spec)
    protocol = build_protocol(spec)
    numba = get_backend("numba").run(scene, protocol)
    yade = yade_backend.run(scene, protocol)

    assert yade.completed, yade.failure
    np.testing.assert_allclose(yade.time, numba.time, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(yade.stage, numba.stage)
    pressurise = numba.stage == STAGE_CODES["pressurise"]
    radius = scene.lattice.s_rm

    def radial_displacement(result):
        """Mean radial displacement of the envelope from its volume, r (sqrt(V/V0) - 1) [m]."""
        volume = result.series["envelope_volume"][pressurise]
        return radius * (np.sqrt(volume / result.series["envelope_volume"][0]) - 1.0)

    assert np.max(np.abs(radial_displacement(numba))) > 1e-6
    assert relative_difference(radial_displacement(numba), radial_displacement(yade)) < 0.01
    assert relative_difference(numba.series["force"][pressurise], yade.series["force"][pressurise]) < 0.01
    np.testing.assert_allclose(yade.series["underpressure"], numba.series["underpressure"], rtol=0, atol=1e-9)
    assert yade.attrs["backend"] == "yade" and yade.attrs["yade_version"]
    assert yade.attrs["time_step"] == pytest.approx(numba.attrs["time_step"], rel=1e-15)


def test_capabilities_leave_out_hertz_mindlin_and_the_rigid_cylinder():
    capabilities = YadeBackend().capabilities()
    assert "hertz_mindlin" not in capabilities.effects
    assert "cylinder_wall" not in capabilities.effects
    assert {"granular_contact", "friction", "foil_links", "pressure", "drive"} <= capabilities.effects


def test_a_rigid_cylinder_is_refused_before_yade_runs():
    scene = granular_scene([[0.0, 0.0, 0.002]], RADIUS, planes=[plane(0.0)], cylinder_radius=0.005)
    protocol = drive_protocol(AMPLITUDE, FREQUENCY, SAMPLE_INTERVAL, TIME_STEP)
    with pytest.raises(UnsupportedEffect, match="cylinder_wall"):
        YadeBackend(executable="no-such-yade").run(scene, protocol)


def test_an_inclined_wall_is_refused():
    tilted = plane(0.0, normal=(0.0, math.sin(0.2), math.cos(0.2)))
    scene = granular_scene([[0.0, 0.0, 0.002]], RADIUS, planes=[tilted])
    protocol = drive_protocol(AMPLITUDE, FREQUENCY, SAMPLE_INTERVAL, TIME_STEP)
    with pytest.raises(UnsupportedEffect, match="not along x, y or z"):
        YadeBackend(executable="no-such-yade").run(scene, protocol)


def granule_rolling_round_the_fill_tube():
    """(scene, protocol): one granule launched along the inside of the fill tube, above a short foil envelope.

    The granule starts touching the tube (radius s_rm + r_kf) with 0.3 m/s tangential to it: the centripetal
    load v^2/r ~ 26 g presses it on the tube, it slides while it spins up, bounces along the tube and falls
    under gravity, so the normal force, the incremental shear carried round with the turning normal, the
    ratcheting factor, the Coulomb cap and the torque all act. The fill lasts 20 ms; no other granule is there.

    The granule's mass is scaled 100 x in every stage, the fill included (the foil's: auto), the weight physical,
    so it sinks at g / 100: on this
    path rounding stays rounding (Numba against itself with the launch speed changed by 1e-14: 7e-8 of the
    kinetic energy at most, no contact sample differs), so the backends can be held to the same contact at
    every sample. At physical granule mass (the default's S_g = 1 here, step 3.1e-7 s) the same 1e-14 grows to
    4e-4 in 5 ms and flips 174 of the 803 contact samples: the exact comparison would measure rounding.
    """
    spec = StudySpec(
        geometry=dict(envelope_radius=0.004, envelope_height=0.008, foil_sphere_radius=0.0005, foil_thickness=0.001),
        granules=dict(radius=0.001, count=1),
        stages=dict(fill=dict(max_time=0.02, quiet_time=0.005)),
        loading=dict(underpressure=0.0, ramp_time=0.0, hold_time=0.0, hold_max_time=1e-5),
        excitation=dict(cycles=1, frequency=2000.0, amplitude=1e-7),
        numerics=dict(mass_scaling=dict(granules=100, foil="auto"), fill_mass_scaling=dict(granules=100, foil="auto")),
    )
    scene = build_scene(spec)
    granule = scene.n_particles - 1
    assert scene.kind[granule] == ParticleKind.GRANULE
    tube_radius = scene.lattice.s_rm + scene.radii[0]
    positions = scene.positions.copy()
    positions[granule] = (tube_radius - scene.radii[granule], 0.0, 0.014)
    velocities = np.zeros_like(positions)
    velocities[granule] = (0.0, 0.3, 0.0)
    return dataclasses.replace(scene, positions=positions, velocities=velocities), build_protocol(spec)


@pytest.mark.yade
def test_fill_tube_contact_agrees_with_numba_and_partial_results_are_checkpointed(yade_backend):
    """The fill tube's law (Python-side in Yade) against the Numba cylinder kernel: the contact at every sample,
    and the ledger terms to 1 % (measured below)."""
    scene, protocol = granule_rolling_round_the_fill_tube()
    numba = get_backend("numba").run(scene, protocol)
    partial_results = []
    yade = yade_backend.run(scene, protocol, checkpoint=partial_results.append)

    assert yade.completed, yade.failure
    fill = numba.stage == STAGE_CODES["fill"]
    np.testing.assert_array_equal(yade.stage, numba.stage)
    # the granule bounces along the tube, touching it at 40 % of the samples, and slides on it
    assert np.mean(numba.series["contacts"][fill] == 1) > 0.3
    assert numba.series["friction_dissipation"][fill][-1] > 0.1 * numba.series["kinetic_energy"][0]
    for name in ("kinetic_energy", "elastic_energy", "friction_dissipation", "damping_dissipation", "gravity_work"):
        assert relative_difference(numba.series[name][fill], yade.series[name][fill]) < 0.01, name
    np.testing.assert_array_equal(yade.series["contacts"][fill], numba.series["contacts"][fill])

    # one checkpoint at each stage end at least, each a prefix of the final histories
    assert len(partial_results) >= 3
    assert not any(partial.completed for partial in partial_results)
    # a timed checkpoint (every 20 s of wall time) may fall inside a stage: compare the stage-end sequence.
    # The backend reads a checkpoint when it reads the script's line: by then the script may have written a newer
    # one (this scene's pressurise takes milliseconds), so the fill-end hand-over may already be a later state.
    finished = [partial.stages[-1].name for partial in partial_results if partial.stages]
    stage_ends = [name for k, name in enumerate(finished) if k == 0 or finished[k - 1] != name]
    assert stage_ends[-2:] == ["pressurise", "oscillate"]
    for partial in partial_results:
        # histories and stage records of one hand-over come from the same checkpoint: the finished stages never
        # cover more simulated time than the histories hold
        finished_time = sum(record.simulated_time for record in partial.stages)
        assert finished_time <= partial.time[-1] + 0.5 * yade.attrs["time_step"]
        samples = partial.time.shape[0]
        np.testing.assert_array_equal(partial.time, yade.time[:samples])
        np.testing.assert_array_equal(partial.series["kinetic_energy"], yade.series["kinetic_energy"][:samples])
    assert partial_results[-1].time.shape == yade.time.shape


def test_a_missing_yade_names_the_install_command():
    message = YadeBackend(executable="no-such-yade").availability()
    assert message is not None and INSTALL_COMMAND in message


@pytest.mark.yade
def test_benchmark_reports_the_numba_bench_keys_and_a_rate(yade_backend):
    from vppsim.engine.yade.bench import benchmark_yade

    start = time.perf_counter()
    entry = benchmark_yade("column", 1, 20, granules=300)
    elapsed = time.perf_counter() - start
    assert set(entry) == {
        "scene", "backend", "threads", "particles", "steps", "wall_time", "particle_steps_per_second", "note"
    }
    assert entry["backend"] == "yade" and entry["particles"] == 300 and entry["threads"] == 1
    # The timed window fits inside the call, measured around it here (Yade's start-up is outside the window).
    assert 0.0 < 300 * 20 / entry["particle_steps_per_second"] < elapsed
    with pytest.raises(ValueError, match="column"):
        benchmark_yade("table1", 1, 20)

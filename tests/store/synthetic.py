"""Synthetic RunResults with an analytic friction-like loop, for store, analysis and report tests.

The drive is x = A sin ω(t − t₀). The reaction force is F = k x + F_y(t) tanh(ẋ / v_s) + c ẋ: a stiffness, a
smoothed Coulomb friction whose level F_y grows from 40 % to its steady value over the first cycles (so there is a
transient to detect), and a small viscous part. k and F_y grow with the underpressure, like a VPP damper. The
energy ledger is integrated from the same force, so loop area and ledger agree and the residual is ~0.
"""

from __future__ import annotations

import numpy as np

from vppsim.engine.result import HISTORY_VARIABLES, STAGE_CODES, RunResult, Snapshot, StageRecord
from vppsim.scene.scene import ParticleKind

FREQUENCY = 20.0  # Hz
AMPLITUDE = 1e-3  # m
VISCOUS_DAMPING = 2.0  # N s/m


def stiffness(underpressure: float) -> float:
    """k [N/m] of the synthetic damper at an underpressure [Pa]."""
    return 2.0e4 + 0.2 * underpressure


def friction_force(underpressure: float) -> float:
    """Steady friction level F_y [N] at an underpressure [Pa]."""
    return 5.0 + 2.0e-4 * underpressure


def _cumulative_trapezoid(integrand: np.ndarray, time: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(time))])


def synthetic_run_result(
    underpressure: float = 60e3,
    *,
    cycles: int = 8,
    samples_per_cycle: int = 200,
    transient_cycles: float = 1.0,
    pre_drive_samples: int = 60,
    completed: bool = True,
    force_noise: float = 0.0,
    seed: int = 0,
) -> RunResult:
    """A RunResult of ``pre_drive_samples`` samples of build/fill/pressurise followed by ``cycles`` drive cycles.

    ``force_noise`` adds Gaussian noise of that fraction of the peak force to the force history.
    """
    sample_interval = 1.0 / (FREQUENCY * samples_per_cycle)
    omega = 2.0 * np.pi * FREQUENCY
    drive_samples = cycles * samples_per_cycle + 1
    time = np.arange(pre_drive_samples + drive_samples) * sample_interval
    drive_start = time[pre_drive_samples]
    drive_time = np.clip(time - drive_start, 0.0, None)
    driving = time >= drive_start

    stage = np.full(time.size, STAGE_CODES["oscillate"], dtype=np.int8)
    third = pre_drive_samples // 3
    stage[:third] = STAGE_CODES["build"]
    stage[third : 2 * third] = STAGE_CODES["fill"]
    stage[2 * third : pre_drive_samples] = STAGE_CODES["pressurise"]

    displacement = np.where(driving, AMPLITUDE * np.sin(omega * drive_time), 0.0)
    velocity = np.where(driving, AMPLITUDE * omega * np.cos(omega * drive_time), 0.0)
    k = stiffness(underpressure)
    friction_level = friction_force(underpressure) * (
        1.0 - 0.6 * np.exp(-drive_time * FREQUENCY / transient_cycles)
    )
    friction = np.where(driving, friction_level * np.tanh(velocity / (0.05 * AMPLITUDE * omega)), 0.0)
    viscous = VISCOUS_DAMPING * velocity
    force = k * displacement + friction + viscous
    if force_noise:
        rng = np.random.default_rng(seed)
        force = force + rng.normal(0.0, force_noise * np.abs(force).max(), force.size)

    pressurising = stage == STAGE_CODES["pressurise"]
    ramp = np.cumsum(pressurising) / max(int(pressurising.sum()), 1)
    underpressure_history = np.where(stage < STAGE_CODES["pressurise"], 0.0, underpressure * np.minimum(ramp, 1.0))
    envelope_volume = np.pi * 0.01**2 * 0.05 * (1.0 - 0.02 * underpressure_history / 1e5)
    pressure_work = underpressure_history * (envelope_volume[0] - envelope_volume)

    friction_dissipation = _cumulative_trapezoid(friction * velocity, time)
    damping_dissipation = _cumulative_trapezoid(viscous * velocity, time)
    drive_work = _cumulative_trapezoid(force * velocity, time)
    elastic_energy = pressure_work + 0.5 * k * displacement**2
    kinetic_energy = np.zeros(time.size)
    gravity_work = np.zeros(time.size)
    energy_residual = drive_work + pressure_work + gravity_work - (
        kinetic_energy + elastic_energy + friction_dissipation + damping_dissipation
    )
    series = {
        "displacement": displacement,
        "force": force,
        "force_fixed": force,  # a massless quasi-static sample: the fixed side carries what the drive applies
        "underpressure": underpressure_history,
        "envelope_volume": envelope_volume,
        "contacts": np.where(stage >= STAGE_CODES["fill"], 4000.0 + underpressure_history / 100.0, 0.0),
        "max_overlap_ratio": np.full(time.size, 0.004) + underpressure_history * 1e-8,
        "escaped_granules": np.zeros(time.size),
        "kinetic_energy": kinetic_energy,
        "elastic_energy": elastic_energy,
        "link_elastic_energy": 0.8 * elastic_energy,  # the foil's share, as in the quick study at p = 0
        "friction_dissipation": friction_dissipation,
        "damping_dissipation": damping_dissipation,
        "gravity_work": gravity_work,
        "pressure_work": pressure_work,
        "drive_work": drive_work,
        "shear_kinematics_work": np.zeros(time.size),  # a synthetic loop has no contact kinematics
        "energy_residual": energy_residual,
    }
    assert set(series) == set(HISTORY_VARIABLES)
    stages = [
        StageRecord(name, steps=1000 * (code + 1), simulated_time=float(np.ptp(time[stage == code])), wall_time=0.5)
        for code, name in enumerate(("build", "fill", "pressurise", "oscillate"))
    ]
    return RunResult(
        time=time,
        series=series,
        stage=stage,
        attrs={
            "backend": "synthetic",
            "time_step": 1e-7,
            "threads": 2,
            "wall_time": 12.5,
            "particle_steps": 10**7,
            "drive_frequency": FREQUENCY,
            "drive_amplitude": AMPLITUDE,
            "engine_version": "0.0-test",
        },
        stages=stages,
        completed=completed,
        failure="" if completed else "stopped by the test",
    )


def truncated(result: RunResult, samples: int) -> RunResult:
    """The first ``samples`` samples of ``result``, marked incomplete (what a checkpoint hands over)."""
    return RunResult(
        time=result.time[:samples],
        series={name: values[:samples] for name, values in result.series.items()},
        stage=result.stage[:samples],
        attrs=dict(result.attrs),
        stages=result.stages[:-1],
        completed=False,
        failure="",
    )


def synthetic_snapshots(frames: int = 3, particles: int = 50, *, seed: int = 0) -> list[Snapshot]:
    """``frames`` particle snapshots of ``particles`` particles (a few foil spheres of each kind, then granules)
    moving with constant random velocities; friction dissipation grows and contact counts vary between frames."""
    rng = np.random.default_rng(seed)
    kind = np.full(particles, ParticleKind.GRANULE, dtype=np.int8)
    kind[: particles // 3] = ParticleKind.FOIL
    kind[: particles // 10] = ParticleKind.FOIL_CENTRE
    radii = np.where(kind == ParticleKind.GRANULE, 1e-3, 4e-4)
    start = rng.uniform(-5e-3, 5e-3, (particles, 3))
    velocities = rng.normal(0.0, 0.05, (particles, 3))
    dissipation_rate = rng.uniform(0.0, 1e-4, particles)
    snapshots = []
    for frame in range(frames):
        time = 0.2 + 0.01 * frame
        snapshots.append(
            Snapshot(
                time=time,
                positions=start + velocities * time,
                velocities=velocities.copy(),
                radii=radii.copy(),
                kind=kind.copy(),
                friction_dissipation=dissipation_rate * time,
                contact_count=rng.integers(0, 9, particles).astype(np.int32),
            )
        )
    return snapshots


def with_snapshots(result: RunResult, snapshots: list[Snapshot]) -> RunResult:
    """``result`` carrying ``snapshots`` (what a backend returns with output.snapshot_frames > 0)."""
    result.snapshots = list(snapshots)
    return result


def store_metrics(dataset):
    """The ``enrich`` of RunWriter.finish that ``vppsim run`` uses (vppsim.pipeline): the per-cycle metrics
    stored in run.nc, or the reason they are not."""
    from vppsim.pipeline import _with_cycle_metrics

    return _with_cycle_metrics(dataset)


def scale_stored_metric(run_path, name: str, factor: float) -> None:
    """Multiply the per-cycle metric ``name`` stored in the run.nc at ``run_path`` by ``factor`` (and nothing else),
    so a test can tell a reader that takes the stored metrics from one that recomputes them from the histories."""
    import xarray as xr

    from vppsim.store.runs import write_netcdf_atomic

    with xr.open_dataset(run_path) as stored:
        dataset = stored.load()
    assert "cycle" in dataset.dims, f"{run_path} stores no per-cycle metrics"
    dataset[name] = dataset[name] * factor
    dataset[name].attrs = stored[name].attrs
    write_netcdf_atomic(dataset, run_path)

"""Loop metrics on analytic loops with known answers (ARCHITECTURE §5)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from vppsim.analysis.loops import (
    LoopDataError,
    MeasuredLoopError,
    add_cycle_metrics,
    cycle_boundaries,
    cycle_metrics,
    cycle_metrics_from_arrays,
    loop_area,
    metrics_from_csv,
    steady_state_start,
    summary,
    upward_zero_crossings,
)

from vppsim_tests_seeds import seed as suite_seed

AMPLITUDE = 1e-3  # m
FREQUENCY = 5.0  # Hz
OMEGA = 2 * math.pi * FREQUENCY
STIFFNESS = 3.0e4  # N/m
DAMPING = 400.0  # N s/m
YIELD_FORCE = 12.0  # N


def drive(cycles: float, samples_per_cycle: int = 200, phase: float = 0.0):
    """Time, displacement and velocity of x = x0 sin(ωt + phase) over ``cycles`` periods."""
    samples = int(round(cycles * samples_per_cycle)) + 1
    time = np.arange(samples) / (FREQUENCY * samples_per_cycle)
    displacement = AMPLITUDE * np.sin(OMEGA * time + phase)
    velocity = AMPLITUDE * OMEGA * np.cos(OMEGA * time + phase)
    return time, displacement, velocity


def viscous_ellipse(cycles: float = 5, **options):
    time, displacement, velocity = drive(cycles, **options)
    return time, displacement, STIFFNESS * displacement + DAMPING * velocity


def test_viscous_ellipse_dissipates_pi_c_omega_x0_squared():
    metrics = cycle_metrics_from_arrays(*viscous_ellipse())
    expected = math.pi * DAMPING * OMEGA * AMPLITUDE**2
    assert metrics.sizes["cycle"] == 5
    np.testing.assert_allclose(metrics["dissipated_energy"], expected, rtol=1e-3)
    np.testing.assert_allclose(metrics["equivalent_viscous_damping"], DAMPING, rtol=1e-3)
    np.testing.assert_allclose(metrics["amplitude"], AMPLITUDE, rtol=1e-9)
    np.testing.assert_allclose(metrics["angular_frequency"], OMEGA, rtol=1e-9)


def test_viscous_ellipse_secant_stiffness_includes_the_damping_force():
    """F_max of the ellipse is x0 √(k² + (cω)²) (reached before x_max), so k_sec = √(k² + (cω)²); the force at the
    displacement peaks gives k itself."""
    metrics = cycle_metrics_from_arrays(*viscous_ellipse())
    secant = math.hypot(STIFFNESS, DAMPING * OMEGA)
    np.testing.assert_allclose(metrics["secant_stiffness"], secant, rtol=1e-3)
    np.testing.assert_allclose(metrics["stiffness_at_peak_displacement"], STIFFNESS, rtol=1e-6)
    np.testing.assert_allclose(metrics["peak_force"], AMPLITUDE * secant, rtol=1e-3)


def test_viscous_ellipse_loss_factor_and_damping_ratio():
    metrics = cycle_metrics_from_arrays(*viscous_ellipse())
    loss_factor = DAMPING * OMEGA / math.hypot(STIFFNESS, DAMPING * OMEGA)
    np.testing.assert_allclose(metrics["loss_factor"], loss_factor, rtol=2e-3)
    np.testing.assert_allclose(metrics["equivalent_damping_ratio"], loss_factor / 2, rtol=2e-3)
    np.testing.assert_allclose(
        metrics["stored_energy"], 0.5 * math.hypot(STIFFNESS, DAMPING * OMEGA) * AMPLITUDE**2, rtol=1e-3
    )


def test_rigid_plastic_loop_dissipates_four_yield_force_amplitude():
    time, displacement, velocity = drive(4, samples_per_cycle=400)
    force = YIELD_FORCE * np.sign(velocity)
    metrics = cycle_metrics_from_arrays(time, displacement, force)
    np.testing.assert_allclose(metrics["dissipated_energy"], 4 * YIELD_FORCE * AMPLITUDE, rtol=5e-3)
    np.testing.assert_allclose(metrics["secant_stiffness"], YIELD_FORCE / AMPLITUDE, rtol=1e-3)
    np.testing.assert_allclose(metrics["loss_factor"], 4 / math.pi, rtol=5e-3)


def test_a_loop_run_counter_clockwise_gives_negative_dissipation():
    """Sign convention: the force resists the motion for a dissipative loop; a force that pushes along gives < 0."""
    time, displacement, velocity = drive(3)
    metrics = cycle_metrics_from_arrays(time, displacement, STIFFNESS * displacement - DAMPING * velocity)
    assert np.all(metrics["dissipated_energy"] < 0)


def test_partial_cycles_at_both_ends_are_dropped():
    time, displacement, velocity = drive(5.6, phase=1.0)
    force = STIFFNESS * displacement + DAMPING * velocity
    boundaries = cycle_boundaries(time, displacement)
    assert boundaries.size == 5  # 4 full cycles between the first and last upward crossings
    assert boundaries[0] >= time[0] and boundaries[-1] <= time[-1]
    metrics = cycle_metrics_from_arrays(time, displacement, force)
    np.testing.assert_allclose(metrics["dissipated_energy"], math.pi * DAMPING * OMEGA * AMPLITUDE**2, rtol=1e-3)


def test_rest_before_and_after_the_drive_is_not_a_cycle():
    time, displacement, force = viscous_ellipse(cycles=4)
    period_samples = 200
    rest = np.zeros(2 * period_samples)
    sample_interval = time[1] - time[0]
    padded_time = np.arange(time.size + 2 * rest.size) * sample_interval
    padded_displacement = np.concatenate([rest, displacement, rest])
    padded_force = np.concatenate([rest, force, rest])
    metrics = cycle_metrics_from_arrays(padded_time, padded_displacement, padded_force)
    assert metrics.sizes["cycle"] == 4
    np.testing.assert_allclose(metrics["dissipated_energy"], math.pi * DAMPING * OMEGA * AMPLITUDE**2, rtol=1e-3)


def test_estimated_frequency_matches_the_given_one():
    time, displacement, force = viscous_ellipse(cycles=6.3)
    estimated = cycle_metrics_from_arrays(time, displacement, force)
    given_frequency = cycle_metrics_from_arrays(time, displacement, force, frequency=FREQUENCY)
    np.testing.assert_allclose(estimated["cycle_start_time"], given_frequency["cycle_start_time"], atol=1e-9)
    np.testing.assert_allclose(estimated["dissipated_energy"], given_frequency["dissipated_energy"], rtol=1e-6)


def test_noise_of_one_percent_changes_dissipation_by_a_few_percent():
    time, displacement, force = viscous_ellipse(cycles=8)
    rng = np.random.default_rng(suite_seed(7))
    noisy_displacement = displacement + rng.normal(0, 0.01 * AMPLITUDE, displacement.size)
    noisy_force = force + rng.normal(0, 0.01 * np.abs(force).max(), force.size)
    crossings = upward_zero_crossings(time, noisy_displacement)
    # One crossing per cycle despite noise around zero (the one at t = 0 is lost when the first sample is > 0).
    assert crossings.size in (7, 8)
    np.testing.assert_allclose(np.diff(crossings), 1 / FREQUENCY, rtol=0.01)
    metrics = cycle_metrics_from_arrays(time, noisy_displacement, noisy_force)
    assert metrics.sizes["cycle"] == 8
    np.testing.assert_allclose(metrics["dissipated_energy"], math.pi * DAMPING * OMEGA * AMPLITUDE**2, rtol=0.03)
    np.testing.assert_allclose(metrics["amplitude"], AMPLITUDE, rtol=0.01)


def test_steady_state_starts_where_the_changes_settle():
    energies = np.array([1.0, 2.0, 2.6, 2.9, 2.95, 2.97, 2.98, 2.98])
    assert steady_state_start(energies, relative_tolerance=0.05) == 3
    assert steady_state_start(energies, relative_tolerance=0.5) == 0
    assert steady_state_start(np.array([1.0, 2.0, 3.0, 4.0, 5.0])) is None
    assert steady_state_start(np.array([1.0, 1.0])) is None  # fewer cycles than the minimum


def test_less_than_one_cycle_is_a_clear_error():
    time, displacement, force = viscous_ellipse(cycles=0.8)
    with pytest.raises(LoopDataError, match="full drive cycle"):
        cycle_metrics_from_arrays(time, displacement, force)


def shoelace_circulation(x: np.ndarray, y: np.ndarray) -> float:
    """∮ y dx of a closed polygon by the shoelace formula, the slow obvious twin of loop_area."""
    return float(-0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=3, max_size=30))
def test_loop_area_of_a_closed_polygon_matches_the_shoelace_formula(points):
    x, y = (np.array(values) for values in zip(*points))
    closed_x, closed_y = np.append(x, x[0]), np.append(y, y[0])
    assert loop_area(closed_x, closed_y) == pytest.approx(shoelace_circulation(x, y), abs=1e-9)


def test_run_dataset_loop_area_matches_the_energy_ledger(make_dataset):
    """E_d (the ledger's drive work per cycle), the sampled loop area and friction + damping agree (the synthetic
    ledger is integrated from the sampled force itself)."""
    metrics = cycle_metrics(make_dataset(60e3))
    assert metrics.sizes["cycle"] == 8
    dissipation = metrics["cycle_friction_dissipation"] + metrics["cycle_damping_dissipation"]
    np.testing.assert_allclose(metrics["dissipated_energy"], dissipation, rtol=1e-3)
    np.testing.assert_allclose(metrics["dissipated_energy"], metrics["loop_area"], rtol=1e-3)
    steady = metrics["steady"].values.astype(bool)
    assert not steady[0] and steady[-3:].all()
    assert metrics["steady"].attrs["steady_state_reached"] == 1


@pytest.mark.parametrize("underpressure", [20e3, 60e3])
def test_dissipation_of_the_synthetic_damper_is_its_analytic_loop_area(make_dataset, synthetic, underpressure):
    """The last of 8 cycles of the synthetic damper (F = k x + F_y tanh(ẋ / v_s) + c ẋ, tests/store/synthetic.py):
    the spring stores and returns, the smoothed Coulomb term dissipates F_y A ∫ tanh(20 cos θ) cos θ dθ
    (v_s = ẋ_max / 20; the friction level has reached 1 − 0.6 e^−7 of its steady value) and the viscous term
    π c ω A² — integrated here by quadrature, not by the loop code."""
    theta = np.linspace(0.0, 2.0 * np.pi, 200_001)
    smoothed_coulomb = float(np.trapezoid(np.tanh(20.0 * np.cos(theta)) * np.cos(theta), theta))
    amplitude, omega = synthetic.AMPLITUDE, 2.0 * np.pi * synthetic.FREQUENCY
    level = synthetic.friction_force(underpressure) * (1.0 - 0.6 * math.exp(-7.0))
    expected = level * amplitude * smoothed_coulomb + np.pi * synthetic.VISCOUS_DAMPING * omega * amplitude**2
    measured = float(cycle_metrics(make_dataset(underpressure))["dissipated_energy"][-1])
    assert measured == pytest.approx(expected, rel=1e-3)  # sampling: 200 a cycle (3e-5 seen)


def test_add_cycle_metrics_merges_and_survives_netcdf(make_dataset, tmp_path):
    dataset = add_cycle_metrics(make_dataset())
    again = add_cycle_metrics(dataset)  # replaces instead of clashing
    assert again.sizes["cycle"] == dataset.sizes["cycle"] == 8
    assert dataset.attrs["spec_hash"] == "hash60000"
    assert dataset["dissipated_energy"].attrs["units"] == "J"
    dataset.to_netcdf(tmp_path / "run.nc")
    with xr.open_dataset(tmp_path / "run.nc") as reopened:
        np.testing.assert_allclose(reopened["loss_factor"], dataset["loss_factor"])


def test_a_run_without_oscillation_is_a_clear_error(make_dataset):
    dataset = make_dataset()
    before_drive = dataset.isel(time=slice(0, 50))
    with pytest.raises(LoopDataError, match="oscillate stage"):
        cycle_metrics(before_drive)


def test_summary_is_strict_json(make_dataset):
    metrics = cycle_metrics(make_dataset())
    result = summary(metrics, source="x")
    text = json.dumps(result, allow_nan=False)
    assert json.loads(text)["cycles"] == 8
    assert result["steady_cycles"][-1] == 8
    steady_energy = result["steady"]["dissipated_energy"]
    assert steady_energy["units"] == "J" and steady_energy["std"] < 0.05 * steady_energy["mean"]


def test_summary_of_a_loop_without_ledger_uses_null():
    result = summary(cycle_metrics_from_arrays(*viscous_ellipse()))
    json.dumps(result, allow_nan=False)
    assert result["steady"]["cycle_friction_dissipation"]["mean"] is None
    assert result["steady"]["damping_share"]["mean"] is None


def write_csv(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(f"{value:.12g}" for value in row) for row in rows) + "\n")
    return path


def test_measured_loop_from_csv(tmp_path):
    time, displacement, force = viscous_ellipse(cycles=4)
    path = write_csv(tmp_path / "loop.csv", "Force, time ,displacement,comment_free", zip(force, time, displacement, time))
    metrics = metrics_from_csv(path)
    assert metrics.sizes["cycle"] == 4
    np.testing.assert_allclose(metrics["dissipated_energy"], math.pi * DAMPING * OMEGA * AMPLITUDE**2, rtol=1e-3)


def test_csv_without_a_force_column_says_what_is_expected(tmp_path):
    time, displacement, _ = viscous_ellipse(cycles=2)
    path = write_csv(tmp_path / "loop.csv", "time,displacement,load", zip(time, displacement, displacement))
    with pytest.raises(MeasuredLoopError) as raised:
        metrics_from_csv(path)
    message = str(raised.value)
    assert "'force'" in message and "'load'" in message and "SI units" in message


def test_csv_with_a_bad_number_names_the_line(tmp_path):
    path = tmp_path / "loop.csv"
    path.write_text("time,displacement,force\n0,0,0\n0.1,abc,1\n")
    with pytest.raises(MeasuredLoopError, match="line 3"):
        metrics_from_csv(path)


def test_missing_csv_file_is_a_measured_loop_error(tmp_path):
    with pytest.raises(MeasuredLoopError, match="Cannot read"):
        metrics_from_csv(tmp_path / "absent.csv")

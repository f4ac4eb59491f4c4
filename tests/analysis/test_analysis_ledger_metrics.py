"""Per-cycle metrics from the energy ledger (issue 15): E_d as the drive's work, friction and local damping per
cycle and their split, the foil's elastic share at peak, the drive's ramp kept out of the steady state, and the
warnings of a drive that is not quasi-static — on the analytic damper of tests/analysis/ledger_loop.py, whose
answers are closed forms."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from vppsim.analysis.catalog import format_metrics
from vppsim.analysis.loops import (
    DAMPING_SHARE_LIMIT,
    QUASI_STATIC_INDICATOR_LIMIT,
    QUASI_STATIC_INERTIAL_NUMBER,
    add_cycle_metrics,
    cycle_metrics,
    cycle_metrics_from_arrays,
    quasi_static_warnings,
    run_cycle_metrics,
    steady_cycle_mask,
    steady_state_statistics,
    summary,
)


def _load_ledger_loop():
    name = "vppsim_tests_ledger_loop"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("ledger_loop.py"))
        sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


ledger_loop = _load_ledger_loop()
LedgerLoop, ledger_loop_dataset = ledger_loop.LedgerLoop, ledger_loop.ledger_loop_dataset


def steady_values(metrics: xr.Dataset, name: str) -> np.ndarray:
    return np.asarray(metrics[name].values)[metrics["steady"].values.astype(bool)]


def test_dissipated_energy_is_the_drive_work_not_the_sampled_loop_area():
    """40 samples a cycle of a friction loop: the sampled area misses the corners of the loop by about 0.5 %,
    the ledger (summed 50 times per sample) does not, so E_d is the closed-form dissipation to 1e-5 (from cycle 2
    on: without a ramp the drive starts with a velocity jump, which the first ledger step smears)."""
    loop = LedgerLoop(samples_per_cycle=40)
    metrics = cycle_metrics(ledger_loop_dataset(loop)).isel(cycle=slice(1, None))
    expected = loop.friction_per_cycle() + loop.damping_per_cycle()
    assert metrics.sizes["cycle"] == loop.cycles - 1
    np.testing.assert_allclose(metrics["dissipated_energy"], expected, rtol=1e-5)
    area_error = np.abs(metrics["loop_area"].values / expected - 1.0)
    assert np.all(area_error > 1e-3) and np.all(area_error < 0.02), area_error
    assert metrics["dissipated_energy"].attrs["computed_from"] == "drive_work (energy ledger)"
    # The loss factor and c_eq are made from E_d, the exact one.
    np.testing.assert_allclose(
        metrics["equivalent_viscous_damping"],
        expected / (math.pi * loop.omega * metrics["amplitude"].values ** 2),
        rtol=1e-5,
    )


def test_without_a_drive_work_history_the_loop_area_is_the_dissipated_energy():
    dataset = ledger_loop_dataset(LedgerLoop(samples_per_cycle=40)).drop_vars("drive_work")
    metrics = cycle_metrics(dataset)
    np.testing.assert_array_equal(metrics["dissipated_energy"].values, metrics["loop_area"].values)
    assert metrics["dissipated_energy"].attrs["computed_from"] == "loop_area (no drive_work history)"


@pytest.mark.parametrize("viscous_damping", [0.5, 15.0])
def test_friction_and_local_damping_per_cycle_are_the_known_split(viscous_damping):
    loop = LedgerLoop(viscous_damping=viscous_damping, ramp_cycles=1.0)
    metrics = cycle_metrics(ledger_loop_dataset(loop)).isel(cycle=slice(1, None))  # after the ramp
    friction, damping = loop.friction_per_cycle(), loop.damping_per_cycle()
    np.testing.assert_allclose(metrics["cycle_friction_dissipation"], friction, rtol=1e-5)
    np.testing.assert_allclose(metrics["cycle_damping_dissipation"], damping, rtol=1e-5)
    np.testing.assert_allclose(metrics["damping_share"], damping / (friction + damping), rtol=1e-5)
    # Over a full-amplitude cycle the spring returns what it stored: the drive's work is friction + damping.
    np.testing.assert_allclose(metrics["dissipated_energy"], friction + damping, rtol=1e-5)


def test_foil_elastic_share_is_the_links_share_of_the_energy_the_stroke_stores():
    """k_l / k, whatever the energies at rest (the pre-stress of a pressurised foil) and the linear term: not the
    links' share of all the energy stored at the peak, which the energy at rest dominates."""
    loop = LedgerLoop()
    metrics = cycle_metrics(ledger_loop_dataset(loop))
    np.testing.assert_allclose(metrics["foil_elastic_share"], loop.foil_share_at_peak(), rtol=1e-6)
    assert abs(loop.foil_share_of_the_energy_at_peak() / loop.foil_share_at_peak() - 1.0) > 0.1
    prestressed = dataclasses.replace(loop, link_energy_at_rest=1.0, link_asymmetry=-loop.link_asymmetry)
    np.testing.assert_allclose(cycle_metrics(ledger_loop_dataset(prestressed))["foil_elastic_share"],
                               loop.foil_share_at_peak(), rtol=1e-6)


def test_a_run_nc_without_link_elastic_energy_has_no_foil_share():
    """Older run.nc files read back with NaN for link_elastic_energy: the share is NaN, and null in JSON."""
    dataset = ledger_loop_dataset(LedgerLoop())
    dataset["link_elastic_energy"] = dataset["link_elastic_energy"] * math.nan
    metrics = cycle_metrics(dataset)
    assert np.isnan(metrics["foil_elastic_share"].values).all()
    document = json.loads(json.dumps(summary(metrics), allow_nan=False))
    assert document["steady"]["foil_elastic_share"]["mean"] is None
    assert np.isfinite(metrics["damping_share"].values).all()  # the rest is there


def test_the_cycles_of_the_drive_ramp_are_flagged_and_never_steady():
    """Ramp over 1.5 cycles: cycles 1 and 2 (⌈1.5⌉) are the ramp's; the loop is steady from cycle 3."""
    metrics = cycle_metrics(ledger_loop_dataset(LedgerLoop(ramp_cycles=1.5)))
    assert metrics.sizes["cycle"] == 6
    assert metrics["in_drive_ramp"].values.tolist() == [1, 1, 0, 0, 0, 0]
    assert metrics["steady"].values.tolist() == [0, 0, 1, 1, 1, 1]
    assert metrics["cycle_start_time"].values[0] == pytest.approx(20 / (200 * 20.0), abs=1e-9)  # t0, the drive start


@pytest.mark.parametrize("ramp_cycles", [1.0, 2.0])
def test_a_ramp_loses_no_cycle(ramp_cycles):
    """The ramp's growing amplitude would bias a phase fit over all samples by ~0.3 % of a period and drop the
    last cycle; the fit leaves the ramp out, so all 5 cycles are there, starting at the drive's start."""
    loop = LedgerLoop(cycles=5, ramp_cycles=ramp_cycles)
    metrics = cycle_metrics(ledger_loop_dataset(loop))
    assert metrics.sizes["cycle"] == 5
    period = 1.0 / loop.frequency
    drive_start = loop.pre_drive_samples / (loop.frequency * loop.samples_per_cycle)
    np.testing.assert_allclose(metrics["cycle_start_time"], drive_start + period * np.arange(5), atol=1e-9)
    assert int(metrics["in_drive_ramp"].sum()) == int(ramp_cycles)


def test_a_ramp_cycle_is_not_steady_even_where_its_energy_is():
    """A constant drive power makes every cycle's E_d equal, the ramp's too: the steady state still starts after
    the ramp (counted on the cycles from the drive's start)."""
    loop = LedgerLoop(ramp_cycles=1.5)
    dataset = ledger_loop_dataset(loop)
    time = dataset["time"].values
    drive_start = time[dataset["stage"].values == 3][0]
    dataset["drive_work"] = ("time", 0.01 * loop.frequency * np.clip(time - drive_start, 0.0, None))
    metrics = cycle_metrics(dataset)
    np.testing.assert_allclose(metrics["dissipated_energy"], 0.01, rtol=1e-9)
    assert metrics["steady"].values.tolist() == [0, 0, 1, 1, 1, 1]


def test_the_stand_in_for_a_steady_state_leaves_the_ramp_out():
    """E_d growing 10 % a cycle never settles: the last three cycles stand in for a steady state, but never a
    ramp cycle — of 4 cycles with a ramp of 2, cycles 3 and 4."""
    loop = LedgerLoop(cycles=4, ramp_cycles=2.0)
    dataset = ledger_loop_dataset(loop)
    time = dataset["time"].values
    drive_start = time[dataset["stage"].values == 3][0]
    cycles_done = np.clip(time - drive_start, 0.0, None) * loop.frequency
    dataset["drive_work"] = ("time", 0.01 * (1.1**cycles_done - 1.0) / math.log(1.1))
    metrics = cycle_metrics(dataset)
    assert metrics["steady"].attrs["steady_state_reached"] == 0
    mask = steady_cycle_mask(metrics)
    assert mask.tolist() == [False, False, True, True]
    energies = metrics["dissipated_energy"].values
    assert steady_state_statistics(metrics)["dissipated_energy"]["mean"] == pytest.approx(energies[2:].mean())
    assert summary(metrics)["drive_ramp_cycles"] == [1, 2]


def test_two_cycles_after_a_ramp_of_one_keep_both_and_average_the_second():
    """The tiny test runs: 2 cycles, the first the ramp's; the phase fit has exactly one period after the ramp."""
    metrics = cycle_metrics(ledger_loop_dataset(LedgerLoop(cycles=2, ramp_cycles=1.0)))
    assert metrics["in_drive_ramp"].values.tolist() == [1, 0]
    assert steady_cycle_mask(metrics).tolist() == [False, True]


def test_only_ramp_cycles_make_an_empty_steady_set():
    metrics = cycle_metrics(ledger_loop_dataset(LedgerLoop(cycles=3, ramp_cycles=2.5)))
    assert metrics["in_drive_ramp"].values.all()
    assert not steady_cycle_mask(metrics).any()
    assert math.isnan(steady_state_statistics(metrics)["dissipated_energy"]["mean"])


def test_the_quasi_static_indicator_measures_the_samples_inertia():
    """|F − F_fixed| peaks at W + M ω² A / 2: a light sample is quasi-static (no warning), a heavy one is not."""
    for mass, warns in ((1e-3, False), (1.0, True)):
        loop = LedgerLoop(sample_mass=mass)
        dataset = add_cycle_metrics(ledger_loop_dataset(loop))
        expected = loop.inertial_force() / dataset["peak_force"].values
        np.testing.assert_allclose(dataset["quasi_static_indicator"], expected, rtol=1e-6)
        assert bool(expected.mean() > QUASI_STATIC_INDICATOR_LIMIT) is warns
        found = [line for line in quasi_static_warnings(dataset) if "quasi_static_indicator" in line]
        assert len(found) == int(warns), found


@pytest.mark.parametrize(
    ("inertial_number", "warns"),
    [(2 * QUASI_STATIC_INERTIAL_NUMBER, True), (0.5 * QUASI_STATIC_INERTIAL_NUMBER, False)],
)
def test_an_inertial_number_above_the_quasi_static_bound_warns(inertial_number, warns):
    dataset = add_cycle_metrics(
        ledger_loop_dataset(LedgerLoop(), inertial_number=inertial_number, granule_mass_scaling=10.0)
    )
    found = [line for line in quasi_static_warnings(dataset) if "inertial number" in line]
    assert len(found) == int(warns)
    if warns:
        assert f"{inertial_number:.3g}" in found[0] and "S_g = 10" in found[0]
        assert "even at physical masses" not in found[0]  # physical_inertial_number not given: nothing to say


def test_a_drive_too_fast_even_at_physical_masses_names_the_quasi_static_frequency():
    """I = 3e-3 at physical masses and f = 20 Hz: quasi-static at 20 x 1e-3 / 3e-3 = 6.67 Hz or below."""
    dataset = add_cycle_metrics(ledger_loop_dataset(LedgerLoop(), inertial_number=3e-3, physical_inertial_number=3e-3,
                                                    granule_mass_scaling=1.0))
    found = [line for line in quasi_static_warnings(dataset) if "inertial number" in line]
    assert len(found) == 1 and "6.67 Hz or below" in found[0]


def test_a_damping_share_above_two_percent_warns():
    """c = 15 N s/m dissipates 5.6 % of the loop's energy, c = 0.5 N s/m 0.2 %."""
    for viscous_damping, warns in ((15.0, True), (0.5, False)):
        dataset = add_cycle_metrics(ledger_loop_dataset(LedgerLoop(viscous_damping=viscous_damping),
                                                        local_damping_oscillate=0.1))
        share = float(steady_values(dataset, "damping_share").mean())
        assert bool(share > DAMPING_SHARE_LIMIT) is warns
        found = [line for line in quasi_static_warnings(dataset) if "local damping" in line]
        assert len(found) == int(warns), found
        if warns:
            assert f"{share:.1%}" in found[0] and "numerics.local_damping.oscillate = 0.1" in found[0]


def test_a_quasi_static_friction_loop_warns_of_nothing():
    dataset = add_cycle_metrics(ledger_loop_dataset(LedgerLoop(), inertial_number=1e-4))
    assert quasi_static_warnings(dataset) == []


def test_without_cycle_metrics_only_the_inertial_number_is_judged():
    """The pipeline calls it after add_cycle_metrics, which finds no cycle in a run stopped early: the inertial
    number still warns; the missing metrics do not raise."""
    dataset = ledger_loop_dataset(LedgerLoop(sample_mass=1.0, viscous_damping=15.0), inertial_number=5e-3)
    (found,) = quasi_static_warnings(dataset)
    assert "inertial number" in found


def test_the_stored_metrics_and_their_warnings_survive_netcdf(tmp_path):
    dataset = add_cycle_metrics(ledger_loop_dataset(LedgerLoop(ramp_cycles=1.0, sample_mass=1.0),
                                                    inertial_number=3e-3))
    dataset.to_netcdf(tmp_path / "run.nc")
    with xr.open_dataset(tmp_path / "run.nc") as stored:
        reread = stored.load()
    metrics = run_cycle_metrics(reread)
    assert metrics["in_drive_ramp"].values.tolist() == [1, 0, 0, 0, 0, 0]
    xr.testing.assert_allclose(metrics, cycle_metrics(dataset))
    assert quasi_static_warnings(reread) == quasi_static_warnings(dataset)
    assert len(quasi_static_warnings(reread)) == 2  # the inertial number and the indicator


def test_a_metrics_file_prints_damping_beside_friction_per_cycle():
    loop = LedgerLoop(ramp_cycles=1.0, viscous_damping=15.0)
    dataset = add_cycle_metrics(ledger_loop_dataset(loop))
    result = summary(cycle_metrics(dataset), source="run.nc")
    result["warnings"] = ["first warning", "second warning"]
    lines = format_metrics(result).splitlines()
    header_index = lines.index("per cycle:")
    assert lines[header_index + 1].split()[:6] == ["cycle", "state", "E_d", "loop", "area", "friction"]
    rows = [line.split() for line in lines[header_index + 3 : header_index + 3 + loop.cycles]]
    assert [row[1] for row in rows] == ["ramp", "steady", "steady", "steady", "steady", "steady"]
    friction_mj, damping_mj = (float(rows[-1][index]) for index in (4, 5))
    assert friction_mj == pytest.approx(1e3 * loop.friction_per_cycle(), rel=1e-3)
    assert damping_mj == pytest.approx(1e3 * loop.damping_per_cycle(), rel=1e-3)
    share = loop.damping_per_cycle() / (loop.friction_per_cycle() + loop.damping_per_cycle())
    assert float(rows[-1][6]) == pytest.approx(100 * share, rel=1e-2)  # damping share [%], 3 digits
    assert float(rows[-1][7]) == pytest.approx(100 * loop.foil_share_at_peak(), rel=1e-2)  # foil share [%]
    assert lines[-2:] == ["  - first warning", "  - second warning"]


def test_the_arrays_api_counts_the_ramp_from_the_drive_start():
    """cycle_metrics_from_arrays counts the ramp's cycles from drive_start_time (default: the first sample): the
    drive samples alone and the samples with the rest before the drive flag the same cycle."""
    dataset = ledger_loop_dataset(LedgerLoop(ramp_cycles=1.0))
    drive = dataset["stage"].values == 3
    arrays = [dataset[name].values for name in ("time", "displacement", "force")]
    alone = cycle_metrics_from_arrays(*(values[drive] for values in arrays), frequency=20.0, drive_ramp_cycles=1.0)
    assert alone["in_drive_ramp"].values.tolist() == [1, 0, 0, 0, 0, 0]
    with_rest = cycle_metrics_from_arrays(
        *arrays, frequency=20.0, drive_ramp_cycles=1.0, drive_start_time=float(dataset["time"].values[drive][0])
    )
    xr.testing.assert_identical(with_rest, alone)

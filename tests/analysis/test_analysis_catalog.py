"""Run listings (``vppsim ls``) and metrics of one file (``vppsim metrics FILE --json``): from the metrics run.nc
stores, computed from the histories only where it stores none."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr

from vppsim.analysis.catalog import list_runs, metrics_for_file
from vppsim.analysis.loops import LoopDataError, cycle_metrics, run_cycle_metrics, stored_cycle_metrics
from vppsim.store.catalog import read_run
from vppsim.store.runs import RunState, RunWriter


def write_run(root, synthetic, underpressure, *, finish=True, samples=None, enrich="stored", study="demo"):
    """A synthetic run finished as ``vppsim run`` finishes it (``enrich="stored"``: its per-cycle metrics stored in
    run.nc), as an older vppsim did (``enrich=None``: histories only), or checkpointed (``finish=False``)."""
    spec_yaml = f"name: {study}\nloading:\n  underpressure: {underpressure}\nnumerics:\n  seed: 1\n"
    writer = RunWriter.create(root, study, spec_yaml=spec_yaml, spec_hash=f"h{underpressure}", seed=1,
                              backend="synthetic", engine_version="0.0-test")
    result = synthetic.synthetic_run_result(underpressure)
    if finish:
        writer.finish(result, enrich=synthetic.store_metrics if enrich == "stored" else enrich)
    else:
        writer.checkpoint(synthetic.truncated(result, samples))
    return writer.directory


def test_list_runs_shows_state_differences_and_metrics(synthetic, tmp_path):
    for underpressure in (20e3, 60e3):
        write_run(tmp_path, synthetic, underpressure)
    write_run(tmp_path, synthetic, 90e3, finish=False, samples=500)
    listings = {listing.parameters["loading.underpressure"]: listing for listing in list_runs(tmp_path)}
    assert set(listings) == {20e3, 60e3, 90e3}
    assert listings[20e3].state is RunState.DONE and listings[20e3].completed
    assert listings[90e3].state is RunState.RUNNING and not listings[90e3].completed
    assert listings[60e3].metrics["dissipated_energy"] > listings[20e3].metrics["dissipated_energy"] > 0
    assert listings[60e3].metrics["underpressure"] == pytest.approx(60e3)
    assert listings[60e3].metrics["cycles"] == 8
    assert listings[90e3].metrics["cycles"] < 8  # partial run: its full cycles so far
    json.dumps([listing.as_dict() for listing in listings.values()], allow_nan=False)


def test_list_runs_of_a_run_without_cycles_explains_why(synthetic, tmp_path):
    write_run(tmp_path, synthetic, 20e3, finish=False, samples=40)  # stopped before the drive
    (listing,) = list_runs(tmp_path)
    assert "oscillate stage" in listing.note
    assert listing.parameters == {}  # a single run has nothing to differ from


def test_metrics_for_run_directory_file_and_csv(synthetic, tmp_path):
    directory = write_run(tmp_path, synthetic, 60e3)
    from_directory = metrics_for_file(directory)
    from_file = metrics_for_file(directory / "run.nc")
    assert from_directory["steady"] == from_file["steady"]
    assert from_directory["provenance"]["backend"] == "synthetic"
    assert from_directory["provenance"]["completed"] == 1
    assert from_directory["underpressure"] == pytest.approx(60e3)
    json.dumps(from_directory, allow_nan=False)

    time = np.arange(801) / 4000.0
    displacement = 1e-3 * np.sin(2 * math.pi * 20 * time)
    force = 3e4 * displacement + 100 * np.gradient(displacement, time)
    csv_path = tmp_path / "measured.csv"
    csv_path.write_text("time,displacement,force\n" + "\n".join(f"{t},{x},{f}" for t, x, f in zip(time, displacement, force)))
    measured = metrics_for_file(csv_path)
    assert measured["cycles"] == 4
    assert measured["steady"]["dissipated_energy"]["mean"] == pytest.approx(math.pi * 100 * 2 * math.pi * 20 * 1e-6, rel=2e-3)


def test_metrics_for_a_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        metrics_for_file(tmp_path / "nothing.nc")


def test_metrics_for_a_run_stopped_before_the_drive(synthetic, tmp_path):
    directory = write_run(tmp_path, synthetic, 20e3, finish=False, samples=40)
    with pytest.raises(LoopDataError):
        metrics_for_file(directory)


def test_readers_take_the_metrics_run_nc_stores(synthetic, tmp_path):
    """E_d doubled in run.nc only (the histories untouched): ls and metrics show the doubled value, so neither
    recomputed it; an explicit frequency recomputes it from the histories."""
    directory = write_run(tmp_path, synthetic, 60e3)
    before = metrics_for_file(directory)["steady"]["dissipated_energy"]["mean"]
    synthetic.scale_stored_metric(directory / "run.nc", "dissipated_energy", 2.0)
    (listing,) = list_runs(tmp_path)
    assert listing.metrics["dissipated_energy"] == pytest.approx(2.0 * before, rel=1e-12)
    summary = metrics_for_file(directory)
    assert summary["steady"]["dissipated_energy"]["mean"] == pytest.approx(2.0 * before, rel=1e-12)
    assert summary["steady"]["peak_force"]["mean"] == listing.metrics["peak_force"]  # the rest as stored
    recomputed = metrics_for_file(directory, frequency=synthetic.FREQUENCY)
    assert recomputed["steady"]["dissipated_energy"]["mean"] == pytest.approx(before, rel=1e-12)


def test_a_run_nc_without_stored_metrics_gets_them_computed(synthetic, tmp_path):
    """A run.nc of an older vppsim (histories, no `cycle` variables) lists the same metrics as one that stores
    them."""
    stored = write_run(tmp_path / "new", synthetic, 60e3)
    older = write_run(tmp_path / "old", synthetic, 60e3, enrich=None)
    assert stored_cycle_metrics(read_run(older)) is None
    assert stored_cycle_metrics(read_run(stored)) is not None
    (new_listing,), (old_listing,) = list_runs(tmp_path / "new"), list_runs(tmp_path / "old")
    assert old_listing.metrics == new_listing.metrics
    assert old_listing.metrics["cycles"] == 8
    assert metrics_for_file(older)["per_cycle"] == metrics_for_file(stored)["per_cycle"]


def test_stored_metrics_are_the_computed_ones(synthetic, tmp_path):
    dataset = read_run(write_run(tmp_path, synthetic, 40e3))
    xr.testing.assert_identical(run_cycle_metrics(dataset), cycle_metrics(dataset))


def test_a_finished_run_without_a_loop_keeps_the_stored_reason(synthetic, tmp_path):
    """run.nc says why its metrics were not computed: the readers report that reason and do not try again (this
    run has full cycles, so computing them would succeed)."""

    def not_computed(dataset):
        dataset.attrs["cycle_metrics"] = "not computed: no loop, on purpose"
        return dataset

    directory = write_run(tmp_path, synthetic, 60e3, enrich=not_computed)
    with pytest.raises(LoopDataError, match="^no loop, on purpose$"):
        run_cycle_metrics(read_run(directory))
    (listing,) = list_runs(tmp_path)
    assert listing.note == "no loop, on purpose" and "cycles" not in listing.metrics
    with pytest.raises(LoopDataError, match="no loop, on purpose"):
        metrics_for_file(directory)


def test_a_run_that_has_written_no_run_nc_yet_is_listed_without_metrics(tmp_path):
    RunWriter.create(tmp_path, "demo", spec_yaml="name: demo\n", spec_hash="h", seed=1, backend="synthetic",
                     engine_version="0.0-test")
    (listing,) = list_runs(tmp_path)
    assert listing.state is RunState.RUNNING and listing.note == "no run.nc yet" and listing.metrics == {}

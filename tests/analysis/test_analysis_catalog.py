"""Run listings (``vppsim ls``) and metrics of one file (``vppsim metrics FILE --json``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vppsim.analysis.catalog import list_runs, metrics_for_file
from vppsim.analysis.loops import LoopDataError
from vppsim.store.runs import RunState, RunWriter


def write_run(root, synthetic, underpressure, *, finish=True, samples=None):
    spec_yaml = f"name: demo\nloading:\n  underpressure: {underpressure}\nnumerics:\n  seed: 1\n"
    writer = RunWriter.create(root, "demo", spec_yaml=spec_yaml, spec_hash=f"h{underpressure}", seed=1,
                              backend="synthetic", engine_version="0.0-test")
    result = synthetic.synthetic_run_result(underpressure)
    if finish:
        writer.finish(result)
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

"""A calibration on a Dask LocalCluster of 2 workers finds the same trials, hence the same best trial, as one on
2 local processes: trials are asked and told in batches of the worker count, in order, and the runs of one spec,
seed and thread count on one machine are bit-identical."""

from __future__ import annotations

import pytest
from conftest import FIT_OVERRIDES, QUICK_STUDY

from vppsim.fit.calibrate import CalibrationSettings, calibrate
from vppsim.fit.parameters import parse_parameter_ranges
from vppsim.fit.runner import ExecutorChoice
from vppsim_tests_seeds import seed_override

pytestmark = pytest.mark.xdist_group("fit")


def test_dask_and_local_processes_give_the_same_best_trial(measured_loop, tmp_path):
    settings = CalibrationSettings(
        study_path=QUICK_STUDY,
        overrides=(*FIT_OVERRIDES, seed_override(1)),
        measured_path=measured_loop,
        parameters=parse_parameter_ranges(["granules.friction_angle=0.3:0.7", "loading.underpressure=30e3:90e3"]),
        budget=4,
        noise_seeds=2,
        max_seeds=1,
    )
    # Each on a run store of its own, so that the Dask calibration runs its runs instead of reusing the others'.
    local = calibrate(settings, tmp_path / "local", results_root=tmp_path / "local-runs",
                      executor=ExecutorChoice(workers=2))
    dask = calibrate(settings, tmp_path / "dask", results_root=tmp_path / "dask-runs",
                     executor=ExecutorChoice(workers=2, local_cluster=True))
    # Every run ran in each (reused only within a calibration: the best trial's own run among its noise seeds).
    assert dask.runs_run == local.runs_run > 0 and dask.runs_reused == local.runs_reused
    assert dask.best_trial == local.best_trial
    assert [fit.best for fit in dask.fits] == [fit.best for fit in local.fits]
    assert dask.best_value == local.best_value
    assert dask.noise_distances == local.noise_distances

    def trials(result):
        return [(row["trial"], row["state"], row["objective"], *(row[p.field] for p in settings.parameters))
                for row in result.trials]

    assert trials(dask) == trials(local)

"""Fixtures of the calibration and sensitivity tests: a tiny scene, a "measured" loop simulated at known values.

All tests here share one xdist group (``fit``): one pytest worker runs them in turn, so their sweep workers
reuse the session's compiled Numba cache slots and their calibrations never compete for the two cores.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from vppsim.engine.result import STAGE_CODES
from vppsim_tests_seeds import seed
from vppsim_tests_shared_fixtures import load_test_module

REPOSITORY = Path(__file__).resolve().parents[2]
QUICK_STUDY = REPOSITORY / "studies" / "quick.yaml"
VPPSIM = Path(sys.executable).with_name("vppsim")

_real_runs = load_test_module("vppsim_tests_real_runs", "real_runs.py")

#: The suite's tiny quick study (tests/store/real_runs.py: 40 granules, a short fill and hold, drive cycles at 100 Hz)
#: without its snapshots and seed (each test sets its seeds), with four drive cycles (three after an amplitude ramp
#: of one cycle: the measured loop needs two upward zero crossings after the ramp) and explicit cheap numerics (one thread, mass scaling 100, local damping 0.2 in every stage), so that
#: changes of the defaults do not change what these tests cost.
FIT_OVERRIDES: tuple[str, ...] = (
    *(
        item
        for item in _real_runs.TINY_OVERRIDES
        if not item.startswith(("output.snapshot_frames", "numerics.seed", "excitation.cycles"))
    ),
    "excitation.cycles=4",
    "numerics.threads=1",
    "numerics.mass_scaling=100",
    "numerics.local_damping=0.2",
)

#: The values the "measured" loop is simulated at, and the seed of its packing (the calibrations use others).
TRUE_VALUES = {"geometry.foil_thickness": 0.0012, "loading.underpressure": 60e3}
MEASURED_SEED = seed(11)


def vppsim(*arguments: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run the ``vppsim`` console script and return the finished process."""
    completed = subprocess.run(
        [str(VPPSIM), *arguments], capture_output=True, text=True, cwd=REPOSITORY, timeout=3600
    )
    if check:
        command = " ".join(arguments)
        assert completed.returncode == 0, f"vppsim {command} failed:\n{completed.stdout}\n{completed.stderr}"
    return completed


def write_loop_csv(run_directory: Path, path: Path) -> Path:
    """The drive stage of a run after its amplitude ramp as a measured-loop CSV (time, displacement, force), read
    with plain xarray: a measured loop carries no flag of a ramp, so the ramp's cycles are left out."""
    with xr.open_dataset(run_directory / "run.nc") as dataset:
        ramping = np.asarray(dataset["in_drive_ramp"].values, dtype=bool)
        starts = np.asarray(dataset["cycle_start_time"].values)
        recording_start = starts[int(np.flatnonzero(~ramping)[0])]
        driving = (np.asarray(dataset["stage"].values) == STAGE_CODES["oscillate"]) & (
            np.asarray(dataset["time"].values) >= recording_start
        )
        columns = [np.asarray(dataset[name].values)[driving] for name in ("time", "displacement", "force")]
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time", "displacement", "force"])
        writer.writerows(zip(*(column.tolist() for column in columns)))
    return path


@pytest.fixture(scope="session")
def fit_results_root(tmp_path_factory):
    """One run store for the session's calibrations, so a run asked for twice runs once."""
    return tmp_path_factory.mktemp("fit-results")


@pytest.fixture(scope="session")
def measured_loop(fit_results_root, tmp_path_factory) -> Path:
    """A "measured" loop: the tiny scene at :data:`TRUE_VALUES` with the packing of :data:`MEASURED_SEED`."""
    values = [f"{field}={value!r}" for field, value in TRUE_VALUES.items()]
    completed = vppsim(
        "run", str(QUICK_STUDY), "--out", str(fit_results_root), "--no-progress", *FIT_OVERRIDES, *values,
        f"numerics.seed={MEASURED_SEED}",
    )
    run_directory = Path(completed.stdout.splitlines()[0].split(": ", 1)[1].strip())
    return write_loop_csv(run_directory, tmp_path_factory.mktemp("measured") / "measured.csv")

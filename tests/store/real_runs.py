"""Real runs of the quick study, shrunk by overrides to seconds, through the `vppsim run` command.

Every caller hands the same session-wide results root to :func:`tiny_run`, so the store's reuse of finished runs
(an identical request gives the same run id) makes each distinct run happen once per test session, whichever
test folder asks first.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from vppsim_tests_seeds import seed_override

REPOSITORY = Path(__file__).resolve().parents[2]
QUICK_STUDY = REPOSITORY / "studies" / "quick.yaml"
VPPSIM = Path(sys.executable).with_name("vppsim")

#: The quick study shrunk to ~20 s of CPU: 40 granules in a lower envelope, a short fill and hold, two drive cycles
#: at 100 Hz, and three particle snapshots over the drive; the granules placed with the suite's seed. A 100 Hz drive
#: is far from quasi-static (I = 5.5e-3 even at physical masses: the run warns), and undamped its 40 loose granules
#: rattle out of contact; the tests on this run check the store, the commands and the report, not the loop's
#: fidelity, so its drive keeps Cundall's damping (the run warns of that too).
TINY_OVERRIDES: tuple[str, ...] = (
    "numerics.local_damping.oscillate=0.2",
    "excitation.cycles=2",
    "excitation.frequency=100",
    "granules.count=40",
    "geometry.envelope_height=0.012",
    "stages.fill.max_time=0.04",
    "loading.ramp_time=0.005",
    "loading.hold_max_time=0.01",
    "output.snapshot_frames=3",
    seed_override(),
)


def vppsim_command(results_root: Path, *overrides: str, study: Path = QUICK_STUDY) -> list[str]:
    """argv of `vppsim run STUDY --out RESULTS_ROOT --no-progress OVERRIDES...`."""
    return [str(VPPSIM), "run", str(study), "--out", str(results_root), "--no-progress", *overrides]


def stop_when(process: subprocess.Popen, look: Callable[[], Any], wait: float) -> Any:
    """Let ``process`` run in 50 ms windows and keep it stopped (SIGSTOP) while ``look()`` inspects its files;
    return the first value of ``look()`` that is not None, with the process left stopped, or None when the
    process ended or ``wait`` seconds passed first. What is found is then a state the process cannot run past
    before the caller acts, however the machine is loaded."""
    deadline = time.monotonic() + wait
    found = None
    while found is None and process.poll() is None and time.monotonic() < deadline:
        process.send_signal(signal.SIGCONT)
        time.sleep(0.05)
        process.send_signal(signal.SIGSTOP)
        found = look()
    return found


def run_environment() -> dict[str, str]:
    """Environment of a child run: two engine threads, as on the shared test machines."""
    return {**os.environ, "NUMBA_NUM_THREADS": "2"}


def tiny_run(results_root: Path, *overrides: str, timeout: float = 600.0) -> Path:
    """Run (or reuse) the tiny quick study plus ``overrides`` into ``results_root``; return its run directory."""
    completed = subprocess.run(
        vppsim_command(results_root, *TINY_OVERRIDES, *overrides),
        capture_output=True, text=True, timeout=timeout, env=run_environment(), cwd=REPOSITORY,
    )
    assert completed.returncode == 0, f"vppsim run failed:\n{completed.stdout}\n{completed.stderr}"
    # The command prints "finished: DIR" or "reused finished run: DIR" on its first line.
    first_line = completed.stdout.splitlines()[0]
    return Path(first_line.split(": ", 1)[1].strip())


#: Loop metrics compared with what run.nc stores, and their units (as in metrics.csv headings).
STORED_METRIC_UNITS = {"dissipated_energy": "J", "peak_force": "N", "secant_stiffness": "N m-1"}


def stored_steady_means(run: Path | str) -> dict[str, float]:
    """{metric of :data:`STORED_METRIC_UNITS`: mean over the cycles run.nc flags steady} as the run.nc of ``run`` (a
    run directory or its run.nc) stores them when the run finished — read with plain xarray, not through vppsim's
    readers, so the commands and the report can be checked against it. Without a steady state, the documented
    stand-in: the last ``minimum_steady_cycles`` after the drive's amplitude ramp."""
    path = Path(run)
    with xr.open_dataset(path / "run.nc" if path.is_dir() else path) as stored:
        steady = stored["steady"].values.astype(bool)
        if not steady.any():
            after_ramp = np.flatnonzero(stored["in_drive_ramp"].values == 0)
            steady[after_ramp[-int(stored["steady"].attrs["minimum_steady_cycles"]):]] = True
        return {name: float(stored[name].values[steady].mean()) for name in STORED_METRIC_UNITS}

"""The runtime guard on deliberately unstable specs, through the real ``vppsim run`` command.

A time step of 3x the critical step (numerics.time_step with numerics.force_time_step=true) must end in a
clean message (no traceback), exit code 3, and the partial run kept: run.nc readable with ``completed`` = 0
and the failure named. Which of the guards (overlap, energy created, non-finite state) sees the divergence
first depends on the trajectory, so any of them counts. Without force_time_step the same step is refused
before the run (exit code 2).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import xarray as xr

from vppsim.spec.load import load_spec
from vppsim_tests_seeds import seed_override
from vppsim_tests_stability_hard_cases import QUICK_STUDY, REDUCED, stage_stability_limits

pytestmark = pytest.mark.xdist_group("stability-guard")

RUN_FAILED_EXIT_CODE = 3
USER_ERROR_EXIT_CODE = 2
UNSTABLE_FACTOR = 3.0

#: Scenes the guard is tried on: the foil alone (diverges while pressurising) and with granules (while filling).
SCENES = {
    "foil-only": REDUCED + ("granules.count=none",),
    "with-granules": REDUCED + (seed_override(),),
}

#: The guards' messages: each names what it saw.
GUARD_MESSAGES = ("exceeded the guard", "energy is being created", "non-finite positions or velocities")


def _vppsim(*arguments: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run the installed ``vppsim`` command line (vppsim.cli:main) in a subprocess."""
    command = [sys.executable, "-c", "from vppsim.cli import main; main()", *arguments]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, check=False)


def _unstable_overrides(scene_overrides: tuple[str, ...]) -> list[str]:
    """A time step UNSTABLE_FACTOR times the largest stability limit of the stages (each at its masses)."""
    critical = stage_stability_limits(load_spec(QUICK_STUDY, scene_overrides))[1]
    return [*scene_overrides, f"numerics.time_step={UNSTABLE_FACTOR * critical!r}"]


@pytest.mark.parametrize("scene", list(SCENES), ids=list(SCENES))
def test_forced_unstable_time_step_stops_cleanly_and_keeps_the_partial_run(tmp_path, scene):
    overrides = _unstable_overrides(SCENES[scene]) + ["numerics.force_time_step=true"]
    finished = _vppsim("run", str(QUICK_STUDY), *overrides, "--out", str(tmp_path), "--no-progress", cwd=tmp_path)

    assert finished.returncode == RUN_FAILED_EXIT_CODE, finished.stderr
    assert "Traceback" not in finished.stderr
    guard = load_spec(QUICK_STUDY).numerics.max_overlap_ratio
    assert any(message in finished.stderr for message in GUARD_MESSAGES), finished.stderr
    if "exceeded the guard" in finished.stderr:
        assert f"exceeded the guard {guard:.3g}" in finished.stderr  # the spec's guard, not another
    assert "time_step_safety" in finished.stderr  # the fix is named
    assert "The partial result is kept in run.nc (completed = 0)." in finished.stderr
    assert finished.stdout.startswith("FAILED: ")

    directory = Path(finished.stdout.split("FAILED: ", 1)[1].strip())
    with xr.open_dataset(directory / "run.nc") as partial:
        assert int(partial.attrs["completed"]) == 0
        assert any(message in partial.attrs["failure"] for message in GUARD_MESSAGES)
        assert partial.attrs["time_step"] == pytest.approx(UNSTABLE_FACTOR * partial.attrs["time_step_limit"])
        assert partial.sizes["time"] >= 2  # the samples up to the failure are kept
        assert float(partial["time"].values[-1]) > 0.0


def test_unstable_time_step_without_force_is_refused_before_running(tmp_path):
    overrides = _unstable_overrides(SCENES["foil-only"])
    refused = _vppsim("run", str(QUICK_STUDY), *overrides, "--out", str(tmp_path), "--no-progress", cwd=tmp_path)

    assert refused.returncode == USER_ERROR_EXIT_CODE
    assert "Traceback" not in refused.stderr
    assert "exceeds the stability limit" in refused.stderr
    assert "numerics.force_time_step=true" in refused.stderr
    assert not list(tmp_path.rglob("run.nc"))

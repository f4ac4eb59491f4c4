"""SIGKILL a real `vppsim run` in its fill or its drive, run it again: it resumes from its restart checkpoint, and
its histories, metrics and snapshots are bit-identical to those of an uninterrupted run (same machine, same
thread count)."""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from vppsim.engine.driver import latest_checkpoint
from vppsim.store.runs import LOG_FILE, RESTART_DIRECTORY, RUN_FILE
from vppsim.store.snapshots import SNAPSHOT_FILE

#: A restart checkpoint every 0.2 s of wall time, one engine thread (determinism is per thread count).
RESUME_OVERRIDES = ("output.restart_interval=0.2", "numerics.threads=1")
CHECKPOINT_WAIT = 300.0  # s
#: Differs between two runs of the same spec by its nature: seconds of wall time.
WALL_CLOCK_VARIABLES = {"stage_wall_time"}

pytestmark = pytest.mark.xdist_group("tiny_real_runs")


def checkpoint_inside(run_directory: Path, stage: str) -> dict | None:
    """The position of the run's newest restart checkpoint when it lies inside ``stage`` with steps done there."""
    checkpoint = latest_checkpoint(str(run_directory / RESTART_DIRECTORY))
    if checkpoint is None:
        return None
    try:
        position = json.loads((Path(checkpoint) / "driver.json").read_text())
    except (OSError, ValueError):  # replaced by a newer checkpoint between the two reads
        return None
    inside = position["stage_name"] == stage and position["in_stage"] and position["segment_done"] > 0
    return position if inside else None


def kill_inside(real_runs, command: list[str], study_directory: Path, stage: str) -> dict:
    """Start ``command``, SIGKILL it once a restart checkpoint inside ``stage`` exists; return its position."""

    def look() -> dict | None:
        for directory in study_directory.glob("*") if study_directory.exists() else ():
            position = checkpoint_inside(directory, stage)
            if position is not None:
                return position
        return None

    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               env=real_runs.run_environment(), cwd=real_runs.REPOSITORY)
    try:
        position = real_runs.stop_when(process, look, CHECKPOINT_WAIT)
        assert position is not None, f"no restart checkpoint inside the {stage} appeared before the run ended"
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == -signal.SIGKILL
    return position


def assert_bit_identical(resumed: xr.Dataset, uninterrupted: xr.Dataset) -> None:
    assert set(resumed.variables) == set(uninterrupted.variables)
    for name in uninterrupted.variables:
        if name in WALL_CLOCK_VARIABLES:
            continue
        left, right = resumed[name].values, uninterrupted[name].values
        if left.dtype.kind in "fiu":
            assert left.shape == right.shape and np.array_equal(left, right, equal_nan=True), name
        else:
            assert (left == right).all(), name


@pytest.mark.parametrize("stage", ["fill", "oscillate"])
def test_a_run_killed_in_a_stage_resumes_from_its_checkpoint_bit_identically(real_runs, tmp_path, stage):
    overrides = (*real_runs.TINY_OVERRIDES, *RESUME_OVERRIDES)
    environment = real_runs.run_environment()
    reference = real_runs.tiny_run(tmp_path / "uninterrupted", *RESUME_OVERRIDES)

    root = tmp_path / "killed"
    command = real_runs.vppsim_command(root, *overrides)
    position = kill_inside(real_runs, command, root / reference.parent.name, stage)
    killed = root / reference.parent.name / reference.name
    with xr.open_dataset(killed / RUN_FILE) as partial:
        assert partial.attrs["completed"] == 0

    rerun = subprocess.run(command, capture_output=True, text=True, env=environment, cwd=real_runs.REPOSITORY,
                           timeout=600)
    assert rerun.returncode == 0, rerun.stderr
    assert rerun.stdout.splitlines()[0].startswith(f"finished (resumed from checkpoint-")
    log = (killed / LOG_FILE).read_text()
    assert "resumed from its restart checkpoint" in log and f"stage {stage}" in log
    assert not (killed / RESTART_DIRECTORY).exists()  # a finished run keeps no restart files
    with xr.open_dataset(killed / RUN_FILE) as resumed, xr.open_dataset(reference / RUN_FILE) as uninterrupted:
        assert resumed.attrs["completed"] == 1
        assert "resumed_from" in resumed.attrs and "resumed_from" not in uninterrupted.attrs
        assert resumed["time"].values[-1] > position["time"] > 0.0
        assert_bit_identical(resumed, uninterrupted)
    with xr.open_dataset(killed / SNAPSHOT_FILE) as resumed, xr.open_dataset(reference / SNAPSHOT_FILE) as uninterrupted:
        assert_bit_identical(resumed, uninterrupted)

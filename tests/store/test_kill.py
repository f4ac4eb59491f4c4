"""SIGKILL a real `vppsim run`: earlier runs stay intact, the partial is readable and marked, a rerun completes it."""

from __future__ import annotations

import hashlib
import json
import shutil
import signal
import subprocess

import netCDF4
import pytest
import xarray as xr

from vppsim.analysis import list_runs
from vppsim.store.runs import (
    DONE_MARKER,
    LOG_FILE,
    RUN_FILE,
    STATUS_FILE,
    RunState,
    find_finished_run,
    run_state,
)

#: The killed run differs from the earlier one by its drive, so it gets its own run id and takes longer.
KILLED_RUN_OVERRIDES = ("excitation.cycles=3",)
CHECKPOINT_WAIT = 300.0  # s; a loaded two-core machine needs a minute or so to reach the first checkpoint

# Under `pytest -n 2 --dist loadgroup` the tests that use tiny real runs share one worker, hence one results root,
# so each tiny run happens once.
pytestmark = pytest.mark.xdist_group("tiny_real_runs")


def file_digests(directory):
    """{relative path: sha256} of every file below ``directory``."""
    return {
        str(path.relative_to(directory)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(directory.rglob("*"))
        if path.is_file()
    }


def checkpoint_with_samples(study_directory, known):
    """The directory of a new run below ``study_directory`` whose checkpoint run.nc holds samples, else None."""
    for directory in study_directory.iterdir():
        if directory.name in known or not (directory / RUN_FILE).exists():
            continue
        try:
            status = json.loads((directory / STATUS_FILE).read_text())
        except (OSError, ValueError):  # between the atomic rename of run.nc and that of status.json
            continue
        if status.get("samples", 0) > 0:
            return directory
    return None


def test_sigkill_leaves_earlier_runs_intact_and_a_readable_partial_that_a_rerun_replaces(
    real_runs, real_results_root, tmp_path
):
    # An earlier finished run in the results root (the session's tiny run, copied in as it is).
    earlier_source = real_runs.tiny_run(real_results_root)
    root = tmp_path / "results"
    earlier = root / earlier_source.parent.name / earlier_source.name
    shutil.copytree(earlier_source, earlier)
    earlier_files = file_digests(earlier)

    command = real_runs.vppsim_command(root, *real_runs.TINY_OVERRIDES, *KILLED_RUN_OVERRIDES)
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               env=real_runs.run_environment(), cwd=real_runs.REPOSITORY)
    try:
        # A run that finished inside one 50 ms window would fail the test, not pass it by luck.
        partial = real_runs.stop_when(process, lambda: checkpoint_with_samples(earlier.parent, {earlier.name}),
                                      CHECKPOINT_WAIT)
        assert partial is not None, "no checkpoint with samples appeared before the run ended or the wait ran out"
        assert process.poll() is None, "the run finished within one 50 ms window after its checkpoint"
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stdout.close()
        process.stderr.close()
    assert process.returncode == -signal.SIGKILL

    assert file_digests(earlier) == earlier_files  # bit for bit
    assert run_state(earlier) is RunState.DONE
    # The partial: readable by plain xarray and netCDF4, marked incomplete, reported stale, never reused.
    with xr.open_dataset(partial / RUN_FILE) as dataset:
        assert dataset.attrs["completed"] == 0
        assert dataset.sizes["time"] > 0
        assert dataset["force"].attrs["units"] == "N"
    with netCDF4.Dataset(partial / RUN_FILE) as plain:
        assert plain.completed == 0
    assert not (partial / DONE_MARKER).exists()
    assert run_state(partial) is RunState.STALE
    assert find_finished_run(root, partial.parent.name, partial.name) is None
    states = {listing.directory.name: listing.state for listing in list_runs(root)}
    assert states == {earlier.name: RunState.DONE, partial.name: RunState.STALE}

    rerun = subprocess.run(command, capture_output=True, text=True, env=real_runs.run_environment(),
                           cwd=real_runs.REPOSITORY, timeout=600)
    assert rerun.returncode == 0, rerun.stderr
    # the same run id, resumed from the restart checkpoint the killed run left (not reused, not started anew)
    assert rerun.stdout.splitlines()[0].startswith("finished (resumed from checkpoint-")
    assert rerun.stdout.splitlines()[0].endswith(f": {partial}")
    assert run_state(partial) is RunState.DONE and (partial / DONE_MARKER).exists()
    with xr.open_dataset(partial / RUN_FILE) as dataset:
        assert dataset.attrs["completed"] == 1
        assert "dissipated_energy" in dataset  # the cycle metrics of the full run
        assert dataset.sizes["cycle"] >= 2
    assert "resumed from its restart checkpoint" in (partial / LOG_FILE).read_text()
    assert [path.name for path in partial.glob(".*.tmp")] == []
    assert file_digests(earlier) == earlier_files

"""Atomic writes, run directories, checkpoints, status, reuse and the run catalog."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

from vppsim.engine.driver import _write_checkpoint
from vppsim.store.catalog import find_run_directories, find_run_files, read_run, scan_runs, spec_differences
from vppsim.store.dataset import result_to_dataset
from vppsim.store.runs import (
    DONE_MARKER,
    HEARTBEAT_FILE,
    LOG_FILE,
    RUN_FILE,
    SPEC_FILE,
    STATUS_FILE,
    RunDirectoryError,
    RunState,
    RunWriter,
    find_finished_run,
    run_directory,
    run_id,
    run_state,
    write_netcdf_atomic,
)

SPEC_YAML = "name: demo\nloading:\n  underpressure: 60000.0\n"


def create_writer(root, spec_yaml=SPEC_YAML, spec_hash="hash-a", **options):
    return RunWriter.create(
        root, "demo", spec_yaml=spec_yaml, spec_hash=spec_hash, seed=1, backend="synthetic",
        engine_version="0.0-test", **options,
    )


def test_run_id_is_a_content_hash():
    assert run_id("a", "numba", "1") == run_id("a", "numba", "1")
    assert len({run_id("a", "numba", "1"), run_id("b", "numba", "1"), run_id("a", "yade", "1"),
                run_id("a", "numba", "2")}) == 4
    assert len(run_id("a", "numba", "1")) == 16


def test_atomic_write_leaves_no_temporary_file(synthetic, tmp_path):
    dataset = result_to_dataset(synthetic.synthetic_run_result(), spec_yaml="", spec_hash="h", study_name="s", seed=0)
    write_netcdf_atomic(dataset, tmp_path / "run.nc")
    write_netcdf_atomic(dataset, tmp_path / "run.nc")
    assert sorted(entry.name for entry in tmp_path.iterdir()) == ["run.nc"]


def test_failed_write_keeps_the_existing_file(synthetic, tmp_path, monkeypatch):
    dataset = result_to_dataset(synthetic.synthetic_run_result(), spec_yaml="", spec_hash="h", study_name="s", seed=0)
    path = write_netcdf_atomic(dataset, tmp_path / "run.nc")
    before = path.read_bytes()

    def write_half_then_fail(self, target, *args, **kwargs):
        with open(target, "wb") as handle:
            handle.write(b"CDF half a file")
        raise OSError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", write_half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        write_netcdf_atomic(dataset.assign_attrs(seed=99), path)
    assert path.read_bytes() == before
    assert sorted(entry.name for entry in tmp_path.iterdir()) == ["run.nc"]


def test_run_directory_layout_and_finish(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    directory = run_directory(tmp_path, "demo", run_id("hash-a", "synthetic", "0.0-test"))
    assert writer.directory == directory
    assert (directory / SPEC_FILE).read_text() == SPEC_YAML
    assert run_state(directory) is RunState.RUNNING
    assert find_finished_run(tmp_path, "demo", writer.identifier) is None
    writer.finish(synthetic.synthetic_run_result())
    assert run_state(directory) is RunState.DONE
    assert (directory / DONE_MARKER).exists()
    assert find_finished_run(tmp_path, "demo", writer.identifier) == directory
    with xr.open_dataset(directory / RUN_FILE) as dataset:
        assert dataset.attrs["completed"] == 1
    log = (directory / LOG_FILE).read_text()
    assert "started" in log and "finished" in log


def test_checkpoint_leaves_a_readable_partial_marked_incomplete(synthetic, tmp_path):
    full = synthetic.synthetic_run_result()
    writer = create_writer(tmp_path)
    writer.checkpoint(synthetic.truncated(full, 300))
    writer.checkpoint(synthetic.truncated(full, 600))
    with xr.open_dataset(writer.run_path) as dataset:
        assert dataset.attrs["completed"] == 0
        assert dataset.sizes["time"] == 600
    status = json.loads((writer.directory / STATUS_FILE).read_text())
    assert status["state"] == "running" and status["samples"] == 600
    assert sorted(entry.name for entry in writer.directory.iterdir()) == sorted(
        [SPEC_FILE, STATUS_FILE, HEARTBEAT_FILE, LOG_FILE, RUN_FILE]
    )


def test_checkpoint_is_never_complete_even_if_the_result_says_so(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    writer.checkpoint(synthetic.synthetic_run_result(completed=True))
    with xr.open_dataset(writer.run_path) as dataset:
        assert dataset.attrs["completed"] == 0
    assert find_finished_run(tmp_path, "demo", writer.identifier) is None


def test_a_killed_run_becomes_stale(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    writer.checkpoint(synthetic.truncated(synthetic.synthetic_run_result(), 300))
    assert run_state(writer.directory, stale_after=60) is RunState.RUNNING
    assert run_state(writer.directory, stale_after=60, now=time.time() + 120) is RunState.STALE
    finished_process = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                                      capture_output=True, text=True, check=True)
    status = json.loads((writer.directory / STATUS_FILE).read_text())
    status["pid"] = int(finished_process.stdout)
    (writer.directory / STATUS_FILE).write_text(json.dumps(status))
    assert run_state(writer.directory) is RunState.STALE
    with xr.open_dataset(writer.run_path) as dataset:  # the partial stays readable
        assert dataset.attrs["completed"] == 0


def test_guard_stopped_run_is_failed_without_done_marker(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    writer.finish(synthetic.synthetic_run_result(completed=False))
    assert run_state(writer.directory) is RunState.FAILED
    assert not (writer.directory / DONE_MARKER).exists()
    assert json.loads((writer.directory / STATUS_FILE).read_text())["failure"] == "stopped by the test"
    assert find_finished_run(tmp_path, "demo", writer.identifier) is None


def test_an_exception_marks_the_run_failed_and_keeps_the_checkpoint(synthetic, tmp_path):
    with pytest.raises(RuntimeError, match="overlap"):
        with create_writer(tmp_path) as writer:
            writer.checkpoint(synthetic.truncated(synthetic.synthetic_run_result(), 300))
            raise RuntimeError("overlap too large")
    assert run_state(writer.directory) is RunState.FAILED
    assert "RuntimeError: overlap too large" in (writer.directory / LOG_FILE).read_text()
    with xr.open_dataset(writer.run_path) as dataset:
        assert dataset.sizes["time"] == 300


def test_finished_run_is_kept_unless_forced(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    writer.finish(synthetic.synthetic_run_result())
    with pytest.raises(RunDirectoryError, match="--force"):
        create_writer(tmp_path)
    rerun = create_writer(tmp_path, force=True)
    assert rerun.directory == writer.directory
    assert run_state(rerun.directory) is RunState.RUNNING
    assert not (rerun.directory / DONE_MARKER).exists() and not rerun.run_path.exists()
    assert "discarded" in (rerun.directory / LOG_FILE).read_text()


def test_a_live_run_is_not_taken_over_but_a_stale_one_is(synthetic, tmp_path):
    create_writer(tmp_path)
    with pytest.raises(RunDirectoryError, match="running in another process"):
        create_writer(tmp_path)
    heartbeat = next(tmp_path.rglob(HEARTBEAT_FILE))
    old = time.time() - 3600
    os.utime(heartbeat, (old, old))
    assert create_writer(tmp_path, stale_after=60).directory == heartbeat.parent


@pytest.mark.parametrize("restart", [False, True], ids=["resumed", "restarted"])
def test_a_rerun_removes_the_temporary_file_a_killed_writer_left(synthetic, tmp_path, restart):
    """A writer killed inside an atomic write (here: of its heartbeat) leaves the temporary file; the rerun that
    takes the stale run over, resuming it from its checkpoint or starting again, removes it."""
    writer = create_writer(tmp_path)
    writer.checkpoint(synthetic.truncated(synthetic.synthetic_run_result(), 300))
    _write_checkpoint(str(writer.restart_directory), lambda directory: None)
    left_behind = writer.directory / f".{HEARTBEAT_FILE}.killed.tmp"
    left_behind.write_text("half a heartbeat")
    old = time.time() - 3600
    os.utime(writer.directory / HEARTBEAT_FILE, (old, old))
    rerun = create_writer(tmp_path, stale_after=60, restart=restart)
    assert (rerun.resumed_checkpoint is None) is restart
    assert not left_behind.exists()
    assert rerun.run_path.exists() is not restart  # a resumed run keeps its partial run.nc


def test_catalog_finds_runs_and_their_differing_parameters(synthetic, tmp_path):
    for underpressure in (20e3, 60e3):
        spec_yaml = f"name: demo\nloading:\n  underpressure: {underpressure}\n  ramp_time: 0.01\n"
        writer = create_writer(tmp_path, spec_yaml=spec_yaml, spec_hash=f"h{underpressure}")
        writer.finish(synthetic.synthetic_run_result(underpressure))
    entries = scan_runs(tmp_path)
    assert len(entries) == 2 and all(entry.state is RunState.DONE for entry in entries)
    assert find_run_directories(entries[0].directory) == [entries[0].directory]
    differences = spec_differences([entry.spec for entry in entries])
    assert sorted(difference["loading.underpressure"] for difference in differences) == [20e3, 60e3]
    assert all(set(difference) == {"loading.underpressure"} for difference in differences)


def test_catalog_finds_and_reads_the_run_files(synthetic, tmp_path):
    """Only directories holding a run.nc give run files (a run that has written only its spec gives none); a run
    is read whole from its directory or its file, and the file is closed again."""
    finished = create_writer(tmp_path, spec_hash="finished")
    finished.finish(synthetic.synthetic_run_result(20e3))
    create_writer(tmp_path, spec_hash="just-started")  # spec.yaml and status.json, no run.nc yet
    assert len(find_run_directories(tmp_path)) == 2
    assert find_run_files(tmp_path) == [finished.run_path]
    assert find_run_files(finished.run_path) == find_run_files(finished.directory) == [finished.run_path]
    assert find_run_files(tmp_path / "absent") == []
    from_directory, from_file = read_run(finished.directory), read_run(finished.run_path)
    xr.testing.assert_identical(from_directory, from_file)
    assert from_directory["force"].values.size == synthetic.synthetic_run_result(20e3).time.size
    finished.run_path.unlink()  # nothing holds the file open
    assert from_directory["force"].values.size > 0
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_run(finished.directory)


def test_spec_differences_report_missing_fields():
    assert spec_differences([{"a": {"b": 1}}]) == [{}]
    assert spec_differences([{"a": {"b": 1}, "c": 2}, {"a": {"b": 1}}]) == [{"c": 2}, {"c": None}]


def test_finished_run_with_an_unreadable_file_is_not_reused(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    writer.finish(synthetic.synthetic_run_result())
    writer.run_path.write_bytes(np.zeros(10, dtype=np.uint8).tobytes())
    assert find_finished_run(tmp_path, "demo", writer.identifier) is None

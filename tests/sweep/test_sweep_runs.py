"""Sweeps of real tiny runs (the Numba engine, real run directories and netCDF files): reuse, failures and exit
code 3, Dask against local processes, a Dask worker killed mid-sweep, the driver killed mid-sweep."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import sweep_tasks
import typer
import xarray as xr
from sweep_fixtures import QUICK_STUDY, TINY_OVERRIDES, UNDERPRESSURE_AXIS
from typer.testing import CliRunner

import vppsim.cli
from vppsim.analysis import metrics_for_file
from vppsim.store.runs import DONE_MARKER, LOG_FILE, RUN_FILE, STATUS_FILE, RunState, run_state
from vppsim.sweep import RowOutcome, run_sweep
from vppsim.sweep.commands import status, sweep
from vppsim.sweep.driver import SWEEP_FAILED_EXIT_CODE
from vppsim.sweep.plan import PointState, plan_sweep

TWO_PRESSURES = "loading.underpressure=20e3,60e3"


def _sweep(results_root: Path, *items: str, **options):
    options.setdefault("workers", 2)
    return run_sweep(QUICK_STUDY, [*TINY_OVERRIDES, *items], results_root=results_root, show_progress=False, **options)


def _assert_complete_runs(directories: list[Path]) -> None:
    for directory in directories:
        assert run_state(directory) is RunState.DONE
        with xr.open_dataset(directory / RUN_FILE) as dataset:
            assert int(dataset.attrs["completed"]) == 1
            assert dataset.sizes["time"] > 0


def _cli_app() -> typer.Typer:
    """The sweep commands on an app with the vppsim CLI's error handling, registered as the CLI does."""
    app = typer.Typer(cls=vppsim.cli.app.info.cls)
    app.command("sweep")(sweep)
    app.command("status")(status)
    return app


def test_a_sweep_runs_its_points_and_a_repeat_reuses_them(tmp_path):
    first = _sweep(tmp_path, TWO_PRESSURES)
    assert [row.outcome for row in first.rows] == [RowOutcome.RAN, RowOutcome.RAN]
    assert all(row.attempts == 1 and row.wall_time > 0 for row in first.rows)
    directories = [row.directory for row in first.rows]
    run_ids = sorted(row.point.run_id for row in first.rows)
    assert sorted(path.name for path in (tmp_path / "quick").iterdir()) == run_ids
    _assert_complete_runs(directories)
    written = [(directory / RUN_FILE).stat().st_mtime_ns for directory in directories]

    again = _sweep(tmp_path, TWO_PRESSURES)
    assert [row.outcome for row in again.rows] == [RowOutcome.REUSED, RowOutcome.REUSED]
    assert [row.state_before for row in again.rows] == [PointState.DONE, PointState.DONE]
    assert again.executor == "none"
    assert [(directory / RUN_FILE).stat().st_mtime_ns for directory in directories] == written

    three_pressures = "loading.underpressure=20e3,40e3,60e3"
    result = CliRunner().invoke(
        _cli_app(), ["sweep", str(QUICK_STUDY), *TINY_OVERRIDES, three_pressures, "--out", str(tmp_path), "--dry-run"]
    )
    assert result.exit_code == 0, result.output
    plan = plan_sweep(QUICK_STUDY, [*TINY_OVERRIDES, three_pressures], results_root=tmp_path)
    for point, state in zip(plan.points, ("done", "missing", "done")):
        line = next(line for line in result.output.splitlines() if point.run_id in line)
        assert f" {state} " in line
    assert "dry run: 2 reused, 1 to run" in result.output
    assert not plan.directory(plan.points[1]).exists()


def test_failed_runs_exit_3_and_a_repeat_runs_only_them(tmp_path):
    """A tiny overlap guard stops one point's run deterministically; the other point still runs."""
    arguments = ["sweep", str(QUICK_STUDY), *TINY_OVERRIDES, "numerics.max_overlap_ratio=0.1,1e-4", "--out",
                 str(tmp_path), "--workers", "2", "--retries", "1"]
    result = CliRunner().invoke(_cli_app(), arguments)
    assert result.exit_code == SWEEP_FAILED_EXIT_CODE, result.output
    assert "1 ran, 1 failed" in result.output
    assert "exceeded the guard" in result.output

    plan = plan_sweep(QUICK_STUDY, [*TINY_OVERRIDES, "numerics.max_overlap_ratio=0.1,1e-4"], results_root=tmp_path)
    assert [plan.state(point) for point in plan.points] == [PointState.DONE, PointState.FAILED]
    summary = _sweep(tmp_path, "numerics.max_overlap_ratio=0.1,1e-4")
    assert [row.outcome for row in summary.rows] == [RowOutcome.REUSED, RowOutcome.FAILED]
    assert summary.rows[1].attempts == 1, "a run the engine stopped is final: retrying it would fail the same way"
    assert summary.exit_code == SWEEP_FAILED_EXIT_CODE

    listing = CliRunner().invoke(_cli_app(), ["status", str(tmp_path), "--json"])
    states = sorted(entry["state"] for entry in json.loads(listing.output))
    assert states == ["done", "failed"]


def _steady_metrics(directory: Path) -> dict:
    summary = metrics_for_file(directory)
    return {"per_cycle": summary["per_cycle"], "steady": summary["steady"], "cycles": summary["cycles"]}


@pytest.mark.xdist_group("dask-cluster")  # the session's one cluster (tests/sweep/conftest.py)
def test_dask_local_cluster_gives_the_local_executors_metrics(tmp_path, dask_cluster):
    local = _sweep(tmp_path / "local", TWO_PRESSURES)
    distributed = _sweep(tmp_path / "dask", TWO_PRESSURES, executor="dask", scheduler=dask_cluster.scheduler_address)
    assert distributed.executor.startswith("Dask cluster tcp://127.0.0.1:")
    assert [row.outcome for row in distributed.rows] == [RowOutcome.RAN, RowOutcome.RAN]
    own_cluster = _sweep(tmp_path / "dask-local", "loading.underpressure=20e3", executor="dask-local", workers=1)
    assert [row.outcome for row in own_cluster.rows] == [RowOutcome.RAN]
    assert _steady_metrics(own_cluster.rows[0].directory) == _steady_metrics(local.rows[0].directory)
    for local_row, dask_row in zip(local.rows, distributed.rows):
        assert local_row.point.run_id == dask_row.point.run_id
        assert _steady_metrics(dask_row.directory) == _steady_metrics(local_row.directory)
        with xr.open_dataset(local_row.directory / RUN_FILE) as expected, xr.open_dataset(
            dask_row.directory / RUN_FILE
        ) as actual:
            timings = [name for name in expected.variables if "wall_time" in name]
            xr.testing.assert_identical(
                actual.drop_attrs().drop_vars(timings), expected.drop_attrs().drop_vars(timings)
            )


@pytest.mark.xdist_group("dask-cluster")  # the session's one cluster (tests/sweep/conftest.py)
def test_a_dask_worker_killed_mid_sweep_does_not_lose_or_corrupt_runs(tmp_path, dask_cluster):
    from distributed import Client

    client = Client(dask_cluster, set_as_default=False)
    worker_of_pid = {pid: address for address, pid in client.run(os.getpid).items()}
    summaries = []
    sweeper = threading.Thread(
        target=lambda: summaries.append(
            _sweep(tmp_path, UNDERPRESSURE_AXIS, executor="dask", scheduler=dask_cluster.scheduler_address)
        )
    )
    sweeper.start()
    killed_run = _kill_the_worker_of_a_running_run(client, worker_of_pid, tmp_path / "quick")
    sweeper.join(timeout=600)
    client.close()
    assert not sweeper.is_alive()

    summary = summaries[0]
    assert [row.outcome for row in summary.rows] == [RowOutcome.RAN] * 4
    run_ids = sorted(row.point.run_id for row in summary.rows)
    assert sorted(path.name for path in (tmp_path / "quick").iterdir()) == run_ids
    _assert_complete_runs([row.directory for row in summary.rows])
    assert "previous attempt" in (killed_run / LOG_FILE).read_text(), "the killed run was started again"


def _kill_the_worker_of_a_running_run(client, worker_of_pid: dict[int, str], study_directory: Path) -> Path:
    """Wait until a run is running on a worker, kill that worker process (os._exit); return the run directory."""
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        for status_file in study_directory.glob(f"*/{STATUS_FILE}"):
            try:
                status_document = json.loads(status_file.read_text())
            except (OSError, ValueError):
                continue
            address = worker_of_pid.get(status_document.get("pid"))
            if status_document.get("state") == "running" and address is not None:
                client.run(sweep_tasks.exit_process, workers=[address], wait=False)
                return status_file.parent
        time.sleep(0.02)
    raise AssertionError("no run was seen running on a Dask worker")


_DRIVER = """
import sys
sys.path.insert(0, {tests!r})
from sweep_fixtures import QUICK_STUDY, TINY_OVERRIDES
from vppsim.sweep import run_sweep
run_sweep(QUICK_STUDY, [*TINY_OVERRIDES, {axis!r}], workers=1, results_root={results!r}, show_progress=False)
"""


def test_a_killed_driver_leaves_only_unfinished_runs_for_the_rerun(tmp_path):
    axis = "loading.underpressure=20e3,40e3,60e3"
    script = _DRIVER.format(tests=str(Path(__file__).parent), axis=axis, results=str(tmp_path))
    driver = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)])
    try:
        deadline = time.monotonic() + 300
        while not list(tmp_path.glob(f"quick/*/{DONE_MARKER}")):
            assert time.monotonic() < deadline and driver.poll() is None, "the driver never finished a run"
            time.sleep(0.02)
        driver.send_signal(signal.SIGKILL)
        driver.wait()
    finally:
        driver.kill()
        driver.wait()

    plan = plan_sweep(QUICK_STUDY, [*TINY_OVERRIDES, axis], results_root=tmp_path)
    # The worker gets SIGKILL when its driver dies; it may take a moment to be gone (and reaped). The deadline
    # only ends a broken test.
    deadline = time.monotonic() + 120
    while PointState.RUNNING in (states := [plan.state(point) for point in plan.points]):
        assert time.monotonic() < deadline, "the worker outlived its driver"
        time.sleep(0.1)
    finished = {point.run_id for point, state in zip(plan.points, states) if state is PointState.DONE}
    assert 1 <= len(finished) < 3
    written = {run_id: (tmp_path / "quick" / run_id / RUN_FILE).stat().st_mtime_ns for run_id in finished}

    summary = _sweep(tmp_path, axis, workers=1)
    for row in summary.rows:
        expected = RowOutcome.REUSED if row.point.run_id in finished else RowOutcome.RAN
        assert row.outcome is expected
    assert {run_id: (tmp_path / "quick" / run_id / RUN_FILE).stat().st_mtime_ns for run_id in finished} == written
    _assert_complete_runs([row.directory for row in summary.rows])


def test_workers_load_their_compiled_kernels_from_their_own_cache_slot(tmp_path):
    """A second sweep on warm slots writes no new Numba cache index: every worker loaded, none compiled.

    An index the second sweep holds is one the first wrote, where it was or copied from another slot by the seeding
    (which keeps a copy's time stamp, and copies the newer of two slots' entries: where the in-tree cache lacked an
    entry, both workers of the first sweep compiled it, a moment apart); a compile would write a new stamp.
    The slots live under the test's own root: the machine-wide default root is shared with whatever else runs
    sweeps at the same time (other test workers), whose workers may hold the lowest slots.
    """
    cache_root = tmp_path / "numba-workers"
    _sweep(tmp_path / "warm-up", TWO_PRESSURES, cache_root=cache_root)
    indexes = sorted(cache_root.glob("slot-*/**/*.nbi"))
    assert any("pair_chunk" in path.name for path in indexes)
    written = {path.stat().st_mtime_ns for path in indexes}
    _sweep(tmp_path / "again", TWO_PRESSURES, cache_root=cache_root)
    again = {path: path.stat().st_mtime_ns for path in sorted(cache_root.glob("slot-*/**/*.nbi"))}
    assert set(again) >= set(indexes)
    assert {path: stamp for path, stamp in again.items() if stamp not in written} == {}

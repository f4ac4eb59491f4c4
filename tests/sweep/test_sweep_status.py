"""``vppsim status``: done / running / failed / stale for every run under a directory, table and JSON."""

from __future__ import annotations

import json
import os
import shutil
import time

import pytest
import typer
from sweep_fixtures import QUICK_STUDY, write_run
from typer.testing import CliRunner

import vppsim.cli
from vppsim.errors import UserError
from vppsim.store.runs import HEARTBEAT_FILE, RunState
from vppsim.sweep.commands import status, sweep
from vppsim.sweep.plan import plan_sweep
from vppsim.sweep.status import runs_status, state_counts

STATES = ("done", "failed", "running", "stale")


@pytest.fixture(scope="module")
def results_root(tmp_path_factory):
    return tmp_path_factory.mktemp("results")


@pytest.fixture(scope="module")
def four_runs(results_root):
    """Runs of seeds 1..4 under results_root, one in each state; returns {run-id: state}."""
    plan = plan_sweep(QUICK_STUDY, ["numerics.seed=1,2,3,4"], results_root=results_root)
    for point, state in zip(plan.points, STATES):
        write_run(results_root, point.spec, state)
    return {point.run_id: state for point, state in zip(plan.points, STATES)}


def test_every_run_has_its_state_and_differing_fields(results_root, four_runs):
    statuses = runs_status(results_root)
    assert {entry.identifier: entry.state.value for entry in statuses} == four_runs
    assert {entry.parameters["numerics.seed"] for entry in statuses} == {1, 2, 3, 4}
    assert all(set(entry.parameters) == {"numerics.seed"} for entry in statuses)
    failed = next(entry for entry in statuses if entry.state is RunState.FAILED)
    assert failed.failure == "RuntimeError: failed on purpose"
    done = next(entry for entry in statuses if entry.state is RunState.DONE)
    assert done.samples and done.simulated_time > 0
    assert state_counts(statuses) == {state: 1 for state in RunState}


def test_an_old_heartbeat_makes_a_live_run_stale(results_root, four_runs, tmp_path):
    copy = tmp_path / "results"
    shutil.copytree(results_root, copy)
    an_hour_ago = time.time() - 3600
    for heartbeat in copy.glob(f"quick/*/{HEARTBEAT_FILE}"):
        os.utime(heartbeat, (an_hour_ago, an_hour_ago))
    statuses = runs_status(copy, stale_after=60.0)
    assert sorted(entry.state.value for entry in statuses) == ["done", "failed", "stale", "stale"]


def test_a_study_or_run_directory_lists_what_is_below_it(results_root, four_runs):
    run_id = next(iter(four_runs))
    assert [entry.identifier for entry in runs_status(results_root / "quick" / run_id)] == [run_id]
    assert len(runs_status(results_root / "quick")) == 4


def test_a_missing_directory_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        runs_status(tmp_path / "nowhere")


def _cli_app() -> typer.Typer:
    app = typer.Typer(cls=vppsim.cli.app.info.cls)
    app.command("sweep")(sweep)
    app.command("status")(status)
    return app


def test_command_prints_a_table_and_the_counts(results_root, four_runs):
    result = CliRunner().invoke(_cli_app(), ["status", str(results_root)])
    assert result.exit_code == 0, result.output
    for run_id, state in four_runs.items():
        line = next(line for line in result.output.splitlines() if run_id in line)
        assert f" {state} " in line
    assert "4 runs: 1 done, 1 running, 1 failed, 1 stale" in result.output


def test_command_json_has_one_object_per_run(results_root, four_runs):
    result = CliRunner().invoke(_cli_app(), ["status", str(results_root), "--json"])
    documents = json.loads(result.output)
    assert {document["run_id"]: document["state"] for document in documents} == four_runs


def test_command_missing_directory_exits_2(tmp_path):
    result = CliRunner().invoke(_cli_app(), ["status", str(tmp_path / "nowhere")])
    assert result.exit_code == 2
    assert "does not exist" in result.output

"""A calibration killed with SIGKILL mid-way and run again: the trial count continues, finished trials are not
rerun, the Optuna storage is intact; while the first one runs, a second one in the same directory is refused."""

from __future__ import annotations

import signal
import sqlite3
import subprocess
from pathlib import Path

import pytest
from conftest import FIT_OVERRIDES, QUICK_STUDY, VPPSIM, vppsim

from vppsim_tests_seeds import seed_override

pytestmark = pytest.mark.xdist_group("fit")

BUDGET = 4
KILL_WAIT = 900.0  # s; only ends a broken test: the run is stopped (SIGSTOP) while its storage is read


def completed_trial_numbers(database):
    """Numbers of the COMPLETE trials in an Optuna SQLite storage, read-only; None while it is locked or absent."""
    if not database.exists():
        return None
    try:
        with sqlite3.connect(f"file:{database}?mode=ro", uri=True, timeout=0) as connection:
            rows = connection.execute("SELECT number FROM trials WHERE state = 'COMPLETE'").fetchall()
    except sqlite3.OperationalError:
        return None
    return sorted(number for (number,) in rows)


def stored_trials(database):
    """{number: (state, params, value, user attributes)} of every trial, through Optuna."""
    import optuna

    study = optuna.load_study(study_name="vppsim-calibration", storage=f"sqlite:///{database}")
    return {t.number: (t.state.name, t.params, t.value, t.user_attrs) for t in study.trials}


def test_a_killed_calibration_continues_where_it_stopped(measured_loop, tmp_path, real_runs):
    out, results = tmp_path / "calibration", tmp_path / "results"  # a run store of its own: every run really runs
    arguments = [
        "calibrate", str(QUICK_STUDY), str(measured_loop), *FIT_OVERRIDES, seed_override(1),
        "--param", "granules.friction_angle=0.3:0.7", "--param", "loading.underpressure=30e3:90e3",
        "--budget", str(BUDGET), "--noise-seeds", "2", "--max-seeds", "1", "--workers", "1",
        "--results", str(results), "--out", str(out),
    ]
    database = out / "calibration.db"
    process = subprocess.Popen([str(VPPSIM), *arguments], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        found = real_runs.stop_when(process, lambda: (lambda done: done if done and len(done) >= 2 else None)(
            completed_trial_numbers(database)), KILL_WAIT)
        assert found is not None, "the calibration ended or never completed two trials"
        # Stopped mid-way, it holds its directory: a second calibration there is refused, with exit code 2.
        second = vppsim(*arguments, check=False)
        assert second.returncode == 2 and "another calibration is running" in second.stderr, second.stderr
        process.send_signal(signal.SIGKILL)
    finally:
        process.kill()
        process.wait()
    before = stored_trials(database)
    finished_before = {number: trial for number, trial in before.items() if trial[0] == "COMPLETE"}
    assert len(finished_before) >= 2 and len(before) < BUDGET
    run_files = {path: (path / "run.nc").stat().st_mtime_ns
                 for trial in finished_before.values() for path in map(Path, trial[3]["runs"])}

    resumed = vppsim(*arguments)
    with sqlite3.connect(database) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    after = stored_trials(database)
    assert sorted(after) == list(range(BUDGET))  # the count went on from where it stopped, to the budget
    assert all(trial[0] == "COMPLETE" for trial in after.values())
    for number, trial in finished_before.items():
        assert after[number] == trial  # kept as it was: same values, same runs
        assert f"trial {number}:" not in resumed.stderr  # and not evaluated again
    for number, trial in before.items():
        if trial[0] == "RUNNING":  # left running by the kill: evaluated with the values it had been given (the
            # kill may fall before some were stored: those are suggested on resume)
            assert trial[1].items() <= after[number][1].items()
            assert set(after[number][1]) == {"granules.friction_angle", "loading.underpressure"}
            assert f"trial {number}:" in resumed.stderr
    # The finished trials' runs were reused, not run again.
    assert {path: (path / "run.nc").stat().st_mtime_ns for path in run_files} == run_files


def test_a_trial_killed_before_all_its_parameters_were_stored_gets_the_missing_ones(tmp_path):
    """The kill can fall between the storage's writes of an asked trial and its parameters (the CI machine
    measured it: a resumed calibration found a running trial without ``granules.friction_angle``). The resume
    gives such a trial the missing values inside their ranges, keeps the stored one, and runs it as it is."""
    import optuna

    from vppsim.fit.calibrate import _with_every_parameter
    from vppsim.fit.parameters import ParameterRange

    parameters = (
        ParameterRange("loading.underpressure", 30e3, 90e3, False),
        ParameterRange("granules.friction_angle", 0.3, 0.7, False),
    )
    study = optuna.create_study(storage=f"sqlite:///{tmp_path / 'calibration.db'}", study_name="resume")
    partial = study.ask()
    stored = partial.suggest_float("loading.underpressure", 30e3, 90e3)
    left_running = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
    assert [set(trial.params) for trial in left_running] == [{"loading.underpressure"}]

    completed = _with_every_parameter(study, left_running[0], parameters)
    assert completed.number == partial.number and completed.params["loading.underpressure"] == stored
    assert 0.3 <= completed.params["granules.friction_angle"] <= 0.7
    assert completed.state == optuna.trial.TrialState.RUNNING
    assert _with_every_parameter(study, completed, parameters) is completed

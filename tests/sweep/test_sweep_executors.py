"""Executors with trivial tasks: values, retries, failures that do not stop the rest, dead worker processes,
worker preparation (thread budget, private Numba cache slots) — on local processes and a real Dask cluster."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import sweep_tasks

from vppsim.sweep.executors import ClusterUnreachable, DaskExecutor, LocalProcessExecutor
from vppsim.sweep.workers import available_cores

#: One worker runs this module under `pytest -n 2 --dist loadgroup`, with the session's one Dask cluster.
pytestmark = pytest.mark.xdist_group("dask-cluster")


@pytest.fixture
def local_executor(tmp_path):
    with LocalProcessExecutor(2, threads_per_worker=1, cache_root=tmp_path / "cache") as executor:
        yield executor


@pytest.fixture
def dask_executor(dask_cluster, worker_cache_root):
    """The session's cluster with the test run's cache root (a Dask worker process keeps the slot it claimed first
    for its life, so every executor on it names the same root)."""
    from distributed import Client

    with DaskExecutor(Client(dask_cluster, set_as_default=False), cache_root=worker_cache_root) as executor:
        yield executor


@pytest.fixture(params=["local", "dask"])
def executor(request):
    return request.getfixturevalue(f"{request.param}_executor")


def test_every_task_returns_once(executor):
    reported = []
    outcomes = executor.run(sweep_tasks.square, {str(n): n for n in range(6)}, on_outcome=reported.append)
    assert {key: outcome.value for key, outcome in outcomes.items()} == {str(n): n * n for n in range(6)}
    assert all(outcome.succeeded and outcome.attempts == 1 for outcome in outcomes.values())
    assert sorted(outcome.key for outcome in reported) == sorted(outcomes)


def test_a_failure_does_not_stop_the_others(executor):
    outcomes = executor.run(sweep_tasks.fail_on_odd, {str(n): n for n in range(5)}, retries=1)
    assert {key for key, outcome in outcomes.items() if outcome.succeeded} == {"0", "2", "4"}
    for key in ("1", "3"):
        assert outcomes[key].attempts == 2
        assert outcomes[key].error == f"ValueError: {key} is odd"
        assert "fail_on_odd" in outcomes[key].details


def test_retries_until_success(executor, tmp_path):
    arguments = {"twice": (str(tmp_path / "twice"), 2), "never": (str(tmp_path / "never"), 0)}
    outcomes = executor.run(sweep_tasks.flaky, arguments, retries=2)
    assert outcomes["twice"].succeeded and outcomes["twice"].value == 3 and outcomes["twice"].attempts == 3
    assert outcomes["never"].value == 1 and outcomes["never"].attempts == 1


def test_retries_exhausted_reports_the_last_error(executor, tmp_path):
    outcome = executor.run(sweep_tasks.flaky, {"k": (str(tmp_path / "k"), 5)}, retries=1)["k"]
    assert not outcome.succeeded
    assert outcome.attempts == 2
    assert outcome.error == "RuntimeError: call 2 fails on purpose"


def test_local_worker_death_is_a_failed_attempt_and_the_rest_go_on(local_executor, tmp_path):
    arguments = {"dies": (sweep_tasks.die_once, str(tmp_path / "marker"))}
    arguments.update({str(n): (sweep_tasks.square, n) for n in range(4)})
    outcomes = local_executor.run(sweep_tasks.call, arguments, retries=1)
    assert outcomes["dies"].succeeded and outcomes["dies"].attempts == 2
    assert all(outcomes[str(n)].value == n * n for n in range(4))


def test_local_worker_death_without_retries_fails_only_that_task(local_executor, tmp_path):
    outcomes = local_executor.run(sweep_tasks.die_once, {"dies": str(tmp_path / "marker")})
    assert outcomes["dies"].error == "its worker process died (killed, or crashed) while running it"
    assert local_executor.run(sweep_tasks.square, {"after": 3})["after"].value == 9


def test_a_task_dask_gives_up_on_as_killedworker_is_retried_here(tmp_path):
    """Dask's own retries= skip a task that died with its worker: after allowed-failures + 1 dead workers it errs
    with KilledWorker, retries or not. --retries covers it: a new attempt runs (here, with allowed-failures = 0,
    after the first death), and without retries the outcome says KilledWorker. A cluster of its own, so that the
    session's is not told to give up on tasks at once."""
    import dask
    from distributed import Client, LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=":0")
    with cluster, DaskExecutor(Client(cluster, set_as_default=False), cache_root=tmp_path / "cache") as executor:
        retried = executor.run(sweep_tasks.die_once, {"dies": str(tmp_path / "retried")}, retries=1)["dies"]
        assert retried.succeeded and retried.attempts == 2
        given_up = executor.run(sweep_tasks.die_once, {"dies": str(tmp_path / "given-up")})["dies"]
        assert not given_up.succeeded and given_up.attempts == 1
        assert given_up.error.startswith("KilledWorker: ")
        # the nanny restarts the killed worker: closing the cluster before that process has started fails in
        # distributed (nanny.kill joins a process without a pid: "can only join a started process", seen on a
        # loaded 2-core machine); the restarted worker signing in means its process runs
        executor.client.wait_for_workers(1, timeout=120)


def test_local_workers_get_private_cache_slots_and_their_thread_share(local_executor, tmp_path):
    barrier = (str(tmp_path / "barrier"), 2)
    outcomes = local_executor.run(sweep_tasks.worker_settings, {"a": barrier, "b": barrier})
    settings = [outcome.value for outcome in outcomes.values()]
    assert {setting["slot"] for setting in settings} == {str(tmp_path / "cache" / f"slot-{n}") for n in (0, 1)}
    assert all(setting["cache_directory"] == setting["slot"] for setting in settings)
    assert all(setting["numba_threads"] == 1 for setting in settings)
    assert settings[0]["pid"] != settings[1]["pid"]


def test_dask_workers_get_private_cache_slots_and_their_thread_share(dask_executor, worker_cache_root, tmp_path):
    barrier = (str(tmp_path / "barrier"), 2)
    outcomes = dask_executor.run(sweep_tasks.worker_settings, {"a": barrier, "b": barrier})
    settings = [outcome.value for outcome in outcomes.values()]
    slots = {Path(setting["slot"]) for setting in settings}
    # two slots of the run's root (which others, held by the other tests' live workers, is not fixed)
    assert len(slots) == 2 and {slot.parent for slot in slots} == {worker_cache_root}
    assert all(setting["cache_directory"] == setting["slot"] for setting in settings)
    cores = dask_executor.client.run(available_cores)
    assert all(setting["numba_threads"] == max(1, min(cores.values()) // 2) for setting in settings)


def test_an_unreachable_scheduler_is_a_user_error():
    with pytest.raises(ClusterUnreachable, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        DaskExecutor.connect("tcp://127.0.0.1:9", timeout="1s")


def test_a_scheduler_file_reaches_its_cluster(dask_cluster, tmp_path):
    scheduler_file = tmp_path / "scheduler.json"
    scheduler_file.write_text(json.dumps({"address": dask_cluster.scheduler_address}))
    with DaskExecutor.connect(scheduler_file=scheduler_file) as executor:
        assert executor.describe().startswith(f"Dask cluster {dask_cluster.scheduler_address}: 2 worker(s)")


def test_a_dask_sweep_leaves_the_drivers_dask_scheduler_alone(dask_cluster):
    """The driver writes netCDF files with xarray after a sweep: no closed client may stay its default."""
    import dask

    with DaskExecutor.connect(dask_cluster.scheduler_address) as executor:
        assert executor.run(sweep_tasks.square, {"two": 2})["two"].value == 4
    assert dask.config.get("scheduler", None) != "dask.distributed"

"""Executors: run one picklable function over many arguments, with per-task retries, reporting each outcome.

Both executors share one contract, :meth:`run`: ``function(argument)`` is called once per key until it returns,
or until it has raised (or its worker process died) ``1 + retries`` times; a failure never stops the other
tasks. Values the function *returns* are final, whatever they say: a deterministic failure (a run stopped by
the engine's runtime guard) is reported by the sweep's task as a value, so it is not retried in vain.

* :class:`LocalProcessExecutor`: a ``concurrent.futures.ProcessPoolExecutor`` with spawned worker processes
  (prepared by :func:`vppsim.sweep.workers.prepare_worker_process`). A worker process that dies breaks the
  pool; the tasks it had in flight count one attempt each and go to a fresh pool.
* :class:`DaskExecutor`: tasks on a Dask distributed cluster (an existing one, or a LocalCluster it starts).
  When a worker dies, the scheduler moves its tasks to other workers by itself; a task that killed several
  workers (Dask's ``KilledWorker``) or raised counts as a failed attempt here.

Why the retries are counted here and not left to the libraries (checked against Python 3.11's concurrent.futures
and distributed 2026.11):

* ``concurrent.futures`` has no retries, and a ``ProcessPoolExecutor`` whose worker died is broken for good
  (every later ``submit`` raises ``BrokenProcessPool``). Going on means a new pool, and charging an attempt only
  to the tasks that were running — hence at most ``workers`` tasks in flight, so none was merely queued.
* Dask's ``client.submit(..., retries=n)`` reruns a task that *raised* (the same guarantee), but a task whose
  worker died is rerun by the scheduler without touching ``retries``, and once it has killed
  ``distributed.scheduler.allowed-failures`` + 1 workers it errs with ``KilledWorker`` straight away, ``retries``
  or not (``Scheduler.remove_worker``): ``--retries`` would not cover it. Nor does the client learn how many calls
  a task took, which :attr:`TaskOutcome.attempts` (the sweep's "tries") reports. So each attempt is a new task
  of its own key here, submitted with ``retries=0``.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import multiprocessing
import traceback
from collections.abc import Callable, Mapping
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from vppsim.errors import UserError
from vppsim.sweep.workers import available_cores, default_cache_root, prepare_worker_process, thread_budget

OutcomeCallback = Callable[["TaskOutcome"], None]


class ClusterUnreachable(UserError):
    """The Dask scheduler named on the command line cannot be reached."""


@dataclasses.dataclass
class TaskOutcome:
    """How one task ended: its ``value`` when it returned, else ``error`` (one line) and ``details`` (the
    traceback of the last attempt); ``attempts`` counts calls, the first included."""

    key: str
    value: Any = None
    error: str = ""
    details: str = ""
    attempts: int = 0

    @property
    def succeeded(self) -> bool:
        """True when the function returned a value."""
        return not self.error


def _describe(error: BaseException) -> tuple[str, str]:
    """(one line, full traceback) of a task's exception; the worker's own traceback where there is one."""
    if isinstance(error, BrokenProcessPool):
        return "its worker process died (killed, or crashed) while running it", ""
    line = f"{type(error).__name__}: {error}".splitlines()[0]
    remote = error.__cause__
    details = str(remote) if remote is not None else "".join(traceback.format_exception(error))
    return line, details


class LocalProcessExecutor:
    """Runs tasks in ``workers`` spawned processes on this machine, each with ``threads_per_worker`` engine
    threads (default: cores // workers) and its own Numba cache slot under ``cache_root``."""

    def __init__(
        self, workers: int, *, threads_per_worker: int | None = None, cache_root: Path | str | None = None
    ) -> None:
        self.workers = max(1, workers)
        self.threads_per_worker = threads_per_worker or thread_budget(self.workers)
        self.cache_root = Path(cache_root) if cache_root is not None else default_cache_root()
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    def describe(self) -> str:
        """One line for the sweep's header."""
        return f"{self.workers} local worker process(es), {self.threads_per_worker} engine thread(s) each"

    def _new_pool(self) -> concurrent.futures.ProcessPoolExecutor:
        return concurrent.futures.ProcessPoolExecutor(
            max_workers=self.workers,
            # spawn, not fork: a forked child would inherit the driver's threads and Numba state mid-flight.
            mp_context=multiprocessing.get_context("spawn"),
            initializer=prepare_worker_process,
            initargs=(self.threads_per_worker, str(self.cache_root)),
        )

    def _replace_pool(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new_pool()

    def run(
        self,
        function: Callable[[Any], Any],
        arguments: Mapping[str, Any],
        *,
        retries: int = 0,
        on_outcome: OutcomeCallback | None = None,
    ) -> dict[str, TaskOutcome]:
        """Call ``function`` on every value of ``arguments``; the outcomes by key (see the module docstring)."""
        if self._pool is None:
            self._pool = self._new_pool()
        # Hand-rolled on purpose: concurrent.futures neither retries nor recovers a broken pool (module docstring).
        queue = collections.deque(arguments)
        attempts: collections.Counter[str] = collections.Counter()
        # future -> (key, generation of the pool that runs it): only a break of the current pool replaces it.
        in_flight: dict[concurrent.futures.Future, tuple[str, int]] = {}
        generation = 0
        outcomes: dict[str, TaskOutcome] = {}
        while queue or in_flight:
            # No more tasks in flight than workers: when the pool breaks, every task it held was running.
            while queue and len(in_flight) < self.workers:
                key = queue.popleft()
                attempts[key] += 1
                in_flight[self._pool.submit(function, arguments[key])] = (key, generation)
            finished, _ = concurrent.futures.wait(in_flight, return_when=concurrent.futures.FIRST_COMPLETED)
            current_pool_broken = False
            for future in finished:
                key, future_generation = in_flight.pop(future)
                error = future.exception()
                if error is None:
                    outcomes[key] = TaskOutcome(key, value=future.result(), attempts=attempts[key])
                else:
                    if isinstance(error, BrokenProcessPool) and future_generation == generation:
                        current_pool_broken = True
                    if attempts[key] <= retries:
                        queue.append(key)
                        continue
                    line, details = _describe(error)
                    outcomes[key] = TaskOutcome(key, error=line, details=details, attempts=attempts[key])
                if on_outcome is not None:
                    on_outcome(outcomes[key])
            if current_pool_broken:
                self._replace_pool()
                generation += 1
        return outcomes

    def close(self) -> None:
        """Stop the worker processes (queued tasks are cancelled; a running one is left to its pool's end)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> LocalProcessExecutor:
        return self

    def __exit__(self, *exception_info: object) -> None:
        self.close()


class DaskExecutor:
    """Runs tasks on a Dask distributed cluster through ``client``; ``close`` also closes what it started.

    Its clients are never the process's default Dask scheduler: xarray and the store keep computing locally in
    the driver, also after the sweep (a closed default client would leave them asking for one).

    Build one with :meth:`connect` (an existing scheduler by address or scheduler file) or :meth:`local_cluster`.
    Before the first task, every worker gets the :class:`~vppsim.sweep.dask_plugin.SweepWorkerPlugin` (thread
    budget, Numba cache slot).
    """

    def __init__(self, client: Any, *, cache_root: Path | str | None = None, owned: tuple[Any, ...] = ()) -> None:
        self.client = client
        self.cache_root = str(cache_root) if cache_root is not None else None
        self._owned = owned
        self._plugin_registered = False

    @classmethod
    def connect(
        cls,
        scheduler: str | None = None,
        scheduler_file: Path | str | None = None,
        *,
        timeout: str = "20s",
        **options: Any,
    ) -> DaskExecutor:
        """Connect to an existing cluster at ``scheduler`` (``tcp://HOST:PORT``) or through its ``scheduler_file``,
        giving up after ``timeout`` (a Dask duration)."""
        from distributed import Client

        where = scheduler or f"the scheduler file {scheduler_file}"
        try:
            if scheduler_file is not None:
                client = Client(scheduler_file=str(scheduler_file), timeout=timeout, set_as_default=False)
            else:
                client = Client(scheduler, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as error:
            raise ClusterUnreachable(
                f"cannot reach the Dask scheduler at {where}: {error}. Check that the cluster is running and the "
                "address (tcp://HOST:PORT) or scheduler file is right, or run the sweep on local processes "
                "(leave out --scheduler / --scheduler-file)."
            ) from None
        return cls(client, owned=(client,), **options)

    @classmethod
    def local_cluster(cls, workers: int, **options: Any) -> DaskExecutor:
        """Start a Dask LocalCluster on loopback: ``workers`` processes with one thread each."""
        from distributed import Client, LocalCluster

        # ":0": the dashboard (if bokeh is installed) on a free port, never a clash with a running cluster's 8787.
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0"
        )
        client = Client(cluster, set_as_default=False)
        return cls(client, owned=(client, cluster), **options)

    def describe(self) -> str:
        """One line for the sweep's header."""
        workers = self.client.scheduler_info()["workers"]
        threads = sum(worker["nthreads"] for worker in workers.values())
        return f"Dask cluster {self.client.scheduler.address}: {len(workers)} worker(s), {threads} thread(s)"

    def host_budgets(self) -> dict[str, int]:
        """host -> engine threads per Dask worker thread there (cores there // Dask threads there)."""
        workers = self.client.scheduler_info()["workers"]
        cores = self.client.run(available_cores)
        threads_per_host: collections.Counter[str] = collections.Counter()
        cores_per_host: dict[str, int] = {}
        for address, worker in workers.items():
            threads_per_host[worker["host"]] += worker["nthreads"]
            cores_per_host[worker["host"]] = cores.get(address, 1)
        return {host: thread_budget(threads, cores_per_host[host]) for host, threads in threads_per_host.items()}

    def _register_plugin(self) -> None:
        from vppsim.sweep.dask_plugin import SweepWorkerPlugin

        if not self._plugin_registered:
            self.client.register_plugin(SweepWorkerPlugin(self.host_budgets(), self.cache_root))
            self._plugin_registered = True

    def run(
        self,
        function: Callable[[Any], Any],
        arguments: Mapping[str, Any],
        *,
        retries: int = 0,
        on_outcome: OutcomeCallback | None = None,
    ) -> dict[str, TaskOutcome]:
        """Call ``function`` on every value of ``arguments`` on the cluster; the outcomes by key."""
        from distributed import as_completed

        self._register_plugin()
        attempts: collections.Counter[str] = collections.Counter()
        task_of: dict[Any, str] = {}

        # Not Dask's retries=: they skip tasks that died with their worker (KilledWorker) and count no attempts
        # (module docstring).
        def submit(key: str) -> Any:
            attempts[key] += 1
            future = self.client.submit(
                function, arguments[key], key=f"vppsim-{key}-attempt-{attempts[key]}", pure=False, retries=0
            )
            task_of[future] = key
            return future

        outcomes: dict[str, TaskOutcome] = {}
        pending = as_completed([submit(key) for key in arguments], loop=self.client.loop)
        for future in pending:
            key = task_of.pop(future)
            if future.status == "finished":
                outcomes[key] = TaskOutcome(key, value=future.result(), attempts=attempts[key])
            elif attempts[key] > retries:
                error = future.exception() if future.status == "error" else RuntimeError(f"task {future.status}")
                line, details = _describe(error)
                outcomes[key] = TaskOutcome(key, error=line, details=details, attempts=attempts[key])
            future.release()
            if key not in outcomes:
                pending.add(submit(key))
            elif on_outcome is not None:
                on_outcome(outcomes[key])
        return outcomes

    def close(self) -> None:
        """Close the client and, for a LocalCluster this executor started, the cluster."""
        for resource in self._owned:
            resource.close()

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exception_info: object) -> None:
        self.close()


def default_workers(pending_runs: int) -> int:
    """Worker processes when ``--workers`` is not given: one per core, no more than there are runs to do."""
    return max(1, min(pending_runs, available_cores()))

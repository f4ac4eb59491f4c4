"""Trivial picklable tasks for the executor tests (importable by spawned and Dask worker processes, which get
this directory on their sys.path from the test process)."""

from __future__ import annotations

import os
import time
from pathlib import Path


def call(task_and_argument: tuple) -> object:
    """task(argument), for a mix of tasks in one executor run."""
    task, argument = task_and_argument
    return task(argument)


def square(number: int) -> int:
    """number^2, after a short pause so that several workers share the tasks."""
    time.sleep(0.05)
    return number * number


def fail_on_odd(number: int) -> int:
    """number for even numbers; raises ValueError for odd ones."""
    if number % 2:
        raise ValueError(f"{number} is odd")
    return number


def flaky(arguments: tuple[str, int]) -> int:
    """Raises on the first ``failures`` calls for this counter file, then returns the number of calls made."""
    counter_path, failures = Path(arguments[0]), arguments[1]
    calls = int(counter_path.read_text()) + 1 if counter_path.exists() else 1
    counter_path.write_text(str(calls))
    if calls <= failures:
        raise RuntimeError(f"call {calls} fails on purpose")
    return calls


def die_once(marker_path: str) -> int:
    """Kills its own worker process (os._exit) on the first call for this marker file; returns its pid after."""
    marker = Path(marker_path)
    if not marker.exists():
        marker.write_text("died once")
        os._exit(13)
    return os.getpid()


def worker_settings(barrier: tuple[str, int]) -> dict:
    """The cache slot and thread budget of the worker running this task. ``barrier`` = (directory, count): the
    task signs in there and waits until ``count`` tasks have, so ``count`` tasks run on ``count`` workers at
    once (none can take a second one while its first waits); it gives up after two minutes."""
    from vppsim.sweep.workers import worker_settings as settings

    directory, count = Path(barrier[0]), barrier[1]
    directory.mkdir(parents=True, exist_ok=True)
    (directory / str(os.getpid())).touch()
    deadline = time.monotonic() + 120.0
    while len(list(directory.iterdir())) < count:
        if time.monotonic() > deadline:
            raise TimeoutError(f"only {len(list(directory.iterdir()))} of {count} tasks started on their own workers")
        time.sleep(0.01)
    return settings()


def sleep_forever(pid_path: str) -> None:
    """Writes this worker's pid to ``pid_path``, then sleeps (until its process is killed)."""
    Path(pid_path).write_text(str(os.getpid()))
    while True:
        time.sleep(1)


async def exit_process() -> None:
    """Ends the worker process at once (a coroutine, so that Dask's client.run can fire it without waiting)."""
    os._exit(1)

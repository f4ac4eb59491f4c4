"""Worker preparation: cache slots held by live processes only and seeded from the warm cache, thread budgets,
workers that die with the driver."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from vppsim.sweep.workers import thread_budget

_HOLD_SLOT = """
import sys, time
from vppsim.sweep.workers import claim_cache_slot
print(claim_cache_slot(sys.argv[1]), flush=True)
print(claim_cache_slot(sys.argv[1]), flush=True)
time.sleep(float(sys.argv[2]))
"""


def _hold_slot(cache_root: Path, seconds: float) -> tuple[subprocess.Popen, Path]:
    process = subprocess.Popen(
        [sys.executable, "-c", _HOLD_SLOT, str(cache_root), str(seconds)], stdout=subprocess.PIPE, text=True
    )
    first, again = process.stdout.readline().strip(), process.stdout.readline().strip()
    assert first == again, "a process keeps the slot it claimed"
    return process, Path(first)


def test_live_processes_hold_distinct_slots_and_a_dead_ones_slot_is_reused(tmp_path):
    first, first_slot = _hold_slot(tmp_path, 30)
    second, second_slot = _hold_slot(tmp_path, 30)
    try:
        assert (first_slot.name, second_slot.name) == ("slot-0", "slot-1")
        assert first_slot.is_dir() and second_slot.is_dir()
        first.send_signal(signal.SIGKILL)
        first.wait()
        third, third_slot = _hold_slot(tmp_path, 0)
        third.wait()
        assert third_slot == first_slot, "the kernel releases a killed process's lock"
    finally:
        for process in (first, second):
            process.kill()
            process.wait()


def test_a_new_holder_removes_the_unfinished_copies_a_dead_seeder_left(tmp_path):
    """A worker killed while seeding its slot leaves ``<entry>.seed.<pid>`` files (Numba reads none of them); the
    slot's next holder deletes them and nothing else."""
    folder = tmp_path / "slot-0" / "engine_numba"
    folder.mkdir(parents=True)
    leftover = folder / "neighbours._build-148.py311.nbi.seed.4242"
    kept = [folder / "seed.kernel-12.py311.nbi", folder / "notes.seed.txt", folder / "a.nbi.seed.12x"]
    for path in (leftover, *kept):
        path.write_text("x")
    process, slot = _hold_slot(tmp_path, 0)
    process.wait()
    assert slot == tmp_path / "slot-0"
    assert not leftover.exists()
    assert all(path.exists() for path in kept)


_COMPILE_ONE_KERNEL = """
import json, os, shutil, sys
from pathlib import Path
if sys.argv[2]:
    from vppsim.sweep.workers import claim_cache_slot, reseed_claimed_slot, use_numba_settings
    own_cache = os.environ["NUMBA_CACHE_DIR"]
    use_numba_settings(1, claim_cache_slot(sys.argv[2]))
    if sys.argv[3]:
        # after the claim, another worker's slot (or this process's own cache) gets the entries of the cache
        # sys.argv[3]; then a run begins
        where = Path(own_cache) if sys.argv[4] == "own" else Path(sys.argv[2]) / "slot-9"
        shutil.copytree(sys.argv[3], where, dirs_exist_ok=True)
        reseed_claimed_slot()
import numpy as np
from vppsim.engine.numba import neighbours
kernel = getattr(neighbours, sys.argv[1])
if sys.argv[1] == "_counting_sort":
    kernel(np.array([2, 0, 1, 2]), 3)
else:
    kernel(np.zeros((3, 3)), 1.0, 27)
stats = kernel.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
"""


def _engine_kernel_run(
    numba_cache: Path,
    cache_root: Path | None = None,
    kernel: str = "_counting_sort",
    appears: Path | None = None,
    appears_in: str = "sibling",
) -> dict:
    """Load or compile the engine kernel ``kernel`` (of neighbours.py) in a new process whose ``NUMBA_CACHE_DIR``
    is ``numba_cache``, as a sweep worker with a slot under ``cache_root`` when given (and, with ``appears``, that
    cache's entries copied after the claim, before a run, into a sibling slot or, ``appears_in="own"``, into
    ``numba_cache``); its cache hits and misses."""
    output = subprocess.run(
        [sys.executable, "-c", _COMPILE_ONE_KERNEL, kernel, str(cache_root or ""), str(appears or ""), appears_in],
        capture_output=True, text=True, check=True, env=dict(os.environ, NUMBA_CACHE_DIR=str(numba_cache)),
    ).stdout
    return json.loads(output.splitlines()[-1])


def test_a_fresh_slot_is_seeded_from_the_warm_cache_and_its_worker_loads_instead_of_compiling(tmp_path):
    warm, cold, root = tmp_path / "warm", tmp_path / "cold", tmp_path / "slots"
    assert _engine_kernel_run(warm)["misses"] == 1, "the process without a slot compiles into its own cache"
    assert _engine_kernel_run(warm, root) == {"hits": 1, "misses": 0}, "a worker of a fresh slot loads the kernel"
    warm_files = {path.relative_to(warm): path.read_bytes() for path in warm.rglob("*.nb[ic]")}
    assert warm_files and all((root / "slot-0" / name).read_bytes() == data for name, data in warm_files.items())
    # the slot, now warm, keeps its own entries; a worker whose cache is cold (nothing to seed from) compiles
    assert _engine_kernel_run(cold, root) == {"hits": 1, "misses": 0}
    assert _engine_kernel_run(cold, tmp_path / "other slots")["misses"] == 1


def test_a_slot_that_holds_other_entries_still_gets_the_ones_it_lacks(tmp_path):
    """As after an engine update (the kernels' names carry the sources' digest): the slot has entries in the
    folder, but not the warm cache's newer one."""
    warm, cold, root = tmp_path / "warm", tmp_path / "cold", tmp_path / "slots"
    assert _engine_kernel_run(cold, root)["misses"] == 1  # slot-0 compiles one kernel of the folder itself
    assert _engine_kernel_run(warm, kernel="_cell_grid")["misses"] == 1
    assert _engine_kernel_run(warm, root, kernel="_cell_grid") == {"hits": 1, "misses": 0}
    assert _engine_kernel_run(warm, root) == {"hits": 1, "misses": 0}, "the slot's own entry is kept"


def test_a_slot_gets_the_entries_of_every_cache_not_only_the_warmest(tmp_path):
    """The in-tree cache (here ``warm``) holds as many indexes as another slot but not that slot's: the new slot
    gets both, the newest copy of each."""
    warm, other, root = tmp_path / "warm", tmp_path / "other", tmp_path / "slots"
    assert _engine_kernel_run(warm)["misses"] == 1
    assert _engine_kernel_run(other, kernel="_cell_grid")["misses"] == 1
    shutil.copytree(other, root / "slot-7")  # as a worker of another sweep compiled it into its slot
    assert _engine_kernel_run(warm, root, kernel="_cell_grid") == {"hits": 1, "misses": 0}
    assert _engine_kernel_run(warm, root) == {"hits": 1, "misses": 0}


@pytest.mark.parametrize("appears_in", ["sibling", "own"])
def test_a_worker_loads_what_was_compiled_after_it_claimed_its_slot(tmp_path, appears_in):
    """As a Dask worker, which claims its slot when it joins the cluster, long before a sweep whose kernels another
    worker (``sibling``) or the driver's process (``own``: the cache the worker had before its slot) compiles: its
    slot is seeded again before each run."""
    other, cold, root = tmp_path / "other", tmp_path / "cold", tmp_path / "slots"
    assert _engine_kernel_run(other, kernel="_cell_grid")["misses"] == 1
    loaded = _engine_kernel_run(cold, root, kernel="_cell_grid", appears=other, appears_in=appears_in)
    assert loaded == {"hits": 1, "misses": 0}
    assert _engine_kernel_run(tmp_path / "cold too", tmp_path / "slots without", kernel="_cell_grid")["misses"] == 1


@pytest.mark.parametrize(("workers", "cores", "expected"), [(1, 16, 16), (2, 16, 8), (3, 16, 5), (4, 2, 1), (0, 4, 4)])
def test_thread_budget_keeps_workers_times_threads_within_the_cores(workers, cores, expected):
    assert thread_budget(workers, cores) == expected


_DRIVER = """
import sys, time
sys.path.insert(0, {tests!r})
import sweep_tasks
from vppsim.sweep.executors import LocalProcessExecutor
with LocalProcessExecutor(1, threads_per_worker=1, cache_root={cache!r}) as executor:
    executor.run(sweep_tasks.sleep_forever, {{"forever": {pid_file!r}}})
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers die with their driver through prctl (Linux)")
def test_local_workers_die_with_a_killed_driver(tmp_path):
    pid_file = tmp_path / "worker.pid"
    script = _DRIVER.format(tests=str(Path(__file__).parent), cache=str(tmp_path / "cache"), pid_file=str(pid_file))
    driver = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)])
    try:
        deadline = time.monotonic() + 60
        while not pid_file.exists() or not pid_file.read_text():
            assert time.monotonic() < deadline, "the worker never started its task"
            assert driver.poll() is None, "the driver ended early"
            time.sleep(0.05)
        worker_pid = int(pid_file.read_text())
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        # The kernel signals the worker when its parent dies (prctl); the deadline only ends a broken test.
        deadline = time.monotonic() + 120
        while _alive(worker_pid):
            assert time.monotonic() < deadline, "the worker outlived its driver"
            time.sleep(0.05)
    finally:
        driver.kill()
        driver.wait()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A dead child of a dead driver is reaped by init; until then it is a zombie, which is not alive either.
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as stat:
            return stat.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False

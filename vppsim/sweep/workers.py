"""Preparing a worker process for sweep runs: its thread budget, its private Numba cache, its lifetime.

Numba compilation. Every worker process compiles the engine once, into a Numba cache directory that no other
live process uses, so workers never race on one on-disk cache (concurrent writers of one cache each compile
the same kernels and overwrite each other's index files). The private directories are *slots*
``<cache root>/slot-<k>``: a worker claims the lowest-numbered slot no live process holds, by an exclusive
``flock`` on ``slot-<k>.lock`` kept for the rest of its life (the operating system releases it when the process
dies, even by SIGKILL), and points ``NUMBA_CACHE_DIR`` at it before the engine is imported. Slots persist, so
the next sweep's workers (or a Dask worker restarted by its nanny) find their kernels compiled and only load
them. The cache root is ``$VPPSIM_WORKER_CACHE`` or ``$XDG_CACHE_HOME/vppsim/numba-workers``
(``~/.cache/...``), on each worker's own machine. We chose this over warming one shared cache in the driver:
it needs no driver-side compile, works unchanged on remote Dask workers, and a kernel specialisation the
warm-up missed could not reintroduce the race.

A slot is *seeded* when claimed, before the worker imports the engine, and again before each of its runs: for
each folder of engine sources it gets the Numba cache entries it lacks (or holds older) from the caches this
machine already has for that folder — the one the process would use without a slot (``$NUMBA_CACHE_DIR``, else
the in-tree ``__pycache__``) and the other slots — the newest copy of each. Numba reads a function's index when
the function is first called, so entries copied before a run are loaded by it. Numba checks every copied entry as
it checks its own (its version, the source file's stamp, the machine), and compiles what is missing or stale, so
a copy can only save work. A copy is written under a temporary name and renamed; the temporary files of a worker
killed mid-seed are deleted by the slot's next holder. A cold compile of the engine is about a minute of one core
(the tiny study's three stages: 64 s against 13 s warm, on the 2-core development machine), which every fresh
slot paid before: a sweep's workers, a Dask worker, each test session's slots.

Threads. A worker process gets ``NUMBA_NUM_THREADS`` = its thread budget, so that workers x threads <= cores
on each machine; a study with ``numerics.threads = 0`` ("all cores") then uses the budget, and its spec (and
run-id) stays the same whatever the number of workers.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import fcntl
import glob
import itertools
import os
import shutil
import signal
import sys
from pathlib import Path
from typing import IO, Any

WORKER_CACHE_VARIABLE = "VPPSIM_WORKER_CACHE"
"""Environment variable naming the root of the per-worker Numba cache slots."""

_PR_SET_PDEATHSIG = 1
"""prctl option (linux/prctl.h): the signal this process receives when its parent dies."""

_claimed_slot: tuple[Path, IO[str], str | None] | None = None
"""This process's cache slot, the open lock file that holds it (kept open for the life of the process) and the
``NUMBA_CACHE_DIR`` the process had before (None: the in-tree caches), which its seedings read."""


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one, else the CPU count)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def thread_budget(workers: int, cores: int | None = None) -> int:
    """Engine threads per worker so that ``workers`` x threads <= ``cores`` (default: this machine's); >= 1."""
    return max(1, (cores or available_cores()) // max(workers, 1))


def default_cache_root() -> Path:
    """Root of the per-worker cache slots: ``$VPPSIM_WORKER_CACHE``, else the user cache directory."""
    if os.environ.get(WORKER_CACHE_VARIABLE):
        return Path(os.environ[WORKER_CACHE_VARIABLE])
    user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return user_cache / "vppsim" / "numba-workers"


def claim_cache_slot(cache_root: Path | str) -> Path:
    """The cache directory of this process: the lowest free slot under ``cache_root``, held until exit.

    Calling it again in the same process returns the same slot (a Dask plugin may be set up twice).
    """
    global _claimed_slot
    if _claimed_slot is not None:
        return _claimed_slot[0]
    cache_root = Path(cache_root)
    cache_root.mkdir(parents=True, exist_ok=True)
    for index in itertools.count():
        lock_file = open(cache_root / f"slot-{index}.lock", "a", encoding="utf-8")
        try:
            fcntl.flock(lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock_file.close()
            continue
        slot = cache_root / f"slot-{index}"
        slot.mkdir(exist_ok=True)
        remove_unfinished_copies(slot)
        own_cache = os.environ.get("NUMBA_CACHE_DIR")
        seed_cache_slot(slot, cache_root, own_cache)
        _claimed_slot = (slot, lock_file, own_cache)
        return slot
    raise AssertionError("itertools.count() does not end")


#: The engine's source folders (every Numba-compiled function lives below vppsim/engine).
_ENGINE = Path(__file__).resolve().parents[1] / "engine"

#: Infix of a seeding's temporary files, ``<entry>.seed.<pid>``.
_SEED_INFIX = ".seed"


def remove_unfinished_copies(slot: Path) -> None:
    """Delete the temporary files a seeding left in ``slot`` (``<entry>.seed.<pid>``, :func:`seed_cache_slot`): only
    the slot's holder writes them, so once its lock is held they are a dead holder's unfinished copies, which Numba
    never reads and nothing else would remove."""
    for path in slot.rglob(f"*{_SEED_INFIX}*"):
        stem, _, pid = path.name.rpartition(".")
        if stem.endswith(_SEED_INFIX) and pid.isdigit():
            path.unlink(missing_ok=True)


def seed_cache_slot(slot: Path, cache_root: Path, own_cache: str | None) -> None:
    """Copy into ``slot`` the Numba cache entries it lacks, or holds older, from the caches this machine already
    has for each engine source folder: the one this process would use without a slot (``own_cache``, its
    ``$NUMBA_CACHE_DIR``, else the in-tree ``__pycache__``) and the other slots under ``cache_root``; of an entry
    several of them hold, the newest copy. The union, not the warmest one cache: the in-tree cache of a checkout
    whose tests compiled many variants can lack the few a sweep needs, which another slot's worker has compiled
    meanwhile.

    An entry is one index file (a function's cached overloads) with its data files, copied whole, data first: an
    index never points at another index's data. So a slot left from an older engine (whose kernels carry the old
    source digest in their names) is seeded again after an update. Each file is written under a temporary name
    and renamed, as Numba writes its own; the slot is this process's alone."""
    from numba.core.caching import UserProvidedCacheLocator

    siblings = [path for path in sorted(cache_root.glob("slot-*")) if path.is_dir() and path != slot]
    for folder in sorted({path.parent for path in _ENGINE.rglob("*.py")}):
        subpath = UserProvidedCacheLocator.get_suitable_cache_subpath(str(folder / "__init__.py"))
        candidates = [Path(own_cache) / subpath] if own_cache else [folder / "__pycache__"]
        candidates += [sibling / subpath for sibling in siblings]
        target = slot / subpath
        for index in _newest_indexes(candidates):
            mine = target / index.name
            try:
                if mine.exists() and mine.stat().st_mtime >= index.stat().st_mtime:
                    continue
                entry = [*index.parent.glob(f"{glob.escape(index.stem)}.*.nbc"), index]
                target.mkdir(parents=True, exist_ok=True)
                mine.unlink(missing_ok=True)  # until the new index lands, none points at the data being replaced
                for path in entry:
                    temporary = target / f"{path.name}{_SEED_INFIX}.{os.getpid()}"
                    shutil.copy2(path, temporary)  # keeps the time stamp the test above compares
                    os.replace(temporary, target / path.name)
            except FileNotFoundError:
                pass  # its owner replaced it meanwhile; Numba compiles what the copy lacks


def _newest_indexes(directories: list[Path]) -> list[Path]:
    """Of each index file name (``*.nbi``) held in any of ``directories``, the newest copy."""
    newest: dict[str, tuple[float, Path]] = {}
    for directory in directories:
        for index in directory.glob("*.nbi"):
            try:
                stamp = index.stat().st_mtime
            except FileNotFoundError:
                continue
            if index.name not in newest or stamp > newest[index.name][0]:
                newest[index.name] = (stamp, index)
    return [path for _, path in newest.values()]


def reseed_claimed_slot() -> None:
    """Seed this process's slot again, if it holds one (a sweep worker, before each run): the entries other
    workers compiled since the slot was claimed are then loaded, not compiled once more. A Dask worker claims its
    slot when it joins, often before any sweep compiled the kernels its runs need."""
    if _claimed_slot is not None:
        slot, _, own_cache = _claimed_slot
        seed_cache_slot(slot, slot.parent, own_cache)


def use_numba_settings(threads: int, cache_directory: Path) -> None:
    """Point Numba at ``cache_directory`` with ``threads`` threads, also when numba is already imported.

    A Numba cache locator is chosen when a function is decorated, so this must run before the engine modules
    are imported; the thread count must be set before Numba's threads start (the first parallel call).
    """
    os.environ["NUMBA_CACHE_DIR"] = str(cache_directory)
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    if "numba" in sys.modules:
        from numba.core import config

        config.reload_config()


def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when its parent dies, so a killed sweep driver leaves no worker
    running on: the runs it held become stale (dead pid) and the next sweep runs them again. Elsewhere a
    worker outliving its driver finishes its current run, then finds its task queue closed and exits."""
    if not sys.platform.startswith("linux"):
        return
    library = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    library.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() == 1:
        # The parent died before prctl took effect: nothing would deliver the signal any more.
        os._exit(1)


def prepare_worker_process(threads: int, cache_root: str, die_with_parent: bool = True) -> None:
    """Initializer of a local sweep worker: thread budget, private Numba cache slot, lifetime tied to the driver."""
    if die_with_parent:
        _die_with_parent()
    use_numba_settings(threads, claim_cache_slot(cache_root))


def worker_settings() -> dict[str, Any]:
    """What a worker process runs with (for tests and ``--dry-run`` diagnostics): pid, cache slot, threads."""
    from numba.core import config

    return {
        "pid": os.getpid(),
        "cache_directory": config.CACHE_DIR,
        "numba_threads": config.NUMBA_NUM_THREADS,
        "slot": str(_claimed_slot[0]) if _claimed_slot else None,
    }

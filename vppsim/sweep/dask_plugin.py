"""The Dask side of a sweep's worker preparation (see :mod:`vppsim.sweep.workers`), apart so that local
worker processes do not import distributed."""

from __future__ import annotations

from typing import Any

from distributed.comm import get_address_host
from distributed.diagnostics.plugin import WorkerPlugin

from vppsim.sweep.workers import claim_cache_slot, default_cache_root, thread_budget, use_numba_settings


class SweepWorkerPlugin(WorkerPlugin):
    """Dask worker plugin: gives each Dask worker process its thread budget and its own Numba cache slot.

    ``budgets``: host -> threads per worker on that host (cores there // Dask worker threads there), computed by
    the driver from the scheduler's view of the cluster; a worker on a host not listed (it joined later) takes
    its cores // its own thread count. Registered with ``client.register_plugin``: set up on every worker,
    including ones that join or restart later. The slot stays claimed until the worker process exits.
    """

    name = "vppsim-sweep-worker"

    def __init__(self, budgets: dict[str, int], cache_root: str | None = None) -> None:
        self.budgets = budgets
        self.cache_root = cache_root

    def setup(self, worker: Any) -> None:
        """Claim the cache slot and set the thread budget in the worker process (before any sweep task)."""
        threads = self.budgets.get(get_address_host(worker.address))
        if threads is None:
            threads = thread_budget(worker.state.nthreads)
        slot = claim_cache_slot(self.cache_root or default_cache_root())
        try:
            use_numba_settings(threads, slot)
        except RuntimeError:
            # Numba's threads already run (an earlier sweep on this worker): their count cannot change now.
            from numba.core import config

            config.CACHE_DIR = str(slot)

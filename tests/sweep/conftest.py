"""Fixtures of the sweep tests (the shared constants and helpers are in sweep_fixtures.py).

The tests that use the Dask cluster share one xdist group (``dask-cluster``), so a test session starts one
cluster of 2 worker processes, not one per xdist worker and module. Sweep workers keep their Numba caches in
slots under the test run's cache root (tests/conftest.py, ``$VPPSIM_WORKER_CACHE``), not the user's cache directory.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def dask_cluster():
    """A real Dask LocalCluster on loopback: 2 worker processes with 1 thread each."""
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0")
    yield cluster
    cluster.close()

"""Fixtures of the sweep tests (the shared constants and helpers are in sweep_fixtures.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def dask_cluster():
    """A real Dask LocalCluster on loopback: 2 worker processes with 1 thread each."""
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0")
    yield cluster
    cluster.close()

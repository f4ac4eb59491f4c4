"""Fixtures and helpers shared by the whole suite, loaded once by path (the test folders are not packages):

* tests/seeds.py as ``vppsim_tests_seeds``: every seed of the suite, shifted by ``VPPSIM_TEST_SEED_OFFSET``;
* tests/ensembles.py as ``vppsim_tests_ensembles``: the statistics that compare ensembles of chaotic runs;
* the store, analysis, report and export fixtures of tests/store/shared_fixtures.py (synthetic runs and tiny
  real runs);
* the root of the sweep workers' Numba cache slots, one for the whole test run.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

from vppsim.sweep.workers import WORKER_CACHE_VARIABLE

_TESTS = Path(__file__).resolve().parent


def _load(module_name: str, path: Path):
    if module_name not in sys.modules:
        spec = importlib.util.spec_from_file_location(module_name, path)
        sys.modules[module_name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[module_name])
    return sys.modules[module_name]


_seeds = _load("vppsim_tests_seeds", _TESTS / "seeds.py")
_load("vppsim_tests_ensembles", _TESTS / "ensembles.py")
_shared = _load("vppsim_tests_shared_fixtures", _TESTS / "store" / "shared_fixtures.py")
synthetic = _shared.synthetic
make_dataset = _shared.make_dataset
real_runs = _shared.real_runs
real_results_root = _shared.real_results_root


def pytest_report_header(config):
    return f"vppsim test seeds shifted by {_seeds.SEED_OFFSET} (VPPSIM_TEST_SEED_OFFSET)"


@pytest.fixture(scope="session", autouse=True)
def worker_cache_root(tmp_path_factory):
    """The root of every sweep, Dask and calibration worker's Numba cache slot in this test run (never the user's
    cache directory): one for all xdist workers (under their base directories' common parent), as a machine has
    one, so a worker's slot is seeded with what any other test's workers compiled."""
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "worker-cache"
    root.mkdir(exist_ok=True)
    patch = pytest.MonkeyPatch()
    patch.setenv(WORKER_CACHE_VARIABLE, str(root))
    yield root
    patch.undo()


#: The suite's longest xdist groups (and one long ungrouped test), longest first, with their worker time in the
#: f49523a clean clone (`--durations`, 2-core AMD EPYC). `--dist loadgroup` hands out groups in collection order,
#: which is folder order: the stability ensembles came near the end, so one worker could still be running one
#: while the other had run out of tests. Started first, the long ones leave the short tests to fill in
#: (longest-first packing). A hint for the scheduler only: every test still runs, in any order.
LONGEST_FIRST = (
    "fit",  # about 400 s: the calibration, the Dask fit, the killed calibration, Morris
    "stability-reduced-no-granules",  # 367 s
    "stability-reduced-reference",  # 330 s
    "tests/backends/test_backends_yade_damper.py::test_reduced_quick_study_loops_agree_between_backends",  # 214 s
    "stability-reduced-time-step-0.9-limit",  # 197 s
    "dask-cluster",  # about 170 s
    "physics-damper",  # about 140 s
)


def _longest_first_rank(item) -> int:
    marker = item.get_closest_marker("xdist_group")
    group = (marker.args[0] if marker.args else marker.kwargs.get("name")) if marker else None
    for rank, name in enumerate(LONGEST_FIRST):
        if name == group or item.nodeid.startswith(name):
            return rank
    return len(LONGEST_FIRST)


def pytest_collection_modifyitems(config, items):
    items.sort(key=_longest_first_rank)  # stable: the rest keeps its order

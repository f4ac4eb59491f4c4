"""Fixtures and helpers shared by the whole suite, loaded once by path (the test folders are not packages):

* tests/seeds.py as ``vppsim_tests_seeds``: every seed of the suite, shifted by ``VPPSIM_TEST_SEED_OFFSET``;
* tests/ensembles.py as ``vppsim_tests_ensembles``: the statistics that compare ensembles of chaotic runs;
* the store, analysis, report and export fixtures of tests/store/shared_fixtures.py (synthetic runs and tiny
  real runs).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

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

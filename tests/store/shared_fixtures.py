"""Fixtures shared by tests/store, tests/report and tests/export (their conftest.py files load this by path).

* ``synthetic``: tests/store/synthetic.py (analytic runs and snapshots);
* ``make_dataset``: factory of run datasets of synthetic runs;
* ``real_runs``: tests/store/real_runs.py (tiny real runs through `vppsim run`);
* ``real_results_root``: one results root per session, so identical tiny runs are reused across folders.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_HERE = Path(__file__).resolve().parent


def load_test_module(module_name: str, file_name: str):
    """Import tests/store/<file_name> once per session under ``module_name``."""
    if module_name not in sys.modules:
        spec = importlib.util.spec_from_file_location(module_name, _HERE / file_name)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        spec.loader.exec_module(module)
    return sys.modules[module_name]


@pytest.fixture(scope="session")
def synthetic():
    """The synthetic-run module: ``synthetic.synthetic_run_result(underpressure, ...)``, ``synthetic.truncated``,
    ``synthetic.synthetic_snapshots``."""
    return load_test_module("vppsim_tests_synthetic", "synthetic.py")


@pytest.fixture
def make_dataset(synthetic):
    """Factory: a run dataset of a synthetic run at an underpressure [Pa]."""
    from vppsim.store.dataset import result_to_dataset

    def make(underpressure: float = 60e3, **options):
        result = synthetic.synthetic_run_result(underpressure, **options)
        spec_yaml = f"name: synthetic\nloading:\n  underpressure: {underpressure}\n"
        return result_to_dataset(
            result, spec_yaml=spec_yaml, spec_hash=f"hash{underpressure:.0f}", study_name="synthetic", seed=1
        )

    return make


@pytest.fixture(scope="session")
def real_runs():
    """The tiny-real-run module: ``real_runs.tiny_run(root, *overrides)``, ``real_runs.TINY_OVERRIDES``."""
    return load_test_module("vppsim_tests_real_runs", "real_runs.py")


@pytest.fixture(scope="session")
def real_results_root(tmp_path_factory):
    """A results root for the whole session: a tiny run asked for twice is run once, then reused."""
    root = tmp_path_factory.getbasetemp() / "real-results"
    root.mkdir(exist_ok=True)
    return root

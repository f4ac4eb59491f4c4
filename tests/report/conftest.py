"""Fixtures: synthetic runs (tests/store/synthetic.py, loaded by path so every test folder shares one copy)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_MODULE_NAME = "vppsim_tests_synthetic"


def _load_synthetic():
    if _MODULE_NAME not in sys.modules:
        path = Path(__file__).resolve().parents[1] / "store" / "synthetic.py"
        spec = importlib.util.spec_from_file_location(_MODULE_NAME, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[_MODULE_NAME] = module
        spec.loader.exec_module(module)
    return sys.modules[_MODULE_NAME]


@pytest.fixture(scope="session")
def synthetic():
    """The synthetic-run module: ``synthetic.synthetic_run_result(underpressure, ...)``, ``synthetic.truncated``."""
    return _load_synthetic()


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

"""Fixtures: synthetic runs and tiny real runs (tests/store/shared_fixtures.py, loaded by path so that every test
folder shares one copy)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_MODULE_NAME = "vppsim_tests_shared_fixtures"

if _MODULE_NAME not in sys.modules:
    _spec = importlib.util.spec_from_file_location(
        _MODULE_NAME, Path(__file__).resolve().parents[1] / "store" / "shared_fixtures.py"
    )
    sys.modules[_MODULE_NAME] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules[_MODULE_NAME])

_shared = sys.modules[_MODULE_NAME]
synthetic = _shared.synthetic
make_dataset = _shared.make_dataset
real_runs = _shared.real_runs
real_results_root = _shared.real_results_root

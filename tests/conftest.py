"""Fixtures shared by the store, analysis, report and export tests: synthetic runs and tiny real runs
(defined in tests/store/shared_fixtures.py, loaded once by path; the test folders are not packages)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_MODULE_NAME = "vppsim_tests_shared_fixtures"

if _MODULE_NAME not in sys.modules:
    _path = Path(__file__).resolve().parent / "store" / "shared_fixtures.py"
    _spec = importlib.util.spec_from_file_location(_MODULE_NAME, _path)
    sys.modules[_MODULE_NAME] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules[_MODULE_NAME])

_shared = sys.modules[_MODULE_NAME]
synthetic = _shared.synthetic
make_dataset = _shared.make_dataset
real_runs = _shared.real_runs
real_results_root = _shared.real_results_root

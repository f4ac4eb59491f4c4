"""Fixtures of the stability suite: the session cache of hard-case runs.

The cases and their runner live in tests/stability/hard_cases.py, loaded by path (no package needed) and
registered as ``vppsim_tests_stability_hard_cases`` so the test modules can import it.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_MODULE_NAME = "vppsim_tests_stability_hard_cases"


def _load_hard_cases():
    if _MODULE_NAME not in sys.modules:
        spec = importlib.util.spec_from_file_location(_MODULE_NAME, Path(__file__).resolve().parent / "hard_cases.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[_MODULE_NAME] = module
        spec.loader.exec_module(module)
    return sys.modules[_MODULE_NAME]


hard = _load_hard_cases()


@pytest.fixture(scope="session")
def case_runs():
    """Session cache of hard-case runs (each case and size runs once: its members, each with its twin)."""
    return hard.CaseRuns()

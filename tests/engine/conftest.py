"""Fixtures of the engine tests: the naive twin and the scene factories, loaded by path (no package needed).

``naive`` is tests/engine/naive.py (slow, obvious twins of the kernels); ``scenes`` is tests/engine/scenes.py
(builders of small scenes and simulations, HOOMD-blue style: factories, the tests pick the values).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_HERE = Path(__file__).resolve().parent


def _load(file_name: str):
    name = f"vppsim_tests_engine_{file_name.removesuffix('.py')}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, _HERE / file_name)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


@pytest.fixture(scope="session")
def naive():
    """The naive twin module (tests/engine/naive.py)."""
    return _load("naive.py")


@pytest.fixture(scope="session")
def scenes():
    """The scene-factory module (tests/engine/scenes.py)."""
    return _load("scenes.py")

"""Shared pieces of the sweep tests: the tiny study (:data:`~vppsim.sweep.tiny_study.TINY_OVERRIDES` of
studies/quick.yaml, with the suite's seed) and its underpressure axis, and run directories in a chosen state made by the store's
own RunWriter (as the pipeline makes them)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

from vppsim.sources import engine_version
from vppsim.spec.load import dump_spec, spec_hash
from vppsim.store.runs import RunWriter
from vppsim.sweep import tiny_study

REPOSITORY = Path(__file__).resolve().parents[2]
QUICK_STUDY = REPOSITORY / "studies" / "quick.yaml"
SWEEP_STUDY = REPOSITORY / "studies" / "sweep_underpressure.yaml"

#: An underpressure axis [Pa] over which every tiny run completes the protocol.
UNDERPRESSURE_AXIS = "loading.underpressure=20e3,40e3,60e3,80e3"

_SYNTHETIC_MODULE = "vppsim_tests_synthetic"
_SEEDS_MODULE = "vppsim_tests_seeds"

#: Run in a child process: opens a run directory for the spec on stdin, then dies without finishing it.
_DIE_WHILE_RUNNING = """
import os, sys
sys.path.insert(0, {directory!r})
from sweep_fixtures import open_writer
from vppsim.spec.load import load_spec_text
open_writer({results_root!r}, load_spec_text(sys.stdin.read()))
os._exit(0)
"""


def _test_module(name: str, relative_path: str):
    """tests/<relative_path>, loaded by path once under ``name`` (shared with the other test folders; this module
    is also imported by child processes, which run no conftest)."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, REPOSITORY / "tests" / relative_path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def synthetic_module():
    """tests/store/synthetic.py."""
    return _test_module(_SYNTHETIC_MODULE, "store/synthetic.py")


#: The tiny study with the suite's seed (tests/seeds.py).
TINY_OVERRIDES: tuple[str, ...] = (*tiny_study.TINY_OVERRIDES, _test_module(_SEEDS_MODULE, "seeds.py").seed_override())


def open_writer(results_root: Path | str, spec) -> RunWriter:
    """A RunWriter for ``spec``'s run, created with the pipeline's arguments (so the run-ids agree)."""
    return RunWriter.create(
        results_root,
        spec.name,
        spec_yaml=dump_spec(spec),
        spec_hash=spec_hash(spec),
        seed=spec.numerics.seed,
        backend=spec.backend.name,
        engine_version=engine_version(),
    )


def write_run(results_root: Path, spec, state: str) -> Path:
    """Create ``spec``'s run directory in ``state`` and return it: 'done' or 'failed' (a synthetic result or a
    failure), 'running' (held by this live process), 'stale' (held by a process that died before finishing)."""
    if state == "stale":
        script = _DIE_WHILE_RUNNING.format(directory=str(Path(__file__).parent), results_root=str(results_root))
        subprocess.run([sys.executable, "-c", script], input=dump_spec(spec), text=True, check=True)
        return Path(results_root) / spec.name / _run_id(spec)
    writer = open_writer(results_root, spec)
    if state == "done":
        writer.finish(synthetic_module().synthetic_run_result(spec.loading.underpressure, cycles=3))
    elif state == "failed":
        writer.fail("RuntimeError: failed on purpose")
    elif state != "running":
        raise ValueError(f"unknown run state {state}")
    return writer.directory


def _run_id(spec) -> str:
    from vppsim.pipeline import run_identifier

    return run_identifier(spec)

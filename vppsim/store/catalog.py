"""Finding runs under a results tree and reading their files: the one place that walks run directories.

``vppsim ls`` (:func:`vppsim.analysis.catalog.list_runs`), ``vppsim status`` (:mod:`vppsim.sweep.status`),
``vppsim report`` (:func:`vppsim.report.build.collect_run_files`), ``vppsim metrics`` and the accuracy study find
and open runs through here; what they compute from a run.nc (its stored loop metrics) is done in
:mod:`vppsim.analysis`, which touches no file of a run itself.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import xarray as xr
from ruamel.yaml import YAML, YAMLError

from vppsim.store.runs import DEFAULT_STALE_AFTER, RUN_FILE, SPEC_FILE, STATUS_FILE, RunState, read_status, run_state

_RUN_DIRECTORY_FILES = (SPEC_FILE, STATUS_FILE, RUN_FILE)


@dataclasses.dataclass
class RunEntry:
    """One run directory: where it is, its state, its spec (nested dict, {} if unreadable) and status.json."""

    directory: Path
    study_name: str
    identifier: str
    state: RunState
    spec: dict[str, Any]
    status: dict[str, Any]

    @property
    def run_path(self) -> Path:
        return self.directory / RUN_FILE


def _is_run_directory(path: Path) -> bool:
    return path.is_dir() and any((path / name).exists() for name in _RUN_DIRECTORY_FILES)


def find_run_directories(root: Path | str) -> list[Path]:
    """Run directories at or below ``root`` (a results root, a study directory or a run directory), sorted."""
    root = Path(root)
    if _is_run_directory(root):
        return [root]
    if not root.is_dir():
        return []
    candidates = {marker.parent for name in _RUN_DIRECTORY_FILES for marker in root.rglob(name)}
    return sorted(path for path in candidates if _is_run_directory(path))


def find_run_files(path: Path | str) -> list[Path]:
    """The run.nc files at or below ``path`` (a run.nc, a run directory, a study directory or a results root),
    sorted; [] when there is none."""
    path = Path(path)
    if path.is_file():
        return [path]
    files = (directory / RUN_FILE for directory in find_run_directories(path))
    return [file for file in files if file.is_file()]


def run_file(path: Path | str) -> Path:
    """The run.nc of ``path``: the file itself, or the run.nc in a run directory (which may not exist)."""
    path = Path(path)
    return path / RUN_FILE if path.is_dir() else path


def read_run(path: Path | str) -> xr.Dataset:
    """The run dataset of a run directory or a run.nc file, read whole into memory (the file is closed again, so a
    running run can rewrite it). Raises FileNotFoundError when there is no such file, and OSError or ValueError
    (from the netCDF reader) when it is not a readable netCDF file."""
    path = run_file(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist (expected a run.nc or a run directory holding one).")
    with xr.open_dataset(path) as dataset:
        return dataset.load()


def read_spec(directory: Path | str) -> dict[str, Any]:
    """The spec.yaml of a run directory as a nested dict ({} when absent or not valid YAML)."""
    try:
        text = (Path(directory) / SPEC_FILE).read_text(encoding="utf-8")
        loaded = YAML(typ="safe").load(text)
    except (OSError, YAMLError):
        return {}
    return loaded if isinstance(loaded, dict) else {}


def scan_runs(root: Path | str, *, stale_after: float = DEFAULT_STALE_AFTER) -> list[RunEntry]:
    """Every run directory at or below ``root`` with its state, spec and status."""
    entries = []
    for directory in find_run_directories(root):
        status = read_status(directory)
        entries.append(
            RunEntry(
                directory=directory,
                study_name=str(status.get("study_name", directory.parent.name)),
                identifier=str(status.get("run_id", directory.name)),
                state=run_state(directory, stale_after=stale_after),
                spec=read_spec(directory),
                status=status,
            )
        )
    return entries


def flatten_spec(spec: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested spec dict -> {"loading.underpressure": 60000.0, ...}; lists stay values."""
    flat: dict[str, Any] = {}
    for key, value in spec.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            flat.update(flatten_spec(value, prefix=f"{name}."))
        else:
            flat[name] = value
    return flat


_ABSENT = object()


def spec_differences(specs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """For each spec, the dotted fields whose values are not the same in all specs (a field missing from a spec
    counts as different and is reported as None there). With fewer than two specs nothing differs."""
    flattened = [flatten_spec(spec) for spec in specs]
    if len(flattened) < 2:
        return [{} for _ in flattened]
    fields = sorted({name for flat in flattened for name in flat})
    differing = [
        name for name in fields if len({repr(flat.get(name, _ABSENT)) for flat in flattened}) > 1
    ]
    return [{name: flat.get(name) for name in differing} for flat in flattened]

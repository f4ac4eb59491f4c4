"""Run listings with loop metrics (``vppsim ls``) and metrics of one file (``vppsim metrics FILE``)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import xarray as xr

from vppsim.analysis.loops import (
    LoopDataError,
    cycle_metrics,
    drive_underpressure,
    metrics_from_csv,
    steady_state_statistics,
    summary,
)
from vppsim.store.catalog import scan_runs, spec_differences
from vppsim.store.runs import DEFAULT_STALE_AFTER, RUN_FILE, RunState

#: Metrics shown per run by :func:`list_runs` (steady-state means).
LISTED_METRICS: tuple[str, ...] = ("dissipated_energy", "secant_stiffness", "loss_factor", "peak_force")


@dataclasses.dataclass
class RunListing:
    """One row of ``vppsim ls``.

    ``parameters``: the dotted spec fields that differ between the listed runs; ``metrics``: steady-state means of
    :data:`LISTED_METRICS` (SI) plus ``underpressure`` [Pa] and ``cycles``, empty when run.nc is missing or holds
    no full cycle; ``note``: why metrics are missing, or the failure.
    """

    directory: Path
    study_name: str
    identifier: str
    state: RunState
    completed: bool
    parameters: dict[str, Any]
    metrics: dict[str, float]
    wall_time: float
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (NaN -> None)."""
        return {
            "directory": str(self.directory),
            "study_name": self.study_name,
            "run_id": self.identifier,
            "state": self.state.value,
            "completed": self.completed,
            "parameters": self.parameters,
            "metrics": {name: (value if math.isfinite(value) else None) for name, value in self.metrics.items()},
            "wall_time": self.wall_time if math.isfinite(self.wall_time) else None,
            "note": self.note,
        }


def _run_metrics(path: Path) -> tuple[dict[str, float], bool, float, str]:
    """(metrics, completed, wall time, note) of one run.nc."""
    try:
        with xr.open_dataset(path) as dataset:
            dataset = dataset.load()
    except (OSError, ValueError) as error:
        return {}, False, math.nan, f"run.nc unreadable: {error}"
    completed = int(dataset.attrs.get("completed", 0)) == 1
    wall_time = float(dataset.attrs.get("wall_time", math.nan))
    note = str(dataset.attrs.get("failure", ""))
    try:
        metrics = cycle_metrics(dataset)
    except LoopDataError as error:
        return {"underpressure": drive_underpressure(dataset)}, completed, wall_time, note or str(error)
    statistics = steady_state_statistics(metrics)
    values = {name: statistics[name]["mean"] for name in LISTED_METRICS}
    values["underpressure"] = drive_underpressure(dataset)
    values["cycles"] = float(metrics.sizes["cycle"])
    return values, completed, wall_time, note


def list_runs(root: Path | str, *, stale_after: float = DEFAULT_STALE_AFTER) -> list[RunListing]:
    """Every run at or below ``root`` (results root, study directory or run directory): state, the spec fields
    that differ between the runs, and steady-state loop metrics."""
    entries = scan_runs(root, stale_after=stale_after)
    differences = spec_differences([entry.spec for entry in entries])
    listings = []
    for entry, parameters in zip(entries, differences):
        if entry.run_path.exists():
            metrics, completed, wall_time, note = _run_metrics(entry.run_path)
        else:
            metrics, completed, wall_time, note = {}, False, math.nan, "no run.nc yet"
        if entry.state is RunState.FAILED and not note:
            note = str(entry.status.get("failure", ""))
        listings.append(
            RunListing(
                directory=entry.directory,
                study_name=entry.study_name,
                identifier=entry.identifier,
                state=entry.state,
                completed=completed,
                parameters=parameters,
                metrics=metrics,
                wall_time=wall_time,
                note=note,
            )
        )
    return listings


def metrics_for_file(path: Path | str, *, frequency: float | None = None) -> dict[str, Any]:
    """:func:`~vppsim.analysis.loops.summary` of a run.nc, a run directory, or a measured-loop CSV file.

    For runs the summary also carries ``provenance`` (backend, versions, spec hash, time step, threads, wall time,
    completed) and ``underpressure`` [Pa]. Raises :class:`~vppsim.analysis.loops.LoopDataError` (or its
    subclass MeasuredLoopError for CSV files) when there is no loop to analyse, FileNotFoundError when ``path``
    does not exist.
    """
    path = Path(path)
    if path.is_dir():
        path = path / RUN_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist (expected a run.nc, a run directory or a CSV file).")
    if path.suffix.lower() == ".csv":
        return summary(metrics_from_csv(path, frequency=frequency), source=str(path))
    with xr.open_dataset(path) as dataset:
        dataset = dataset.load()
    result = summary(cycle_metrics(dataset, frequency=frequency), source=str(path))
    underpressure = drive_underpressure(dataset)
    result["underpressure"] = underpressure if math.isfinite(underpressure) else None
    result["provenance"] = provenance(dataset)
    return result


#: Global attributes of run.nc shown as provenance (report table, ``vppsim metrics``).
PROVENANCE_ATTRIBUTES: tuple[str, ...] = (
    "study_name",
    "backend",
    "vppsim_version",
    "engine_version",
    "spec_hash",
    "seed",
    "time_step",
    "threads",
    "wall_time",
    "particle_steps",
    "host",
    "python_version",
    "numba_version",
    "completed",
    "failure",
    "history",
)


def provenance(dataset: xr.Dataset) -> dict[str, Any]:
    """The :data:`PROVENANCE_ATTRIBUTES` present in a run dataset, as JSON-safe Python values."""
    values = {}
    for name in PROVENANCE_ATTRIBUTES:
        if name in dataset.attrs:
            value = dataset.attrs[name]
            values[name] = value.item() if hasattr(value, "item") else value
    return values

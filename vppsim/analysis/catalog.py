"""Run listings with loop metrics (``vppsim ls``) and metrics of one file (``vppsim metrics FILE``).

No file access of its own: :mod:`vppsim.store.catalog` finds the run directories and reads their files; this
module turns what run.nc stores (its per-cycle loop metrics, see :func:`~vppsim.analysis.loops.run_cycle_metrics`)
into listings and summaries. The ``vppsim ls`` table is drawn by :func:`vppsim.sweep.tables.run_table`.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import xarray as xr

from vppsim.analysis.loops import (
    LoopDataError,
    drive_underpressure,
    metrics_from_csv,
    run_cycle_metrics,
    steady_state_statistics,
    summary,
)
from vppsim.store.catalog import RunEntry, read_run, run_file, scan_runs, spec_differences
from vppsim.store.dataset import PROVENANCE_ATTRIBUTES
from vppsim.store.runs import DEFAULT_STALE_AFTER, RunState

#: Metrics shown per run by :func:`list_runs` (steady-state means).
LISTED_METRICS: tuple[str, ...] = ("dissipated_energy", "secant_stiffness", "loss_factor", "peak_force")

#: Spec fields that name or describe a study rather than parametrise it: never listed as differing parameters.
DESCRIPTIVE_SPEC_FIELDS: frozenset[str] = frozenset({"name", "description"})


@dataclasses.dataclass
class RunListing:
    """One row of ``vppsim ls``.

    ``parameters``: the dotted spec fields that differ between the listed runs (name and description excluded);
    ``metrics``: steady-state means of :data:`LISTED_METRICS` (SI) plus ``underpressure`` [Pa] and ``cycles``,
    empty when run.nc is missing or holds no full cycle; ``note``: why metrics are missing, or the failure;
    ``requested_underpressure``: loading.underpressure of the spec [Pa] (NaN when absent); ``simulated_time``:
    how far the run got [s] by its last status update (NaN when unknown).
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
    requested_underpressure: float = math.nan
    simulated_time: float = math.nan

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
            "requested_underpressure": _finite_or_none(self.requested_underpressure),
            "simulated_time": _finite_or_none(self.simulated_time),
        }


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _number(value: Any) -> float:
    """``value`` as a float, NaN when it is not a number (missing spec fields, text)."""
    if isinstance(value, bool):
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _value_order(value: Any) -> tuple[int, float, str]:
    """Sort key of one value: numbers first, by value; then anything else by its text."""
    number = _number(value)
    return (0, number, "") if math.isfinite(number) else (1, 0.0, str(value))


def _listing_order(listing: RunListing) -> tuple:
    """Sort key: study, requested underpressure, the other differing parameters by name, then directory."""
    others = tuple(_value_order(value) for _, value in sorted(listing.parameters.items()))
    return (listing.study_name, _value_order(listing.requested_underpressure), others, str(listing.directory))


def _run_metrics(entry: RunEntry) -> tuple[dict[str, float], bool, float, str]:
    """(metrics, completed, wall time, note) of the run.nc of one run directory."""
    try:
        dataset = read_run(entry.run_path)
    except FileNotFoundError:
        return {}, False, math.nan, "no run.nc yet"
    except (OSError, ValueError) as error:
        return {}, False, math.nan, f"run.nc unreadable: {error}"
    completed = int(dataset.attrs.get("completed", 0)) == 1
    wall_time = float(dataset.attrs.get("wall_time", math.nan))
    note = str(dataset.attrs.get("failure", ""))
    try:
        metrics = run_cycle_metrics(dataset)
    except LoopDataError as error:
        return {"underpressure": drive_underpressure(dataset)}, completed, wall_time, note or str(error)
    statistics = steady_state_statistics(metrics)
    values = {name: statistics[name]["mean"] for name in LISTED_METRICS}
    values["underpressure"] = drive_underpressure(dataset)
    values["cycles"] = float(metrics.sizes["cycle"])
    return values, completed, wall_time, note


def list_runs(root: Path | str, *, stale_after: float = DEFAULT_STALE_AFTER) -> list[RunListing]:
    """Every run at or below ``root`` (results root, study directory or run directory): state, the spec fields
    that differ between the runs, and steady-state loop metrics; sorted by study, then by those fields."""
    entries = scan_runs(root, stale_after=stale_after)
    differences = spec_differences([entry.spec for entry in entries])
    listings = []
    for entry, differing in zip(entries, differences):
        parameters = {name: value for name, value in differing.items() if name not in DESCRIPTIVE_SPEC_FIELDS}
        metrics, completed, wall_time, note = _run_metrics(entry)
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
                requested_underpressure=_number(entry.spec.get("loading", {}).get("underpressure"))
                if isinstance(entry.spec.get("loading"), dict)
                else math.nan,
                simulated_time=_number(entry.status.get("simulated_time")),
            )
        )
    return sorted(listings, key=_listing_order)


def metrics_for_file(path: Path | str, *, frequency: float | None = None) -> dict[str, Any]:
    """:func:`~vppsim.analysis.loops.summary` of a run.nc, a run directory, or a measured-loop CSV file.

    A run's metrics are those its run.nc stores (computed only where it stores none, or for another
    ``frequency``: see :func:`~vppsim.analysis.loops.run_cycle_metrics`). For runs the summary also carries
    ``provenance`` (backend, versions, spec hash, time step, threads, wall time, completed) and ``underpressure``
    [Pa]. Raises :class:`~vppsim.analysis.loops.LoopDataError` (or its subclass MeasuredLoopError for CSV files)
    when there is no loop to analyse, FileNotFoundError when ``path`` does not exist.
    """
    path = run_file(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist (expected a run.nc, a run directory or a CSV file).")
    if path.suffix.lower() == ".csv":
        return summary(metrics_from_csv(path, frequency=frequency), source=str(path))
    dataset = read_run(path)
    result = summary(run_cycle_metrics(dataset, frequency=frequency), source=str(path))
    underpressure = drive_underpressure(dataset)
    result["underpressure"] = underpressure if math.isfinite(underpressure) else None
    result["provenance"] = provenance(dataset)
    return result


def provenance(dataset: xr.Dataset) -> dict[str, Any]:
    """The :data:`~vppsim.store.dataset.PROVENANCE_ATTRIBUTES` present in a run dataset, as JSON-safe Python
    values."""
    values = {}
    for name in PROVENANCE_ATTRIBUTES:
        if name in dataset.attrs:
            value = dataset.attrs[name]
            values[name] = value.item() if hasattr(value, "item") else value
    return values

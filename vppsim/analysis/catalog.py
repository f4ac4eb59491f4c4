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
from vppsim.store.dataset import PROVENANCE_ATTRIBUTES
from vppsim.store.runs import DEFAULT_STALE_AFTER, RUN_FILE, RunState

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
    that differ between the runs, and steady-state loop metrics; sorted by study, then by those fields."""
    entries = scan_runs(root, stale_after=stale_after)
    differences = spec_differences([entry.spec for entry in entries])
    listings = []
    for entry, differing in zip(entries, differences):
        parameters = {name: value for name, value in differing.items() if name not in DESCRIPTIVE_SPEC_FIELDS}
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
                requested_underpressure=_number(entry.spec.get("loading", {}).get("underpressure"))
                if isinstance(entry.spec.get("loading"), dict)
                else math.nan,
                simulated_time=_number(entry.status.get("simulated_time")),
            )
        )
    return sorted(listings, key=_listing_order)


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


def provenance(dataset: xr.Dataset) -> dict[str, Any]:
    """The :data:`~vppsim.store.dataset.PROVENANCE_ATTRIBUTES` present in a run dataset, as JSON-safe Python
    values."""
    values = {}
    for name in PROVENANCE_ATTRIBUTES:
        if name in dataset.attrs:
            value = dataset.attrs[name]
            values[name] = value.item() if hasattr(value, "item") else value
    return values


#: Metric columns of :func:`format_run_table`: metric -> (heading, display scale from SI, number format).
TABLE_METRICS: dict[str, tuple[str, float, str]] = {
    "cycles": ("cycles", 1.0, "{:.0f}"),
    "dissipated_energy": ("E_d [mJ]", 1e3, "{:.4g}"),
    "peak_force": ("F_peak [N]", 1.0, "{:.4g}"),
    "secant_stiffness": ("k_sec [kN/m]", 1e-3, "{:.4g}"),
    "loss_factor": ("eta [-]", 1.0, "{:.3g}"),
}
#: Differing parameters shown as columns; the rest are counted below the table (all are in ``vppsim ls --json``).
MAXIMUM_PARAMETER_COLUMNS = 5
MAXIMUM_CELL_WIDTH = 24
RUN_ID_WIDTH = 8  # a prefix this long is unique among any realistic number of runs and fits a terminal
UNDERPRESSURE_FIELD = "loading.underpressure"
MISSING = "-"


def _cell(value: Any) -> str:
    """A parameter value for the table: numbers with :g, None as '-', long text cut with an ellipsis."""
    if value is None:
        return MISSING
    if isinstance(value, float):
        text = f"{value:g}"
    else:
        text = str(value)
    return text if len(text) <= MAXIMUM_CELL_WIDTH else text[: MAXIMUM_CELL_WIDTH - 3] + "..."


def _metric_cell(metrics: dict[str, float], name: str) -> str:
    heading, scale, number_format = TABLE_METRICS[name]
    value = metrics.get(name, math.nan)
    return number_format.format(value * scale) if math.isfinite(value) else MISSING


def _state_note(listing: RunListing) -> str:
    """The note column: what happened to runs that are not done, else why metrics are missing."""
    progress = f"t = {listing.simulated_time:.4g} s simulated" if math.isfinite(listing.simulated_time) else ""
    if listing.state is RunState.STALE:
        where = f" at {progress}" if progress else ""
        return f"killed or hung{where}; run it again to replace the partial run.nc"
    if listing.state is RunState.RUNNING:
        return f"running{', ' + progress if progress else ''}"
    return listing.note


def format_run_table(listings: list[RunListing]) -> str:
    """The runs of :func:`list_runs` as an aligned text table for ``vppsim ls``.

    Columns: state, study, run id (first 8 hex digits), requested underpressure [kPa], the spec fields that differ
    between the runs (up to :data:`MAXIMUM_PARAMETER_COLUMNS`), cycles and steady-state metrics in display units
    (E_d mJ, F_peak N, k_sec kN/m, eta), wall time [s] and a note (progress of running or killed runs, failures,
    why metrics are missing). '-' marks a value that does not exist. Ends with a newline.
    """
    if not listings:
        return "no runs found\n"
    differing = sorted(
        {name for listing in listings for name in listing.parameters if name != UNDERPRESSURE_FIELD}
    )
    shown_parameters = differing[:MAXIMUM_PARAMETER_COLUMNS]
    headings = ["state", "study", "run", "p [kPa]", *shown_parameters, *(h for h, _, _ in TABLE_METRICS.values()),
                "wall [s]", "note"]
    rows = []
    for listing in listings:
        pressure = listing.requested_underpressure
        rows.append(
            [
                listing.state.value,
                listing.study_name,
                listing.identifier[:RUN_ID_WIDTH],
                f"{pressure * 1e-3:g}" if math.isfinite(pressure) else MISSING,
                *(_cell(listing.parameters.get(name)) for name in shown_parameters),
                *(_metric_cell(listing.metrics, name) for name in TABLE_METRICS),
                f"{listing.wall_time:.0f}" if math.isfinite(listing.wall_time) else MISSING,
                _state_note(listing),
            ]
        )
    widths = [max(len(row[column]) for row in [headings, *rows]) for column in range(len(headings))]
    numeric_columns = set(range(3, len(headings) - 1))

    def line(cells: list[str]) -> str:
        # Numbers right-aligned so their magnitudes line up; text left-aligned; the note is not padded.
        padded = [
            cell.rjust(width) if column in numeric_columns else cell.ljust(width)
            for column, (cell, width) in enumerate(zip(cells[:-1], widths[:-1]))
        ]
        return "  ".join([*padded, cells[-1]]).rstrip()

    lines = [line(headings), line(["-" * width for width in widths]), *(line(row) for row in rows)]
    hidden = differing[MAXIMUM_PARAMETER_COLUMNS:]
    if hidden:
        lines.append(f"{len(hidden)} more differing field(s) not shown: {', '.join(hidden)} (see vppsim ls --json)")
    counts = {state: sum(listing.state is state for listing in listings) for state in RunState}
    lines.append(
        f"{len(listings)} run(s): " + ", ".join(f"{count} {state.value}" for state, count in counts.items() if count)
    )
    return "\n".join(lines) + "\n"

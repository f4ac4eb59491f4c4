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
LISTED_METRICS: tuple[str, ...] = (
    "dissipated_energy",
    "secant_stiffness",
    "loss_factor",
    "peak_force",
    "damping_share",
    "foil_elastic_share",
    "quasi_static_indicator",
)

#: Spec fields that name or describe a study rather than parametrise it: never listed as differing parameters.
DESCRIPTIVE_SPEC_FIELDS: frozenset[str] = frozenset({"name", "description"})


@dataclasses.dataclass
class RunListing:
    """One row of ``vppsim ls``.

    ``parameters``: the dotted spec fields that differ between the listed runs (name and description excluded);
    ``metrics``: steady-state means of :data:`LISTED_METRICS` (SI) plus ``underpressure`` [Pa] and ``cycles``,
    empty when run.nc is missing or holds no full cycle; ``note``: why metrics are missing, or the failure;
    ``requested_underpressure``: loading.underpressure of the spec [Pa] (NaN when absent); ``simulated_time``:
    how far the run got [s] by its last status update (NaN when unknown); ``warnings``: the lines of run.nc's
    ``warnings`` attribute.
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
    warnings: tuple[str, ...] = ()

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
            "warnings": list(self.warnings),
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


def run_warnings(dataset: xr.Dataset) -> list[str]:
    """The lines of a run dataset's ``warnings`` attribute (what the run warned of: the scene's choices, the
    stages, :func:`~vppsim.analysis.loops.quasi_static_warnings`); [] when it has none."""
    return [line for line in str(dataset.attrs.get("warnings", "")).splitlines() if line.strip()]


def _run_metrics(entry: RunEntry) -> tuple[dict[str, float], bool, float, str, list[str]]:
    """(metrics, completed, wall time, note, warnings) of the run.nc of one run directory."""
    try:
        dataset = read_run(entry.run_path)
    except FileNotFoundError:
        return {}, False, math.nan, "no run.nc yet", []
    except (OSError, ValueError) as error:
        return {}, False, math.nan, f"run.nc unreadable: {error}", []
    completed = int(dataset.attrs.get("completed", 0)) == 1
    wall_time = float(dataset.attrs.get("wall_time", math.nan))
    note = str(dataset.attrs.get("failure", ""))
    warnings = run_warnings(dataset)
    try:
        metrics = run_cycle_metrics(dataset)
    except LoopDataError as error:
        return {"underpressure": drive_underpressure(dataset)}, completed, wall_time, note or str(error), warnings
    statistics = steady_state_statistics(metrics)
    values = {name: statistics[name]["mean"] for name in LISTED_METRICS}
    values["underpressure"] = drive_underpressure(dataset)
    values["cycles"] = float(metrics.sizes["cycle"])
    return values, completed, wall_time, note, warnings


def list_runs(root: Path | str, *, stale_after: float = DEFAULT_STALE_AFTER) -> list[RunListing]:
    """Every run at or below ``root`` (results root, study directory or run directory): state, the spec fields
    that differ between the runs, and steady-state loop metrics; sorted by study, then by those fields."""
    entries = scan_runs(root, stale_after=stale_after)
    differences = spec_differences([entry.spec for entry in entries])
    listings = []
    for entry, differing in zip(entries, differences):
        parameters = {name: value for name, value in differing.items() if name not in DESCRIPTIVE_SPEC_FIELDS}
        metrics, completed, wall_time, note, warnings = _run_metrics(entry)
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
                warnings=tuple(warnings),
            )
        )
    return sorted(listings, key=_listing_order)


def metrics_for_file(path: Path | str, *, frequency: float | None = None) -> dict[str, Any]:
    """:func:`~vppsim.analysis.loops.summary` of a run.nc, a run directory, or a measured-loop CSV file.

    A run's metrics are those its run.nc stores (computed only where it stores none, or for another
    ``frequency``: see :func:`~vppsim.analysis.loops.run_cycle_metrics`). For runs the summary also carries
    ``provenance`` (backend, versions, spec hash, time step, threads, wall time, completed), ``underpressure``
    [Pa] and ``warnings`` (the lines of run.nc's ``warnings`` attribute). Raises
    :class:`~vppsim.analysis.loops.LoopDataError` (or its subclass MeasuredLoopError for CSV files)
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
    result["warnings"] = run_warnings(dataset)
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


#: Per-cycle columns of :func:`format_metrics`: metric -> (heading, second heading line, display scale from SI,
#: number format).
PER_CYCLE_COLUMNS: dict[str, tuple[str, str, float, str]] = {
    "dissipated_energy": ("E_d", "[mJ]", 1e3, "{:.4g}"),
    "loop_area": ("loop area", "[mJ]", 1e3, "{:.4g}"),
    "cycle_friction_dissipation": ("friction", "[mJ]", 1e3, "{:.4g}"),
    "cycle_damping_dissipation": ("damping", "[mJ]", 1e3, "{:.4g}"),
    "damping_share": ("damping", "share [%]", 100.0, "{:.3g}"),
    "foil_elastic_share": ("foil share", "at peak [%]", 100.0, "{:.3g}"),
    "quasi_static_indicator": ("quasi-static", "indicator", 1.0, "{:.3g}"),
    "peak_force": ("F_peak", "[N]", 1.0, "{:.4g}"),
}
_MISSING = "-"


def _cycle_states(result: dict[str, Any]) -> list[str]:
    """Per cycle of a :func:`~vppsim.analysis.loops.summary`: 'ramp' (inside the drive's amplitude ramp),
    'steady' (a steady cycle, or one standing in for the steady state), else 'transient'."""
    steady, ramp = set(result["steady_cycles"]), set(result["drive_ramp_cycles"])
    return [
        "ramp" if number in ramp else ("steady" if number in steady else "transient")
        for number in range(1, result["cycles"] + 1)
    ]


def format_metrics(result: dict[str, Any]) -> str:
    """The text of ``vppsim metrics FILE``: the steady means ± standard deviations of the loop metrics, a table
    of the per-cycle metrics (:data:`PER_CYCLE_COLUMNS`: E_d, loop area, friction and damping dissipation, the
    damping share, the foil's elastic share at peak, the quasi-static indicator, the peak force), the run's
    warnings and its provenance. ``result``: :func:`metrics_for_file`'s summary."""
    reached = "steady state reached" if result["steady_state_reached"] else "no steady state: the last cycles stand in"
    ramp = ", ".join(map(str, result["drive_ramp_cycles"])) or "none"
    lines = [
        f"source: {result['source']}",
        f"{result['cycles']} cycles; in the drive's ramp: {ramp}; steady cycles "
        f"{', '.join(map(str, result['steady_cycles'])) or 'none'} ({reached})",
    ]
    if result.get("underpressure") is not None:
        lines.append(f"underpressure: {result['underpressure']:.6g} Pa")
    lines.append("steady means ± std:")
    for name, entry in result["steady"].items():
        if entry["mean"] is not None:
            lines.append(f"    {name:<32} {entry['mean']:.4g} ± {entry['std'] or 0.0:.2g} {entry['units']}")
    headings = [("cycle", ""), ("state", ""), *((first, second) for first, second, _, _ in PER_CYCLE_COLUMNS.values())]
    rows = []
    for index, state in enumerate(_cycle_states(result)):
        cells = [str(index + 1), state]
        for name, (_, _, scale, number_format) in PER_CYCLE_COLUMNS.items():
            value = result["per_cycle"][name][index]
            cells.append(_MISSING if value is None else number_format.format(value * scale))
        rows.append(cells)
    table = [[first for first, _ in headings], [second for _, second in headings], *rows]
    widths = [max(len(text) for text in column) for column in zip(*table)]
    lines.append("per cycle:")
    lines += ["  " + "  ".join(text.rjust(width) for text, width in zip(cells, widths)).rstrip() for cells in table]
    if result.get("warnings"):
        lines.append("warnings:")
        lines += [f"  - {warning}" for warning in result["warnings"]]
    if result.get("provenance"):
        lines.append("provenance: " + ", ".join(f"{name} {value}" for name, value in result["provenance"].items()))
    return "\n".join(lines)

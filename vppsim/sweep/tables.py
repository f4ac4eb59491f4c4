"""Rich tables of a sweep (its plan or its summary), of ``vppsim status`` and of ``vppsim ls``."""

from __future__ import annotations

import json
import math
from typing import Any

from rich import box
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from vppsim.analysis.catalog import RunListing
from vppsim.store.runs import RunState
from vppsim.sweep.driver import RowOutcome, SweepSummary
from vppsim.sweep.plan import PointState
from vppsim.sweep.status import RunStatus, state_counts

_STATE_STYLES = {
    PointState.DONE: "green",
    PointState.MISSING: "cyan",
    PointState.FAILED: "red",
    PointState.STALE: "yellow",
    PointState.RUNNING: "blue",
    RunState.DONE: "green",
    RunState.FAILED: "red",
    RunState.STALE: "yellow",
    RunState.RUNNING: "blue",
}

_OUTCOME_STYLES = {
    RowOutcome.REUSED: "green",
    RowOutcome.RAN: "green",
    RowOutcome.FAILED: "bold red",
    RowOutcome.RUNNING_ELSEWHERE: "blue",
    RowOutcome.TO_RUN: "cyan",
}


def _value_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return value if isinstance(value, str) else json.dumps(value)


def _seconds(value: float) -> str:
    return "" if math.isnan(value) else f"{value:.1f}"


def sweep_table(summary: SweepSummary) -> Table:
    """One row per point: its index, swept values, run-id, state before the sweep and, after a real sweep,
    the outcome, attempts, wall time [s] and note."""
    plan = summary.plan
    title = f"sweep of {plan.study_path} ({plan.combine}, {len(plan.points)} runs) in {plan.results_root}"
    table = Table(title=title, title_justify="left")
    table.add_column("#", justify="right")
    for field in plan.fields:
        table.add_column(escape(field), justify="right")
    table.add_column("run-id", no_wrap=True, min_width=16)
    table.add_column("state", no_wrap=True)
    table.add_column("outcome", no_wrap=True)
    if not summary.dry_run:
        table.add_column("tries", justify="right")
        table.add_column(escape("wall [s]"), justify="right")
        table.add_column("note", overflow="fold")
    for row in summary.rows:
        state = row.state_before
        cells = [
            str(row.point.index),
            *(escape(_value_text(value)) for _, value in row.point.values),
            row.point.run_id,
            f"[{_STATE_STYLES[state]}]{state.value}[/]",
            f"[{_OUTCOME_STYLES[row.outcome]}]{row.outcome.value}[/]",
        ]
        if not summary.dry_run:
            cells += [str(row.attempts or ""), _seconds(row.wall_time), escape(row.note)]
        table.add_row(*cells)
    return table


def sweep_totals(summary: SweepSummary) -> str:
    """One line: how many runs ran, were reused, failed, were left to another process; the wall time."""
    parts = [f"{summary.count(outcome)} {outcome.value}" for outcome in RowOutcome if summary.count(outcome)]
    if summary.dry_run:
        return f"dry run: {', '.join(parts)}"
    return f"{', '.join(parts)} in {summary.wall_time:.1f} s on {summary.executor}"


def status_table(statuses: list[RunStatus]) -> Table:
    """One row per run directory: study, run-id, state, the differing spec fields, progress, update, failure."""
    parameter_names = sorted({name for status in statuses for name in status.parameters})
    table = Table()
    table.add_column("study")
    table.add_column("run-id", no_wrap=True, min_width=16)
    table.add_column("state", no_wrap=True)
    for name in parameter_names:
        table.add_column(escape(name), justify="right")
    table.add_column("samples", justify="right")
    table.add_column(escape("sim. time [s]"), justify="right")
    table.add_column("updated")
    table.add_column("failure", overflow="fold")
    for status in statuses:
        table.add_row(
            escape(status.study_name),
            status.identifier,
            f"[{_STATE_STYLES[status.state]}]{status.state.value}[/]",
            *(escape(_value_text(status.parameters.get(name))) for name in parameter_names),
            "" if status.samples is None else str(status.samples),
            "" if status.simulated_time is None else f"{status.simulated_time:.4g}",
            status.updated,
            escape(status.failure),
        )
    return table


def status_totals(statuses: list[RunStatus]) -> str:
    """One line: the number of runs in each state."""
    counts = state_counts(statuses)
    return f"{len(statuses)} runs: " + ", ".join(f"{count} {state.value}" for state, count in counts.items())


#: Metric columns of :func:`run_table`: metric -> (heading, display scale from SI, number format).
#: Units go on a second heading line, so the table fits a terminal of 80 columns when the notes are short.
RUN_TABLE_METRICS: dict[str, tuple[str, float, str]] = {
    "cycles": ("cycles", 1.0, "{:.0f}"),
    "dissipated_energy": ("E_d\n[mJ]", 1e3, "{:.4g}"),
    "peak_force": ("F_peak\n[N]", 1.0, "{:.4g}"),
    "secant_stiffness": ("k_sec\n[kN/m]", 1e-3, "{:.4g}"),
    "loss_factor": ("eta\n[-]", 1.0, "{:.3g}"),
}
#: Differing parameters shown as columns; the rest are named below the table (all are in ``vppsim ls --json``).
MAXIMUM_PARAMETER_COLUMNS = 5
MAXIMUM_CELL_WIDTH = 24
RUN_ID_WIDTH = 8  # a prefix this long is unique among any realistic number of runs and fits a terminal
UNDERPRESSURE_FIELD = "loading.underpressure"
MISSING = "-"


def _parameter_cell(value: Any) -> str:
    """A parameter value for the ls table: numbers with :g, None as '-', long text cut with an ellipsis."""
    if value is None:
        return MISSING
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return text if len(text) <= MAXIMUM_CELL_WIDTH else text[: MAXIMUM_CELL_WIDTH - 3] + "..."


def _metric_cell(metrics: dict[str, float], name: str) -> str:
    _, scale, number_format = RUN_TABLE_METRICS[name]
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


def _differing_fields(listings: list[RunListing]) -> list[str]:
    return sorted({name for listing in listings for name in listing.parameters if name != UNDERPRESSURE_FIELD})


def run_table(listings: list[RunListing]) -> Table:
    """The runs of :func:`~vppsim.analysis.catalog.list_runs` as the ``vppsim ls`` table, one row per run.

    Columns: state, study, run id (first 8 hex digits), requested underpressure [kPa], the spec fields that differ
    between the runs (up to :data:`MAXIMUM_PARAMETER_COLUMNS`), cycles and steady-state metrics in display units
    (E_d mJ, F_peak N, k_sec kN/m, eta), wall time [s] and a note (progress of running or killed runs, failures,
    why metrics are missing). '-' marks a value that does not exist; numbers are right-aligned. Only the note
    and parameter columns may wrap; every other cell is kept whole (rich would cut it at the console's width).
    Drawn without vertical rules, so a listing of many columns still fits a terminal.
    """
    shown_parameters = _differing_fields(listings)[:MAXIMUM_PARAMETER_COLUMNS]
    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False, collapse_padding=True)
    table.add_column("state", no_wrap=True)
    table.add_column("study", no_wrap=True)
    table.add_column("run", no_wrap=True)
    table.add_column(Text("p\n[kPa]"), justify="right", no_wrap=True)
    for name in shown_parameters:
        table.add_column(Text(name), justify="right")
    for heading, _, _ in RUN_TABLE_METRICS.values():
        table.add_column(Text(heading), justify="right", no_wrap=True)
    table.add_column(Text("wall\n[s]"), justify="right", no_wrap=True)
    table.add_column("note", overflow="fold")
    for listing in listings:
        pressure = listing.requested_underpressure
        cells = [
            listing.study_name,
            listing.identifier[:RUN_ID_WIDTH],
            f"{pressure * 1e-3:g}" if math.isfinite(pressure) else MISSING,
            *(_parameter_cell(listing.parameters.get(name)) for name in shown_parameters),
            *(_metric_cell(listing.metrics, name) for name in RUN_TABLE_METRICS),
            f"{listing.wall_time:.0f}" if math.isfinite(listing.wall_time) else MISSING,
            _state_note(listing),
        ]
        table.add_row(Text(listing.state.value, style=_STATE_STYLES[listing.state]), *map(Text, cells))
    return table


def run_totals(listings: list[RunListing]) -> str:
    """The lines below the ``vppsim ls`` table: the differing fields that got no column (if any), then the number
    of runs in each state that occurs."""
    lines = []
    hidden = _differing_fields(listings)[MAXIMUM_PARAMETER_COLUMNS:]
    if hidden:
        lines.append(f"{len(hidden)} more differing field(s) not shown: {', '.join(hidden)} (see vppsim ls --json)")
    counts = {state: sum(listing.state is state for listing in listings) for state in RunState}
    lines.append(
        f"{len(listings)} run(s): " + ", ".join(f"{count} {state.value}" for state, count in counts.items() if count)
    )
    return "\n".join(lines)

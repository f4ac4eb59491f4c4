"""Rich tables of a sweep (its plan or its summary) and of ``vppsim status``."""

from __future__ import annotations

import json
import math
from typing import Any

from rich.table import Table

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
        table.add_column(field, justify="right")
    table.add_column("run-id", no_wrap=True, min_width=16)
    table.add_column("state", no_wrap=True)
    table.add_column("outcome", no_wrap=True)
    if not summary.dry_run:
        table.add_column("tries", justify="right")
        table.add_column("wall [s]", justify="right")
        table.add_column("note", overflow="fold")
    for row in summary.rows:
        state = row.state_before
        cells = [
            str(row.point.index),
            *(_value_text(value) for _, value in row.point.values),
            row.point.run_id,
            f"[{_STATE_STYLES[state]}]{state.value}[/]",
            f"[{_OUTCOME_STYLES[row.outcome]}]{row.outcome.value}[/]",
        ]
        if not summary.dry_run:
            cells += [str(row.attempts or ""), _seconds(row.wall_time), row.note]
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
        table.add_column(name, justify="right")
    table.add_column("samples", justify="right")
    table.add_column("sim. time [s]", justify="right")
    table.add_column("updated")
    table.add_column("failure", overflow="fold")
    for status in statuses:
        table.add_row(
            status.study_name,
            status.identifier,
            f"[{_STATE_STYLES[status.state]}]{status.state.value}[/]",
            *(_value_text(status.parameters.get(name)) for name in parameter_names),
            "" if status.samples is None else str(status.samples),
            "" if status.simulated_time is None else f"{status.simulated_time:.4g}",
            status.updated,
            status.failure,
        )
    return table


def status_totals(statuses: list[RunStatus]) -> str:
    """One line: the number of runs in each state."""
    counts = state_counts(statuses)
    return f"{len(statuses)} runs: " + ", ".join(f"{count} {state.value}" for state, count in counts.items())

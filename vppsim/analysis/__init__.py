"""vppsim.analysis: loop metrics of runs and measured loops (pure functions; no plotting, no numba)."""

from vppsim.analysis.catalog import RunListing, list_runs, metrics_for_file, provenance
from vppsim.analysis.loops import (
    CYCLE_VARIABLES,
    LoopDataError,
    MeasuredLoopError,
    add_cycle_metrics,
    cycle_boundaries,
    cycle_metrics,
    cycle_metrics_from_arrays,
    drive_underpressure,
    loop_area,
    metrics_from_csv,
    run_cycle_metrics,
    steady_state_start,
    steady_state_statistics,
    stored_cycle_metrics,
    summary,
    upward_zero_crossings,
)

__all__ = [
    "CYCLE_VARIABLES",
    "LoopDataError",
    "MeasuredLoopError",
    "RunListing",
    "add_cycle_metrics",
    "cycle_boundaries",
    "cycle_metrics",
    "cycle_metrics_from_arrays",
    "drive_underpressure",
    "list_runs",
    "loop_area",
    "metrics_for_file",
    "metrics_from_csv",
    "provenance",
    "run_cycle_metrics",
    "steady_state_start",
    "steady_state_statistics",
    "stored_cycle_metrics",
    "summary",
    "upward_zero_crossings",
]

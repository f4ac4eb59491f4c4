"""vppsim.sweep: families of runs over swept spec fields, on local processes or a Dask cluster; run status.

Library entry points: :func:`run_sweep` (plan, run what is missing, summarise), :func:`plan_sweep` (the points
and their run-ids, nothing run), :func:`runs_status` (``vppsim status``). The Typer commands are in
:mod:`vppsim.sweep.commands`.
"""

from vppsim.sweep.axes import AxisItem, AxisSyntaxError, parse_axis_item
from vppsim.sweep.driver import SWEEP_FAILED_EXIT_CODE, RowOutcome, SweepRow, SweepSummary, run_sweep
from vppsim.sweep.plan import PointState, SweepPlan, SweepPlanError, SweepPoint, plan_sweep
from vppsim.sweep.status import RunStatus, runs_status, state_counts

__all__ = [
    "SWEEP_FAILED_EXIT_CODE",
    "AxisItem",
    "AxisSyntaxError",
    "PointState",
    "RowOutcome",
    "RunStatus",
    "SweepPlan",
    "SweepPlanError",
    "SweepPoint",
    "SweepRow",
    "SweepSummary",
    "parse_axis_item",
    "plan_sweep",
    "run_sweep",
    "runs_status",
    "state_counts",
]

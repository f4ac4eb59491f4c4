"""``run_sweep``: plan a sweep, run what is not done yet on an executor, and sum it up.

Content addressing makes a sweep resumable: every point is a run-id (:func:`vppsim.pipeline.run_identifier`),
a point whose run is finished is reused, one whose run is live in another process is left to it, and
everything else (missing, failed, stale: killed or hung) is run. Rerunning a sweep after a crash, a kill or a
failure therefore runs only what is unfinished.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import math
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from vppsim.errors import UserError, UserWarningMessage
from vppsim.spec.study import SweepAxis
from vppsim.sweep.axes import AxisItem
from vppsim.sweep.executors import DaskExecutor, LocalProcessExecutor, TaskOutcome, default_workers
from vppsim.sweep.plan import Combine, PointState, SweepPlan, SweepPoint, plan_sweep
from vppsim.sweep.tasks import PointRequest, PointResult, run_point

SWEEP_FAILED_EXIT_CODE = 3
"""Exit code of ``vppsim sweep`` when at least one run failed (2 stays for user errors)."""

ExecutorName = Literal["local", "dask", "dask-local"]


class RowOutcome(str, enum.Enum):
    """What the sweep did with one point."""

    REUSED = "reused"
    RAN = "ran"
    FAILED = "failed"
    RUNNING_ELSEWHERE = "running elsewhere"
    TO_RUN = "to run"


@dataclasses.dataclass
class SweepRow:
    """One point of a finished (or dry-run) sweep: its state before the sweep, what happened, where the run is,
    the attempts made, the worker's wall time [s] (NaN when not run) and a note (failure, or why skipped)."""

    point: SweepPoint
    state_before: PointState
    outcome: RowOutcome
    directory: Path
    attempts: int = 0
    wall_time: float = math.nan
    note: str = ""
    details: str = ""


@dataclasses.dataclass
class SweepSummary:
    """The result of :func:`run_sweep`: the plan, one row per point, the executor used and the wall time [s]."""

    plan: SweepPlan
    rows: list[SweepRow]
    executor: str
    dry_run: bool
    wall_time: float

    def count(self, outcome: RowOutcome) -> int:
        """Number of points with this outcome."""
        return sum(row.outcome is outcome for row in self.rows)

    @property
    def failed(self) -> list[SweepRow]:
        """The rows whose run failed (after its retries)."""
        return [row for row in self.rows if row.outcome is RowOutcome.FAILED]

    @property
    def exit_code(self) -> int:
        """:data:`SWEEP_FAILED_EXIT_CODE` when some run failed, else 0."""
        return SWEEP_FAILED_EXIT_CODE if self.failed else 0


def _planned_outcome(state: PointState, force: bool) -> RowOutcome:
    if force:
        return RowOutcome.TO_RUN
    if state is PointState.DONE:
        return RowOutcome.REUSED
    if state is PointState.RUNNING:
        return RowOutcome.RUNNING_ELSEWHERE
    return RowOutcome.TO_RUN


def _apply_outcome(row: SweepRow, outcome: TaskOutcome) -> None:
    row.attempts = outcome.attempts
    if not outcome.succeeded:
        row.outcome, row.note, row.details = RowOutcome.FAILED, outcome.error, outcome.details
        return
    result: PointResult = outcome.value
    row.directory = Path(result.directory)
    row.wall_time = result.wall_time
    if result.reused:
        row.outcome, row.note = RowOutcome.REUSED, "finished by another process meanwhile"
    elif result.completed:
        row.outcome = RowOutcome.RAN
    else:
        row.outcome, row.note = RowOutcome.FAILED, result.failure or "the engine stopped the run incomplete"


def _make_executor(
    executor: ExecutorName | None,
    workers: int | None,
    scheduler: str | None,
    scheduler_file: Path | str | None,
    pending_runs: int,
    cache_root: Path | str | None,
) -> LocalProcessExecutor | DaskExecutor:
    if executor is None:
        executor = "dask" if scheduler or scheduler_file else "local"
    if executor == "local":
        return LocalProcessExecutor(workers or default_workers(pending_runs), cache_root=cache_root)
    if executor == "dask-local":
        return DaskExecutor.local_cluster(workers or default_workers(pending_runs), cache_root=cache_root)
    if executor == "dask":
        if not scheduler and not scheduler_file:
            raise UserError(
                "a sweep on an existing Dask cluster needs its scheduler: pass --scheduler tcp://HOST:PORT or "
                "--scheduler-file FILE, or use --cluster local for a cluster on this machine."
            )
        return DaskExecutor.connect(scheduler, scheduler_file, cache_root=cache_root)
    raise UserError(f"unknown sweep executor '{executor}'. Use 'local', 'dask' or 'dask-local'.")


def _warn_thread_oversubscription(points: list[SweepPoint], executor: LocalProcessExecutor | DaskExecutor) -> None:
    if not isinstance(executor, LocalProcessExecutor):
        return
    wanted = max((point.spec.numerics.threads for point in points), default=0)
    if wanted > executor.threads_per_worker:
        warnings.warn(
            UserWarningMessage(
                f"the study asks for numerics.threads = {wanted} per run, but {executor.workers} workers on this "
                f"machine leave {executor.threads_per_worker} thread(s) each: the runs will oversubscribe the "
                "cores. Use fewer --workers, or set numerics.threads: 0 (each worker's share)."
            ),
            stacklevel=3,
        )


def _progress_bar(console: Console | None) -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("runs"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console or Console(stderr=True),
    )


def run_sweep(
    spec_path: Path | str,
    axes: Sequence[str | SweepAxis | AxisItem] = (),
    *,
    executor: ExecutorName | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    scheduler_file: Path | str | None = None,
    retries: int = 0,
    results_root: Path | str = "results",
    dry_run: bool = False,
    force: bool = False,
    combine: Combine | None = None,
    backend_name: str | None = None,
    cache_root: Path | str | None = None,
    show_progress: bool = True,
    console: Console | None = None,
) -> SweepSummary:
    """Run the sweep of the study at ``spec_path`` and return its summary.

    ``axes``: ``FIELD=VALUES`` items or :class:`SweepAxis` (see :func:`vppsim.sweep.plan.plan_sweep`, which
    also explains ``combine`` and ``backend_name``). ``executor``: 'local' (processes on this machine, the
    default), 'dask' (an existing cluster: ``scheduler`` address or ``scheduler_file``; the default when one
    is given) or 'dask-local' (a LocalCluster of ``workers`` processes). ``workers``: local processes or
    LocalCluster workers (default: one per core, at most one per run). ``retries``: extra attempts of a run
    that raised or lost its worker. ``dry_run``: only list the points and their state. ``force``: rerun
    finished runs too. ``cache_root``: root of the per-worker Numba caches (:mod:`vppsim.sweep.workers`).
    """
    started = time.perf_counter()
    plan = plan_sweep(spec_path, axes, combine=combine, results_root=results_root, backend_name=backend_name)
    rows = []
    for point in plan.points:
        state = plan.state(point)
        rows.append(SweepRow(point, state, _planned_outcome(state, force), plan.directory(point)))
    to_run = [row for row in rows if row.outcome is RowOutcome.TO_RUN]
    if dry_run or not to_run:
        return SweepSummary(plan, rows, "none (dry run)" if dry_run else "none", dry_run, time.perf_counter() - started)
    requests = {row.point.run_id: PointRequest(row.point.spec, str(plan.results_root), force) for row in to_run}
    row_of: dict[str, SweepRow] = {row.point.run_id: row for row in to_run}
    with _make_executor(executor, workers, scheduler, scheduler_file, len(to_run), cache_root) as chosen:
        _warn_thread_oversubscription([row.point for row in to_run], chosen)
        description = chosen.describe()
        progress = _progress_bar(console)
        with progress if show_progress else contextlib.nullcontext():
            bar = progress.add_task(f"sweep {plan.points[0].spec.name}", total=len(to_run))

            def record(outcome: TaskOutcome) -> None:
                _apply_outcome(row_of[outcome.key], outcome)
                progress.advance(bar)

            chosen.run(run_point, requests, retries=retries, on_outcome=record)
    return SweepSummary(plan, rows, description, dry_run, time.perf_counter() - started)


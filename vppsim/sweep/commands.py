"""Typer commands ``vppsim sweep`` and ``vppsim status``; the CLI registers them with
``app.command("sweep")(sweep)`` and ``app.command("status")(status)``.

Both are thin: they parse options, call :func:`vppsim.sweep.driver.run_sweep` or
:func:`vppsim.sweep.status.runs_status`, and print rich tables. User errors propagate as
:class:`~vppsim.errors.UserError` (exit code 2 in the CLI); a sweep with failed runs exits with
:data:`~vppsim.sweep.driver.SWEEP_FAILED_EXIT_CODE` (3) after its summary.
"""

from __future__ import annotations

import enum
import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from vppsim.errors import UserError
from vppsim.store.runs import DEFAULT_STALE_AFTER

DETAIL_LINES = 12
"""Lines of a failed run's traceback shown after the summary (the last ones, where the error is)."""


class CombineChoice(str, enum.Enum):
    """How the axes combine: every combination, or value by value."""

    grid = "grid"
    zip = "zip"


class ClusterChoice(str, enum.Enum):
    """Clusters ``--cluster`` can start."""

    local = "local"


def sweep(
    study: Annotated[Path, typer.Argument(help="Study file (YAML), e.g. studies/sweep_underpressure.yaml.")],
    items: Annotated[
        list[str] | None,
        typer.Argument(
            help=(
                "FIELD=VALUES items. Several values make an axis: loading.underpressure=10e3,30e3,50e3, "
                "=[10e3, 30e3], =linspace(10e3,90e3,5) or =range(1,4); axes given here replace the study's "
                "sweep: block. One value overrides that field in every run (excitation.cycles=2)."
            ),
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers", "-w", min=1, help="Worker processes (local, or --cluster local). Default: one per core.",
            show_default=False,
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Run on this existing Dask cluster: tcp://HOST:PORT.", show_default=False),
    ] = None,
    scheduler_file: Annotated[
        Path | None,
        typer.Option("--scheduler-file", help="Run on the Dask cluster of this scheduler file.", show_default=False),
    ] = None,
    cluster: Annotated[
        ClusterChoice | None,
        typer.Option("--cluster", help="Start a Dask cluster: 'local' = a LocalCluster on this machine.",
                     show_default=False),
    ] = None,
    combine: Annotated[
        CombineChoice | None,
        typer.Option("--combine", help="grid: every combination; zip: the i-th values together. Default: the "
                     "study's sweep block, else grid.", show_default=False),
    ] = None,
    retries: Annotated[
        int, typer.Option("--retries", min=0, help="Extra attempts of a run that raised or lost its worker.")
    ] = 0,
    out: Annotated[Path, typer.Option("--out", help="Results root; the runs go to OUT/<study>/<run-id>/.")] = Path(
        "results"
    ),
    backend: Annotated[
        str | None, typer.Option("--backend", help="Engine backend of every run (default: the study's).",
                                 show_default=False)
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="List the runs (values, run-id, done/missing/failed/stale); run none.")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Run finished runs again too.")] = False,
) -> None:
    """Run a family of studies that differ in a few fields, side by side; resumable and fault-tolerant.

    Every run is content-addressed (its run-id), so running the same sweep again only runs what is missing,
    failed or stale; finished runs are reused. Runs go to local worker processes, or to a Dask cluster with
    --scheduler, --scheduler-file or --cluster local. Exit code 3 when some runs failed.
    """
    from vppsim.sweep.driver import run_sweep
    from vppsim.sweep.tables import sweep_table, sweep_totals

    if cluster is not None and (scheduler or scheduler_file):
        raise UserError("--cluster local starts its own cluster; leave out --scheduler / --scheduler-file with it.")
    if scheduler and scheduler_file:
        raise UserError("give the Dask cluster once: either --scheduler or --scheduler-file, not both.")
    summary = run_sweep(
        study,
        items or (),
        executor="dask-local" if cluster is not None else None,
        workers=workers,
        scheduler=scheduler,
        scheduler_file=scheduler_file,
        retries=retries,
        results_root=out,
        dry_run=dry_run,
        force=force,
        combine=combine.value if combine is not None else None,
        backend_name=backend,
    )
    console = Console(soft_wrap=False)
    console.print(sweep_table(summary))
    console.print(sweep_totals(summary))
    if summary.failed:
        errors = Console(stderr=True)
        for row in summary.failed:
            errors.print(f"[bold red]run {row.point.run_id} ({row.point.label}) failed:[/] {row.note}")
            if row.details:
                errors.print("\n".join(row.details.rstrip().splitlines()[-DETAIL_LINES:]), markup=False)
        raise typer.Exit(summary.exit_code)


def status(
    directory: Annotated[
        Path, typer.Argument(help="Results root, study directory or run directory.")
    ] = Path("results"),
    stale_after: Annotated[
        float, typer.Option("--stale-after", min=0, help="Seconds without a heartbeat after which a run is stale.")
    ] = DEFAULT_STALE_AFTER,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON, one object per run.")] = False,
) -> None:
    """Show every run under DIRECTORY as done, running, failed or stale (a heartbeat tells dead from running)."""
    from vppsim.sweep.status import runs_status
    from vppsim.sweep.tables import status_table, status_totals

    statuses = runs_status(directory, stale_after=stale_after)
    if as_json:
        documents = [
            {
                "directory": str(entry.directory),
                "study_name": entry.study_name,
                "run_id": entry.identifier,
                "state": entry.state.value,
                "parameters": entry.parameters,
                "samples": entry.samples,
                "simulated_time": entry.simulated_time,
                "updated": entry.updated,
                "failure": entry.failure,
            }
            for entry in statuses
        ]
        typer.echo(json.dumps(documents, indent=2, default=str))
        return
    console = Console(soft_wrap=False)
    console.print(status_table(statuses))
    console.print(status_totals(statuses))

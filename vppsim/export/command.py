"""``vppsim export ...``: a Typer sub-app; the CLI registers it with ``app.add_typer(export_app, name="export")``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

export_app = typer.Typer(
    name="export",
    help="Export run data to other tools (VTK XML for ParaView).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


@export_app.callback()
def export_group() -> None:
    """Export run data to other tools (VTK XML for ParaView)."""
    # A callback keeps `export` a command group even while it has a single subcommand (Typer would flatten it).


@export_app.command("vtk")
def export_vtk_command(
    run: Annotated[
        Path, typer.Argument(help="Run directory (results/<study>/<run-id>), its run.nc or its snapshots.nc.")
    ],
    out: Annotated[
        Path | None, typer.Option("--out", help="Directory for the .vtp frames and the .pvd series [RUN/vtk].")
    ] = None,
) -> None:
    """Particle snapshots as one .vtp per frame plus a .pvd series; open the .pvd in ParaView.

    Needs a run made with output.snapshot_frames=N (N > 0).
    """
    from vppsim.export.vtk import export_vtk_series

    series, frames = export_vtk_series(run, out)
    typer.echo(f"wrote {frames} frame(s): {series}")

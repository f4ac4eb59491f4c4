"""Typer command ``vppsim accuracy``; the CLI registers it with ``app.command("accuracy")(accuracy)``.

Thin: parses options, calls :func:`vppsim.accuracy.study.accuracy_study`, prints the table (or JSON), writes
``accuracy-<axis>.csv`` and ``accuracy-<axis>.png`` (the cost frontier) into OUT/<study>/.
"""

from __future__ import annotations

import enum
import json
from pathlib import Path
from typing import Annotated

import typer

from vppsim.errors import UserError


class AxisChoice(str, enum.Enum):
    """Fidelity axes of an accuracy study."""

    dt = "dt"
    scaling = "scaling"
    resolution = "resolution"


def _parse_ladder(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise UserError(f"--ladder takes comma-separated numbers such as 0.8,0.4,0.2; got '{text}'.") from None


def accuracy(
    study: Annotated[Path, typer.Argument(help="Study file (YAML), e.g. studies/quick.yaml.", show_default=False)],
    overrides: Annotated[
        list[str] | None,
        typer.Argument(help="Overrides KEY.PATH=VALUE applied to every run (e.g. excitation.cycles=4).",
                       show_default=False),
    ] = None,
    axis: Annotated[
        AxisChoice, typer.Option("--axis", help="dt: time-step safety; scaling: mass/time scaling; resolution: r_kf.")
    ] = AxisChoice.dt,
    tolerance: Annotated[
        float, typer.Option("--tolerance", help="Largest relative error of E_d and peak force accepted.")
    ] = 0.02,
    ladder: Annotated[
        str | None,
        typer.Option("--ladder", help="Comma-separated values of the axis field (default: the axis's ladder).",
                     show_default=False),
    ] = None,
    field: Annotated[
        str | None,
        typer.Option("--field", help="Field the scaling axis varies: numerics.mass_scaling (default; both "
                     "classes), numerics.mass_scaling.granules, numerics.mass_scaling.foil, numerics.time_scaling "
                     "or excitation.frequency.", show_default=False),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the table as JSON.")] = False,
    out: Annotated[Path, typer.Option("--out", help="Results root; runs go to OUT/<study>/<run-id>/.")] = Path(
        "results"
    ),
    force: Annotated[bool, typer.Option("--force", help="Rerun rungs whose run is already finished.")] = False,
    noise_seeds: Annotated[
        int, typer.Option("--noise-seeds", min=0, help="Rerun the finest rung with this many other seeds to "
                          "measure the noise floor (seed-to-seed spread).")
    ] = 0,
) -> None:
    """Run a study on a ladder of fidelity; tabulate wall time and the error of E_d and peak force against the
    finest rung, plot the cost frontier and name the cheapest setting within the tolerance."""
    from vppsim.accuracy.plotting import plot_cost_frontier
    from vppsim.accuracy.study import accuracy_study
    from vppsim.spec.load import load_spec

    spec = load_spec(study, overrides or ())

    def announce(index: int, count: int, rung) -> None:
        typer.echo(f"[{index + 1}/{count}] {rung.label}", err=True)

    table = accuracy_study(
        spec, axis.value, _parse_ladder(ladder), tolerance, out, field=field, force=force, noise_seeds=noise_seeds,
        progress=announce,
    )
    stem = Path(out) / spec.name / f"accuracy-{axis.value}"
    csv_path = table.write_csv(stem.with_suffix(".csv"))
    png_path = plot_cost_frontier(table, stem.with_suffix(".png"))
    if as_json:
        document = table.as_json() | {"csv": str(csv_path), "plot": str(png_path)}
        typer.echo(json.dumps(document, indent=2))
        return
    typer.echo(table.format())
    typer.echo(f"table: {csv_path}\nplot: {png_path}")

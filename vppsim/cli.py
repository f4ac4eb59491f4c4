"""The ``vppsim`` command line: a thin Typer app over library functions.

Every command parses its arguments, calls one library function and prints the result. A :class:`UserError`
(a bad study, a missing file ...) is printed as a paragraph on stderr with exit code 2; a traceback is shown
only with ``vppsim --debug``. Warnings meant for users (:class:`UserWarningMessage`) print as
``warning: <paragraph>``.

To add a command: define a function decorated with ``@app.command()``, with a docstring (it becomes the help)
and ``Annotated`` arguments; keep the work in the library.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import click
import typer
from typer.core import TyperGroup

from vppsim.errors import UserError, UserWarningMessage

USER_ERROR_EXIT_CODE = 2


@dataclasses.dataclass
class CliState:
    """Global options, kept on the click context (``ctx.obj``)."""

    debug: bool = False


def _user_warning_printer(fallback: Callable[..., None]) -> Callable[..., None]:
    """A ``warnings.showwarning`` that prints user warnings as paragraphs and hands the rest to ``fallback``."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if isinstance(message, UserWarningMessage):
            typer.echo(f"warning: {message}", err=True)
        else:
            fallback(message, category, filename, lineno, file, line)

    return show


class _UserErrorGroup(TyperGroup):
    """Runs a command, turning user errors into a paragraph on stderr and exit code 2."""

    def invoke(self, ctx: click.Context) -> Any:
        previous_showwarning = warnings.showwarning
        warnings.showwarning = _user_warning_printer(previous_showwarning)
        try:
            return super().invoke(ctx)
        except UserError as error:
            state = ctx.obj if isinstance(ctx.obj, CliState) else CliState()
            if state.debug:
                traceback.print_exc(file=sys.stderr)
            typer.echo(f"error: {error}", err=True)
            ctx.exit(USER_ERROR_EXIT_CODE)
        finally:
            warnings.showwarning = previous_showwarning


app = typer.Typer(
    cls=_UserErrorGroup,
    name="vppsim",
    help="Simulate Vacuum Packed Particle (VPP) dampers with DEM (Chodkiewicz, Lengiewicz, Zalewski).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)

StudyArgument = Annotated[
    Path, typer.Argument(help="Study file (YAML), e.g. studies/quick.yaml.", show_default=False)
]
OverridesArgument = Annotated[
    list[str] | None,
    typer.Argument(
        help="Overrides KEY.PATH=VALUE applied on top of the file; VALUE is YAML (1e5, true, [1, 2], fill).",
        show_default=False,
    ),
]


@app.callback()
def _global_options(
    ctx: typer.Context,
    debug: Annotated[bool, typer.Option("--debug", help="Show full tracebacks for user errors too.")] = False,
) -> None:
    """Simulate Vacuum Packed Particle (VPP) dampers with DEM.

    A study is a YAML file (see studies/); any field can be overridden on the command line as
    KEY.PATH=VALUE, e.g. `vppsim show studies/quick.yaml loading.underpressure=0.03e6`.
    """
    ctx.obj = CliState(debug=debug)


@app.command()
def validate(study: StudyArgument, overrides: OverridesArgument = None) -> None:
    """Check a study file (plus overrides) and print a one-line summary, or what is wrong and where.

    Refuses everything `vppsim run` refuses before it starts: besides the file's fields and rules, the scene
    is built and the backend's checks applied (effects it lacks, the time step, whether it is installed).
    """
    from vppsim.preflight import preflight
    from vppsim.spec.load import load_spec, spec_hash
    from vppsim.spec.summary import summarize_spec

    spec = load_spec(study, overrides or ())
    preflight(spec)
    typer.echo(f"OK {study}: {summarize_spec(spec)}; spec hash {spec_hash(spec)}")


def _json_ready(value: Any) -> Any:
    """numpy scalars and other number-likes as plain Python numbers, for json.dumps."""
    return value.item() if hasattr(value, "item") else str(value)


@app.command()
def show(
    study: StudyArgument,
    overrides: OverridesArgument = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON: {study, spec_hash, derived}.")] = False,
) -> None:
    """Print the quantities derived from a study: lattice counts, particle counts, time step, cost estimate."""
    from vppsim.scene.build import derived_quantities
    from vppsim.spec.load import load_spec, spec_hash

    spec = load_spec(study, overrides or ())
    derived = derived_quantities(spec)
    if as_json:
        document = {"study": spec.name, "file": str(study), "spec_hash": spec_hash(spec), "derived": derived}
        typer.echo(json.dumps(document, indent=2, default=_json_ready))
        return
    typer.echo(f"{study}: study '{spec.name}', spec hash {spec_hash(spec)}")
    width = max(len(name) for name in derived)
    for name, value in derived.items():
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        typer.echo(f"  {name:<{width}}  {shown}")


@app.command()
def schema(
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the schema to this file instead of stdout.", show_default=False)
    ] = None,
) -> None:
    """Print (or write) the JSON Schema of study files, for editors and yaml-language-server."""
    from vppsim.spec.load import json_schema_text

    text = json_schema_text()
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.write_text(text, encoding="utf-8")
        typer.echo(f"wrote {out}", err=True)


RUN_FAILED_EXIT_CODE = 3


@app.command()
def run(
    study: StudyArgument,
    overrides: OverridesArgument = None,
    out: Annotated[Path, typer.Option("--out", help="Results root; the run goes to OUT/<study>/<run-id>/.")] = Path(
        "results"
    ),
    backend: Annotated[
        str | None, typer.Option("--backend", help="Backend to use instead of the study's backend.name.")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Run again even if this exact run is finished.")] = False,
    restart: Annotated[
        bool, typer.Option("--restart", help="Start a killed run from zero instead of resuming its checkpoint.")
    ] = False,
    report: Annotated[bool, typer.Option("--report/--no-report", help="Write the run's report next to it.")] = False,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar per stage.")] = True,
) -> None:
    """Run a study through all stages (fill, pressurise, oscillate) and store run.nc with its metrics.

    An identical request (same effective spec, backend and engine version) reuses the finished run; a killed
    run resumes from its last restart checkpoint (run.log says from where; --restart starts from zero); a run
    stopped by the runtime guard keeps its partial run.nc (marked incomplete) and exits with code 3.
    """
    from vppsim.pipeline import run_study
    from vppsim.progress import RichStageProgress
    from vppsim.spec.load import load_spec

    spec = load_spec(study, overrides or ())
    if progress:
        with RichStageProgress() as bar:
            outcome = run_study(
                spec, results_root=out, backend_name=backend, force=force, restart=restart, progress=bar
            )
    else:
        outcome = run_study(spec, results_root=out, backend_name=backend, force=force, restart=restart)
    state = "reused finished run" if outcome.reused else ("finished" if outcome.completed else "FAILED")
    if outcome.resumed_from:
        state += f" (resumed from {outcome.resumed_from})"
    typer.echo(f"{state}: {outcome.directory}")
    if not outcome.completed:
        typer.echo(f"error: {outcome.failure}", err=True)
        typer.echo("The partial result is kept in run.nc (completed = 0).", err=True)
        raise typer.Exit(RUN_FAILED_EXIT_CODE)
    _print_metrics(outcome.directory)
    if report:
        _report([outcome.directory], outcome.directory / "report")


def _print_metrics(run_directory: Path) -> None:
    from vppsim.analysis import metrics_for_file

    summary = metrics_for_file(run_directory)
    label = "steady cycles" if summary.get("steady_state_reached") else "last cycles (no steady state)"
    typer.echo(f"  {summary.get('cycles', 0)} cycles; {label} {summary.get('steady_cycles')}:")
    for name in ("dissipated_energy", "peak_force", "secant_stiffness", "loss_factor", "damping_share",
                 "foil_elastic_share", "quasi_static_indicator"):
        value = summary.get("steady", {}).get(name)
        if value and value["mean"] is not None:
            typer.echo(f"    {name:<22} {value['mean']:.4g} ± {value['std'] or 0.0:.2g} {value['units']}")
    for warning in summary.get("warnings", []):
        typer.echo(f"  warning: {warning}")


def _report(paths: list[Path], out: Path) -> Path:
    from vppsim.report import make_report

    html = make_report(paths, out)
    typer.echo(f"report: {html}")
    return html


@app.command()
def report(
    paths: Annotated[list[Path], typer.Argument(help="Run directories, run.nc files or directories holding runs.")],
    out: Annotated[Path, typer.Option("--out", help="Directory for the figures, metrics.csv and report.html.")] = Path(
        "results/report"
    ),
) -> None:
    """Hysteresis loops (like the paper's Fig. 9), energy per cycle, trends over underpressure, energy ledger."""
    _report(paths, out)


@app.command()
def metrics(
    path: Annotated[Path, typer.Argument(help="A run directory, run.nc, or a measured loop CSV (time, displacement, force).")],
    frequency: Annotated[
        float | None, typer.Option("--frequency", help="Drive frequency [Hz] (default: from the run or estimated).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
) -> None:
    """Loop metrics per cycle and at steady state: dissipated energy (the drive's work; the loop area beside it),
    friction and local-damping dissipation, damping share, the foil's elastic share at peak, quasi-static
    indicator, peak force, secant stiffness, loss factor; and the run's warnings."""
    from vppsim.analysis import metrics_for_file
    from vppsim.analysis.catalog import format_metrics

    summary = metrics_for_file(path, frequency=frequency)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
        return
    typer.echo(format_metrics(summary))


@app.command("ls")
def list_results(
    root: Annotated[Path, typer.Argument(help="Results directory to list.")] = Path("results"),
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """List runs with their status, the parameters that differ between them, and the loop metrics run.nc stores."""
    from rich.console import Console

    from vppsim.analysis import list_runs
    from vppsim.sweep.tables import run_table, run_totals

    listings = list_runs(root)
    if as_json:
        typer.echo(json.dumps([item.as_dict() for item in listings], indent=2, default=_json_ready))
        return
    if not listings:
        typer.echo("no runs found")
        return
    table = run_table(listings)
    console = Console(soft_wrap=False)
    widths = console.measure(table, options=console.options.update_width(10_000))
    # Never narrower than the table's minimum (rich would cut numbers and run ids with '…' to fit); into a file or
    # a pipe, the whole table on one line per run, not squeezed to the 80 columns rich assumes there.
    width = max(console.width, widths.minimum if console.is_terminal else widths.maximum)
    console = Console(soft_wrap=False, width=width)
    console.print(table)
    console.print(run_totals(listings), markup=False, highlight=False)
    for listing in listings:
        if listing.warnings:
            count = len(listing.warnings)
            console.print(f"run {listing.identifier[:8]}: {count} warning{'s' if count > 1 else ''} (vppsim metrics "
                          f"{listing.directory} lists them)", markup=False, highlight=False)


@app.command()
def backends() -> None:
    """List the simulation backends and whether each is usable on this machine."""
    from vppsim.engine.registry import backend_names, get_backend

    for name in backend_names():
        backend = get_backend(name, require_available=False)
        missing = backend.availability()
        typer.echo(f"{name:<8} {'available' if missing is None else 'unavailable: ' + missing}")
        typer.echo(f"         {backend.capabilities().notes}")


@app.command()
def bench(
    scenes: Annotated[str, typer.Option("--scenes", help="Comma-separated: column, quick, table1, table1-drive.")] = "column",
    threads: Annotated[str, typer.Option("--threads", help="Comma-separated thread counts.")] = "1,2",
    steps: Annotated[int, typer.Option("--steps", help="Timed steps per entry (column, table1, table1-drive).")] = 1000,
    repeats: Annotated[
        int, typer.Option("--repeats", min=1, help="Timed windows per column entry, taken in turn; the fastest counts.")
    ] = 3,
    backends: Annotated[str, typer.Option("--backends", help="Comma-separated: numba, yade.")] = "numba",
    as_json: Annotated[bool, typer.Option("--json", help="Print {results: [...], speedup}.")] = False,
) -> None:
    """Particle-steps per second of the engines on benchmark scenes, measured side by side in one run."""
    from vppsim.bench import run_benchmarks, speedup

    thread_counts = [int(t) for t in threads.split(",")]
    entries = [entry.as_dict() for entry in run_benchmarks(scenes.split(","), thread_counts, steps, repeats)]
    if "yade" in backends.split(","):
        from vppsim.engine.yade.bench import benchmark_yade

        for scene in scenes.split(","):
            for count in thread_counts:
                entries.append(benchmark_yade(scene, count, steps))
    numba_rates = [e for e in entries if e["backend"] == "numba" and e["note"].endswith("per granule")]
    yade_rates = [e for e in entries if e["backend"] == "yade"]
    document = {"results": entries, "speedup": None}
    from vppsim.bench import BenchEntry

    numba_entries = [BenchEntry(**e) for e in entries if e["backend"] == "numba"]
    document["speedup"] = speedup(numba_entries)
    document["speedup_by_scene"] = {scene: speedup(numba_entries, scene) for scene in scenes.split(",")}
    if numba_rates and yade_rates:
        document["numba_over_yade"] = {
            str(y["threads"]): next(
                (n["particle_steps_per_second"] for n in numba_rates if n["threads"] == y["threads"]), float("nan")
            )
            / y["particle_steps_per_second"]
            for y in yade_rates
        }
    if as_json:
        typer.echo(json.dumps(document, indent=2))
        return
    for e in entries:
        typer.echo(
            f"{e['scene']:<7} {e['backend']:<6} threads {e['threads']}  {e['particles']:>6} particles  "
            f"{e['particle_steps_per_second']:.3g} particle-steps/s  {e['note']}"
        )
    for scene, scene_speedup in document["speedup_by_scene"].items():
        if scene_speedup:
            typer.echo(f"{scene}: speed-up on {max(thread_counts)} threads: {scene_speedup:.2f}x")


def _register_commands() -> None:
    """Commands whose code lives with their stage of the flow (sweep, accuracy, export, fit)."""
    from vppsim.accuracy.command import accuracy
    from vppsim.export.command import export_app
    from vppsim.fit.commands import calibrate, sensitivity
    from vppsim.sweep.commands import status, sweep

    app.command("sweep")(sweep)
    app.command("status")(status)
    app.command("accuracy")(accuracy)
    app.command("calibrate")(calibrate)
    app.command("sensitivity")(sensitivity)
    app.add_typer(export_app, name="export")


_register_commands()


def main() -> None:
    """Console entry point of ``vppsim``."""
    app(prog_name="vppsim")

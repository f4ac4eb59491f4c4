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
    """Check a study file (plus overrides) and print a one-line summary, or what is wrong and where."""
    from vppsim.spec.load import load_spec, spec_hash
    from vppsim.spec.summary import summarize_spec

    spec = load_spec(study, overrides or ())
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


def main() -> None:
    """Console entry point of ``vppsim``."""
    app(prog_name="vppsim")

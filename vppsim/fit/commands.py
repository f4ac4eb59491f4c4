"""Typer commands ``vppsim calibrate`` and ``vppsim sensitivity``; the CLI registers them with
``app.command("calibrate")(calibrate)`` and ``app.command("sensitivity")(sensitivity)``.

Thin: they parse options, call :func:`vppsim.fit.calibrate.calibrate` or
:func:`vppsim.fit.sensitivity.morris_sensitivity`, and print the results; user errors propagate as
:class:`~vppsim.errors.UserError` (exit code 2 in the CLI).
"""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated

import typer

from vppsim.errors import UserError
from vppsim.sweep.commands import ClusterChoice


class SamplerChoice(str, enum.Enum):
    """Optuna samplers a calibration can use."""

    tpe = "tpe"
    cmaes = "cmaes"


class MethodChoice(str, enum.Enum):
    """Sensitivity methods."""

    morris = "morris"


ParamOption = Annotated[
    list[str],
    typer.Option(
        "--param", "-p",
        help="FIELD=LOW:HIGH[:log|:linear], once per parameter (log by default when HIGH/LOW >= 10).",
        show_default=False,
    ),
]
OverridesArgument = Annotated[
    list[str] | None,
    typer.Argument(help="Overrides KEY.PATH=VALUE applied to every run (e.g. excitation.cycles=3).",
                   show_default=False),
]
WorkersOption = Annotated[
    int | None,
    typer.Option("--workers", "-w", min=1, help="Worker processes (local, or --cluster local). Default: one per core.",
                 show_default=False),
]
ClusterOption = Annotated[
    ClusterChoice | None,
    typer.Option("--cluster", help="Start a Dask cluster: 'local' = a LocalCluster on this machine.",
                 show_default=False),
]
SchedulerOption = Annotated[
    str | None,
    typer.Option("--scheduler", help="Run on this existing Dask cluster: tcp://HOST:PORT.", show_default=False),
]
ResultsOption = Annotated[Path, typer.Option("--results", help="Run store: the runs go to RESULTS/<study>/<run-id>/.")]


def _executor(workers: int | None, cluster: ClusterChoice | None, scheduler: str | None):
    from vppsim.fit.runner import ExecutorChoice

    if cluster is not None and scheduler:
        raise UserError("--cluster local starts its own cluster; leave out --scheduler with it.")
    return ExecutorChoice(workers=workers, local_cluster=cluster is not None, scheduler=scheduler)


def calibrate(
    study: Annotated[Path, typer.Argument(help="Study file (YAML), e.g. studies/quick.yaml.", show_default=False)],
    measured: Annotated[
        Path, typer.Argument(help="Measured loop, CSV with columns time, displacement, force (s, m, N).",
                             show_default=False)
    ],
    overrides: OverridesArgument = None,
    param: ParamOption = (),
    budget: Annotated[int, typer.Option("--budget", min=1, help="Trials in all, resumed ones included.")] = 20,
    sampler: Annotated[
        SamplerChoice, typer.Option("--sampler", help="Optuna sampler: TPE or CMA-ES.")
    ] = SamplerChoice.tpe,
    sampler_seed: Annotated[int, typer.Option("--sampler-seed", help="Seed of the sampler.")] = 0,
    noise_seeds: Annotated[
        int, typer.Option("--noise-seeds", min=2, help="Seeds of the noise-floor measurement at the study's values.")
    ] = 5,
    max_seeds: Annotated[
        int, typer.Option("--max-seeds", min=1, help="Seeds a trial within the noise margin of the best averages.")
    ] = 3,
    noise_multiple: Annotated[
        float, typer.Option("--noise-multiple", min=0.0, help="The margin in noise floors: trials closer are equal.")
    ] = 2.0,
    workers: WorkersOption = None,
    cluster: ClusterOption = None,
    scheduler: SchedulerOption = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Calibration directory. Default: RESULTS/<study>/calibration.",
                                  show_default=False)
    ] = None,
    results: ResultsOption = Path("results"),
) -> None:
    """Fit study parameters to a measured loop (Optuna); resumable: rerun the same command to continue.

    Minimises the distance between the measured and the simulated steady loops (the force on a common
    displacement grid per branch, a normalised L2, plus relative E_d and k_sec terms). The measured loop sets
    the drive's amplitude and frequency where the study gives none. Writes best.yaml (loadable by `vppsim run`),
    trials.csv, calibration.json and report/report.html into OUT.
    """
    from vppsim.fit.calibrate import CalibrationSettings
    from vppsim.fit.calibrate import calibrate as run_calibration
    from vppsim.fit.parameters import parse_parameter_ranges
    from vppsim.spec.load import load_spec

    spec = load_spec(study, overrides or ())
    settings = CalibrationSettings(
        study_path=study, overrides=tuple(overrides or ()), measured_path=measured,
        parameters=parse_parameter_ranges(param), budget=budget, sampler=sampler.value, sampler_seed=sampler_seed,
        noise_seeds=noise_seeds, max_seeds=max_seeds, noise_multiple=noise_multiple,
    )
    out_dir = out if out is not None else results / spec.name / "calibration"
    result = run_calibration(
        settings, out_dir, results_root=results, executor=_executor(workers, cluster, scheduler),
        report=lambda line: typer.echo(line, err=True),
    )
    typer.echo(f"best trial {result.best_trial}: objective {result.best_value:.4g} (noise floor "
               f"{result.noise_floor:.3g}; trials up to {result.spread_threshold:.3g} are not told from it)")
    for fit in result.fits:
        note = "" if fit.resolved else "  (spread not resolved: too few trials within the margin)"
        typer.echo(f"  {fit.field} = {fit.best:.5g}  spread {fit.spread_low:.5g} .. {fit.spread_high:.5g}{note}")
    for name, path in result.files.items():
        typer.echo(f"{name}: {path}")


def sensitivity(
    study: Annotated[Path, typer.Argument(help="Study file (YAML), e.g. studies/quick.yaml.", show_default=False)],
    overrides: OverridesArgument = None,
    param: ParamOption = (),
    method: Annotated[MethodChoice, typer.Option("--method", help="Sensitivity method.")] = MethodChoice.morris,
    trajectories: Annotated[int, typer.Option("--trajectories", min=2, help="Morris trajectories.")] = 4,
    levels: Annotated[int, typer.Option("--levels", min=2, help="Morris grid levels (even).")] = 4,
    noise_seeds: Annotated[
        int, typer.Option("--noise-seeds", min=2, help="Seeds at the study's values that measure the noise.")
    ] = 3,
    sample_seed: Annotated[int, typer.Option("--sample-seed", help="Seed of SALib's trajectories.")] = 0,
    workers: WorkersOption = None,
    cluster: ClusterOption = None,
    scheduler: SchedulerOption = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Output directory. Default: RESULTS/<study>/sensitivity.",
                                  show_default=False)
    ] = None,
    results: ResultsOption = Path("results"),
) -> None:
    """Morris elementary effects (SALib) of the parameters on E_d, F_peak, k_sec and η: table, CSV, plot, report.

    Each μ* is listed beside the elementary effect the seed noise alone gives; a μ* below it is not resolved.
    """
    from vppsim.fit.parameters import parse_parameter_ranges
    from vppsim.fit.sensitivity import morris_sensitivity, write_sensitivity_files
    from vppsim.spec.load import load_spec

    spec = load_spec(study, overrides or ())
    result = morris_sensitivity(
        study, tuple(overrides or ()), parse_parameter_ranges(param), trajectories=trajectories, levels=levels,
        noise_seeds=noise_seeds, sample_seed=sample_seed, results_root=results,
        executor=_executor(workers, cluster, scheduler), report=lambda line: typer.echo(line, err=True),
    )
    write_sensitivity_files(result, out if out is not None else results / spec.name / "sensitivity")
    typer.echo(result.format())
    for name, path in result.files.items():
        typer.echo(f"{name}: {path}")

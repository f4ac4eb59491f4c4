"""``sensitivity``: which parameters move the loop — Morris elementary effects (SALib) on E_d, F_peak, k_sec, η.

SALib draws ``trajectories`` Morris trajectories on a grid of ``levels`` levels of the unit hypercube; each
coordinate is a fraction of one parameter's range along its scale (log for ranges of a decade or more, see
:mod:`vppsim.fit.parameters`). Every point of every trajectory is a run of the study (through the sweep
machinery, :mod:`vppsim.fit.runner`, all at the study's seed; a point that recurs is run once), and SALib's
Morris analysis gives, per output, each parameter's μ* (mean absolute elementary effect) and σ (their standard
deviation: interactions and non-linearity). An elementary effect is the change of the output over a step of Δ = levels / (2 (levels − 1)) of
the range, divided by Δ: μ* is in the output's units per whole range.

**Noise.** The packing changes with the seed, so part of every elementary effect is noise. The study's own point
is run at ``noise_seeds`` seeds; with s the standard deviation of an output over those seeds, the noise of one
elementary effect is √2 s / Δ (two runs, each off by s), and a μ* below that level is not resolved: it is listed
beside each μ* (``noise_effect``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vppsim.analysis.loops import run_cycle_metrics, steady_state_statistics
from vppsim.errors import UserError
from vppsim.fit.parameters import ParameterRange, study_value
from vppsim.fit.runner import ExecutorChoice, StudyVariants, Variant, VariantRun, csv_text, recorded_wall_time
from vppsim.store.catalog import read_run
from vppsim.store.runs import write_text_atomic

#: The outputs whose sensitivity is measured: steady metric -> (label, display unit, scale from SI).
OUTPUTS: dict[str, tuple[str, str, float]] = {
    "dissipated_energy": ("E_d", "mJ", 1e3),
    "peak_force": ("F_peak", "N", 1.0),
    "secant_stiffness": ("k_sec", "kN/m", 1e-3),
    "loss_factor": ("η", "-", 1.0),
}

METHODS = ("morris",)
TABLE_FILE = "sensitivity.csv"
POINTS_FILE = "sensitivity_points.csv"


class SensitivityError(UserError):
    """A sensitivity study that cannot run as asked."""


@dataclasses.dataclass(frozen=True)
class ElementaryEffects:
    """One parameter's Morris statistics for one output (SI units of the output per whole range): ``mu_star``,
    its 95 % bootstrap half-width ``mu_star_confidence``, ``mu`` (signed mean), ``sigma``, and ``noise_effect``,
    the elementary effect the seed noise alone gives (see the module docstring)."""

    field: str
    output: str
    mu_star: float
    mu_star_confidence: float
    mu: float
    sigma: float
    noise_effect: float

    @property
    def resolved(self) -> bool:
        """μ* stands above the noise of one elementary effect."""
        return self.mu_star > self.noise_effect


@dataclasses.dataclass
class SensitivityResult:
    """A sensitivity study: its ranges, the effects (one per parameter and output), the Morris points (in SALib's
    sample order: their unit-cube ``samples`` (n, d), ``outputs`` {output: (n,)} and ``run_directories``), the
    noise runs' outputs, the runs' cost and the files written."""

    study: str
    parameters: tuple[ParameterRange, ...]
    trajectories: int
    levels: int
    effects: list[ElementaryEffects]
    samples: np.ndarray
    outputs: dict[str, np.ndarray]
    run_directories: list[Path]
    noise_outputs: dict[str, list[float]]
    noise_seeds: list[int]
    runs: int
    distinct_runs: int
    run_wall_time: float
    wall_time: float
    files: dict[str, Path] = dataclasses.field(default_factory=dict)

    def effect(self, field: str, output: str) -> ElementaryEffects:
        """The effects of ``field`` on ``output``."""
        return next(e for e in self.effects if e.field == field and e.output == output)

    def records(self) -> list[dict[str, Any]]:
        """One row per parameter and output, SI units (the CSV's rows)."""
        return [dataclasses.asdict(effect) | {"resolved": effect.resolved} for effect in self.effects]

    def format(self) -> str:
        """The table as aligned text: μ* ± its confidence, σ, and the noise level, in display units."""
        lines = [
            f"Morris elementary effects on study '{self.study}' ({self.trajectories} trajectories, {self.levels} "
            f"levels, {self.runs} points, {self.distinct_runs} distinct runs; noise from seeds {self.noise_seeds})",
            f"{'parameter':<28} {'output':<8} {'mu*':>18} {'sigma':>10} {'noise':>10}  resolved",
        ]
        for effect in self.effects:
            label, unit, scale = OUTPUTS[effect.output]
            mu_star = f"{effect.mu_star * scale:.3g}±{effect.mu_star_confidence * scale:.2g}"
            lines.append(
                f"{effect.field:<28} {label:<8} {mu_star:>18} {effect.sigma * scale:>10.3g} "
                f"{effect.noise_effect * scale:>10.3g}  {'yes' if effect.resolved else 'no'}  [{unit}]"
            )
        lines.append("(mu*, sigma: change of the output over the whole range of the parameter; noise: the elementary "
                     "effect the seed scatter alone gives)")
        return "\n".join(lines)


def run_outputs(directory: Path) -> dict[str, float]:
    """The steady means of :data:`OUTPUTS` of the finished run in ``directory`` (SI)."""
    statistics = steady_state_statistics(run_cycle_metrics(read_run(directory)))
    return {name: statistics[name]["mean"] for name in OUTPUTS}


def _outputs_of(runs: Sequence[VariantRun]) -> dict[str, np.ndarray]:
    failed = [run for run in runs if not run.completed]
    if failed:
        lines = "; ".join(f"seed {run.variant.seed}, {dict(run.variant.values)}: {run.failure}" for run in failed[:3])
        raise SensitivityError(
            f"{len(failed)} run(s) of the sensitivity study failed ({lines}). Morris needs every point: narrow the "
            "ranges to where the study runs (vppsim validate with the bounds as overrides)."
        )
    values = [run_outputs(run.directory) for run in runs]
    return {name: np.array([value[name] for value in values]) for name in OUTPUTS}


def morris_sensitivity(
    study_path: Path | str,
    overrides: Sequence[str],
    parameters: Sequence[ParameterRange],
    *,
    trajectories: int = 4,
    levels: int = 4,
    noise_seeds: int = 3,
    sample_seed: int = 0,
    results_root: Path | str = "results",
    executor: ExecutorChoice = ExecutorChoice(),
    report: Callable[[str], None] = lambda line: None,
) -> SensitivityResult:
    """Morris elementary effects of ``parameters`` on the study's steady E_d, F_peak, k_sec and η (see the module
    docstring); ``sample_seed`` seeds SALib's trajectories. Raises :class:`SensitivityError` for bad options or
    failed runs."""
    from SALib.analyze import morris as morris_analysis
    from SALib.sample import morris as morris_sample

    started = time.perf_counter()
    if trajectories < 2:
        raise SensitivityError(f"--trajectories must be at least 2 (sigma needs two effects), got {trajectories}.")
    if levels < 2 or levels % 2:
        raise SensitivityError(f"--levels must be an even number of at least 2 (Morris' grid), got {levels}.")
    if noise_seeds < 2:
        raise SensitivityError(f"--noise-seeds must be at least 2 to measure a spread, got {noise_seeds}.")
    fields = [parameter.field for parameter in parameters]
    problem = {"num_vars": len(parameters), "names": fields, "bounds": [[0.0, 1.0]] * len(parameters)}
    samples = morris_sample.sample(problem, N=trajectories, num_levels=levels, seed=sample_seed)
    variants = StudyVariants(study_path, overrides, results_root)
    base_seed = variants.base_spec.numerics.seed
    points = [Variant(tuple((p.field, p.from_unit(float(x))) for p, x in zip(parameters, row)), base_seed)
              for row in samples]
    noise_values = tuple((p.field, study_value(variants.base_spec, p)) for p in parameters)
    seeds = list(range(base_seed, base_seed + noise_seeds))
    noise_points = [Variant(noise_values, seed) for seed in seeds]
    all_points = [*points, *noise_points]
    for point in all_points:
        variants.spec(point)
    distinct = len(set(all_points))
    report(f"{len(points)} Morris points and {noise_seeds} noise seeds: {distinct} distinct runs")
    with executor.open(distinct) as opened:
        runs = variants.run(all_points, opened)
    outputs = _outputs_of(runs[: len(points)])
    noise = _outputs_of(runs[len(points):])
    step = levels / (2.0 * (levels - 1))
    effects = []
    for name in OUTPUTS:
        analysis = morris_analysis.analyze(
            problem, samples, outputs[name], num_levels=levels, print_to_console=False, seed=sample_seed
        )
        noise_effect = math.sqrt(2.0) * float(np.std(noise[name], ddof=1)) / step
        for index, field in enumerate(fields):
            effects.append(
                ElementaryEffects(
                    field=field,
                    output=name,
                    mu_star=float(analysis["mu_star"][index]),
                    mu_star_confidence=float(analysis["mu_star_conf"][index]),
                    mu=float(analysis["mu"][index]),
                    sigma=float(analysis["sigma"][index]),
                    noise_effect=noise_effect,
                )
            )
    run_wall_time = recorded_wall_time(sorted({run.directory for run in runs}))
    return SensitivityResult(
        study=variants.base_spec.name,
        parameters=tuple(parameters),
        trajectories=trajectories,
        levels=levels,
        effects=effects,
        samples=samples,
        outputs=outputs,
        run_directories=[run.directory for run in runs[: len(points)]],
        noise_outputs={name: [float(v) for v in values] for name, values in noise.items()},
        noise_seeds=seeds,
        runs=len(points),
        distinct_runs=distinct,
        run_wall_time=run_wall_time,
        wall_time=time.perf_counter() - started,
    )


def point_records(result: SensitivityResult) -> list[dict[str, Any]]:
    """One row per Morris point in SALib's order: each parameter's unit-cube coordinate (``unit:FIELD``) and
    value, the outputs (SI) and the run directory."""
    rows = []
    for index, directory in enumerate(result.run_directories):
        row: dict[str, Any] = {"point": index}
        for column, parameter in enumerate(result.parameters):
            fraction = float(result.samples[index, column])
            row[f"unit:{parameter.field}"] = fraction
            row[parameter.field] = parameter.from_unit(fraction)
        row |= {name: float(values[index]) for name, values in result.outputs.items()}
        row["run"] = str(directory)
        rows.append(row)
    return rows


def write_sensitivity_files(result: SensitivityResult, out_dir: Path | str) -> SensitivityResult:
    """Write ``sensitivity.csv`` (the effects), ``sensitivity_points.csv`` (the points), the μ*–σ figure and
    ``report.html`` into ``out_dir``; the files go into ``result.files``."""
    from vppsim.report.fitting import write_sensitivity_report

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result.files["table"] = write_text_atomic(csv_text(result.records()), out_dir / TABLE_FILE)
    result.files["points"] = write_text_atomic(csv_text(point_records(result)), out_dir / POINTS_FILE)
    result.files.update(write_sensitivity_report(result, out_dir))
    return result

"""Run a study on a ladder of fidelity and measure what each step down in fidelity costs in accuracy.

For every rung: the wall time of the run (``wall_time`` attribute of run.nc, seconds, the run's own clock —
a reused run reports the wall time it took when it ran), the engine work (``particle_steps``, particles ×
steps, a cost measure that other jobs on the machine cannot inflate), the steady-cycle means of the
dissipated energy E_d [J] and the peak force [N] with their cycle-to-cycle standard deviations, and the
relative errors of both against the finest rung:

    error = |value − value_finest| / |value_finest|.

The *recommended* rung is the cheapest (by wall time) whose both errors are within the tolerance. The
finest rung is the reference and never recommended over a cheaper one that passes; when no cheaper rung
passes, the finest rung itself is named.

Granular loops are chaotic: each rung pours its own packing (another time step or mass gives other
trajectories, as another seed would), so part of every error is placement noise, not fidelity. Two
measures of that noise are reported: the cycle-to-cycle standard deviation of each run, and — with
``noise_seeds`` > 0 — the *noise floor*, the relative spread (max − min)/mean of the reference rung rerun
with other seeds. Errors below the noise floor are not resolved by the study.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from vppsim.accuracy.ladders import Rung, axis_field, build_ladder
from vppsim.analysis.loops import LoopDataError, run_cycle_metrics, steady_cycle_mask
from vppsim.errors import UserError
from vppsim.pipeline import run_study
from vppsim.spec.study import StudySpec
from vppsim.store.catalog import read_run


@dataclasses.dataclass(frozen=True)
class AccuracyRow:
    """One rung's run and its errors. Energies in J, forces in N, times in s; errors are relative (1 = 100 %).

    ``completed`` is False when the runtime guard stopped the run (its metrics are then NaN) and
    ``failure`` says why.
    """

    label: str
    value: float
    run_directory: str
    completed: bool
    wall_time: float
    particle_steps: int
    time_step: float
    steady_cycles: int
    dissipated_energy: float
    dissipated_energy_std: float
    peak_force: float
    peak_force_std: float
    dissipated_energy_error: float = math.nan
    peak_force_error: float = math.nan
    within_tolerance: bool = False
    failure: str = ""

    @property
    def worst_error(self) -> float:
        return max(self.dissipated_energy_error, self.peak_force_error)


@dataclasses.dataclass(frozen=True)
class AccuracyTable:
    """The measured ladder of one axis: ``rows`` coarse → fine (the last is the reference)."""

    study: str
    axis: str
    field: str
    tolerance: float
    rows: tuple[AccuracyRow, ...]
    recommended: str | None
    #: Reference-rung reruns with other seeds: {seed: (E_d [J], peak force [N])}, the reference's seed included.
    noise_runs: dict[int, tuple[float, float]] = dataclasses.field(default_factory=dict)

    @property
    def noise_floor(self) -> tuple[float, float]:
        """(E_d, peak force) relative spread (max − min)/mean over the seeds of the reference; NaN without."""
        if len(self.noise_runs) < 2:
            return (math.nan, math.nan)
        spreads = []
        for column in range(2):
            values = np.array([pair[column] for pair in self.noise_runs.values()])
            spreads.append(float((values.max() - values.min()) / abs(values.mean())))
        return spreads[0], spreads[1]

    @property
    def reference(self) -> AccuracyRow:
        return self.rows[-1]

    def row(self, label: str) -> AccuracyRow:
        for row in self.rows:
            if row.label == label:
                return row
        raise KeyError(label)

    COLUMNS: tuple[str, ...] = (
        "label",
        "value",
        "completed",
        "wall_time",
        "particle_steps",
        "time_step",
        "steady_cycles",
        "dissipated_energy",
        "dissipated_energy_std",
        "dissipated_energy_error",
        "peak_force",
        "peak_force_std",
        "peak_force_error",
        "within_tolerance",
        "run_directory",
        "failure",
    )

    def records(self) -> list[dict[str, Any]]:
        """One dict per rung with the :attr:`COLUMNS` (NaN kept as NaN)."""
        return [{name: getattr(row, name) for name in self.COLUMNS} for row in self.rows]

    def as_json(self) -> dict[str, Any]:
        """JSON-ready dict: study, axis, field, tolerance, reference, recommended, rows (NaN → None)."""

        def plain(value: Any) -> Any:
            if isinstance(value, float) and not math.isfinite(value):
                return None
            return value

        return {
            "study": self.study,
            "axis": self.axis,
            "field": self.field,
            "tolerance": self.tolerance,
            "reference": self.reference.label,
            "recommended": self.recommended,
            "noise_runs": {str(seed): list(pair) for seed, pair in self.noise_runs.items()},
            "noise_floor": {"dissipated_energy": plain(self.noise_floor[0]), "peak_force": plain(self.noise_floor[1])},
            "rows": [{name: plain(value) for name, value in record.items()} for record in self.records()],
        }

    def write_csv(self, path: Path | str) -> Path:
        """Write the table as CSV (header = :attr:`COLUMNS`); returns the path."""
        import csv

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=self.COLUMNS)
            writer.writeheader()
            for record in self.records():
                writer.writerow(record)
        return path

    def format(self) -> str:
        """The table as aligned text, with the reference and the recommendation spelled out."""
        header = (
            f"{'setting':<28} {'wall [s]':>9} {'part.steps':>11} {'dt [s]':>10} {'E_d [mJ]':>16} {'err E_d':>8} "
            f"{'F_peak [N]':>14} {'err F':>7}  ok"
        )
        title = f"accuracy of study '{self.study}' along {self.axis} ({self.field}), tolerance {self.tolerance:.3g}"
        lines = [title, header]
        for row in self.rows:
            if not row.completed:
                lines.append(
                    f"{row.label:<28} {row.wall_time:>9.1f} {'':>11} {row.time_step:>10.3g}  FAILED: {row.failure}"
                )
                continue
            energy = f"{1e3 * row.dissipated_energy:.4g}±{1e3 * row.dissipated_energy_std:.2g}"
            force = f"{row.peak_force:.4g}±{row.peak_force_std:.2g}"
            reference = row is self.reference
            lines.append(
                f"{row.label:<28} {row.wall_time:>9.1f} {row.particle_steps:>11.3g} {row.time_step:>10.3g} "
                f"{energy:>16} {'ref' if reference else f'{row.dissipated_energy_error:.2%}':>8} {force:>14} "
                f"{'ref' if reference else f'{row.peak_force_error:.2%}':>7}  {'yes' if row.within_tolerance else 'no'}"
            )
        lines.append("(± = cycle-to-cycle standard deviation over the steady cycles; errors below it are not resolved)")
        if self.noise_runs:
            energy_floor, force_floor = self.noise_floor
            lines.append(
                f"noise floor (reference rerun with seeds {sorted(self.noise_runs)}): E_d {energy_floor:.2%}, "
                f"peak force {force_floor:.2%} — errors below it are placement noise, not fidelity"
            )
        if self.recommended is None:
            lines.append("no rung completed: nothing to recommend")
        elif self.recommended == self.reference.label:
            lines.append(f"cheapest within {self.tolerance:.3g}: only the reference {self.recommended}")
        else:
            lines.append(f"cheapest within {self.tolerance:.3g}: {self.recommended}")
        return "\n".join(lines)


def spec_with(spec: StudySpec, overrides: dict[str, Any]) -> StudySpec:
    """A validated copy of ``spec`` with dotted-path ``overrides`` set (the spec's rules are re-checked)."""
    data = spec.model_dump(mode="python")
    for path, value in overrides.items():
        node = data
        *parents, leaf = path.split(".")
        for key in parents:
            node = node[key]
        if leaf not in node:
            raise UserError(f"the spec has no field {path}")
        node[leaf] = value
    return StudySpec.model_validate(data)


def measure_run(directory: Path) -> dict[str, Any]:
    """Wall time, cost and steady-cycle means/stds of the run in ``directory``, from the loop metrics its run.nc
    stores (computed from the histories only for a run.nc of an older vppsim that stores none: see
    :func:`~vppsim.analysis.loops.run_cycle_metrics`)."""
    dataset = read_run(directory)
    attrs = dataset.attrs
    values: dict[str, Any] = {
        "wall_time": float(attrs.get("wall_time", math.nan)),
        "particle_steps": int(attrs.get("particle_steps", 0)),
        "time_step": float(attrs.get("time_step", math.nan)),
        "completed": bool(int(attrs.get("completed", 0))),
        "failure": str(attrs.get("failure", "")),
        "steady_cycles": 0,
    }
    for name in ("dissipated_energy", "peak_force"):
        values[name] = values[f"{name}_std"] = math.nan
    if not values["completed"]:
        return values
    try:
        metrics = run_cycle_metrics(dataset)
    except LoopDataError as error:
        values["failure"] = f"no loop metrics: {error}"
        return values
    steady = steady_cycle_mask(metrics)
    values["steady_cycles"] = int(steady.sum())
    for name in ("dissipated_energy", "peak_force"):
        series = np.asarray(metrics[name].values, dtype=np.float64)[steady]
        values[name] = float(series.mean())
        values[f"{name}_std"] = float(series.std(ddof=1)) if series.size > 1 else 0.0
    return values


def _relative_error(value: float, reference: float) -> float:
    if not (math.isfinite(value) and math.isfinite(reference)) or reference == 0.0:
        return math.nan
    return abs(value - reference) / abs(reference)


def _field_value(spec: StudySpec, field: str) -> float | None:
    """The study's value of a dotted spec field (None where it is unset)."""
    value: Any = spec
    for part in field.split("."):
        value = getattr(value, part)
    return None if value is None else float(value)


def accuracy_study(
    spec: StudySpec,
    axis: str,
    ladder: list[float] | None = None,
    tolerance: float = 0.02,
    results_root: Path | str = "results",
    *,
    field: str | None = None,
    backend_name: str | None = None,
    force: bool = False,
    noise_seeds: int = 0,
    progress=None,
) -> AccuracyTable:
    """Run ``spec`` on every rung of the ``axis`` ladder (``ladder``: the field's values, default
    :data:`~vppsim.accuracy.ladders.DEFAULT_LADDERS`) and tabulate cost and error against the finest rung.

    Runs land in ``results_root/<study>/<run-id>/`` like ``vppsim run`` and are reused when already finished
    (``force`` reruns them). ``noise_seeds`` extra runs of the finest rung with seeds seed+1, seed+2, ...
    measure the noise floor (see the module docstring). ``progress`` (optional) is called with (rung index, rung count, Rung) before each
    run. Raises UserError for an unknown axis or field, or a ladder with fewer than two values.
    """
    if not tolerance > 0.0:
        raise UserError(f"the tolerance must be positive, got {tolerance}.")
    field = axis_field(axis, field)
    rungs: list[Rung] = build_ladder(axis, ladder, field=field, study_value=_field_value(spec, field))
    measured = []
    for index, rung in enumerate(rungs):
        if progress is not None:
            progress(index, len(rungs), rung)
        rung_spec = spec_with(spec, dict(rung.overrides))
        outcome = run_study(rung_spec, results_root=results_root, backend_name=backend_name, force=force)
        values = measure_run(outcome.directory)
        if not outcome.completed and not values["failure"]:
            values["failure"] = outcome.failure
        measured.append((rung, outcome.directory, values))

    reference = measured[-1][2]
    noise_runs: dict[int, tuple[float, float]] = {}
    if noise_seeds > 0 and reference["completed"]:
        finest = dict(rungs[-1].overrides)
        noise_runs[spec.numerics.seed] = (reference["dissipated_energy"], reference["peak_force"])
        for offset in range(1, noise_seeds + 1):
            seed = spec.numerics.seed + offset
            if progress is not None:
                progress(len(rungs) + offset - 1, len(rungs) + noise_seeds, Rung(f"seed={seed}", seed, finest))
            outcome = run_study(
                spec_with(spec, finest | {"numerics.seed": seed}),
                results_root=results_root, backend_name=backend_name, force=force,
            )
            values = measure_run(outcome.directory)
            if values["completed"]:
                noise_runs[seed] = (values["dissipated_energy"], values["peak_force"])
    rows = []
    for rung, directory, values in measured:
        energy_error = _relative_error(values["dissipated_energy"], reference["dissipated_energy"])
        force_error = _relative_error(values["peak_force"], reference["peak_force"])
        within = values["completed"] and max(energy_error, force_error) <= tolerance
        rows.append(
            AccuracyRow(
                label=rung.label,
                value=rung.value,
                run_directory=str(directory),
                dissipated_energy_error=energy_error,
                peak_force_error=force_error,
                within_tolerance=bool(within),
                **values,
            )
        )
    passing = [row for row in rows if row.within_tolerance]
    recommended = min(passing, key=lambda row: row.wall_time).label if passing else None
    return AccuracyTable(
        study=spec.name,
        axis=axis,
        field=field,
        tolerance=tolerance,
        rows=tuple(rows),
        recommended=recommended,
        noise_runs=noise_runs,
    )

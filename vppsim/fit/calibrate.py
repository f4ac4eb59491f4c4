"""``calibrate``: fit study parameters to a measured hysteresis loop with Optuna.

The objective is the loop distance of :mod:`vppsim.fit.distance` between the measured steady loop and the
simulated one. Every trial is a set of parameter values; its runs (one per placement seed) go through the sweep
machinery (:mod:`vppsim.fit.runner`: local processes or Dask, the run store). The Optuna study lives in
``OUT/calibration.db`` (SQLite), so a calibration that stops — killed, interrupted, or out of budget — continues
where it stopped when run again: finished trials are kept and never rerun, a trial the killed process left
running is evaluated again with the parameters it was given (its finished runs reused from the run store), and
the trial count goes on up to ``--budget``. A lock file keeps two calibrations from sharing one directory.

**Noise.** The packing changes with the placement seed, so the objective is noisy. Before the first trial the
calibration measures its *noise floor*: the study's own values of the fitted fields (clipped into their ranges)
run at ``noise_seeds`` seeds, each seed's loop compared with the measured one; the floor is the standard
deviation of those distances. A trial runs one seed first; when that puts it within ``noise_multiple`` floors of
the best trial so far it runs ``max_seeds`` - 1 more seeds, and its value is the distance of the seeds' mean loop.

**Spread.** The fitted values are the best trial's. Once the trials are done, the best parameters run at the
``noise_seeds`` seeds (its own runs reused). Two things limit what the best can be told from: the best trial's
objective is the lowest of many noisy draws (the seeds' objectives scatter around their mean), and the measured
loop is one packing, which differs from another packing at the same parameters by the *packing distance* (the
mean distance between two of the best parameters' seed loops, each taken once as the reference). The *spread
threshold* is the larger of the best objective plus the packing distance and the seeds' mean objective plus
``noise_multiple`` standard deviations; a trial below it cannot be told from the best, and the spread of each
parameter is its range over those trials.
With fewer than :data:`MINIMUM_SPREAD_TRIALS` such trials the spread is flagged unresolved (the budget did not
sample the neighbourhood), never reported as a precision it does not have.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import math
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vppsim.analysis.loops import MeasuredLoopError, metrics_from_csv
from vppsim.errors import UserError
from vppsim.fit.distance import LoopDistance, LoopShape, loop_distance, mean_shape, measured_loop_shape, run_loop_shape
from vppsim.fit.parameters import ParameterRange, study_value
from vppsim.fit.runner import (
    ExecutorChoice,
    StudyVariants,
    Variant,
    VariantRun,
    csv_text,
    parallel_slots,
    recorded_wall_time,
    value_override,
)
from vppsim.spec.load import dump_spec, validate_raw
from vppsim.spec.overrides import apply_overrides
from vppsim.spec.source import load_raw
from vppsim.store.runs import write_text_atomic

DATABASE_FILE = "calibration.db"
OPTUNA_STUDY_NAME = "vppsim-calibration"
LOCK_FILE = ".calibration.lock"
BEST_STUDY_FILE = "best.yaml"
TRIALS_FILE = "trials.csv"
SUMMARY_FILE = "calibration.json"

EXCITATION_TOLERANCE = 0.02
"""Largest relative difference between the study's amplitude or frequency and the measured loop's."""

MEASURED_DRIVE_DIGITS = 4
"""The measured amplitude and frequency a study takes over are rounded to this many significant digits: the
measurement's own precision, and a value that runs of the same drive share (a frequency of 19.9999997 Hz would
give every run a run-id of its own)."""

MINIMUM_SPREAD_TRIALS = 3
"""Fewer completed trials than this below the spread threshold: the spread is not resolved."""

#: The fields the measured loop sets; a calibration does not fit them.
EXCITATION_FIELDS = ("excitation.amplitude", "excitation.frequency")

SAMPLERS = ("tpe", "cmaes")


class CalibrationError(UserError):
    """A calibration that cannot start as asked; the message names the file, field or option and what to do."""


@dataclasses.dataclass(frozen=True)
class CalibrationSettings:
    """What a calibration fits, and how.

    ``study_path`` and ``overrides``: the base study; ``measured_path``: the measured loop (CSV); ``parameters``:
    the fitted ranges; ``budget``: trials in all (resumed ones included); ``sampler``: 'tpe' or 'cmaes', seeded
    with ``sampler_seed``; ``noise_seeds``: seeds of the noise floor measurement (>= 2); ``max_seeds``: the most
    seeds a trial averages; ``noise_multiple``: the margins, in noise floors (standard deviations), of the search
    and of the spread.
    """

    study_path: Path
    overrides: tuple[str, ...]
    measured_path: Path
    parameters: tuple[ParameterRange, ...]
    budget: int
    sampler: str = "tpe"
    sampler_seed: int = 0
    noise_seeds: int = 5
    max_seeds: int = 3
    noise_multiple: float = 2.0

    def identity(self) -> dict[str, Any]:
        """What a resumed calibration must share with the stored one (the budget may grow)."""
        return {
            "study": str(self.study_path.resolve()),
            "overrides": list(self.overrides),
            "measured": str(self.measured_path.resolve()),
            "parameters": [parameter.text for parameter in self.parameters],
            "sampler": self.sampler,
            "sampler_seed": self.sampler_seed,
            "noise_seeds": self.noise_seeds,
            "max_seeds": self.max_seeds,
            "noise_multiple": self.noise_multiple,
        }


@dataclasses.dataclass(frozen=True)
class ParameterFit:
    """One fitted field: the ``best`` value, the ``spread_low``..``spread_high`` range over the trials within the
    spread threshold, and whether that spread is ``resolved`` (enough such trials)."""

    field: str
    best: float
    spread_low: float
    spread_high: float
    resolved: bool


@dataclasses.dataclass
class CalibrationResult:
    """A calibration's outcome: the fits, the best trial's number, value and mean loop, the measured loop, the
    noise floor (standard deviation of the one-seed objective) and its seeds' distances with the search's margin,
    the best parameters' objectives at the noise seeds and the spread threshold they give, every trial as a row,
    the runs' cost, and the files written."""

    settings: CalibrationSettings
    fits: list[ParameterFit]
    best_trial: int
    best_value: float
    best_terms: dict[str, float]
    best_shape: LoopShape
    best_runs: list[Path]
    measured: LoopShape
    noise_floor: float
    noise_distances: list[float]
    noise_energy_spread: float
    margin: float
    best_seed_distances: list[float]
    packing_distance: float
    spread_threshold: float
    trials: list[dict[str, Any]]
    importances: dict[str, float]
    importance_note: str
    runs_run: int
    runs_reused: int
    run_wall_time: float
    wall_time: float
    files: dict[str, Path] = dataclasses.field(default_factory=dict)


def _measured_excitation(path: Path) -> tuple[float, float]:
    """(amplitude [m], frequency [Hz]) of the measured loop: the largest cycle amplitude (a ramped first cycle
    is smaller) and the median cycle frequency, each to :data:`MEASURED_DRIVE_DIGITS` significant digits."""
    metrics = metrics_from_csv(path)
    amplitude = float(np.max(metrics["amplitude"].values))
    frequency = float(np.median(metrics["angular_frequency"].values)) / (2.0 * math.pi)
    return tuple(float(f"{value:.{MEASURED_DRIVE_DIGITS}g}") for value in (amplitude, frequency))


def excitation_overrides(study_path: Path, overrides: Sequence[str], measured_path: Path) -> list[str]:
    """The overrides that give the study the measured loop's amplitude and frequency where the study (file or
    overrides) sets none; a study value that differs from the measured one by more than
    :data:`EXCITATION_TOLERANCE` raises :class:`CalibrationError`."""
    try:
        measured = dict(zip(EXCITATION_FIELDS, _measured_excitation(measured_path)))
    except MeasuredLoopError as error:
        raise CalibrationError(f"the measured loop cannot be used: {error}") from None
    raw = apply_overrides(load_raw(study_path), overrides)
    excitation = raw.data.get("excitation") or {}
    added = []
    for field in EXCITATION_FIELDS:
        key = field.split(".")[1]
        if key not in excitation:
            added.append(value_override(field, measured[field]))
            continue
        given = float(excitation[key])
        if abs(given - measured[field]) > EXCITATION_TOLERANCE * abs(measured[field]):
            where = raw.locate(("excitation", key)).where
            raise CalibrationError(
                f"{where}: {field} = {given:g}, but the measured loop {measured_path} has {measured[field]:.6g} "
                f"(more than {EXCITATION_TOLERANCE:.0%} apart). The simulated loop must be driven like the measured "
                f"one: remove {field} from the study (the measured value is then used) or set it to "
                f"{measured[field]:.6g}."
            )
    return added


def _check_parameters(parameters: Sequence[ParameterRange]) -> None:
    for parameter in parameters:
        if parameter.field in (*EXCITATION_FIELDS, "numerics.seed"):
            raise CalibrationError(
                f"--param {parameter.field}: the measured loop sets the drive and the calibration the seeds; fit "
                "material, geometry or loading fields instead (e.g. granules.friction_angle)."
            )


@contextlib.contextmanager
def _directory_lock(out_dir: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out_dir`` (released when the process ends, even by SIGKILL)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / LOCK_FILE, "a", encoding="utf-8") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CalibrationError(
                f"another calibration is running in {out_dir} (it holds {out_dir / LOCK_FILE}). Wait for it to end, "
                "or give this one another --out directory."
            ) from None
        yield


def _sampler(settings: CalibrationSettings, batch: int):
    import optuna

    if settings.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=settings.sampler_seed)
    if settings.sampler == "tpe":
        startup = max(2, min(10, settings.budget // 3))
        return optuna.samplers.TPESampler(
            seed=settings.sampler_seed, n_startup_trials=startup, multivariate=True, constant_liar=batch > 1
        )
    raise CalibrationError(f"--sampler {settings.sampler!r} is not one of {', '.join(SAMPLERS)}.")


def _distributions(parameters: Sequence[ParameterRange]) -> dict[str, Any]:
    from optuna.distributions import FloatDistribution

    return {p.field: FloatDistribution(p.low, p.high, log=p.log) for p in parameters}


def _with_every_parameter(study: Any, trial: Any, parameters: Sequence[ParameterRange]) -> Any:
    """``trial``, left running by a killed calibration, with a value for every fitted field. The storage writes an
    asked trial and its parameters one by one, so a kill between the writes leaves a running trial without some of
    them; the sampler suggests those now (a value already stored is kept), and the trial runs like any other."""
    import optuna

    if all(parameter.field in trial.params for parameter in parameters):
        return trial
    handle = optuna.trial.Trial(study, trial._trial_id)
    for parameter in parameters:
        handle.suggest_float(parameter.field, parameter.low, parameter.high, log=parameter.log)
    return next(stored for stored in study.get_trials(deepcopy=False) if stored.number == trial.number)


def _probe_values(variants: StudyVariants, parameters: Sequence[ParameterRange]) -> tuple[tuple[str, float], ...]:
    """The study's own value of every fitted field, clipped into its range (the range's middle where unset)."""
    return tuple((parameter.field, study_value(variants.base_spec, parameter)) for parameter in parameters)


def _check_ranges(variants: StudyVariants, parameters: Sequence[ParameterRange]) -> None:
    """Every bound of every range makes a valid study (the other fields at their probe values), before any run."""
    probe = dict(_probe_values(variants, parameters))
    for parameter in parameters:
        for bound in (parameter.low, parameter.high):
            values = tuple((probe | {parameter.field: bound}).items())
            try:
                variants.spec(Variant(values, variants.base_spec.numerics.seed))
            except UserError as error:
                raise CalibrationError(
                    f"--param {parameter.text}: the study is not valid at {parameter.field} = {bound!r}; narrow the "
                    f"range.\n{error}"
                ) from None


@dataclasses.dataclass
class _Evaluation:
    """The runs of one set of parameter values so far, their loop shapes, and the distance of their mean."""

    values: tuple[tuple[str, float], ...]
    runs: list[VariantRun] = dataclasses.field(default_factory=list)
    shapes: list[LoopShape] = dataclasses.field(default_factory=list)
    failure: str = ""

    def distance(self, measured: LoopShape) -> LoopDistance:
        return loop_distance(mean_shape(self.shapes), measured)


class _Calibration:
    """The state of one calibration invocation: the variants, the measured loop, the Optuna study, the counters."""

    def __init__(self, settings, variants: StudyVariants, executor, measured: LoopShape, study, report) -> None:
        self.settings = settings
        self.variants = variants
        self.executor = executor
        self.measured = measured
        self.study = study
        self.report = report
        self.runs_run = 0
        self.runs_reused = 0

    def evaluate(self, evaluations: Sequence[_Evaluation], seed_index: int) -> None:
        """Run seed number ``seed_index`` (0 = the study's seed) of each evaluation that has not failed."""
        base_seed = self.variants.base_spec.numerics.seed
        active = [evaluation for evaluation in evaluations if not evaluation.failure]
        runs = self.variants.run(
            [Variant(evaluation.values, base_seed + seed_index) for evaluation in active], self.executor
        )
        for evaluation, run in zip(active, runs):
            evaluation.runs.append(run)
            self.runs_reused += run.reused
            self.runs_run += not run.reused
            if not run.completed:
                evaluation.failure = f"run {run.run_id} (seed {run.variant.seed}) failed: {run.failure}"
                continue
            try:
                evaluation.shapes.append(run_loop_shape(run.directory, self.measured.grid))
            except ValueError as error:
                evaluation.failure = f"run {run.run_id} (seed {run.variant.seed}) has no loop: {error}"

    def noise_floor(self) -> tuple[float, list[float], float]:
        """(floor, the seeds' distances, relative spread (max - min)/mean of their loop areas) at the probe values;
        measured once per calibration and kept in the Optuna study."""
        attributes = self.study.user_attrs
        if "noise_distances" in attributes:
            return attributes["noise_floor"], attributes["noise_distances"], attributes["noise_energy_spread"]
        values = _probe_values(self.variants, self.settings.parameters)
        self.report(f"noise floor: {self.settings.noise_seeds} seeds at {_label(values)}")
        shapes = self.seed_shapes(values)
        distances = [loop_distance(shape, self.measured).total for shape in shapes]
        energies = [shape.loop_area for shape in shapes]
        floor = float(np.std(distances, ddof=1))
        spread = float((max(energies) - min(energies)) / abs(np.mean(energies)))
        self.study.set_user_attr("noise_probe_values", dict(values))
        self.study.set_user_attr("noise_floor", floor)
        self.study.set_user_attr("noise_energy_spread", spread)
        self.study.set_user_attr("noise_distances", distances)
        return floor, distances, spread

    def seed_shapes(self, values: tuple[tuple[str, float], ...]) -> list[LoopShape]:
        """The loops of ``values`` at each of the noise seeds (finished runs reused from the run store)."""
        base_seed = self.variants.base_spec.numerics.seed
        seeds = range(base_seed, base_seed + self.settings.noise_seeds)
        shapes = []
        for run in self.variants.run([Variant(values, seed) for seed in seeds], self.executor):
            self.runs_reused += run.reused
            self.runs_run += not run.reused
            if not run.completed:
                raise CalibrationError(
                    f"the run of {_label(values)} at seed {run.variant.seed} failed: {run.failure}. These values "
                    "must run at every noise seed: fix the study, or narrow the ranges to where it runs."
                )
            shapes.append(run_loop_shape(run.directory, self.measured.grid))
        return shapes

    def run_trials(self, trials: Sequence[Any], margin: float) -> None:
        """Evaluate ``trials`` (Optuna trials, asked or left running) and tell the study their values in order."""
        import optuna

        evaluations = [_Evaluation(tuple((p.field, float(trial.params[p.field])) for p in self.settings.parameters))
                       for trial in trials]
        self.evaluate(evaluations, 0)
        completed = [t.value for t in self.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))]
        first = [evaluation.distance(self.measured).total for evaluation in evaluations if not evaluation.failure]
        best = min(completed + first, default=math.inf)
        for seed_index in range(1, self.settings.max_seeds):
            undecided = [e for e in evaluations if not e.failure and e.distance(self.measured).total <= best + margin]
            if not undecided:
                break
            self.evaluate(undecided, seed_index)
        for trial, evaluation in zip(trials, evaluations):
            handle = optuna.trial.Trial(self.study, trial._trial_id)
            handle.set_user_attr("seeds", [run.variant.seed for run in evaluation.runs])
            handle.set_user_attr("runs", [str(run.directory) for run in evaluation.runs])
            if evaluation.failure:
                handle.set_user_attr("failure", evaluation.failure)
                self.study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
                self.report(f"trial {trial.number}: FAILED ({evaluation.failure})")
                continue
            distance = evaluation.distance(self.measured)
            shape = mean_shape(evaluation.shapes)
            handle.set_user_attr("seed_distances", [loop_distance(s, self.measured).total for s in evaluation.shapes])
            handle.set_user_attr("terms", dataclasses.asdict(distance))
            handle.set_user_attr("metrics", _shape_metrics(shape))
            self.study.tell(trial.number, distance.total)
            self.report(
                f"trial {trial.number}: {_label(evaluation.values)} -> {distance.total:.4g} "
                f"({len(evaluation.shapes)} seed(s))"
            )


def _label(values: Sequence[tuple[str, float]]) -> str:
    return ", ".join(f"{field}={value:.4g}" for field, value in values)


def _shape_metrics(shape: LoopShape) -> dict[str, float]:
    return {
        "loop_area": shape.loop_area,
        "peak_force": shape.peak_force,
        "secant_stiffness": shape.secant_stiffness,
        "loss_factor": shape.loss_factor,
    }


def _open_study(settings: CalibrationSettings, out_dir: Path, batch: int):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(f"sqlite:///{(out_dir / DATABASE_FILE).resolve()}")
    study = optuna.create_study(
        study_name=OPTUNA_STUDY_NAME, storage=storage, direction="minimize", sampler=_sampler(settings, batch),
        load_if_exists=True,
    )
    identity = settings.identity()
    stored = study.user_attrs.get("settings")
    if stored is None:
        study.set_user_attr("settings", identity)
    elif stored != identity:
        differing = sorted(key for key in identity if stored.get(key) != identity[key])
        raise CalibrationError(
            f"{out_dir / DATABASE_FILE} holds a calibration with other settings ({', '.join(differing)} differ: "
            f"stored {[stored.get(key) for key in differing]}, asked {[identity[key] for key in differing]}). Rerun "
            "with the stored settings to resume it, or give this calibration another --out directory."
        )
    return study


def _spreads(trials: list[Any], parameters: Sequence[ParameterRange], threshold: float):
    """(low, high, resolved) of each parameter over the ``trials`` whose objective is at most ``threshold``."""
    within = [trial for trial in trials if trial.value <= threshold]
    resolved = len(within) >= MINIMUM_SPREAD_TRIALS
    return [
        (min(t.params[p.field] for t in within), max(t.params[p.field] for t in within), resolved) for p in parameters
    ]


def _importances(study) -> tuple[dict[str, float], str]:
    import optuna

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            evaluator = optuna.importance.PedAnovaImportanceEvaluator()
            importances = optuna.importance.get_param_importances(study, evaluator=evaluator)
        return dict(importances), (
            "PED-ANOVA (Optuna): how much each parameter's distribution differs between the best trials and all trials"
        )
    except (RuntimeError, ValueError, ZeroDivisionError) as error:
        return {}, f"not computed: {error}"


def best_study_text(variants: StudyVariants, values: Sequence[tuple[str, float]], measured_path: Path) -> str:
    """The best study as a full study file (every field written), loadable by ``vppsim run``."""
    fitted = [value_override(field, value) for field, value in values]
    spec = validate_raw(apply_overrides(variants.raw, [*variants.overrides, *fitted]))
    header = (
        f"# Calibrated by vppsim calibrate to {measured_path}\n"
        f"# fitted: {_label(values)}\n"
    )
    return header + dump_spec(spec)


def _trial_rows(study, parameters: Sequence[ParameterRange], threshold: float) -> list[dict[str, Any]]:
    rows = []
    for trial in study.trials:
        metrics = trial.user_attrs.get("metrics", {})
        terms = trial.user_attrs.get("terms", {})
        value = trial.value if trial.value is not None else math.nan
        row = {"trial": trial.number, "state": trial.state.name, "objective": value}
        row |= {p.field: trial.params.get(p.field, math.nan) for p in parameters}
        row |= {f"term_{name}": terms.get(name, math.nan) for name in ("force", "loop_area", "secant_stiffness")}
        row |= {name: metrics.get(name, math.nan) for name in ("loop_area", "peak_force", "secant_stiffness",
                                                                "loss_factor")}
        row["seeds"] = " ".join(str(seed) for seed in trial.user_attrs.get("seeds", []))
        row["within_noise_of_best"] = bool(math.isfinite(value) and value <= threshold)
        row["failure"] = trial.user_attrs.get("failure", "")
        row["runs"] = " ".join(trial.user_attrs.get("runs", []))
        rows.append(row)
    return rows


def calibrate(
    settings: CalibrationSettings,
    out_dir: Path | str,
    *,
    results_root: Path | str = "results",
    executor: ExecutorChoice = ExecutorChoice(),
    report: Callable[[str], None] = lambda line: None,
) -> CalibrationResult:
    """Run (or resume) the calibration of ``settings`` in ``out_dir`` (see the module docstring) and write its
    files there: the Optuna storage, ``best.yaml``, ``trials.csv``, ``calibration.json`` and ``report/``.

    Runs land in ``results_root`` (the run store). ``report`` is called with one line per step. Raises
    :class:`CalibrationError` (a UserError) for a measured loop, study or option that cannot be used.
    """
    import optuna

    started = time.perf_counter()
    out_dir = Path(out_dir)
    if settings.budget < 1:
        raise CalibrationError(f"--budget must be at least 1 trial, got {settings.budget}.")
    if settings.noise_seeds < 2:
        raise CalibrationError(f"--noise-seeds must be at least 2 to measure a spread, got {settings.noise_seeds}.")
    if settings.max_seeds < 1:
        raise CalibrationError(f"--max-seeds must be at least 1, got {settings.max_seeds}.")
    _check_parameters(settings.parameters)
    try:
        measured = measured_loop_shape(settings.measured_path)
    except MeasuredLoopError as error:
        raise CalibrationError(f"the measured loop cannot be used: {error}") from None
    drive = excitation_overrides(settings.study_path, settings.overrides, settings.measured_path)
    overrides = [*settings.overrides, *drive]
    variants = StudyVariants(settings.study_path, overrides, results_root)
    _check_ranges(variants, settings.parameters)
    with _directory_lock(out_dir):
        with executor.open(settings.noise_seeds) as opened:
            # Trials are asked, run and told in batches of this size, whatever order the runs finish in: the same
            # sampler seed and batch size give the same trials on local processes and on a Dask cluster.
            batch = parallel_slots(opened)
            study = _open_study(settings, out_dir, batch)
            calibration = _Calibration(settings, variants, opened, measured, study, report)
            floor, noise_distances, energy_spread = calibration.noise_floor()
            margin = settings.noise_multiple * floor
            distances = ", ".join(f"{distance:.4g}" for distance in noise_distances)
            report(f"noise floor of the objective: {floor:.4g} (the seeds' distances {distances})")
            distributions = _distributions(settings.parameters)
            left_running = [
                _with_every_parameter(study, trial, settings.parameters)
                for trial in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
            ]
            for start in range(0, len(left_running), batch):
                report(f"resuming {len(left_running[start:start + batch])} trial(s) a stopped calibration left running")
                calibration.run_trials(left_running[start:start + batch], margin)
            while len(study.trials) < settings.budget:
                count = min(batch, settings.budget - len(study.trials))
                calibration.run_trials([study.ask(distributions) for _ in range(count)], margin)
            best_seed_distances, packing_distance = _best_seed_statistics(calibration, out_dir)
        return _finish(settings, out_dir, variants, calibration, floor, noise_distances, energy_spread, margin,
                       best_seed_distances, packing_distance, started)


def _completed_trials(study, out_dir: Path) -> list[Any]:
    import optuna

    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if not complete:
        raise CalibrationError(
            f"no trial of the calibration in {out_dir} completed (see the failures in {out_dir / TRIALS_FILE}); "
            "check the ranges against the study (vppsim validate), or raise --budget."
        )
    return complete


def _best_seed_statistics(calibration: _Calibration, out_dir: Path) -> tuple[list[float], float]:
    """(the best parameters' objectives at the noise seeds, the packing distance between their seeds' loops); see
    the module docstring, "Spread"."""
    _completed_trials(calibration.study, out_dir)
    best = calibration.study.best_trial
    values = tuple((p.field, float(best.params[p.field])) for p in calibration.settings.parameters)
    calibration.report(f"best trial {best.number} at the {calibration.settings.noise_seeds} noise seeds")
    shapes = calibration.seed_shapes(values)
    packing = [loop_distance(first, second).total for first in shapes for second in shapes if first is not second]
    return [loop_distance(shape, calibration.measured).total for shape in shapes], float(np.mean(packing))


def _finish(settings, out_dir, variants, calibration, floor, noise_distances, energy_spread, margin,
            best_seed_distances, packing_distance, started):
    study = calibration.study
    complete = _completed_trials(study, out_dir)
    best = study.best_trial
    values = tuple((p.field, float(best.params[p.field])) for p in settings.parameters)
    scatter = float(np.mean(best_seed_distances) + settings.noise_multiple * np.std(best_seed_distances, ddof=1))
    threshold = max(scatter, float(best.value) + packing_distance)
    spreads = _spreads(complete, settings.parameters, threshold)
    fits = [ParameterFit(p.field, value, low, high, resolved)
            for p, (_, value), (low, high, resolved) in zip(settings.parameters, values, spreads)]
    best_runs = [Path(path) for path in best.user_attrs["runs"]]
    best_shape = mean_shape([run_loop_shape(path, calibration.measured.grid) for path in best_runs])
    importances, importance_note = _importances(study) if len(settings.parameters) > 1 else ({}, "one parameter")
    rows = _trial_rows(study, settings.parameters, threshold)
    all_runs = sorted({Path(path) for trial in complete for path in trial.user_attrs.get("runs", [])})
    result = CalibrationResult(
        settings=settings, fits=fits, best_trial=best.number, best_value=float(best.value),
        best_terms=dict(best.user_attrs["terms"]), best_shape=best_shape, best_runs=best_runs,
        measured=calibration.measured, noise_floor=floor, noise_distances=list(noise_distances),
        noise_energy_spread=energy_spread, margin=margin, best_seed_distances=list(best_seed_distances),
        packing_distance=packing_distance, spread_threshold=threshold, trials=rows, importances=importances,
        importance_note=importance_note, runs_run=calibration.runs_run, runs_reused=calibration.runs_reused,
        run_wall_time=recorded_wall_time(all_runs), wall_time=time.perf_counter() - started,
    )
    result.files["best_study"] = write_text_atomic(
        best_study_text(variants, values, settings.measured_path), out_dir / BEST_STUDY_FILE
    )
    result.files["trials"] = write_text_atomic(csv_text(rows), out_dir / TRIALS_FILE)
    summary = json.dumps(summary_document(result), indent=2) + "\n"
    result.files["summary"] = write_text_atomic(summary, out_dir / SUMMARY_FILE)
    from vppsim.report.fitting import write_calibration_report

    result.files["report"] = write_calibration_report(result, out_dir / "report")
    return result


def summary_document(result: CalibrationResult) -> dict[str, Any]:
    """The JSON summary of a calibration (``calibration.json``): fits, best trial, noise floor, cost."""

    def finite(value: float) -> float | None:
        return value if math.isfinite(value) else None

    return {
        "settings": result.settings.identity() | {"budget": result.settings.budget},
        "best_trial": result.best_trial,
        "best_objective": result.best_value,
        "best_terms": result.best_terms,
        "best_runs": [str(path) for path in result.best_runs],
        "fits": [dataclasses.asdict(fit) for fit in result.fits],
        "noise_floor": result.noise_floor,
        "noise_distances": result.noise_distances,
        "noise_energy_spread": result.noise_energy_spread,
        "margin": result.margin,
        "best_seed_distances": result.best_seed_distances,
        "packing_distance": result.packing_distance,
        "spread_threshold": result.spread_threshold,
        "trials": len(result.trials),
        "completed_trials": sum(row["state"] == "COMPLETE" for row in result.trials),
        "importances": result.importances,
        "measured": _shape_metrics(result.measured),
        "best": _shape_metrics(result.best_shape),
        "runs_run": result.runs_run,
        "runs_reused": result.runs_reused,
        "run_wall_time": finite(result.run_wall_time),
        "wall_time": result.wall_time,
    }

"""Hysteresis-loop metrics of the oscillation stage (ARCHITECTURE §5), pure functions of arrays and Datasets.

The drive is x(t) = x₀ sin ω(t − t₀). The oscillation is cut into cycles that start at upward zero crossings of
the displacement; a partial last cycle is dropped. Per cycle (SI units):

* ``dissipated_energy``   E_d = ∮ F dx [J]. ``force`` is the damper's reaction on the drive, positive resisting
  upward motion, so a dissipative loop runs clockwise in the (x, F) plane and E_d > 0;
* ``peak_force``          max |F| [N];
* ``secant_stiffness``    k_sec = (F_max − F_min)/(x_max − x_min) [N/m]. For a viscous ellipse F = k x + c ẋ this
  is √(k² + (c ω)²), not k: F_max is reached before x_max;
* ``stiffness_at_peak_displacement``  (F(x_max) − F(x_min))/(x_max − x_min) [N/m] (= k for the ellipse);
* ``stored_energy``       E_s = ½ k_sec x₀² [J];
* ``loss_factor``         η = E_d/(2π E_s);  ``equivalent_damping_ratio`` ζ = η/2;
* ``equivalent_viscous_damping``  c_eq = E_d/(π ω x₀²) [N s/m];
* ``ledger_dissipated_energy``  friction + local-damping dissipation over the cycle, from the energy ledger [J];
* ``cycle_drive_work``    work done by the drive over the cycle, from the ledger [J].

Steady state: the first cycle from which E_d changes from one cycle to the next by less than a relative
tolerance (relative to the median |E_d|) for all later cycles.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from vppsim.engine.result import STAGE_CODES

OSCILLATE_CODE = STAGE_CODES["oscillate"]

#: Per-cycle variables of :func:`cycle_metrics`: name -> (units, long name).
CYCLE_VARIABLES: dict[str, tuple[str, str]] = {
    "cycle_start_time": ("s", "time of the upward zero crossing that starts the cycle"),
    "cycle_end_time": ("s", "time of the upward zero crossing that ends the cycle"),
    "amplitude": ("m", "displacement amplitude x0 of the cycle (least-squares sinusoid)"),
    "angular_frequency": ("rad s-1", "angular frequency 2 pi / cycle duration"),
    "dissipated_energy": ("J", "energy dissipated in the cycle, loop area integral of force d(displacement)"),
    "peak_force": ("N", "largest absolute force in the cycle"),
    "maximum_force": ("N", "largest force in the cycle"),
    "minimum_force": ("N", "smallest force in the cycle"),
    "secant_stiffness": ("N m-1", "(F_max - F_min) / (x_max - x_min)"),
    "stiffness_at_peak_displacement": ("N m-1", "(F(x_max) - F(x_min)) / (x_max - x_min)"),
    "stored_energy": ("J", "0.5 secant_stiffness amplitude^2"),
    "loss_factor": ("1", "dissipated_energy / (2 pi stored_energy)"),
    "equivalent_damping_ratio": ("1", "loss_factor / 2"),
    "equivalent_viscous_damping": ("N s m-1", "dissipated_energy / (pi angular_frequency amplitude^2)"),
    "ledger_dissipated_energy": ("J", "friction plus local-damping dissipation over the cycle (energy ledger)"),
    "cycle_drive_work": ("J", "work done by the drive over the cycle (energy ledger)"),
    "quasi_static_indicator": (
        "1",
        "largest |force - force_fixed| over the cycle / peak_force: 0 when the fixed side carries what the drive "
        "applies (a quasi-static drive, weight aside); NaN without force_fixed",
    ),
}

#: Metrics averaged over the steady cycles by :func:`steady_state_statistics` and :func:`summary`.
STEADY_METRICS: tuple[str, ...] = (
    "dissipated_energy",
    "peak_force",
    "secant_stiffness",
    "stiffness_at_peak_displacement",
    "stored_energy",
    "loss_factor",
    "equivalent_damping_ratio",
    "equivalent_viscous_damping",
    "ledger_dissipated_energy",
    "cycle_drive_work",
    "amplitude",
)

DEFAULT_STEADY_TOLERANCE = 0.05
DEFAULT_MINIMUM_STEADY_CYCLES = 3

#: Half-width of the Schmitt trigger that finds zero crossings, as a fraction of the displacement amplitude: noise
#: smaller than this cannot produce a spurious crossing.
CROSSING_HYSTERESIS = 0.2

#: A cycle whose amplitude is below this fraction of the largest cycle amplitude is a rest period, not a cycle.
MINIMUM_AMPLITUDE_FRACTION = 0.5

#: A cycle boundary may lie this fraction of a period outside the samples (rounding of the last sample time).
BOUNDARY_SLACK = 1e-3


class LoopDataError(ValueError):
    """Loop data that cannot be analysed; the message says what is wrong and how to fix it."""


class MeasuredLoopError(LoopDataError):
    """A measured-loop CSV file that cannot be read as time, displacement and force columns."""


def _as_float_array(values: Any, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise LoopDataError(f"'{name}' must be a 1-D series, got shape {array.shape}.")
    return array


def _amplitude_scale(displacement: np.ndarray) -> float:
    """Robust half peak-to-peak of the displacement (percentiles ignore single noisy samples)."""
    low, high = np.percentile(displacement, [1.0, 99.0])
    return 0.5 * float(high - low)


def upward_zero_crossings(time: np.ndarray, displacement: np.ndarray) -> np.ndarray:
    """Times (s) at which the displacement crosses zero upwards, shape (K,).

    A Schmitt trigger (±:data:`CROSSING_HYSTERESIS` of the amplitude) decides that a crossing happened; its time is
    interpolated at the last ≤ 0 → > 0 sign change before the signal rose above the upper threshold, so noise
    around zero produces one crossing, not many.
    """
    time = _as_float_array(time, "time")
    displacement = _as_float_array(displacement, "displacement")
    if displacement.size < 2:
        return np.empty(0)
    scale = _amplitude_scale(displacement)
    if scale <= 0.0:
        return np.empty(0)
    threshold = CROSSING_HYSTERESIS * scale
    indices = np.arange(displacement.size)
    # Index of the most recent sample with x <= 0, for every sample (-1 before the first one).
    last_non_positive = np.maximum.accumulate(np.where(displacement <= 0.0, indices, -1))
    crossings = []
    armed = displacement[0] < threshold
    for index in np.flatnonzero((displacement > threshold) | (displacement < -threshold)):
        if displacement[index] < -threshold:
            armed = True
            continue
        if not armed:
            continue
        armed = False
        before = last_non_positive[index]
        if before < 0:
            # The series starts above zero: the crossing happened before the first sample.
            continue
        x0, x1 = displacement[before], displacement[before + 1]
        t0, t1 = time[before], time[before + 1]
        crossings.append(t0 + (t1 - t0) * (0.0 - x0) / (x1 - x0))
    return np.asarray(crossings, dtype=np.float64)


def _fit_sinusoid(time: np.ndarray, displacement: np.ndarray, angular_frequency: float) -> tuple[float, float]:
    """Least-squares x ≈ R sin(ω t + φ) + offset; returns (R, φ)."""
    design = np.column_stack(
        [np.sin(angular_frequency * time), np.cos(angular_frequency * time), np.ones_like(time)]
    )
    (sine, cosine, _), *_ = np.linalg.lstsq(design, displacement, rcond=None)
    return float(math.hypot(sine, cosine)), float(math.atan2(cosine, sine))


def cycle_boundaries(time: np.ndarray, displacement: np.ndarray, *, frequency: float | None = None) -> np.ndarray:
    """Start/end times (s) of the full drive cycles in the series, shape (n_cycles + 1,).

    The drive frequency ``frequency`` (Hz) is estimated from the upward zero crossings when not given. The phase
    comes from a least-squares sinusoid at that frequency, so boundaries are exact for a clean drive and robust to
    noise; the boundaries are then the upward crossings t_k = (2π k − φ)/ω that lie within the samples. A partial
    cycle at either end is dropped. Raises :class:`LoopDataError` when no full cycle is found.
    """
    time = _as_float_array(time, "time")
    displacement = _as_float_array(displacement, "displacement")
    if time.shape != displacement.shape:
        raise LoopDataError(f"time {time.shape} and displacement {displacement.shape} have different lengths.")
    if time.size < 8:
        raise LoopDataError(f"Only {time.size} samples in the oscillation; a loop needs many samples per cycle.")
    if frequency is None:
        crossings = upward_zero_crossings(time, displacement)
        if crossings.size < 2:
            raise LoopDataError(
                "Fewer than two upward zero crossings of the displacement: the series holds less than one full "
                "drive cycle (or the displacement is not centred on zero). Record at least one full cycle, or pass "
                "the drive frequency explicitly."
            )
        frequency = (crossings.size - 1) / (crossings[-1] - crossings[0])
    if not frequency > 0.0:
        raise LoopDataError(f"The drive frequency must be positive, got {frequency} Hz.")
    angular_frequency = 2.0 * math.pi * frequency
    _, phase = _fit_sinusoid(time, displacement, angular_frequency)
    period = 1.0 / frequency
    slack = BOUNDARY_SLACK * period
    first = math.ceil((angular_frequency * (time[0] - slack) + phase) / (2.0 * math.pi))
    last = math.floor((angular_frequency * (time[-1] + slack) + phase) / (2.0 * math.pi))
    boundaries = (2.0 * math.pi * np.arange(first, last + 1) - phase) / angular_frequency
    if boundaries.size < 2:
        raise LoopDataError(
            f"No full drive cycle of {period:.6g} s between t = {time[0]:.6g} s and t = {time[-1]:.6g} s."
        )
    return boundaries


def _window(time: np.ndarray, series: list[np.ndarray], start: float, end: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """Samples strictly inside (start, end) plus values interpolated at both ends, so cycles tile exactly."""
    inside = (time > start) & (time < end)
    window_time = np.concatenate([[start], time[inside], [end]])
    return window_time, [np.concatenate([[np.interp(start, time, s)], s[inside], [np.interp(end, time, s)]]) for s in series]


def loop_area(displacement: np.ndarray, force: np.ndarray) -> float:
    """∮ F dx (J) of a sampled closed path by the trapezoidal rule; > 0 for a clockwise (dissipative) loop."""
    displacement = np.asarray(displacement, dtype=np.float64)
    force = np.asarray(force, dtype=np.float64)
    return float(np.sum(0.5 * (force[1:] + force[:-1]) * np.diff(displacement)))


def _increment(time: np.ndarray, cumulative: np.ndarray | None, start: float, end: float) -> float:
    if cumulative is None:
        return math.nan
    return float(np.interp(end, time, cumulative) - np.interp(start, time, cumulative))


def _quasi_static_indicator(
    time: np.ndarray, force: np.ndarray, fixed_force: np.ndarray | None, start: float, end: float
) -> float:
    """max |F_driven - F_fixed| / max |F_driven| over the samples of the cycle (start, end); NaN without F_fixed
    or when it is not finite (a run.nc of an older vppsim)."""
    if fixed_force is None or not np.all(np.isfinite(fixed_force)):
        return math.nan
    _, (driven, fixed) = _window(time, [force, fixed_force], start, end)
    peak = float(np.abs(driven).max())
    return float(np.abs(driven - fixed).max()) / peak if peak > 0 else math.nan


def steady_state_start(
    dissipated_energy: np.ndarray,
    *,
    relative_tolerance: float = DEFAULT_STEADY_TOLERANCE,
    minimum_cycles: int = DEFAULT_MINIMUM_STEADY_CYCLES,
) -> int | None:
    """Index of the first steady cycle, or None when fewer than ``minimum_cycles`` cycles are steady.

    Steady from cycle k: for every j ≥ k, |E_d[j+1] − E_d[j]| < ``relative_tolerance`` × median |E_d|.
    """
    energies = np.asarray(dissipated_energy, dtype=np.float64)
    if energies.size < minimum_cycles:
        return None
    scale = float(np.median(np.abs(energies)))
    if scale == 0.0:
        return 0
    unsteady_changes = np.flatnonzero(np.abs(np.diff(energies)) >= relative_tolerance * scale)
    start = int(unsteady_changes[-1]) + 1 if unsteady_changes.size else 0
    return start if energies.size - start >= minimum_cycles else None


def cycle_metrics_from_arrays(
    time: np.ndarray,
    displacement: np.ndarray,
    force: np.ndarray,
    *,
    frequency: float | None = None,
    ledger_dissipation: np.ndarray | None = None,
    drive_work: np.ndarray | None = None,
    fixed_force: np.ndarray | None = None,
    relative_tolerance: float = DEFAULT_STEADY_TOLERANCE,
    minimum_steady_cycles: int = DEFAULT_MINIMUM_STEADY_CYCLES,
) -> xr.Dataset:
    """Per-cycle loop metrics of one oscillation, as a Dataset on a ``cycle`` dimension (numbers 1..n).

    ``time``, ``displacement``, ``force``: (T,) series in s, m, N. ``ledger_dissipation`` (T,) cumulative
    friction + damping dissipation [J] and ``drive_work`` (T,) cumulative drive work [J] are optional; without
    them the ledger variables are NaN. ``fixed_force`` (T,) [N], the damper's force on its fixed side, gives the
    quasi-static indicator (NaN without it). ``frequency`` [Hz] is estimated when None. Variables are those of
    :data:`CYCLE_VARIABLES` plus ``steady`` (0/1 flag; its attributes say whether a steady state was reached).
    """
    time = _as_float_array(time, "time")
    displacement = _as_float_array(displacement, "displacement")
    force = _as_float_array(force, "force")
    if not (time.shape == displacement.shape == force.shape):
        raise LoopDataError(
            f"time {time.shape}, displacement {displacement.shape} and force {force.shape} must have one length."
        )
    if np.any(np.diff(time) <= 0):
        raise LoopDataError("Time must increase strictly from sample to sample.")
    finite = np.isfinite(displacement) & np.isfinite(force)
    if not np.all(finite):
        raise LoopDataError(f"{int(np.count_nonzero(~finite))} samples of displacement or force are NaN or infinite.")
    boundaries = cycle_boundaries(time, displacement, frequency=frequency)
    cumulative_dissipation = None if ledger_dissipation is None else _as_float_array(ledger_dissipation, "ledger")
    cumulative_drive_work = None if drive_work is None else _as_float_array(drive_work, "drive_work")
    on_fixed_side = None if fixed_force is None else _as_float_array(fixed_force, "fixed_force")

    rows: dict[str, list[float]] = {name: [] for name in CYCLE_VARIABLES}
    for start, end in zip(boundaries[:-1], boundaries[1:]):
        window_time, (x, f) = _window(time, [displacement, force], start, end)
        angular_frequency = 2.0 * math.pi / (end - start)
        amplitude, _ = _fit_sinusoid(window_time, x, angular_frequency)
        energy = loop_area(x, f)
        displacement_range = float(x.max() - x.min())
        secant = (float(f.max()) - float(f.min())) / displacement_range if displacement_range > 0 else math.nan
        at_peaks = (
            (float(f[np.argmax(x)]) - float(f[np.argmin(x)])) / displacement_range
            if displacement_range > 0
            else math.nan
        )
        stored = 0.5 * secant * amplitude**2
        loss = energy / (2.0 * math.pi * stored) if stored > 0 else math.nan
        values = {
            "cycle_start_time": start,
            "cycle_end_time": end,
            "amplitude": amplitude,
            "angular_frequency": angular_frequency,
            "dissipated_energy": energy,
            "peak_force": float(np.abs(f).max()),
            "maximum_force": float(f.max()),
            "minimum_force": float(f.min()),
            "secant_stiffness": secant,
            "stiffness_at_peak_displacement": at_peaks,
            "stored_energy": stored,
            "loss_factor": loss,
            "equivalent_damping_ratio": 0.5 * loss,
            "equivalent_viscous_damping": energy / (math.pi * angular_frequency * amplitude**2)
            if amplitude > 0
            else math.nan,
            "ledger_dissipated_energy": _increment(time, cumulative_dissipation, start, end),
            "cycle_drive_work": _increment(time, cumulative_drive_work, start, end),
            "quasi_static_indicator": _quasi_static_indicator(time, force, on_fixed_side, start, end),
        }
        for name, value in values.items():
            rows[name].append(float(value))

    columns = {name: np.asarray(values) for name, values in rows.items()}
    # Windows where the drive stood still (samples before or after the motion) are no cycles.
    moving = columns["amplitude"] >= MINIMUM_AMPLITUDE_FRACTION * columns["amplitude"].max()
    columns = {name: values[moving] for name, values in columns.items()}
    cycle_numbers = np.arange(1, int(moving.sum()) + 1, dtype=np.int32)
    data_vars = {
        name: xr.Variable(("cycle",), columns[name], {"units": units, "long_name": long_name})
        for name, (units, long_name) in CYCLE_VARIABLES.items()
    }
    start = steady_state_start(
        columns["dissipated_energy"],
        relative_tolerance=relative_tolerance,
        minimum_cycles=minimum_steady_cycles,
    )
    steady = np.zeros(cycle_numbers.size, dtype=np.int8)
    if start is not None:
        steady[start:] = 1
    data_vars["steady"] = xr.Variable(
        ("cycle",),
        steady,
        {
            "long_name": "cycle belongs to the steady state",
            "flag_values": np.array([0, 1], dtype=np.int8),
            "flag_meanings": "transient steady",
            "steady_state_reached": int(start is not None),
            "steady_relative_tolerance": float(relative_tolerance),
            "minimum_steady_cycles": int(minimum_steady_cycles),
        },
    )
    coords = {"cycle": xr.Variable(("cycle",), cycle_numbers, {"long_name": "drive cycle number (1 = first)"})}
    return xr.Dataset(data_vars, coords=coords)


def oscillation_samples(dataset: xr.Dataset) -> xr.Dataset:
    """The samples of the oscillation stage of a run dataset, plus the sample just before it (the drive's start
    state, x = 0), so the first cycle starts inside the data. A dataset without ``stage`` is returned whole."""
    if "stage" not in dataset.variables:
        return dataset
    oscillating = np.asarray(dataset["stage"].values) == OSCILLATE_CODE
    indices = np.flatnonzero(oscillating)
    if indices.size == 0:
        raise LoopDataError(
            "The run has no sample in the oscillate stage (it stopped before the drive started); there is no loop "
            "to analyse."
        )
    first = max(int(indices[0]) - 1, 0)
    return dataset.isel(time=np.concatenate([[first], indices]) if first < indices[0] else indices)


def drive_frequency(dataset: xr.Dataset) -> float | None:
    """Drive frequency [Hz] recorded by the backend (attribute ``drive_frequency``), None when absent."""
    value = dataset.attrs.get("drive_frequency")
    return float(value) if value is not None else None


def drive_underpressure(dataset: xr.Dataset) -> float:
    """Median underpressure [Pa] during the oscillation (NaN when the run has no underpressure history)."""
    if "underpressure" not in dataset.variables:
        return math.nan
    try:
        samples = oscillation_samples(dataset)
    except LoopDataError:
        samples = dataset
    values = np.asarray(samples["underpressure"].values, dtype=np.float64)
    return float(np.median(values)) if values.size else math.nan


def cycle_metrics(
    dataset: xr.Dataset,
    *,
    frequency: float | None = None,
    relative_tolerance: float = DEFAULT_STEADY_TOLERANCE,
    minimum_steady_cycles: int = DEFAULT_MINIMUM_STEADY_CYCLES,
) -> xr.Dataset:
    """Per-cycle loop metrics of a run dataset (see :func:`cycle_metrics_from_arrays`).

    Uses the oscillation stage only; the frequency defaults to the run's ``drive_frequency`` attribute and is
    estimated when that is absent. The ledger variables come from ``friction_dissipation`` +
    ``damping_dissipation`` and ``drive_work`` when present.
    """
    samples = oscillation_samples(dataset)
    for name in ("displacement", "force"):
        if name not in samples.variables:
            raise LoopDataError(f"The dataset has no '{name}' variable; a loop needs displacement and force.")
    ledger = None
    if "friction_dissipation" in samples.variables and "damping_dissipation" in samples.variables:
        ledger = samples["friction_dissipation"].values + samples["damping_dissipation"].values
    return cycle_metrics_from_arrays(
        samples["time"].values,
        samples["displacement"].values,
        samples["force"].values,
        frequency=frequency if frequency is not None else drive_frequency(dataset),
        ledger_dissipation=ledger,
        drive_work=samples["drive_work"].values if "drive_work" in samples.variables else None,
        fixed_force=samples["force_fixed"].values if "force_fixed" in samples.variables else None,
        relative_tolerance=relative_tolerance,
        minimum_steady_cycles=minimum_steady_cycles,
    )


def add_cycle_metrics(dataset: xr.Dataset, **options: Any) -> xr.Dataset:
    """``dataset`` with the variables of :func:`cycle_metrics` merged in on the ``cycle`` dimension (replacing
    any earlier ones). ``options`` go to :func:`cycle_metrics`."""
    metrics = cycle_metrics(dataset, **options)
    stale = [name for name in (*metrics.data_vars, "cycle") if name in dataset.variables]
    return dataset.drop_vars(stale).merge(metrics, combine_attrs="override")


#: The variables :func:`add_cycle_metrics` stores in a run.nc, on its ``cycle`` dimension.
STORED_CYCLE_VARIABLES: tuple[str, ...] = (*CYCLE_VARIABLES, "steady")

#: Attribute of a finished run.nc whose loop metrics could not be computed: "not computed: <why>"
#: (written by :func:`vppsim.pipeline._with_cycle_metrics`).
CYCLE_METRICS_ATTRIBUTE = "cycle_metrics"
_NOT_COMPUTED = "not computed: "


def stored_cycle_metrics(dataset: xr.Dataset) -> xr.Dataset | None:
    """The per-cycle metrics a run dataset stores (every :data:`STORED_CYCLE_VARIABLES` on ``cycle``), without
    the run's global attributes; None when it does not store all of them."""
    if not all(name in dataset.data_vars and dataset[name].dims == ("cycle",) for name in STORED_CYCLE_VARIABLES):
        return None
    metrics = dataset[list(STORED_CYCLE_VARIABLES)]
    metrics.attrs = {}
    return metrics


def run_cycle_metrics(dataset: xr.Dataset, *, frequency: float | None = None) -> xr.Dataset:
    """The per-cycle loop metrics of a run dataset, as its run.nc stores them: ``vppsim run`` adds them to every
    run it finishes (:func:`add_cycle_metrics`, in the same write as the histories), and the readers (``vppsim
    ls``, ``vppsim metrics``, the report, the accuracy study) take them from there instead of recomputing them.

    They are computed from the histories (:func:`cycle_metrics`) only where run.nc does not store them:

    * a partial run.nc — the checkpoint of a running or killed run, or a run the runtime guard stopped: only a
      completed run gets stored metrics, so these show the full cycles recorded so far;
    * a run.nc written by an older vppsim, from before the metrics were stored (or without all of today's
      :data:`STORED_CYCLE_VARIABLES`);
    * when ``frequency`` [Hz] is given: the stored metrics are cut at the run's own drive frequency.

    Raises :class:`LoopDataError` when there is no loop: for a finished run whose metrics could not be computed
    when it was stored, with the reason run.nc keeps (attribute ``cycle_metrics``), without trying again.
    """
    if frequency is None:
        stored = stored_cycle_metrics(dataset)
        if stored is not None:
            return stored
        note = str(dataset.attrs.get(CYCLE_METRICS_ATTRIBUTE, ""))
        if note.startswith(_NOT_COMPUTED):
            raise LoopDataError(note[len(_NOT_COMPUTED) :])
    return cycle_metrics(dataset, frequency=frequency)


def steady_cycle_mask(metrics: xr.Dataset) -> np.ndarray:
    """Boolean (n_cycles,) mask of the steady cycles; without a steady state, the last
    ``minimum_steady_cycles`` cycles (or all when fewer) stand in for it."""
    steady = np.asarray(metrics["steady"].values, dtype=bool)
    if steady.any():
        return steady
    count = int(metrics["steady"].attrs.get("minimum_steady_cycles", DEFAULT_MINIMUM_STEADY_CYCLES))
    fallback = np.zeros(steady.size, dtype=bool)
    fallback[-count:] = True
    return fallback


def steady_state_statistics(metrics: xr.Dataset) -> dict[str, dict[str, Any]]:
    """Mean and standard deviation of each :data:`STEADY_METRICS` variable over the steady cycles.

    Returns {name: {"mean": float, "std": float, "units": str}}; NaN metrics (no ledger) give NaN.
    """
    mask = steady_cycle_mask(metrics)
    statistics = {}
    for name in STEADY_METRICS:
        values = np.asarray(metrics[name].values, dtype=np.float64)[mask]
        finite = values[np.isfinite(values)]
        statistics[name] = {
            "mean": float(finite.mean()) if finite.size else math.nan,
            "std": float(finite.std(ddof=1)) if finite.size > 1 else (0.0 if finite.size else math.nan),
            "units": metrics[name].attrs.get("units", ""),
        }
    return statistics


def _json_number(value: float) -> float | None:
    """NaN and infinities are not JSON; they become null."""
    return float(value) if math.isfinite(value) else None


def summary(metrics: xr.Dataset, *, source: str | None = None) -> dict[str, Any]:
    """JSON-serialisable summary of per-cycle metrics (the output of ``vppsim metrics FILE --json``).

    Keys: ``source``, ``cycles``, ``steady_state_reached``, ``steady_cycles`` (cycle numbers averaged over),
    ``steady`` ({metric: {mean, std, units}}), ``per_cycle`` ({metric: [values]}), ``units`` ({metric: units}).
    """
    mask = steady_cycle_mask(metrics)
    statistics = steady_state_statistics(metrics)
    per_cycle = {
        name: [_json_number(float(value)) for value in metrics[name].values] for name in CYCLE_VARIABLES
    }
    return {
        "source": source,
        "cycles": int(metrics.sizes["cycle"]),
        "steady_state_reached": bool(metrics["steady"].attrs.get("steady_state_reached", int(mask.any()))),
        "steady_relative_tolerance": float(metrics["steady"].attrs.get("steady_relative_tolerance", math.nan)),
        "steady_cycles": [int(number) for number in metrics["cycle"].values[mask]],
        "steady": {
            name: {"mean": _json_number(entry["mean"]), "std": _json_number(entry["std"]), "units": entry["units"]}
            for name, entry in statistics.items()
        },
        "per_cycle": per_cycle,
        "units": {name: units for name, (units, _) in CYCLE_VARIABLES.items()},
    }


_CSV_COLUMNS = ("time", "displacement", "force")
_CSV_EXPECTATION = (
    "A measured loop is a CSV file whose first row names the columns 'time', 'displacement' and 'force' "
    "(SI units: s, m, N; any order; extra columns are ignored), followed by one numeric row per sample in "
    "time order, for example 'time,displacement,force' then '0.0,0.0,1.2'."
)


def read_measured_loop(path: Path | str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (time [s], displacement [m], force [N]) columns, each of shape (T,), of a measured loop in a CSV file
    with a header row naming the columns ``time``, ``displacement`` and ``force`` (case-insensitive, any order,
    other columns ignored).

    Raises :class:`MeasuredLoopError` for a missing file or column or a non-numeric value.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            rows = list(csv.reader(handle))
    except OSError as error:
        raise MeasuredLoopError(f"Cannot read the measured loop {path}: {error}. {_CSV_EXPECTATION}") from error
    if not rows:
        raise MeasuredLoopError(f"{path} is empty. {_CSV_EXPECTATION}")
    header = [name.strip().lower() for name in rows[0]]
    missing = [name for name in _CSV_COLUMNS if name not in header]
    if missing:
        raise MeasuredLoopError(
            f"{path} lacks the column(s) {', '.join(repr(name) for name in missing)}; its header row has "
            f"{', '.join(repr(name) for name in header) or 'no names'}. {_CSV_EXPECTATION}"
        )
    positions = [header.index(name) for name in _CSV_COLUMNS]
    columns: list[list[float]] = [[], [], []]
    for line_number, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        try:
            values = [float(row[position]) for position in positions]
        except (IndexError, ValueError) as error:
            raise MeasuredLoopError(
                f"{path}, line {line_number}: cannot read numbers from {row!r} ({error}). {_CSV_EXPECTATION}"
            ) from error
        for column, value in zip(columns, values):
            column.append(value)
    time, displacement, force = (np.asarray(column, dtype=np.float64) for column in columns)
    return time, displacement, force


def metrics_from_csv(path: Path | str, *, frequency: float | None = None, **options: Any) -> xr.Dataset:
    """Per-cycle metrics of a measured loop in a CSV file (columns as :func:`read_measured_loop` reads them).

    ``options`` go to :func:`cycle_metrics_from_arrays`. Raises :class:`MeasuredLoopError` for a missing file or
    column, a non-numeric value, or data without a full cycle.
    """
    columns = read_measured_loop(path)
    try:
        return cycle_metrics_from_arrays(*columns, frequency=frequency, **options)
    except LoopDataError as error:
        raise MeasuredLoopError(f"{path}: {error} {_CSV_EXPECTATION}") from error

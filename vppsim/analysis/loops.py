"""Hysteresis-loop metrics of the oscillation stage (ARCHITECTURE §5), pure functions of arrays and Datasets.

The drive is x(t) = x₀ r(t) sin ω(t − t₀), r ramping from 0 to 1 over the first ``drive_ramp_cycles`` cycles (1
after them). The oscillation is cut into cycles that start at upward zero crossings of the displacement; a partial
last cycle is dropped. ``force`` is the damper's reaction on the drive, positive resisting upward motion, so a
dissipative loop runs clockwise in the (x, F) plane. Per cycle (SI units):

* ``dissipated_energy``   E_d [J], the energy the damper dissipates in the cycle: the drive's work over the cycle,
  the increment of the energy ledger's cumulative ``drive_work`` (summed every time step, so exact: no sampling
  error). Over a steady cycle the stored energies return to their values, so the drive's work is what friction and
  damping dissipate. Where there is no ``drive_work`` history (a measured loop), E_d is the sampled loop area;
  the attribute ``computed_from`` of the variable says which;
* ``loop_area``           ∮ F dx of the sampled force and displacement (trapezoidal rule) [J]: the cross-check of
  E_d, equal to it up to the sampling error;
* ``peak_force``          max |F| [N];
* ``secant_stiffness``    k_sec = (F_max − F_min)/(x_max − x_min) [N/m]. For a viscous ellipse F = k x + c ẋ this
  is √(k² + (c ω)²), not k: F_max is reached before x_max;
* ``stiffness_at_peak_displacement``  (F(x_max) − F(x_min))/(x_max − x_min) [N/m] (= k for the ellipse);
* ``stored_energy``       E_s = ½ k_sec x₀² [J];
* ``loss_factor``         η = E_d/(2π E_s);  ``equivalent_damping_ratio`` ζ = η/2;
* ``equivalent_viscous_damping``  c_eq = E_d/(π ω x₀²) [N s/m];
* ``cycle_friction_dissipation``, ``cycle_damping_dissipation``  [J]: the increments over the cycle of the
  ledger's cumulative contact-friction and local-damping dissipation;
* ``damping_share``       local damping / (friction + local damping) over the cycle [1]: the part of the loop's
  dissipation that is numerical (Cundall's local damping) rather than the granules' friction;
* ``foil_elastic_share``  the foil links' share of the energy the cycle's stroke stores [1]: the second
  difference E(x_max) + E(x_min) − 2 E(x_0) of link_elastic_energy over that of elastic_energy, x_0 the cycle's
  start (its upward zero crossing). For E = E₀ + F₀ x + ½ k x² it is k_links / k: the pre-stress a pressurised
  foil holds (E₀, F₀) cancels, so it says how much of the loop's stiffness is the envelope's;
* ``quasi_static_indicator``  max |F − F_fixed| / max |F| over the cycle [1] (F_fixed the damper's force on its
  fixed side).

Flags on ``cycle``: ``in_drive_ramp`` (the first ⌈drive_ramp_cycles⌉ cycles of the drive, whose amplitude is still
ramping in) and ``steady``. Steady state: among the cycles after the ramp, the first cycle from which E_d changes
from one cycle to the next by less than a relative tolerance (relative to the median |E_d|) for all later cycles.
A cycle inside the ramp is never steady, and never stands in for the steady state either
(:func:`steady_cycle_mask`).

:func:`quasi_static_warnings` turns the steady cycles' metrics and the run's inertial number into the sentences a
run warns with when its loop is not the quasi-static, friction-made loop it is meant to be.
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
    "dissipated_energy": (
        "J",
        "energy dissipated in the cycle: the drive's work over the cycle (energy ledger; the sampled loop area "
        "where there is no drive_work history)",
    ),
    "loop_area": (
        "J",
        "loop area integral of force d(displacement) over the samples (cross-check of dissipated_energy)",
    ),
    "peak_force": ("N", "largest absolute force in the cycle"),
    "maximum_force": ("N", "largest force in the cycle"),
    "minimum_force": ("N", "smallest force in the cycle"),
    "secant_stiffness": ("N m-1", "(F_max - F_min) / (x_max - x_min)"),
    "stiffness_at_peak_displacement": ("N m-1", "(F(x_max) - F(x_min)) / (x_max - x_min)"),
    "stored_energy": ("J", "0.5 secant_stiffness amplitude^2"),
    "loss_factor": ("1", "dissipated_energy / (2 pi stored_energy)"),
    "equivalent_damping_ratio": ("1", "loss_factor / 2"),
    "equivalent_viscous_damping": ("N s m-1", "dissipated_energy / (pi angular_frequency amplitude^2)"),
    "cycle_friction_dissipation": ("J", "energy dissipated by contact friction over the cycle (energy ledger)"),
    "cycle_damping_dissipation": ("J", "energy dissipated by local damping over the cycle (energy ledger)"),
    "damping_share": (
        "1",
        "cycle_damping_dissipation / (cycle_friction_dissipation + cycle_damping_dissipation): the numerical part "
        "of the loop's dissipation",
    ),
    "foil_elastic_share": (
        "1",
        "the foil links' share of the energy the stroke stores: E(x_max) + E(x_min) - 2 E(x_0) of "
        "link_elastic_energy over that of elastic_energy (x_0 the cycle's start), k_links / k for quadratic "
        "energies; NaN without link_elastic_energy",
    ),
    "quasi_static_indicator": (
        "1",
        "largest |force - force_fixed| over the cycle / peak_force: 0 when the fixed side carries what the drive "
        "applies (a quasi-static drive, weight aside); NaN without force_fixed",
    ),
}

#: Metrics averaged over the steady cycles by :func:`steady_state_statistics` and :func:`summary`.
STEADY_METRICS: tuple[str, ...] = (
    "dissipated_energy",
    "loop_area",
    "peak_force",
    "secant_stiffness",
    "stiffness_at_peak_displacement",
    "stored_energy",
    "loss_factor",
    "equivalent_damping_ratio",
    "equivalent_viscous_damping",
    "cycle_friction_dissipation",
    "cycle_damping_dissipation",
    "damping_share",
    "foil_elastic_share",
    "quasi_static_indicator",
    "amplitude",
)

DEFAULT_STEADY_TOLERANCE = 0.05
DEFAULT_MINIMUM_STEADY_CYCLES = 3

#: Half-width of the Schmitt trigger that finds zero crossings, as a fraction of the displacement amplitude: noise
#: smaller than this cannot produce a spurious crossing.
CROSSING_HYSTERESIS = 0.2

#: A cycle whose amplitude is below this fraction of the largest cycle amplitude is a rest period, not a cycle
#: (cycles inside the drive's amplitude ramp are kept, flagged ``in_drive_ramp``).
MINIMUM_AMPLITUDE_FRACTION = 0.5

#: A cycle boundary may lie this fraction of a period outside the samples (rounding of the last sample time).
BOUNDARY_SLACK = 1e-3

#: Largest mean quasi_static_indicator of the steady cycles of a quasi-static drive. F − F_fixed is the weight of
#: the sample plus the force that accelerates it (M a of its centre of mass, the mass scaling included). The
#: weight is below 1e-3 of the peak force in the shipped studies (quick: 1.4 g of granules, 0.014 N against
#: F_peak ≈ 46 N), so an indicator above 0.05 is inertia: the two ends of the sample are loaded 5 % apart, and
#: the friction inside it, proportional to the normal forces, with them, an error of the size of the 5 %
#: cycle-to-cycle tolerance of the steady state. Measured (numba, seed 1): the quick study at its defaults, at the
#: quasi-static bound I = 1e-3, has 0.0085 in its last cycles, so a drive the inertial number calls quasi-static
#: stays a factor 6 below the limit (the largest difference over a cycle includes the contact forces' chatter).
QUASI_STATIC_INDICATOR_LIMIT = 0.05

#: Quasi-static bound of the inertial number I = γ̇ d √(ρ S_g / p) (GDR MiDi 2004: below 1e-3 a granular flow's
#: friction does not depend on the rate; the rate sweep in README's "Accuracy and cost" finds E_d rising with I
#: above it).
QUASI_STATIC_INERTIAL_NUMBER = 1e-3

#: Largest mean damping_share of the steady cycles (issue 15's target): local damping is a numerical device, and
#: the loop's dissipation must be the granules' friction, not it.
DAMPING_SHARE_LIMIT = 0.02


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


def estimated_frequency(time: np.ndarray, displacement: np.ndarray) -> float:
    """Drive frequency [Hz] of (T,) ``time`` [s] and ``displacement`` [m] series: full cycles between the first
    and the last upward zero crossing over the time between them. Raises :class:`LoopDataError` for fewer than two
    crossings."""
    crossings = upward_zero_crossings(time, displacement)
    if crossings.size < 2:
        raise LoopDataError(
            "Fewer than two upward zero crossings of the displacement: the series holds less than one full "
            "drive cycle (or the displacement is not centred on zero). Record at least one full cycle, or pass "
            "the drive frequency explicitly."
        )
    return float((crossings.size - 1) / (crossings[-1] - crossings[0]))


def cycle_boundaries(
    time: np.ndarray,
    displacement: np.ndarray,
    *,
    frequency: float | None = None,
    phase_fit_start: float | None = None,
) -> np.ndarray:
    """Start/end times (s) of the full drive cycles in the series, shape (n_cycles + 1,).

    The drive frequency ``frequency`` (Hz) is estimated from the upward zero crossings when not given. The phase
    comes from a least-squares sinusoid at that frequency, so boundaries are exact for a clean drive and robust to
    noise; the boundaries are then the upward crossings t_k = (2π k − φ)/ω that lie within the samples. The fit
    leaves out the samples before ``phase_fit_start`` [s] (the drive's amplitude ramp, whose growing amplitude
    biases the fitted phase by up to 1 % of a period, enough to lose the last cycle) when a full period of samples
    lies after it. A partial cycle at either end is dropped. Raises :class:`LoopDataError` when no full cycle is
    found.
    """
    time = _as_float_array(time, "time")
    displacement = _as_float_array(displacement, "displacement")
    if time.shape != displacement.shape:
        raise LoopDataError(f"time {time.shape} and displacement {displacement.shape} have different lengths.")
    if time.size < 8:
        raise LoopDataError(f"Only {time.size} samples in the oscillation; a loop needs many samples per cycle.")
    if frequency is None:
        frequency = estimated_frequency(time, displacement)
    if not frequency > 0.0:
        raise LoopDataError(f"The drive frequency must be positive, got {frequency} Hz.")
    angular_frequency = 2.0 * math.pi * frequency
    period = 1.0 / frequency
    slack = BOUNDARY_SLACK * period
    fitted = np.ones(time.size, dtype=bool)
    if phase_fit_start is not None and time[-1] + slack - phase_fit_start >= period:
        fitted = time >= phase_fit_start
    _, phase = _fit_sinusoid(time[fitted], displacement[fitted], angular_frequency)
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
    """Change of a cumulative (T,) history over (start, end), interpolated at both ends; NaN without it."""
    if cumulative is None:
        return math.nan
    return float(np.interp(end, time, cumulative) - np.interp(start, time, cumulative))


def _share(part: float, other: float) -> float:
    """part / (part + other); NaN when the sum is not positive (or either is NaN)."""
    total = part + other
    return part / total if total > 0.0 else math.nan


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


def _foil_elastic_share(
    time: np.ndarray,
    displacement: np.ndarray,
    elastic_energy: np.ndarray | None,
    link_elastic_energy: np.ndarray | None,
    start: float,
    end: float,
) -> float:
    """The second difference E(x_max) + E(x_min) − 2 E(x_0) of link_elastic_energy over that of elastic_energy in
    [start, end], x_0 at the first sample (the cycle's upward zero crossing); NaN without either history, where
    link_elastic_energy is NaN (a run.nc of an older vppsim) or the stroke stores no energy."""
    if elastic_energy is None or link_elastic_energy is None:
        return math.nan
    inside = np.flatnonzero((time >= start) & (time <= end))
    if inside.size == 0:
        return math.nan
    peak, trough = inside[np.argmax(displacement[inside])], inside[np.argmin(displacement[inside])]

    def stroke(energy: np.ndarray) -> float:
        return float(energy[peak] + energy[trough] - 2.0 * energy[inside[0]])

    total, in_links = stroke(elastic_energy), stroke(link_elastic_energy)
    return in_links / total if math.isfinite(in_links) and total > 0.0 else math.nan


def drive_ramp_flags(
    cycle_start_times: np.ndarray, period: float, drive_start_time: float, drive_ramp_cycles: float
) -> np.ndarray:
    """Boolean (n_cycles,) flags of the cycles inside the drive's amplitude ramp: the cycle starting k periods
    [s] after ``drive_start_time`` [s] (k rounded to the nearest whole number) is inside when k <
    ⌈``drive_ramp_cycles``⌉."""
    if not drive_ramp_cycles > 0.0:
        return np.zeros(np.size(cycle_start_times), dtype=bool)
    drive_cycle = np.rint((np.asarray(cycle_start_times, dtype=np.float64) - drive_start_time) / period)
    return drive_cycle < math.ceil(drive_ramp_cycles)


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
    drive_work: np.ndarray | None = None,
    friction_dissipation: np.ndarray | None = None,
    damping_dissipation: np.ndarray | None = None,
    fixed_force: np.ndarray | None = None,
    elastic_energy: np.ndarray | None = None,
    link_elastic_energy: np.ndarray | None = None,
    drive_ramp_cycles: float = 0.0,
    drive_start_time: float | None = None,
    relative_tolerance: float = DEFAULT_STEADY_TOLERANCE,
    minimum_steady_cycles: int = DEFAULT_MINIMUM_STEADY_CYCLES,
) -> xr.Dataset:
    """Per-cycle loop metrics of one oscillation, as a Dataset on a ``cycle`` dimension (numbers 1..n).

    ``time``, ``displacement``, ``force``: (T,) series in s, m, N. The optional (T,) histories: ``drive_work``,
    ``friction_dissipation``, ``damping_dissipation`` the ledger's cumulative terms [J] (without ``drive_work``,
    E_d is the sampled loop area; without the other two, their per-cycle increments and the damping share are
    NaN); ``fixed_force`` [N], the damper's force on its fixed side, for the quasi-static indicator;
    ``elastic_energy`` and ``link_elastic_energy`` [J] for the foil's elastic share. The drive began at
    ``drive_start_time`` [s] (default ``time[0]``), its amplitude ramping in over ``drive_ramp_cycles`` cycles:
    the first ⌈drive_ramp_cycles⌉ cycles are flagged ``in_drive_ramp`` and never ``steady``. ``frequency`` [Hz] is
    estimated when None. Variables are those of :data:`CYCLE_VARIABLES` plus the 0/1 flags ``in_drive_ramp`` and
    ``steady`` (whose attributes say whether a steady state was reached).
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
    histories = {
        name: None if values is None else _as_float_array(values, name)
        for name, values in (
            ("drive_work", drive_work),
            ("friction_dissipation", friction_dissipation),
            ("damping_dissipation", damping_dissipation),
            ("fixed_force", fixed_force),
            ("elastic_energy", elastic_energy),
            ("link_elastic_energy", link_elastic_energy),
        )
    }
    drive_start = float(time[0]) if drive_start_time is None else float(drive_start_time)
    drive_ramp_cycles = float(drive_ramp_cycles) if math.isfinite(drive_ramp_cycles) else 0.0
    ramp_end = None
    if drive_ramp_cycles > 0.0:
        if frequency is None:
            frequency = estimated_frequency(time, displacement)
        ramp_end = drive_start + drive_ramp_cycles / frequency
    boundaries = cycle_boundaries(time, displacement, frequency=frequency, phase_fit_start=ramp_end)

    rows: dict[str, list[float]] = {name: [] for name in CYCLE_VARIABLES}
    for start, end in zip(boundaries[:-1], boundaries[1:]):
        window_time, (x, f) = _window(time, [displacement, force], start, end)
        angular_frequency = 2.0 * math.pi / (end - start)
        amplitude, _ = _fit_sinusoid(window_time, x, angular_frequency)
        sampled_area = loop_area(x, f)
        energy = (
            sampled_area if histories["drive_work"] is None else _increment(time, histories["drive_work"], start, end)
        )
        friction = _increment(time, histories["friction_dissipation"], start, end)
        damping = _increment(time, histories["damping_dissipation"], start, end)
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
            "loop_area": sampled_area,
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
            "cycle_friction_dissipation": friction,
            "cycle_damping_dissipation": damping,
            "damping_share": _share(damping, friction),
            "foil_elastic_share": _foil_elastic_share(
                time, displacement, histories["elastic_energy"], histories["link_elastic_energy"], start, end
            ),
            "quasi_static_indicator": _quasi_static_indicator(time, force, histories["fixed_force"], start, end),
        }
        for name, value in values.items():
            rows[name].append(float(value))

    columns = {name: np.asarray(values) for name, values in rows.items()}
    period = float(boundaries[1] - boundaries[0])
    in_ramp = drive_ramp_flags(columns["cycle_start_time"], period, drive_start, drive_ramp_cycles)
    # Windows where the drive stood still (samples before or after the motion) are no cycles; the ramp's small
    # cycles are the drive's own and keep their numbers.
    moving = in_ramp | (columns["amplitude"] >= MINIMUM_AMPLITUDE_FRACTION * columns["amplitude"].max())
    columns = {name: values[moving] for name, values in columns.items()}
    in_ramp = in_ramp[moving]
    cycle_numbers = np.arange(1, int(moving.sum()) + 1, dtype=np.int32)
    data_vars = {
        name: xr.Variable(("cycle",), columns[name], {"units": units, "long_name": long_name})
        for name, (units, long_name) in CYCLE_VARIABLES.items()
    }
    data_vars["dissipated_energy"].attrs["computed_from"] = (
        "loop_area (no drive_work history)" if histories["drive_work"] is None else "drive_work (energy ledger)"
    )
    ramp_count = int(in_ramp.sum())  # the ramp's cycles come first
    start = steady_state_start(
        columns["dissipated_energy"][ramp_count:],
        relative_tolerance=relative_tolerance,
        minimum_cycles=minimum_steady_cycles,
    )
    steady = np.zeros(cycle_numbers.size, dtype=np.int8)
    if start is not None:
        steady[ramp_count + start :] = 1
    data_vars["in_drive_ramp"] = xr.Variable(
        ("cycle",),
        in_ramp.astype(np.int8),
        {
            "long_name": "cycle lies inside the drive's amplitude ramp (never steady)",
            "flag_values": np.array([0, 1], dtype=np.int8),
            "flag_meanings": "full_amplitude ramp",
            "drive_ramp_cycles": drive_ramp_cycles,
        },
    )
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


def drive_start_time(dataset: xr.Dataset) -> float:
    """Time [s] the drive began: the first sample of the oscillate stage (the driver samples the stage's start),
    the first sample of a dataset without ``stage``."""
    times = np.asarray(dataset["time"].values, dtype=np.float64)
    if "stage" in dataset.variables:
        oscillating = np.flatnonzero(np.asarray(dataset["stage"].values) == OSCILLATE_CODE)
        if oscillating.size:
            return float(times[oscillating[0]])
    return float(times[0])


def drive_frequency(dataset: xr.Dataset) -> float | None:
    """Drive frequency [Hz] recorded by the backend (attribute ``drive_frequency``), None when absent."""
    value = dataset.attrs.get("drive_frequency")
    return float(value) if value is not None else None


def drive_ramp_cycles(dataset: xr.Dataset) -> float:
    """Cycles over which the drive's amplitude ramps in (attribute ``drive_ramp_cycles``); 0 when absent (runs of
    a vppsim from before the ramp)."""
    value = float(dataset.attrs.get("drive_ramp_cycles", 0.0))
    return value if math.isfinite(value) else 0.0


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


#: Histories of a run dataset that :func:`cycle_metrics` hands to :func:`cycle_metrics_from_arrays`:
#: history name -> keyword argument.
_HISTORY_ARGUMENTS: dict[str, str] = {
    "drive_work": "drive_work",
    "friction_dissipation": "friction_dissipation",
    "damping_dissipation": "damping_dissipation",
    "force_fixed": "fixed_force",
    "elastic_energy": "elastic_energy",
    "link_elastic_energy": "link_elastic_energy",
}


def cycle_metrics(
    dataset: xr.Dataset,
    *,
    frequency: float | None = None,
    relative_tolerance: float = DEFAULT_STEADY_TOLERANCE,
    minimum_steady_cycles: int = DEFAULT_MINIMUM_STEADY_CYCLES,
) -> xr.Dataset:
    """Per-cycle loop metrics of a run dataset (see :func:`cycle_metrics_from_arrays`).

    Uses the oscillation stage only; the frequency defaults to the run's ``drive_frequency`` attribute and is
    estimated when that is absent; the ramp is the run's ``drive_ramp_cycles`` attribute (0 when absent), from
    the first oscillate sample on. The ledger terms (``drive_work``, ``friction_dissipation``,
    ``damping_dissipation``), ``force_fixed``, ``elastic_energy`` and ``link_elastic_energy`` are used where the
    dataset has them.
    """
    samples = oscillation_samples(dataset)
    for name in ("displacement", "force"):
        if name not in samples.variables:
            raise LoopDataError(f"The dataset has no '{name}' variable; a loop needs displacement and force.")
    histories = {
        argument: samples[name].values for name, argument in _HISTORY_ARGUMENTS.items() if name in samples.variables
    }
    return cycle_metrics_from_arrays(
        samples["time"].values,
        samples["displacement"].values,
        samples["force"].values,
        frequency=frequency if frequency is not None else drive_frequency(dataset),
        drive_ramp_cycles=drive_ramp_cycles(dataset),
        drive_start_time=drive_start_time(dataset),
        relative_tolerance=relative_tolerance,
        minimum_steady_cycles=minimum_steady_cycles,
        **histories,
    )


def add_cycle_metrics(dataset: xr.Dataset, **options: Any) -> xr.Dataset:
    """``dataset`` with the variables of :func:`cycle_metrics` merged in on the ``cycle`` dimension (replacing
    any earlier ones). ``options`` go to :func:`cycle_metrics`."""
    metrics = cycle_metrics(dataset, **options)
    stale = [name for name in (*metrics.data_vars, "cycle") if name in dataset.variables]
    return dataset.drop_vars(stale).merge(metrics, combine_attrs="override")


#: The variables :func:`add_cycle_metrics` stores in a run.nc, on its ``cycle`` dimension.
STORED_CYCLE_VARIABLES: tuple[str, ...] = (*CYCLE_VARIABLES, "in_drive_ramp", "steady")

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
    """Boolean (n_cycles,) mask of the steady cycles; without a steady state, the last ``minimum_steady_cycles``
    cycles after the drive's ramp (or all of those when fewer) stand in for it. Cycles inside the ramp are never
    in the mask, so a run of ramp cycles only has an empty one."""
    steady = np.asarray(metrics["steady"].values, dtype=bool)
    if steady.any():
        return steady
    count = int(metrics["steady"].attrs.get("minimum_steady_cycles", DEFAULT_MINIMUM_STEADY_CYCLES))
    after_ramp = np.flatnonzero(~np.asarray(metrics["in_drive_ramp"].values, dtype=bool))
    fallback = np.zeros(steady.size, dtype=bool)
    fallback[after_ramp[-count:]] = True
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


def quasi_static_warnings(dataset: xr.Dataset) -> list[str]:
    """Sentences (one warning each, [] when none applies) on a run dataset whose drive was not the quasi-static,
    friction-made loop it is meant to be, judged on the steady cycles (:func:`steady_cycle_mask`) of the cycle
    metrics it holds (:func:`add_cycle_metrics`) and on its ``inertial_number`` attribute:

    * the mean ``quasi_static_indicator`` above :data:`QUASI_STATIC_INDICATOR_LIMIT` (the sample's inertia loads
      its two ends differently);
    * ``inertial_number`` above :data:`QUASI_STATIC_INERTIAL_NUMBER` (the granular flow is rate dependent);
    * the mean ``damping_share`` above :data:`DAMPING_SHARE_LIMIT` (local damping, not friction, makes part of
      E_d).

    A dataset without cycle metrics (none computed, or no full cycle) is judged on its inertial number alone;
    NaN metrics (a run.nc without force_fixed or the ledger) warn of nothing.
    """
    found = []
    inertial_number = float(dataset.attrs.get("inertial_number", math.nan))
    if inertial_number > QUASI_STATIC_INERTIAL_NUMBER:
        scaling = float(dataset.attrs.get("granule_mass_scaling", math.nan))
        with_scaling = f" with the granules' mass scaling S_g = {scaling:g}" if math.isfinite(scaling) else ""
        physical = float(dataset.attrs.get("physical_inertial_number", math.nan))
        frequency = float(dataset.attrs.get("drive_frequency", math.nan))
        slower = ""
        if physical > QUASI_STATIC_INERTIAL_NUMBER and math.isfinite(frequency):
            slower = (f"; even at physical masses (I = {physical:.3g}) it is quasi-static only at "
                      f"{frequency * QUASI_STATIC_INERTIAL_NUMBER / physical:.3g} Hz or below")
        found.append(
            f"the drive is not quasi-static: its inertial number I = {inertial_number:.3g}{with_scaling} is above "
            f"{QUASI_STATIC_INERTIAL_NUMBER:g}, where a granular packing's friction starts to depend on the rate, "
            f"so the loop and E_d depend on the drive frequency{slower}; lower excitation.frequency or "
            "numerics.mass_scaling.granules"
        )
    metrics = stored_cycle_metrics(dataset)
    if metrics is None:
        return found
    mask = steady_cycle_mask(metrics)
    if not mask.any():
        return found
    cycles = ", ".join(str(int(number)) for number in metrics["cycle"].values[mask])
    statistics = steady_state_statistics(metrics)
    indicator = statistics["quasi_static_indicator"]["mean"]
    if indicator > QUASI_STATIC_INDICATOR_LIMIT:
        found.append(
            f"the drive is not quasi-static: over the steady cycles ({cycles}) the forces on the driven and the "
            f"fixed side of the damper differ by {indicator:.3g} of the peak force (mean quasi_static_indicator, "
            f"above {QUASI_STATIC_INDICATOR_LIMIT:g}; the weight alone is far less), so the sample's inertia loads "
            "its two ends differently and shapes the loop; lower excitation.frequency or "
            "numerics.mass_scaling.granules"
        )
    share = statistics["damping_share"]["mean"]
    if share > DAMPING_SHARE_LIMIT:
        damping = float(dataset.attrs.get("local_damping_oscillate", math.nan))
        setting = f" (numerics.local_damping.oscillate = {damping:g})" if math.isfinite(damping) else ""
        found.append(
            f"local damping{setting} dissipates {share:.1%} of the loop's dissipation over the steady cycles "
            f"({cycles}), above the {DAMPING_SHARE_LIMIT:.0%} a friction loop allows (mean damping_share): that part "
            "of E_d is numerical, not the granules' friction; lower numerics.local_damping.oscillate"
        )
    return found


def _json_number(value: float) -> float | None:
    """NaN and infinities are not JSON; they become null."""
    return float(value) if math.isfinite(value) else None


def summary(metrics: xr.Dataset, *, source: str | None = None) -> dict[str, Any]:
    """JSON-serialisable summary of per-cycle metrics (the output of ``vppsim metrics FILE --json``).

    Keys: ``source``, ``cycles``, ``steady_state_reached``, ``steady_cycles`` (cycle numbers averaged over),
    ``drive_ramp_cycles`` (cycle numbers inside the drive's amplitude ramp), ``steady`` ({metric: {mean, std,
    units}}), ``per_cycle`` ({metric: [values]}), ``units`` ({metric: units}).
    """
    mask = steady_cycle_mask(metrics)
    statistics = steady_state_statistics(metrics)
    per_cycle = {
        name: [_json_number(float(value)) for value in metrics[name].values] for name in CYCLE_VARIABLES
    }
    in_ramp = np.asarray(metrics["in_drive_ramp"].values, dtype=bool)
    return {
        "source": source,
        "cycles": int(metrics.sizes["cycle"]),
        "steady_state_reached": bool(metrics["steady"].attrs.get("steady_state_reached", int(mask.any()))),
        "steady_relative_tolerance": float(metrics["steady"].attrs.get("steady_relative_tolerance", math.nan)),
        "steady_cycles": [int(number) for number in metrics["cycle"].values[mask]],
        "drive_ramp_cycles": [int(number) for number in metrics["cycle"].values[in_ramp]],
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

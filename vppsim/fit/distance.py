"""The distance between two steady hysteresis loops, the objective a calibration minimises.

A loop is reduced to its *shape* (:class:`LoopShape`): the steady cycles (as :mod:`vppsim.analysis.loops` flags
them; without a steady state its stand-in, the last cycles) are cut into their two branches, rising (dx/dt > 0:
the first and last quarter of a cycle, which starts at an upward zero crossing) and falling (the middle half),
each branch's force is resampled on a common displacement grid of :data:`GRID_POINTS` points evenly spaced over
±:data:`GRID_EXTENT` of the *measured* loop's amplitude (the turning points, where the branches meet, are left
out), and the resampled branches are averaged over the steady cycles. The steady means of the dissipated energy
E_d [J] and the secant stiffness k_sec [N/m] complete the shape. E_d is the sampled loop area ∮ F dx
(``loop_area``) for both loops: a measured loop has no energy ledger, so a run's ledger-exact E_d (its drive work)
would compare two different measures; the two agree up to the sampling error.

The distance of a simulated loop s from the measured loop m is the sum of three relative terms::

    D = ||F_s - F_m|| / ||F_m||  +  |E_d,s - E_d,m| / |E_d,m|  +  |k_sec,s - k_sec,m| / |k_sec,m|

with ||.|| the L2 norm over both branches' grid points (so the first term is the RMS force error over the RMS
measured force). 0 is a perfect fit; each term is a fraction (0.1 = 10 %). A trial run at several seeds is
compared through the mean of its seeds' shapes (:func:`mean_shape`), which averages the packing noise out before
the distance is taken.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from vppsim.analysis.loops import (
    LoopDataError,
    cycle_metrics_from_arrays,
    oscillation_samples,
    read_measured_loop,
    run_cycle_metrics,
    steady_cycle_mask,
)
from vppsim.store.catalog import read_run

GRID_POINTS = 41
"""Displacement grid points per branch."""

GRID_EXTENT = 0.9
"""The grid spans ± this fraction of the measured amplitude."""

RISING_QUARTERS = 0.25
"""A cycle (upward zero crossing to the next) rises over its first and last quarter, and falls in between."""


@dataclasses.dataclass(frozen=True)
class LoopShape:
    """A steady loop reduced for comparison: ``grid`` (G,) displacements [m], ``rising`` and ``falling`` (G,)
    branch forces [N] averaged over the steady cycles, and the steady means ``loop_area`` [J] (E_d as the sampled
    loop area), ``peak_force`` [N], ``secant_stiffness`` [N/m], ``loss_factor`` [-] and ``amplitude`` [m]."""

    grid: np.ndarray
    rising: np.ndarray
    falling: np.ndarray
    loop_area: float
    peak_force: float
    secant_stiffness: float
    loss_factor: float
    amplitude: float


@dataclasses.dataclass(frozen=True)
class LoopDistance:
    """The terms of :func:`loop_distance` (fractions) and their sum ``total``."""

    force: float
    loop_area: float
    secant_stiffness: float

    @property
    def total(self) -> float:
        """The objective: the sum of the three terms."""
        return self.force + self.loop_area + self.secant_stiffness


def displacement_grid(amplitude: float) -> np.ndarray:
    """The (:data:`GRID_POINTS`,) common grid [m] over ± :data:`GRID_EXTENT` × ``amplitude`` [m]."""
    return np.linspace(-GRID_EXTENT * amplitude, GRID_EXTENT * amplitude, GRID_POINTS)


def _branch_force(displacement: np.ndarray, force: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """One branch's force at the grid displacements (samples sorted by displacement, linear interpolation)."""
    order = np.argsort(displacement, kind="stable")
    return np.interp(grid, displacement[order], force[order])


def loop_shape(
    time: np.ndarray, displacement: np.ndarray, force: np.ndarray, metrics: xr.Dataset, grid: np.ndarray | None = None
) -> LoopShape:
    """The shape of a loop from its (T,) ``time`` [s], ``displacement`` [m] and ``force`` [N] samples and its
    per-cycle ``metrics`` (:func:`~vppsim.analysis.loops.cycle_metrics_from_arrays` of the same samples), on
    ``grid`` (default: :func:`displacement_grid` of the loop's own amplitude). Raises LoopDataError when no cycle
    is steady or stands in for the steady state (a drive of ramp cycles only)."""
    steady = steady_cycle_mask(metrics)
    if not steady.any():
        raise LoopDataError(
            "no cycle of the loop lies after the drive's amplitude ramp; run (or record) more cycles."
        )
    starts = np.asarray(metrics["cycle_start_time"].values)[steady]
    ends = np.asarray(metrics["cycle_end_time"].values)[steady]
    amplitude = float(np.mean(np.asarray(metrics["amplitude"].values)[steady]))
    grid = displacement_grid(amplitude) if grid is None else grid
    rising, falling = [], []
    for start, end in zip(starts, ends):
        inside = (time >= start) & (time <= end)
        phase = (time[inside] - start) / (end - start)
        up = (phase <= RISING_QUARTERS) | (phase >= 1.0 - RISING_QUARTERS)
        x, f = displacement[inside], force[inside]
        if up.sum() < 2 or (~up).sum() < 2:
            raise LoopDataError(
                f"the cycle from t = {start:.6g} s to {end:.6g} s has too few samples to cut into branches; record "
                "more samples per cycle."
            )
        rising.append(_branch_force(x[up], f[up], grid))
        falling.append(_branch_force(x[~up], f[~up], grid))

    def steady_mean(name: str) -> float:
        return float(np.mean(np.asarray(metrics[name].values, dtype=np.float64)[steady]))

    return LoopShape(
        grid=grid,
        rising=np.mean(rising, axis=0),
        falling=np.mean(falling, axis=0),
        loop_area=steady_mean("loop_area"),
        peak_force=steady_mean("peak_force"),
        secant_stiffness=steady_mean("secant_stiffness"),
        loss_factor=steady_mean("loop_area") / (math.pi * steady_mean("secant_stiffness") * amplitude**2),
        amplitude=amplitude,
    )


def measured_loop_shape(path: Path | str) -> LoopShape:
    """The shape of the measured loop in a CSV file (time, displacement, force; see
    :func:`~vppsim.analysis.loops.read_measured_loop`), on its own grid. Raises
    :class:`~vppsim.analysis.loops.MeasuredLoopError` for a file that holds no loop."""
    from vppsim.analysis.loops import MeasuredLoopError, metrics_from_csv

    time, displacement, force = read_measured_loop(path)
    metrics = metrics_from_csv(path)
    try:
        return loop_shape(time, displacement, force, metrics)
    except LoopDataError as error:
        raise MeasuredLoopError(f"{path}: {error}") from error


def run_loop_samples(dataset: xr.Dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time [s], displacement [m], force [N]) of a run's oscillation stage, each (T,)."""
    samples = oscillation_samples(dataset)
    return tuple(np.asarray(samples[name].values, dtype=np.float64) for name in ("time", "displacement", "force"))


def run_loop_shape(run_directory: Path | str, grid: np.ndarray) -> LoopShape:
    """The shape of the steady loop of the finished run in ``run_directory`` on ``grid`` [m], from the
    histories and the loop metrics its run.nc stores. Raises LoopDataError when the run has no loop."""
    dataset = read_run(run_directory)
    time, displacement, force = run_loop_samples(dataset)
    return loop_shape(time, displacement, force, run_cycle_metrics(dataset), grid)


def mean_shape(shapes: Sequence[LoopShape]) -> LoopShape:
    """The average of several shapes on one grid (a trial's seeds): branch forces and metrics averaged."""
    first = shapes[0]

    def mean(name: str) -> float:
        return float(np.mean([getattr(shape, name) for shape in shapes]))

    return LoopShape(
        grid=first.grid,
        rising=np.mean([shape.rising for shape in shapes], axis=0),
        falling=np.mean([shape.falling for shape in shapes], axis=0),
        loop_area=mean("loop_area"),
        peak_force=mean("peak_force"),
        secant_stiffness=mean("secant_stiffness"),
        loss_factor=mean("loss_factor"),
        amplitude=mean("amplitude"),
    )


def _relative(value: float, reference: float) -> float:
    return abs(value - reference) / abs(reference) if reference != 0.0 else math.inf


def loop_distance(simulated: LoopShape, measured: LoopShape) -> LoopDistance:
    """The distance of the module docstring between two shapes on the same grid."""
    if simulated.grid.shape != measured.grid.shape or not np.allclose(simulated.grid, measured.grid):
        raise ValueError("the shapes are resampled on different displacement grids")
    difference = np.concatenate([simulated.rising - measured.rising, simulated.falling - measured.falling])
    reference = np.concatenate([measured.rising, measured.falling])
    norm = float(np.linalg.norm(reference))
    return LoopDistance(
        force=float(np.linalg.norm(difference)) / norm if norm > 0 else math.inf,
        loop_area=_relative(simulated.loop_area, measured.loop_area),
        secant_stiffness=_relative(simulated.secant_stiffness, measured.secant_stiffness),
    )

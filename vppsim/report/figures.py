"""Report figures (matplotlib, Agg canvas, no pyplot state). Data are SI; axes show mm, N, mJ, kPa for reading.

Every function takes :class:`RunView` objects and returns a :class:`matplotlib.figure.Figure`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import xarray as xr
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.cm import ScalarMappable
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from vppsim.analysis.loops import LoopDataError, oscillation_samples, steady_cycle_mask
from vppsim.engine.result import STAGE_NAMES

MILLIMETRE = 1e3  # m -> mm
MILLIJOULE = 1e3  # J -> mJ
KILOPASCAL = 1e-3  # Pa -> kPa

#: Ledger terms drawn in the energy panel: variable -> legend label.
LEDGER_TERMS: dict[str, str] = {
    "drive_work": "drive work",
    "pressure_work": "pressure work",
    "gravity_work": "gravity work",
    "kinetic_energy": "kinetic energy",
    "elastic_energy": "elastic energy",
    "link_elastic_energy": "elastic energy of the foil links",
    "friction_dissipation": "friction dissipation",
    "damping_dissipation": "local-damping dissipation",
    "shear_kinematics_work": "work of the shear kinematics",
}

COLOUR_MAP = "viridis"
COLOUR_MAP_TOP = 0.85
MINIMUM_LABELLED_STAGE_FRACTION = 0.08
STAGE_SHADES = ("#f2f2f2", "#e4ecf5", "#f5ece0", "#ffffff")


@dataclasses.dataclass
class RunView:
    """One run as the report sees it: a label, its dataset, its per-cycle metrics (None without a full cycle),
    its drive underpressure [Pa] and a note (why metrics are missing, or the failure)."""

    label: str
    dataset: xr.Dataset
    metrics: xr.Dataset | None
    underpressure: float
    note: str = ""


def new_figure(width: float, height: float) -> Figure:
    """A figure on an Agg canvas (no global pyplot state, safe in worker processes)."""
    figure = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _colour_scale(runs: list[RunView]) -> tuple[Normalize, object]:
    pressures = [run.underpressure * KILOPASCAL for run in runs if math.isfinite(run.underpressure)]
    low, high = (min(pressures), max(pressures)) if pressures else (0.0, 1.0)
    if high <= low:
        low, high = low - 1.0, high + 1.0
    return Normalize(low, high), colormaps[COLOUR_MAP]


def _run_colour(run: RunView, norm: Normalize, colour_map) -> tuple:
    value = run.underpressure * KILOPASCAL if math.isfinite(run.underpressure) else norm.vmin
    # The top of viridis is a pale yellow that vanishes on white; stop short of it.
    return colour_map(COLOUR_MAP_TOP * norm(value))


def _add_underpressure_colour_bar(figure: Figure, axes, runs: list[RunView], norm: Normalize, colour_map) -> None:
    if len({run.underpressure for run in runs}) > 1:
        truncated = ListedColormap(colour_map(np.linspace(0.0, COLOUR_MAP_TOP, 256)))
        mappable = ScalarMappable(norm=norm, cmap=truncated)
        figure.colorbar(mappable, ax=axes, label="underpressure [kPa]")


def hysteresis_loops(runs: list[RunView]) -> Figure:
    """Force vs displacement of the oscillation (like the paper's Fig. 9): steady cycles bold, transient cycles
    faded, colour = underpressure."""
    figure = new_figure(7.0, 5.0)
    axes = figure.add_subplot()
    norm, colour_map = _colour_scale(runs)
    drawn = 0
    for run in runs:
        colour = _run_colour(run, norm, colour_map)
        try:
            samples = oscillation_samples(run.dataset)
        except LoopDataError:
            continue  # stopped before the drive: nothing to draw
        time = samples["time"].values
        displacement = samples["displacement"].values * MILLIMETRE
        force = samples["force"].values
        drawn += 1
        if run.metrics is None:
            axes.plot(displacement, force, color=colour, linewidth=0.7, alpha=0.35, label=run.label)
            continue
        steady = steady_cycle_mask(run.metrics)
        starts = run.metrics["cycle_start_time"].values
        ends = run.metrics["cycle_end_time"].values
        for index, (start, end) in enumerate(zip(starts, ends)):
            # One sample beyond each boundary, so that consecutive cycles join without a gap.
            first = max(int(np.searchsorted(time, start)) - 1, 0)
            inside = slice(first, int(np.searchsorted(time, end, side="right")) + 1)
            style = {"linewidth": 1.6, "alpha": 1.0} if steady[index] else {"linewidth": 0.7, "alpha": 0.3}
            label = run.label if index == len(starts) - 1 else None
            axes.plot(displacement[inside], force[inside], color=colour, label=label, **style)
    axes.axhline(0.0, color="0.6", linewidth=0.5)
    axes.axvline(0.0, color="0.6", linewidth=0.5)
    axes.set_xlabel("displacement [mm]")
    axes.set_ylabel("force on the drive [N]")
    all_steady = all(
        run.metrics is None or bool(run.metrics["steady"].attrs.get("steady_state_reached", 0)) for run in runs
    )
    # Without a steady state, the metrics average the last cycles: say which cycles the bold ones are.
    bold = "steady cycles" if all_steady else "steady cycles (the last ones where no steady state)"
    figure.suptitle("Hysteresis loops")
    axes.set_title(f"bold: {bold}; faded: earlier cycles", fontsize="small", color="0.3")
    if drawn == 0:
        axes.text(0.5, 0.5, "no oscillation recorded", transform=axes.transAxes, ha="center", color="0.5")
    elif len(runs) <= 8:
        axes.legend(fontsize="small", loc="upper left")
    _add_underpressure_colour_bar(figure, axes, runs, norm, colour_map)
    return figure


def _shade_ramp_cycles(axes, metrics: xr.Dataset) -> None:
    """A grey band over the cycles inside the drive's amplitude ramp (cycle numbers ± 0.5)."""
    ramp_cycles = metrics["cycle"].values[metrics["in_drive_ramp"].values.astype(bool)]
    if ramp_cycles.size:
        axes.axvspan(ramp_cycles.min() - 0.5, ramp_cycles.max() + 0.5, color="0.92", zorder=0)


def dissipated_energy_per_cycle(runs: list[RunView]) -> Figure:
    """Top: E_d per cycle (the drive's work; markers, filled = steady) with the sampled loop area (crosses) and
    the ledger's friction (dashed) and local-damping (dotted) dissipation. Bottom: the damping share, the foil's
    elastic share at peak displacement [%] and the quasi-static indicator (right axis). Cycles inside the drive's
    amplitude ramp are shaded."""
    figure = new_figure(7.0, 6.4)
    energy_axes, share_axes = figure.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    indicator_axes = share_axes.twinx()
    norm, colour_map = _colour_scale(runs)
    for run in runs:
        if run.metrics is None:
            continue
        colour = _run_colour(run, norm, colour_map)
        metrics = run.metrics
        cycles = metrics["cycle"].values
        _shade_ramp_cycles(energy_axes, metrics)
        _shade_ramp_cycles(share_axes, metrics)
        energy = metrics["dissipated_energy"].values * MILLIJOULE
        steady = steady_cycle_mask(metrics)
        energy_axes.plot(cycles, energy, color=colour, linewidth=1.0, label=run.label)
        energy_axes.plot(cycles[steady], energy[steady], "o", color=colour, markersize=5)
        energy_axes.plot(cycles[~steady], energy[~steady], "o", color=colour, markerfacecolor="white", markersize=5)
        energy_axes.plot(cycles, metrics["loop_area"].values * MILLIJOULE, "x", color=colour, markersize=6)
        energy_axes.plot(cycles, metrics["cycle_friction_dissipation"].values * MILLIJOULE, "--", color=colour,
                         linewidth=0.9)
        energy_axes.plot(cycles, metrics["cycle_damping_dissipation"].values * MILLIJOULE, ":", color=colour,
                         linewidth=1.2)
        share_axes.plot(cycles, metrics["damping_share"].values * 100.0, ":", marker="s", markersize=3.5,
                        color=colour, linewidth=1.0)
        share_axes.plot(cycles, metrics["foil_elastic_share"].values * 100.0, "-", marker="^", markersize=3.5,
                        color=colour, linewidth=1.0)
        indicator_axes.plot(cycles, metrics["quasi_static_indicator"].values, "-.", marker="d", markersize=3.5,
                            color=colour, linewidth=0.8, alpha=0.7)
    energy_axes.set_ylabel("energy per cycle [mJ]")
    energy_axes.set_title(
        "E_d = drive work (solid, filled = steady), loop area (x), friction (dashed), local damping (dotted); "
        "grey: drive ramp",
        fontsize="small",
    )
    energy_axes.set_ylim(bottom=0.0)
    if len(runs) <= 8:
        energy_axes.legend(fontsize="small")
    share_axes.set_xlabel("cycle")
    share_axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    share_axes.set_ylabel("share [%]")
    share_axes.set_ylim(bottom=0.0)
    share_axes.set_title(
        "damping share (squares), foil elastic share at peak (triangles); quasi-static indicator (diamonds, right)",
        fontsize="small",
    )
    indicator_axes.set_ylabel("quasi-static indicator [-]")
    indicator_axes.set_ylim(bottom=0.0)
    figure.suptitle("Dissipated energy per cycle")
    return figure


def underpressure_trends(runs: list[RunView]) -> Figure:
    """Steady dissipated energy, secant stiffness and loss factor vs underpressure (mean ± std of steady cycles).

    Markers take the underpressure colour of the other figures; a hollow marker is a run without a steady state,
    whose last cycles stand in for it."""
    panels = (
        ("dissipated_energy", MILLIJOULE, "dissipated energy per cycle [mJ]"),
        ("secant_stiffness", 1e-3, "secant stiffness [kN/m]"),
        ("loss_factor", 1.0, "loss factor η [-]"),
    )
    figure = new_figure(10.5, 3.6)
    analysed = sorted((run for run in runs if run.metrics is not None), key=lambda run: run.underpressure)
    norm, colour_map = _colour_scale(analysed)
    pressures = np.array([run.underpressure * KILOPASCAL for run in analysed])
    reached = [bool(run.metrics["steady"].attrs.get("steady_state_reached", 0)) for run in analysed]
    for position, (name, scale, label) in enumerate(panels, start=1):
        axes = figure.add_subplot(1, len(panels), position)
        means, deviations = [], []
        for run in analysed:
            values = run.metrics[name].values[steady_cycle_mask(run.metrics)] * scale
            means.append(values.mean())
            deviations.append(values.std(ddof=1) if values.size > 1 else 0.0)
        axes.plot(pressures, means, color="0.6", linewidth=1.0, zorder=1)
        for run, pressure, mean, deviation, steady in zip(analysed, pressures, means, deviations, reached):
            colour = _run_colour(run, norm, colour_map)
            axes.errorbar(pressure, mean, yerr=deviation, marker="o", markersize=7, capsize=3, color=colour,
                          markerfacecolor=colour if steady else "white", markeredgewidth=1.5, zorder=2)
        axes.set_xlabel("underpressure [kPa]")
        axes.set_ylabel(label)
        axes.grid(alpha=0.3)
    note = "" if all(reached) else "; hollow: no steady state, last cycles"
    figure.suptitle(f"Steady-state loop metrics vs underpressure (mean ± std over steady cycles{note})")
    return figure


def _shade_stages(axes, dataset: xr.Dataset, *, labelled: bool) -> None:
    """Background bands for the stages, so ledger changes can be read against build/fill/pressurise/oscillate."""
    if "stage" not in dataset:
        return
    time = dataset["time"].values
    stage = dataset["stage"].values
    if time.size == 0:
        return
    duration = time[-1] - time[0]
    changes = np.flatnonzero(np.diff(stage)) + 1
    starts = np.concatenate([[0], changes])
    ends = np.concatenate([changes, [time.size - 1]])
    for start, end in zip(starts, ends):
        code = int(stage[start])
        axes.axvspan(time[start], time[end], color=STAGE_SHADES[code % len(STAGE_SHADES)], zorder=0)
        # Names of short stages would overlap their neighbours' names.
        if labelled and time[end] - time[start] >= MINIMUM_LABELLED_STAGE_FRACTION * duration:
            axes.text(0.5 * (time[start] + time[end]), 1.0, STAGE_NAMES[code], transform=axes.get_xaxis_transform(),
                      ha="center", va="bottom", fontsize="x-small", color="0.4")


def energy_ledger(run: RunView) -> Figure:
    """Each ledger term vs time (top) and the closure residual (bottom), in mJ, with the stages shaded."""
    figure = new_figure(9.0, 5.5)
    terms_axes, residual_axes = figure.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    dataset = run.dataset
    time = dataset["time"].values
    for name, label in LEDGER_TERMS.items():
        if name in dataset and np.isfinite(dataset[name].values).any():  # an older run.nc reads NaN for later ones
            terms_axes.plot(time, dataset[name].values * MILLIJOULE, label=label, linewidth=1.1)
    _shade_stages(terms_axes, dataset, labelled=True)
    terms_axes.set_ylabel("energy [mJ]")
    terms_axes.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    terms_axes.set_title(f"Energy ledger: {run.label}", pad=14)
    if "energy_residual" in dataset:
        residual_axes.plot(time, dataset["energy_residual"].values * MILLIJOULE, color="C3", linewidth=1.0)
    _shade_stages(residual_axes, dataset, labelled=False)
    residual_axes.axhline(0.0, color="0.5", linewidth=0.5)
    residual_axes.set_ylabel("residual [mJ]")
    residual_axes.set_xlabel("time [s]")
    return figure

"""The cost frontier figure: error against wall time for every rung of an accuracy ladder.

matplotlib is imported here only (Agg backend, no display needed).
"""

from __future__ import annotations

import math
from pathlib import Path

from vppsim.accuracy.study import AccuracyTable

#: Errors of exactly zero (the reference) are drawn at this floor so a log axis can show them.
ERROR_FLOOR = 1e-4

#: Size of every accuracy figure (width, height) [in] and the resolution of its PNG [dots per inch].
FIGURE_SIZE = (6.4, 4.4)
FIGURE_DPI = 120


def _new_figure():
    """A new (figure, axes) pair of :data:`FIGURE_SIZE` on matplotlib's Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=FIGURE_SIZE, constrained_layout=True)


def _write_figure(figure, axes, path: Path | str, *, x_label: str, y_label: str, title: str) -> Path:
    """Finish an accuracy figure (log x axis, axis labels, title, legend), write it to ``path`` as a PNG of
    :data:`FIGURE_DPI` (parent directories created), close it and return the path."""
    import matplotlib.pyplot as plt

    axes.set_xscale("log")
    axes.set_xlabel(x_label)
    axes.set_ylabel(y_label)
    axes.set_title(title, fontsize=10)
    axes.legend(fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=FIGURE_DPI)
    plt.close(figure)
    return path


def plot_cost_frontier(table: AccuracyTable, path: Path | str) -> Path:
    """Write a log–log plot of relative error (E_d and peak force) against wall time [s] to ``path`` (PNG).

    The reference rung sits at the error floor; the tolerance is a dashed line; the recommended rung is
    circled. The cycle-to-cycle scatter of E_d of the reference (relative) and, when measured, the
    seed-to-seed spread are drawn dotted: errors below them are noise, not fidelity.
    """
    # Sorted by cost so the lines run along the frontier (wall times of a busy machine need not follow the ladder).
    rows = sorted(
        (row for row in table.rows if row.completed and math.isfinite(row.wall_time)), key=lambda row: row.wall_time
    )
    figure, axes = _new_figure()
    for name, marker, label in (
        ("dissipated_energy_error", "o", "dissipated energy per cycle"),
        ("peak_force_error", "s", "peak force"),
    ):
        times = [row.wall_time for row in rows]
        errors = [max(getattr(row, name), ERROR_FLOOR) for row in rows]
        axes.plot(times, errors, marker=marker, linestyle="-", label=label)
    for row in rows:
        axes.annotate(
            row.label.split("=", 1)[-1],
            (row.wall_time, max(row.worst_error, ERROR_FLOOR)),
            textcoords="offset points",
            xytext=(4, 4),
            fontsize=8,
        )
    axes.axhline(table.tolerance, color="black", linestyle="--", linewidth=1, label=f"tolerance {table.tolerance:g}")
    reference = table.reference
    if reference.completed and reference.dissipated_energy:
        scatter = reference.dissipated_energy_std / abs(reference.dissipated_energy)
        if scatter > 0:
            axes.axhline(scatter, color="grey", linestyle=":", linewidth=1, label="cycle-to-cycle scatter of E_d")
    energy_floor, _ = table.noise_floor
    if energy_floor == energy_floor and energy_floor > 0:  # not NaN
        axes.axhline(energy_floor, color="tab:red", linestyle=":", linewidth=1, label="seed-to-seed spread of E_d")
    if table.recommended is not None:
        chosen = table.row(table.recommended)
        axes.plot(
            [chosen.wall_time], [max(chosen.worst_error, ERROR_FLOOR)], marker="o", markersize=14,
            markerfacecolor="none", markeredgecolor="red", linestyle="none", label="cheapest within tolerance",
        )
    axes.set_yscale("log")
    return _write_figure(
        figure,
        axes,
        path,
        x_label="wall time of the run [s]",
        y_label="relative error against the finest rung",
        title=f"{table.study}: cost frontier along {table.field}",
    )


def plot_rate_dependence(points, path: Path | str, *, study: str = "") -> Path:
    """Write E_d per cycle [mJ] (± cycle-to-cycle std) against the inertial number I (log x) to ``path``,
    each point labelled with its drive frequency; the quasi-static bound I = 1e-3 is dashed.
    ``points``: :class:`vppsim.accuracy.rate.RatePoint` sequence. A point with I = inf (nothing confines the
    granules) has no place on the log axis and is left out."""
    done = [point for point in points if point.completed and math.isfinite(point.inertial_number)]
    figure, axes = _new_figure()
    axes.errorbar(
        [point.inertial_number for point in done],
        [1e3 * point.dissipated_energy for point in done],
        yerr=[1e3 * point.dissipated_energy_std for point in done],
        marker="o",
        capsize=3,
    )
    for point in done:
        axes.annotate(
            f"{point.frequency:g} Hz", (point.inertial_number, 1e3 * point.dissipated_energy),
            textcoords="offset points", xytext=(4, 4), fontsize=8,
        )
    axes.axvline(1e-3, color="grey", linestyle="--", linewidth=1, label="I = 1e-3 (quasi-static below)")
    return _write_figure(
        figure,
        axes,
        path,
        x_label="inertial number I = γ̇ d √(ρ/p)  (ρ with mass scaling)",
        y_label="dissipated energy per cycle [mJ]",
        title=f"{study}: rate dependence of the loop",
    )

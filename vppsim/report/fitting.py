"""Figures and HTML pages of ``vppsim calibrate`` and ``vppsim sensitivity`` (matplotlib, Agg canvas).

Data are SI; axes show mm, N, mJ, kN/m for reading. The pages are self-contained like ``report.html`` of
:mod:`vppsim.report.build` (figures embedded as base64 PNG, PDF beside them).
"""

from __future__ import annotations

import datetime as _datetime
import html
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from vppsim import __version__
from vppsim.report.build import FIGURE_DPI, _STYLE, _embedded_figure
from vppsim.report.figures import MILLIMETRE, new_figure
from vppsim.store.runs import write_text_atomic

if TYPE_CHECKING:
    from vppsim.fit.calibrate import CalibrationResult
    from vppsim.fit.sensitivity import SensitivityResult

REPORT_FILE = "report.html"
SENSITIVITY_FIGURE = "sensitivity_morris"


def _save(figure: Figure, out_dir: Path, stem: str) -> Path:
    """Write ``stem``.png and ``stem``.pdf atomically (temporary sibling, then rename); return the PNG."""
    for suffix in (".png", ".pdf"):
        path = out_dir / f"{stem}{suffix}"
        temporary = out_dir / f".{stem}{suffix}.{os.getpid()}.tmp"
        try:
            figure.savefig(temporary, dpi=FIGURE_DPI, format=suffix[1:])
            os.replace(temporary, path)
        finally:
            temporary.unlink(missing_ok=True)
    return out_dir / f"{stem}.png"


def loop_overlay(result: CalibrationResult) -> Figure:
    """The measured steady loop (mean branches) with the best trial's simulated loop (its seeds' mean) overlaid."""
    figure = new_figure(6.0, 4.5)
    axes = figure.add_subplot()
    for shape, label, style in (
        (result.measured, "measured", {"color": "black", "linewidth": 2.0}),
        (result.best_shape, f"best trial {result.best_trial}", {"color": "tab:red", "linestyle": "--"}),
    ):
        displacement = np.concatenate([shape.grid, shape.grid[::-1], shape.grid[:1]]) * MILLIMETRE
        force = np.concatenate([shape.rising, shape.falling[::-1], shape.rising[:1]])
        axes.plot(displacement, force, label=label, **style)
    axes.set_xlabel("displacement [mm]")
    axes.set_ylabel("force [N]")
    axes.set_title(f"steady loop, objective {result.best_value:.3g}")
    axes.legend()
    axes.grid(alpha=0.3)
    return figure


def objective_history(result: CalibrationResult) -> Figure:
    """The objective of every completed trial against its number, the running best, and the noise margin."""
    figure = new_figure(6.0, 4.0)
    axes = figure.add_subplot()
    rows = [row for row in result.trials if row["state"] == "COMPLETE"]
    numbers = np.array([row["trial"] for row in rows])
    values = np.array([row["objective"] for row in rows])
    axes.plot(numbers, values, "o", color="tab:blue", label="trial")
    axes.step(numbers, np.minimum.accumulate(values), where="post", color="tab:red", label="best so far")
    axes.axhspan(result.best_value, result.spread_threshold, color="tab:red", alpha=0.15,
                 label="not told from the best by the noise")
    axes.set_xlabel("trial")
    axes.set_ylabel("objective (loop distance)")
    axes.legend()
    axes.grid(alpha=0.3)
    return figure


def parameter_importance(result: CalibrationResult) -> Figure:
    """Horizontal bars of the parameter importances."""
    figure = new_figure(6.0, 0.6 + 0.5 * max(len(result.importances), 1))
    axes = figure.add_subplot()
    names = list(result.importances)
    axes.barh(names, [result.importances[name] for name in names], color="tab:green")
    axes.set_xlabel("importance")
    axes.invert_yaxis()
    return figure


def _number(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}g}" if math.isfinite(value) else "–"


def _page(title: str, body: list[str]) -> str:
    created = _datetime.datetime.now(_datetime.timezone.utc).isoformat(timespec="seconds")
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{_STYLE}</style></head><body>\n<h1>{html.escape(title)}</h1>\n"
        f"<p>generated {created} by vppsim {html.escape(__version__)}</p>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def _calibration_tables(result: CalibrationResult) -> list[str]:
    fits = "".join(
        f"<tr><td>{html.escape(fit.field)}</td><td>{_number(fit.best)}</td><td>{_number(fit.spread_low)} – "
        f"{_number(fit.spread_high)}</td><td>{'yes' if fit.resolved else 'no: too few trials within the margin'}"
        "</td></tr>"
        for fit in result.fits
    )
    measured, best = result.measured, result.best_shape
    metrics = "".join(
        f"<tr><td>{label}</td><td>{_number(getattr(measured, name) * scale)}</td>"
        f"<td>{_number(getattr(best, name) * scale)}</td></tr>"
        for label, name, scale in (
            ("E<sub>d</sub> as loop area [mJ]", "loop_area", 1e3),
            ("F<sub>peak</sub> [N]", "peak_force", 1.0),
            ("k<sub>sec</sub> [kN/m]", "secant_stiffness", 1e-3),
            ("η [-]", "loss_factor", 1.0),
        )
    )
    terms = ", ".join(f"{name} {value:.3g}" for name, value in result.best_terms.items())
    within = sum(row["within_noise_of_best"] for row in result.trials)
    return [
        "<h2>Fitted values</h2>",
        f"<p>Best trial {result.best_trial} of {len(result.trials)}: objective {result.best_value:.4g} ({terms}). "
        f"Spread: the range over the {within} completed trial(s) with an objective of at most "
        f"{result.spread_threshold:.3g}, the larger of the best plus the packing distance "
        f"{result.packing_distance:.3g} (between the best parameters' seed loops) and the mean of their objectives "
        f"at the noise seeds ({', '.join(f'{d:.3g}' for d in result.best_seed_distances)}) plus "
        f"{result.settings.noise_multiple:g} standard deviations.</p>",
        "<table><thead><tr><th>field</th><th>best</th><th>spread</th><th>resolved</th></tr></thead>"
        f"<tbody>{fits}</tbody></table>",
        "<h2>Noise floor</h2>",
        f"<p>The study's own values at {len(result.noise_distances)} seeds give objectives "
        f"{', '.join(f'{d:.3g}' for d in result.noise_distances)}: a noise floor (standard deviation) of "
        f"{result.noise_floor:.3g}; their E<sub>d</sub> (loop area) spreads by {result.noise_energy_spread:.1%} "
        f"((max − min)/mean). While searching, a trial within {result.settings.noise_multiple:g} floors "
        f"({result.margin:.3g}) of the best so far runs more seeds.</p>",
        "<h2>Measured and best loop</h2>",
        f"<table><thead><tr><th>metric</th><th>measured</th><th>best trial</th></tr></thead><tbody>{metrics}</tbody>"
        "</table>",
        "<h2>Cost</h2>",
        f"<p>{result.runs_run} run(s) run and {result.runs_reused} reused by this invocation; the calibration's runs "
        f"took {result.run_wall_time:.0f} s of wall time when they ran; this invocation {result.wall_time:.0f} s.</p>",
    ]


def write_calibration_report(result: CalibrationResult, out_dir: Path) -> Path:
    """The calibration's figures (PNG + PDF) and ``report.html`` in ``out_dir``; returns the page's path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = [
        (_save(loop_overlay(result), out_dir, "loop_overlay"), "Measured loop and the best simulated loop"),
        (_save(objective_history(result), out_dir, "objective"), "Objective against trials"),
    ]
    if result.importances:
        figures.append((_save(parameter_importance(result), out_dir, "importance"),
                        f"Parameter importance: {result.importance_note}"))
    body = [
        *_calibration_tables(result),
        f"<p>Importance: {html.escape(result.importance_note)}.</p>" if not result.importances else "",
        "<h2>Figures</h2>",
        *(_embedded_figure(png, caption) for png, caption in figures),
    ]
    return write_text_atomic(_page("vppsim calibration", body), out_dir / REPORT_FILE)


def sensitivity_figure(result: SensitivityResult) -> Figure:
    """μ* against σ of every parameter, one panel per output, with the noise level of one elementary effect."""
    from vppsim.fit.sensitivity import OUTPUTS

    figure = new_figure(9.0, 7.0)
    panels = figure.subplots(2, 2)
    for axes, (output, (label, unit, scale)) in zip(panels.flat, OUTPUTS.items()):
        for effect in (e for e in result.effects if e.output == output):
            axes.errorbar(effect.mu_star * scale, effect.sigma * scale, xerr=effect.mu_star_confidence * scale,
                          fmt="o", capsize=3, label=effect.field)
        noise = next(e.noise_effect for e in result.effects if e.output == output) * scale
        axes.axvline(noise, color="grey", linestyle=":", label="seed noise")
        axes.set_xlabel(f"μ* of {label} [{unit}]")
        axes.set_ylabel(f"σ [{unit}]")
        axes.set_xlim(left=0.0)
        axes.set_ylim(bottom=0.0)
        axes.grid(alpha=0.3)
    panels.flat[0].legend(fontsize="small")
    figure.suptitle(f"Morris elementary effects, study '{result.study}' ({result.trajectories} trajectories)")
    return figure


def sensitivity_section(result: SensitivityResult, figure_png: Path) -> list[str]:
    """The report section of a sensitivity study: its table and figure."""
    from vppsim.fit.sensitivity import OUTPUTS

    rows = []
    for effect in result.effects:
        label, unit, scale = OUTPUTS[effect.output]
        rows.append(
            f"<tr><td>{html.escape(effect.field)}</td><td>{label} [{unit}]</td>"
            f"<td>{_number(effect.mu_star * scale, 3)} ± {_number(effect.mu_star_confidence * scale, 2)}</td>"
            f"<td>{_number(effect.sigma * scale, 3)}</td><td>{_number(effect.noise_effect * scale, 3)}</td>"
            f"<td>{'yes' if effect.resolved else 'no'}</td></tr>"
        )
    return [
        "<h2>Sensitivity (Morris elementary effects)</h2>",
        f"<p>{result.trajectories} trajectories on {result.levels} levels: {result.runs} points, "
        f"{result.distinct_runs} distinct runs with the noise seeds {result.noise_seeds}; the runs took "
        f"{result.run_wall_time:.0f} s of wall time when they ran. μ* and σ: change of the output over the whole "
        "range of the parameter; noise: the elementary effect the seed scatter alone gives.</p>",
        "<table><thead><tr><th>parameter</th><th>output</th><th>μ* ± 95 %</th><th>σ</th><th>noise</th>"
        f"<th>resolved</th></tr></thead><tbody>{''.join(rows)}</tbody></table>",
        _embedded_figure(figure_png, "μ* against σ per output"),
    ]


def write_sensitivity_report(result: SensitivityResult, out_dir: Path) -> dict[str, Path]:
    """The sensitivity figure (PNG + PDF) and ``report.html`` with its section in ``out_dir``."""
    png = _save(sensitivity_figure(result), out_dir, SENSITIVITY_FIGURE)
    page = write_text_atomic(_page("vppsim sensitivity", sensitivity_section(result, png)), out_dir / REPORT_FILE)
    return {"figure": png, "report": page}

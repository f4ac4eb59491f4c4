"""``make_report``: figures (PNG + PDF), ``metrics.csv``, ``cycle_metrics.csv`` and one self-contained
``report.html`` (figures embedded as base64 PNG) for one or many runs: the runs' warnings in a box on top, the
steady loop metrics, one table of per-cycle metrics per run, the figures and the provenance."""

from __future__ import annotations

import base64
import csv
import datetime as _datetime
import html
import math
import re
from pathlib import Path

import xarray as xr
from ruamel.yaml import YAML, YAMLError

from vppsim import __version__
from vppsim.analysis.catalog import provenance, run_warnings
from vppsim.analysis.loops import (
    CYCLE_VARIABLES,
    STEADY_METRICS,
    LoopDataError,
    drive_underpressure,
    oscillation_samples,
    run_cycle_metrics,
    steady_cycle_mask,
    steady_state_statistics,
)
from vppsim.report.figures import (
    KILOPASCAL,
    MILLIJOULE,
    RunView,
    dissipated_energy_per_cycle,
    energy_ledger,
    hysteresis_loops,
    underpressure_trends,
)
from vppsim.store.catalog import find_run_files, read_run
from vppsim.store.runs import RUN_FILE

REPORT_FILE = "report.html"
METRICS_FILE = "metrics.csv"
CYCLE_METRICS_FILE = "cycle_metrics.csv"
FIGURE_DPI = 150

#: Provenance table columns: attribute -> heading.
PROVENANCE_COLUMNS: dict[str, str] = {
    "backend": "backend",
    "vppsim_version": "vppsim",
    "engine_version": "engine",
    "spec_hash": "spec hash",
    "seed": "seed",
    "time_step": "time step [s]",
    "threads": "threads",
    "wall_time": "wall time [s]",
    "particle_steps": "particle steps",
    "completed": "completed",
    "host": "host",
}

PERCENT = 100.0  # 1 -> %

#: Metrics table of the HTML page: metric -> (heading, display scale from SI).
DISPLAYED_METRICS: dict[str, tuple[str, float]] = {
    "dissipated_energy": ("E<sub>d</sub> [mJ]", MILLIJOULE),
    "loop_area": ("loop area [mJ]", MILLIJOULE),
    "cycle_friction_dissipation": ("friction [mJ]", MILLIJOULE),
    "cycle_damping_dissipation": ("local damping [mJ]", MILLIJOULE),
    "damping_share": ("damping share [%]", PERCENT),
    "foil_elastic_share": ("foil elastic share at peak [%]", PERCENT),
    "quasi_static_indicator": ("quasi-static indicator [-]", 1.0),
    "peak_force": ("peak force [N]", 1.0),
    "secant_stiffness": ("k<sub>sec</sub> [kN/m]", 1e-3),
    "loss_factor": ("η [-]", 1.0),
    "equivalent_damping_ratio": ("ζ<sub>eq</sub> [-]", 1.0),
    "equivalent_viscous_damping": ("c<sub>eq</sub> [N s/m]", 1.0),
}

#: Per-cycle table of each run on the HTML page: metric -> (heading, display scale from SI).
DISPLAYED_CYCLE_METRICS: dict[str, tuple[str, float]] = {
    name: DISPLAYED_METRICS[name]
    for name in (
        "dissipated_energy",
        "loop_area",
        "cycle_friction_dissipation",
        "cycle_damping_dissipation",
        "damping_share",
        "foil_elastic_share",
        "quasi_static_indicator",
        "peak_force",
        "secant_stiffness",
    )
}


class ReportInputError(ValueError):
    """The report was given no run.nc file to read."""


def collect_run_files(paths: list[Path]) -> list[Path]:
    """run.nc files named directly or found below the given directories (sorted, without duplicates)."""
    found: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            matches = find_run_files(path)
            if not matches:
                raise ReportInputError(f"No {RUN_FILE} below {path}; pass run.nc files or directories holding them.")
            found.extend(matches)
        elif path.is_file():
            found.append(path)
        else:
            raise ReportInputError(f"{path} does not exist; pass run.nc files or directories holding them.")
    unique = list(dict.fromkeys(path.resolve() for path in found))
    if not unique:
        raise ReportInputError("No run given to the report.")
    return unique


def _run_label(dataset: xr.Dataset, path: Path, underpressure: float) -> str:
    study = str(dataset.attrs.get("study_name", path.parent.parent.name))
    pressure = f"{underpressure * KILOPASCAL:g} kPa" if math.isfinite(underpressure) else "no underpressure"
    return f"{study} · {pressure} · {path.parent.name[:8]}"


def requested_underpressure(dataset: xr.Dataset) -> float:
    """loading.underpressure [Pa] of the spec stored in a run dataset (NaN when absent or unreadable)."""
    try:
        spec = YAML(typ="safe").load(str(dataset.attrs.get("spec", "")))
        return float(spec["loading"]["underpressure"])
    except (YAMLError, TypeError, KeyError, ValueError):
        return math.nan


def run_underpressure(dataset: xr.Dataset) -> float:
    """The underpressure [Pa] a run is shown at: the median during the drive, or, for a run stopped before the
    drive (a killed or still running one), the underpressure its spec asks for, not the 0 Pa of its filling."""
    try:
        oscillation_samples(dataset)
    except LoopDataError:
        requested = requested_underpressure(dataset)
        if math.isfinite(requested):
            return requested
    return drive_underpressure(dataset)


def load_run(path: Path) -> RunView:
    """Read one run.nc into memory with the cycle metrics it stores (None, with a note, when it has no full
    cycle); computed from its histories only where run.nc stores none (a partial run.nc, or one of an older
    vppsim: see :func:`~vppsim.analysis.loops.run_cycle_metrics`)."""
    dataset = read_run(path)
    underpressure = run_underpressure(dataset)
    note = str(dataset.attrs.get("failure", ""))
    if int(dataset.attrs.get("completed", 0)) != 1:
        note = f"incomplete run{': ' + note if note else ''}"
    try:
        metrics = run_cycle_metrics(dataset)
    except LoopDataError as error:
        metrics = None
        note = f"{note}; {error}" if note else str(error)
    return RunView(_run_label(dataset, path, underpressure), dataset, metrics, underpressure, note)


def _save(figure, out_dir: Path, stem: str) -> Path:
    """Write ``stem``.png and ``stem``.pdf; return the PNG."""
    png = out_dir / f"{stem}.png"
    figure.savefig(png, dpi=FIGURE_DPI)
    figure.savefig(out_dir / f"{stem}.pdf")
    return png


def _file_stem(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "run"


def _write_metrics_csv(runs: list[RunView], paths: list[Path], out_dir: Path) -> tuple[Path, Path]:
    """metrics.csv: one row per run, steady mean and std of each metric (SI, units in the headings);
    cycle_metrics.csv: one row per run and cycle."""
    summary_path = out_dir / METRICS_FILE
    with open(summary_path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        units = {name: CYCLE_VARIABLES[name][0] for name in STEADY_METRICS}
        header = ["run", "path", "underpressure [Pa]", "cycles", "steady_cycles", "steady_state_reached"]
        for name in STEADY_METRICS:
            header += [f"{name}_mean [{units[name]}]", f"{name}_std [{units[name]}]"]
        writer.writerow([*header, "note"])
        for run, path in zip(runs, paths):
            row = [run.label, str(path), run.underpressure]
            if run.metrics is None:
                row += [0, 0, 0] + [math.nan] * (2 * len(STEADY_METRICS))
            else:
                statistics = steady_state_statistics(run.metrics)
                row += [
                    run.metrics.sizes["cycle"],
                    int(steady_cycle_mask(run.metrics).sum()),
                    int(run.metrics["steady"].attrs.get("steady_state_reached", 0)),
                ]
                for name in STEADY_METRICS:
                    row += [statistics[name]["mean"], statistics[name]["std"]]
            writer.writerow([*row, run.note])
    cycles_path = out_dir / CYCLE_METRICS_FILE
    with open(cycles_path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        names = list(CYCLE_VARIABLES)
        writer.writerow(["run", "underpressure [Pa]", "cycle", "steady", "in_drive_ramp",
                         *(f"{n} [{CYCLE_VARIABLES[n][0]}]" for n in names)])
        for run in runs:
            if run.metrics is None:
                continue
            steady = steady_cycle_mask(run.metrics)
            in_ramp = run.metrics["in_drive_ramp"].values
            for index, cycle in enumerate(run.metrics["cycle"].values):
                values = [float(run.metrics[name].values[index]) for name in names]
                writer.writerow([run.label, run.underpressure, int(cycle), int(steady[index]), int(in_ramp[index]),
                                 *values])
    return summary_path, cycles_path


def _format_number(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}g}" if math.isfinite(value) else "–"


def _metrics_table(runs: list[RunView]) -> str:
    headings = "".join(f"<th>{heading}</th>" for heading, _ in DISPLAYED_METRICS.values())
    rows = []
    for run in runs:
        cells = [f"<td>{html.escape(run.label)}</td>", f"<td>{_format_number(run.underpressure * KILOPASCAL)}</td>"]
        if run.metrics is None:
            cells += ["<td>0</td>"] + ["<td>–</td>"] * len(DISPLAYED_METRICS)
        else:
            statistics = steady_state_statistics(run.metrics)
            steady_count = int(steady_cycle_mask(run.metrics).sum())
            reached = run.metrics["steady"].attrs.get("steady_state_reached", 0)
            cells.append(f"<td>{steady_count}/{run.metrics.sizes['cycle']}{'' if reached else ' (not steady)'}</td>")
            for name, (_, scale) in DISPLAYED_METRICS.items():
                mean, deviation = statistics[name]["mean"] * scale, statistics[name]["std"] * scale
                cells.append(f"<td>{_format_number(mean)} ± {_format_number(deviation, 2)}</td>")
        cells.append(f"<td>{html.escape(run.note)}</td>")
        rows.append(f"<tr>{''.join(cells)}</tr>")
    return (
        '<table class="metrics"><thead><tr><th>run</th><th>underpressure [kPa]</th><th>steady cycles</th>'
        f"{headings}<th>note</th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _cycle_states(metrics: xr.Dataset) -> list[str]:
    """Per cycle: 'ramp' (inside the drive's amplitude ramp), 'steady' (a steady cycle, or one of the last cycles
    standing in for a steady state not reached), else 'transient'."""
    steady = steady_cycle_mask(metrics)
    in_ramp = metrics["in_drive_ramp"].values.astype(bool)
    return ["ramp" if ramp else ("steady" if counted else "transient") for ramp, counted in zip(in_ramp, steady)]


def _cycle_table(run: RunView) -> str:
    """The per-cycle metrics of one run (:data:`DISPLAYED_CYCLE_METRICS`), one row per cycle."""
    headings = "".join(f"<th>{heading}</th>" for heading, _ in DISPLAYED_CYCLE_METRICS.values())
    rows = []
    for index, state in enumerate(_cycle_states(run.metrics)):
        cells = [f"<td>{int(run.metrics['cycle'].values[index])}</td>", f"<td>{state}</td>"]
        for name, (_, scale) in DISPLAYED_CYCLE_METRICS.items():
            cells.append(f"<td>{_format_number(float(run.metrics[name].values[index]) * scale)}</td>")
        rows.append(f'<tr class="{state}">{"".join(cells)}</tr>')
    reached = bool(run.metrics["steady"].attrs.get("steady_state_reached", 0))
    note = "" if reached else " (no steady state: the last cycles after the ramp stand in for it)"
    return (
        f"<h3>{html.escape(run.label)}{note}</h3>"
        f'<table class="cycles"><thead><tr><th>cycle</th><th>state</th>{headings}</tr></thead>'
        f"<tbody>{''.join(rows)}</tbody></table>"
    )


def _warnings_box(runs: list[RunView]) -> str:
    """A box listing every run's warnings (the lines of its run.nc ``warnings`` attribute), or saying there are
    none."""
    warned = [(run, run_warnings(run.dataset)) for run in runs]
    warned = [(run, lines) for run, lines in warned if lines]
    if not warned:
        return '<div class="warnings none"><p>No run warns.</p></div>'
    sections = [
        f"<p><strong>{html.escape(run.label)}</strong></p><ul>"
        + "".join(f"<li>{html.escape(line)}</li>" for line in lines)
        + "</ul>"
        for run, lines in warned
    ]
    return f'<div class="warnings"><h2>Warnings</h2>{"".join(sections)}</div>'


def _provenance_table(runs: list[RunView], paths: list[Path]) -> str:
    headings = "".join(f"<th>{html.escape(heading)}</th>" for heading in PROVENANCE_COLUMNS.values())
    rows = []
    for run, path in zip(runs, paths):
        values = provenance(run.dataset)
        cells = "".join(f"<td>{html.escape(str(values.get(name, '')))}</td>" for name in PROVENANCE_COLUMNS)
        rows.append(f"<tr><td>{html.escape(run.label)}</td>{cells}<td>{html.escape(str(path))}</td></tr>")
    return (
        f'<table class="provenance"><thead><tr><th>run</th>{headings}<th>file</th></tr></thead>'
        f"<tbody>{''.join(rows)}</tbody></table>"
    )


def _embedded_figure(png: Path, caption: str) -> str:
    encoded = base64.b64encode(png.read_bytes()).decode("ascii")
    pdf = png.with_suffix(".pdf").name
    return (
        f'<figure><img src="data:image/png;base64,{encoded}" alt="{html.escape(caption)}">'
        f'<figcaption>{html.escape(caption)} (<a href="{html.escape(pdf)}">PDF</a>)</figcaption></figure>'
    )


_STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; max-width: 1200px; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; }
th { background: #f0f0f0; }
figure { margin: 1.5em 0; }
img { max-width: 100%; }
figcaption { color: #555; font-size: 0.9em; }
.warnings { border: 2px solid #c77700; background: #fff4e0; padding: 0.5em 1em; margin: 1em 0; }
.warnings.none { border-color: #8ab58a; background: #f0f8f0; }
.warnings h2 { margin: 0.2em 0; color: #8a4b00; }
tr.ramp td { color: #888; }
tr.steady td { font-weight: bold; }
"""


def make_report(paths: list[Path], out_dir: Path) -> Path:
    """Report on the runs in ``paths`` (run.nc files, or directories searched for them) into ``out_dir``.

    Writes hysteresis_loops, dissipated_energy_per_cycle, underpressure_trends (two runs or more) and one
    energy_ledger_<n> figure per run, each as PNG and PDF; metrics.csv and cycle_metrics.csv; and report.html,
    which embeds the PNGs and holds the metrics and provenance tables. Returns the path of report.html. Raises
    :class:`ReportInputError` when no run.nc is found.
    """
    run_paths = collect_run_files(list(paths))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    loaded = sorted(
        zip((load_run(path) for path in run_paths), run_paths),
        key=lambda pair: (math.isnan(pair[0].underpressure), pair[0].underpressure, str(pair[1])),
    )
    runs = [run for run, _ in loaded]
    run_paths = [path for _, path in loaded]

    figures: list[tuple[Path, str]] = []
    figures.append((_save(hysteresis_loops(runs), out_dir, "hysteresis_loops"), "Hysteresis loops"))
    if any(run.metrics is not None for run in runs):
        figures.append(
            (_save(dissipated_energy_per_cycle(runs), out_dir, "dissipated_energy_per_cycle"),
             "Dissipated energy per cycle")
        )
    if sum(run.metrics is not None for run in runs) >= 2:
        figures.append(
            (_save(underpressure_trends(runs), out_dir, "underpressure_trends"), "Steady metrics vs underpressure")
        )
    for number, run in enumerate(runs, start=1):
        stem = f"energy_ledger_{number}_{_file_stem(run.label)}"
        figures.append((_save(energy_ledger(run), out_dir, stem), f"Energy ledger: {run.label}"))
    _write_metrics_csv(runs, run_paths, out_dir)

    created = _datetime.datetime.now(_datetime.timezone.utc).isoformat(timespec="seconds")
    body = [
        "<h1>VPP damper simulation report</h1>",
        f"<p>{len(runs)} run(s); generated {created} by vppsim {html.escape(__version__)}. Loop metrics are means ± "
        "standard deviations over the steady cycles; per-cycle values are in "
        f'<a href="{CYCLE_METRICS_FILE}">{CYCLE_METRICS_FILE}</a>, run values in '
        f'<a href="{METRICS_FILE}">{METRICS_FILE}</a> (SI units).</p>',
        _warnings_box(runs),
        "<h2>Loop metrics</h2>",
        "<p>E<sub>d</sub> is the drive's work per cycle from the energy ledger (exact); the loop area, the sampled "
        "∮ F dx, is its cross-check. Friction and local damping are the ledger's dissipation per cycle, the damping "
        "share damping / (friction + damping); the foil elastic share is the foil links' part of the elastic energy "
        "at the cycle's largest displacement; the quasi-static indicator is max |F − F<sub>fixed</sub>| / F<sub>peak"
        "</sub> over the cycle (0 in a quasi-static drive, weight aside).</p>",
        _metrics_table(runs),
        "<h2>Per cycle</h2>",
        "<p>Bold: the steady cycles the means are taken over; grey: cycles inside the drive's amplitude ramp (never "
        "steady).</p>",
        *(_cycle_table(run) for run in runs if run.metrics is not None),
        "<h2>Figures</h2>",
        *(_embedded_figure(png, caption) for png, caption in figures),
        "<h2>Provenance</h2>",
        _provenance_table(runs, run_paths),
    ]
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>vppsim report</title>'
        f"<style>{_STYLE}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
    report_path = out_dir / REPORT_FILE
    report_path.write_text(page, encoding="utf-8")
    return report_path

"""The report of real runs: the quick study alone and a three-underpressure set.

The non-slow tests use tiny runs (the quick study shrunk by overrides, seconds each); the slow ones the quick
study as it is.
"""

from __future__ import annotations

import base64
import csv
import html.parser
import math

import pytest

from vppsim.report import make_report

UNDERPRESSURES_KPA = (20, 40, 60)

# Under `pytest -n 2 --dist loadgroup` the tests that use tiny real runs share one worker, hence one results root,
# so each tiny run happens once.
pytestmark = pytest.mark.xdist_group("tiny_real_runs")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class ReportPage(html.parser.HTMLParser):
    """The parts of report.html the tests look at: embedded images and the cells of each table by class."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.images: list[bytes] = []
        self.tables: dict[str, list[list[str]]] = {}
        self._table: str | None = None
        self._in_body = False
        self._cell: list[str] | None = None
        self.feed(text)

    def handle_starttag(self, tag, attributes):
        attributes = dict(attributes)
        if tag == "img" and attributes.get("src", "").startswith("data:image/png;base64,"):
            self.images.append(base64.b64decode(attributes["src"].split(",", 1)[1]))
        elif tag == "table":
            self._table = attributes.get("class", "")
            self.tables[self._table] = []
        elif tag == "tbody":
            self._in_body = True
        elif tag == "tr" and self._in_body:
            self.tables[self._table].append([])
        elif tag == "td" and self._in_body:
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tbody":
            self._in_body = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def assert_report_of(real_runs, paths, out_dir, *, run_count, expected_figures):
    """Render the report of ``paths`` (``run_count`` runs) and check figures, tables and metrics.csv; return the
    parsed page and the underpressures [kPa] of the metrics table."""
    report = make_report(paths, out_dir)
    page = ReportPage(report.read_text(encoding="utf-8"))
    figure_files = sorted(out_dir.glob("*.png"))
    stems = [path.stem for path in figure_files]
    for prefix in expected_figures:
        assert sum(stem.startswith(prefix) for stem in stems) == expected_figures[prefix], (prefix, stems)
    assert len(figure_files) == sum(expected_figures.values())
    # One embedded image per figure file, byte for byte, each a real plot.
    assert sorted(page.images) == sorted(path.read_bytes() for path in figure_files)
    for image in page.images:
        assert image.startswith(PNG_SIGNATURE) and len(image) > 20_000
    for path in figure_files:
        assert path.with_suffix(".pdf").read_bytes().startswith(b"%PDF")

    metrics_rows = page.tables["metrics"]
    assert len(metrics_rows) == run_count
    assert len(page.tables["provenance"]) == run_count
    pressures = [float(row[1]) for row in metrics_rows]
    assert pressures == sorted(pressures)
    for row in metrics_rows:
        dissipated_energy = float(row[3].split("±")[0])  # E_d [mJ], mean over the steady (or last) cycles
        assert dissipated_energy > 0.0
        assert "incomplete" not in row[-1]
    with open(out_dir / "metrics.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == run_count
    for row in rows:
        assert int(row["cycles"]) >= 2
        assert math.isfinite(float(row["secant_stiffness_mean [N m-1]"]))
        assert float(row["secant_stiffness_mean [N m-1]"]) > 0
    assert_numbers_are_the_runs(real_runs, rows, metrics_rows)
    return page, pressures


def assert_numbers_are_the_runs(real_runs, csv_rows, table_rows):
    """metrics.csv and the report's metrics table show what each run's run.nc stores (its per-cycle metrics,
    written when the run finished, over the cycles it flags steady)."""
    for row, cells in zip(csv_rows, table_rows):
        means = real_runs.stored_steady_means(row["path"])
        for name, value in means.items():
            unit = real_runs.STORED_METRIC_UNITS[name]
            assert float(row[f"{name}_mean [{unit}]"]) == pytest.approx(value, rel=1e-9), name
        assert float(cells[3].split("±")[0]) == pytest.approx(1e3 * means["dissipated_energy"], rel=1e-3)  # mJ, 4 digits


def single_run_figures():
    return {"hysteresis_loops": 1, "dissipated_energy_per_cycle": 1, "energy_ledger_": 1}


def pressure_set_figures():
    return {"hysteresis_loops": 1, "dissipated_energy_per_cycle": 1, "underpressure_trends": 1, "energy_ledger_": 3}


@pytest.fixture(scope="module")
def tiny_pressure_set(real_runs, real_results_root):
    """Tiny runs at 20, 40 and 60 kPa (60 kPa is the quick study's own underpressure: the plain tiny run)."""
    return [
        real_runs.tiny_run(real_results_root, *(() if kpa == 60 else (f"loading.underpressure={kpa * 1000}",)))
        for kpa in UNDERPRESSURES_KPA
    ]


def test_report_of_the_tiny_quick_study(real_runs, tiny_pressure_set, tmp_path):
    quick_run = tiny_pressure_set[-1]
    page, pressures = assert_report_of(real_runs, [quick_run], tmp_path / "report", run_count=1, expected_figures=single_run_figures())
    assert pressures == [60.0]
    assert page.tables["provenance"][0][1] == "numba"


def test_report_of_a_tiny_three_pressure_set(real_runs, tiny_pressure_set, tmp_path):
    results_root = tiny_pressure_set[0].parent
    # Given as run directories or as the study directory holding them, the report is the same set.
    for name, paths in (("runs", tiny_pressure_set), ("study", [results_root])):
        out_dir = tmp_path / name
        _, pressures = assert_report_of(real_runs, paths, out_dir, run_count=3, expected_figures=pressure_set_figures())
        assert pressures == [float(kpa) for kpa in UNDERPRESSURES_KPA]


@pytest.mark.slow
def test_report_of_the_quick_study_and_its_three_pressure_set(real_runs, tmp_path):
    """The quick study as it is (about a minute per run on two cores) at 20, 40 and 60 kPa."""
    import subprocess

    root = tmp_path / "results"
    runs = []
    for kpa in UNDERPRESSURES_KPA:
        command = real_runs.vppsim_command(root, f"loading.underpressure={kpa * 1000}")
        done = subprocess.run(command, capture_output=True, text=True, env=real_runs.run_environment(),
                              cwd=real_runs.REPOSITORY, timeout=1800)
        assert done.returncode == 0, done.stderr
        runs.append(real_runs.REPOSITORY / done.stdout.splitlines()[0].split(": ", 1)[1].strip())
    assert_report_of(real_runs, [runs[-1]], tmp_path / "quick", run_count=1, expected_figures=single_run_figures())
    _, pressures = assert_report_of(real_runs, runs, tmp_path / "set", run_count=3, expected_figures=pressure_set_figures())
    assert pressures == [float(kpa) for kpa in UNDERPRESSURES_KPA]

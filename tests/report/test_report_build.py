"""The report on synthetic runs: figures, embedded images, tables, CSV files."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

from vppsim.report import ReportInputError, collect_run_files, load_run, make_report
from vppsim.store.runs import RunWriter

UNDERPRESSURES = (20e3, 40e3, 60e3)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def write_runs(root, synthetic, underpressures=UNDERPRESSURES):
    """Synthetic runs finished as `vppsim run` finishes them (their per-cycle metrics stored in run.nc)."""
    directories = []
    for underpressure in underpressures:
        writer = RunWriter.create(root, "demo", spec_yaml=f"loading:\n  underpressure: {underpressure}\n",
                                  spec_hash=f"h{underpressure}", seed=1, backend="synthetic", engine_version="t")
        writer.finish(synthetic.synthetic_run_result(underpressure), enrich=synthetic.store_metrics)
        directories.append(writer.directory)
    return directories


@pytest.fixture(scope="module")
def report(tmp_path_factory, synthetic):
    root = tmp_path_factory.mktemp("results")
    write_runs(root, synthetic)
    out_dir = tmp_path_factory.mktemp("report")
    return make_report([root], out_dir)


def test_report_embeds_every_figure(report):
    page = report.read_text()
    figures = ["hysteresis_loops", "dissipated_energy_per_cycle", "underpressure_trends"] + [
        f"energy_ledger_{number}" for number in (1, 2, 3)
    ]
    assert page.count('<img src="data:image/png;base64,') == len(figures)
    for stem in figures:
        (png,) = report.parent.glob(f"{stem}*.png")
        assert png.read_bytes().startswith(PNG_SIGNATURE)
        assert png.stat().st_size > 20_000  # a real plot, not an empty canvas
        assert png.with_suffix(".pdf").read_bytes().startswith(b"%PDF")


def test_report_has_metrics_and_provenance_tables(report):
    page = report.read_text()
    assert '<table class="metrics">' in page and '<table class="provenance">' in page
    for pressure in ("20 kPa", "40 kPa", "60 kPa"):
        assert pressure in page
    assert "synthetic" in page and "h60000.0" in page  # backend and spec hash in the provenance table
    assert page.count("<tr><td>demo") == 6  # three runs in each table


def test_metrics_csv_has_one_row_per_run_with_growing_dissipation(report):
    with open(report.parent / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [float(row["underpressure [Pa]"]) for row in rows] == list(UNDERPRESSURES)
    energies = [float(row["dissipated_energy_mean [J]"]) for row in rows]
    assert energies == sorted(energies) and energies[0] > 0
    with open(report.parent / "cycle_metrics.csv", newline="") as handle:
        assert len(list(csv.DictReader(handle))) == 3 * 8


def test_report_shows_the_metrics_run_nc_stores(tmp_path, synthetic):
    """E_d tripled in run.nc only (the histories untouched): metrics.csv and cycle_metrics.csv carry the stored
    values, so the report did not recompute them."""
    (directory,) = write_runs(tmp_path / "results", synthetic, (60e3,))
    before = load_run(directory / "run.nc").metrics["dissipated_energy"].values
    synthetic.scale_stored_metric(directory / "run.nc", "dissipated_energy", 3.0)
    make_report([directory], tmp_path / "report")
    with open(tmp_path / "report" / "cycle_metrics.csv", newline="") as handle:
        energies = [float(row["dissipated_energy [J]"]) for row in csv.DictReader(handle)]
    assert energies == pytest.approx(3.0 * before, rel=1e-12)
    with open(tmp_path / "report" / "metrics.csv", newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    steady = load_run(directory / "run.nc").metrics["steady"].values.astype(bool)
    assert float(row["dissipated_energy_mean [J]"]) == pytest.approx(3.0 * before[steady].mean(), rel=1e-12)


def test_a_run_directory_is_searched_for_its_run_nc_and_a_file_taken_as_it_is(tmp_path, synthetic):
    directories = write_runs(tmp_path / "results", synthetic, (20e3, 60e3))
    assert collect_run_files([tmp_path / "results"]) == [directory.resolve() / "run.nc" for directory in directories]
    assert collect_run_files([directories[1], directories[1] / "run.nc"]) == [directories[1].resolve() / "run.nc"]


def test_report_on_one_partial_run(tmp_path, synthetic):
    writer = RunWriter.create(tmp_path / "results", "demo", spec_yaml="a: 1\n", spec_hash="p", seed=1,
                              backend="synthetic", engine_version="t")
    writer.checkpoint(synthetic.truncated(synthetic.synthetic_run_result(), 40))  # before the drive starts
    page = make_report([writer.run_path], tmp_path / "report").read_text()
    assert "incomplete run" in page and "oscillate stage" in page
    assert page.count('<img src="data:image/png;base64,') == 2  # loops (empty) and the ledger


def test_report_without_runs_is_a_clear_error(tmp_path):
    with pytest.raises(ReportInputError, match="No run.nc"):
        make_report([tmp_path], tmp_path / "report")
    with pytest.raises(ReportInputError, match="does not exist"):
        make_report([tmp_path / "absent.nc"], tmp_path / "report")


def test_only_the_report_imports_matplotlib():
    code = "import sys, vppsim.store, vppsim.analysis; print('matplotlib' in sys.modules, 'numba' in sys.modules)"
    output = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert output.split() == ["False", "False"]

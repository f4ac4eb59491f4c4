"""The result commands through the installed console script, on one tiny real run: `vppsim run --report` (what
`make run` does), `run --backend`, `metrics`, `ls`, `report` and `backends`. Every number they print is
compared with what the run's run.nc stores, read here with plain xarray."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
from pathlib import Path

import pytest
import xarray as xr

#: The tiny run is shared with the store, report and export tests (one worker, one results root).
pytestmark = pytest.mark.xdist_group("tiny_real_runs")

USER_ERROR_EXIT_CODE = 2


def vppsim(real_runs, *arguments: str) -> subprocess.CompletedProcess:
    """The console script with ``arguments``, as a user runs it."""
    return subprocess.run([str(real_runs.VPPSIM), *arguments], capture_output=True, text=True,
                          env=real_runs.run_environment(), cwd=real_runs.REPOSITORY, timeout=600)


@pytest.fixture(scope="module")
def reported_run(real_runs, tmp_path_factory):
    """`vppsim run STUDY --report` of the tiny study into a fresh results root: (completed process, run dir)."""
    root = tmp_path_factory.mktemp("cli-results")
    finished = vppsim(real_runs, "run", str(real_runs.QUICK_STUDY), "--out", str(root), "--no-progress",
                      "--report", *real_runs.TINY_OVERRIDES)
    assert finished.returncode == 0, finished.stderr
    return finished, Path(finished.stdout.splitlines()[0].split(": ", 1)[1])


def test_run_with_report_prints_the_stored_metrics_and_writes_the_report(real_runs, reported_run):
    finished, directory = reported_run
    assert finished.stdout.startswith(f"finished: {directory}")
    means = real_runs.stored_steady_means(directory)
    printed = {line.split()[0]: float(line.split()[1]) for line in finished.stdout.splitlines()
               if line.startswith("    ")}
    for name, value in means.items():
        assert printed[name] == pytest.approx(value, rel=1e-3), name  # printed to 4 digits
    report = directory / "report" / "report.html"
    assert f"report: {report}" in finished.stdout
    with open(report.parent / "metrics.csv", newline="", encoding="utf-8") as handle:
        (row,) = list(csv.DictReader(handle))
    assert float(row["dissipated_energy_mean [J]"]) == pytest.approx(means["dissipated_energy"], rel=1e-9)


def test_run_with_the_default_backend_named_reuses_the_same_run(real_runs, reported_run):
    _, directory = reported_run
    again = vppsim(real_runs, "run", str(real_runs.QUICK_STUDY), "--out", str(directory.parents[1]),
                   "--no-progress", "--backend", "numba", *real_runs.TINY_OVERRIDES)
    assert again.returncode == 0, again.stderr
    assert again.stdout.splitlines()[0] == f"reused finished run: {directory}"


def test_run_with_an_unknown_backend_exits_2_naming_the_backends(real_runs, tmp_path):
    refused = vppsim(real_runs, "run", str(real_runs.QUICK_STUDY), "--out", str(tmp_path), "--no-progress",
                     "--backend", "no-such-engine", *real_runs.TINY_OVERRIDES)
    assert refused.returncode == USER_ERROR_EXIT_CODE, refused.stderr
    assert "no-such-engine" in refused.stderr and "numba" in refused.stderr
    assert "Traceback" not in refused.stderr
    assert not list(tmp_path.rglob("run.nc"))


def test_metrics_json_is_the_stored_loop(real_runs, reported_run):
    _, directory = reported_run
    shown = vppsim(real_runs, "metrics", str(directory), "--json")
    assert shown.returncode == 0, shown.stderr
    document = json.loads(shown.stdout)
    for name, value in real_runs.stored_steady_means(directory).items():
        assert document["steady"][name]["mean"] == pytest.approx(value, rel=1e-9), name
    with xr.open_dataset(directory / "run.nc") as stored:
        assert document["cycles"] == stored.sizes["cycle"]
        assert document["provenance"]["spec_hash"] == stored.attrs["spec_hash"]


def test_ls_lists_the_run_done_with_its_stored_energy(real_runs, reported_run):
    _, directory = reported_run
    listed = vppsim(real_runs, "ls", str(directory.parents[1]), "--json")
    assert listed.returncode == 0, listed.stderr
    (entry,) = json.loads(listed.stdout)
    assert (entry["run_id"], entry["state"], entry["completed"]) == (directory.name, "done", True)
    assert entry["metrics"]["dissipated_energy"] == pytest.approx(
        real_runs.stored_steady_means(directory)["dissipated_energy"], rel=1e-9
    )
    table = vppsim(real_runs, "ls", str(directory.parents[1]))
    assert table.returncode == 0, table.stderr
    (row,) = [line.split() for line in table.stdout.splitlines() if line.startswith("done")]
    assert row[:3] == ["done", "quick", directory.name[:8]], table.stdout
    energy_mj = real_runs.stored_steady_means(directory)["dissipated_energy"] * 1e3
    assert float(row[5]) == float(f"{energy_mj:.4g}"), table.stdout  # the E_d [mJ] column


def test_report_command_writes_the_stored_numbers(real_runs, reported_run, tmp_path):
    _, directory = reported_run
    written = vppsim(real_runs, "report", str(directory), "--out", str(tmp_path / "report"))
    assert written.returncode == 0, written.stderr
    assert written.stdout.strip() == f"report: {tmp_path / 'report' / 'report.html'}"
    with open(tmp_path / "report" / "metrics.csv", newline="", encoding="utf-8") as handle:
        (row,) = list(csv.DictReader(handle))
    for name, value in real_runs.stored_steady_means(directory).items():
        unit = real_runs.STORED_METRIC_UNITS[name]
        assert float(row[f"{name}_mean [{unit}]"]) == pytest.approx(value, rel=1e-9), name


def test_backends_tells_which_engines_are_usable_here(real_runs):
    listed = vppsim(real_runs, "backends")
    assert listed.returncode == 0, listed.stderr
    lines = {line.split()[0]: line for line in listed.stdout.splitlines() if line and not line.startswith(" ")}
    assert lines["numba"].split()[1] == "available"
    yade_usable = shutil.which("yade") is not None
    assert (lines["yade"].split()[1] == "available") is yade_usable, lines["yade"]

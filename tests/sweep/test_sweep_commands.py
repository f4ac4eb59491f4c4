"""The Typer commands, registered as the vppsim CLI registers them: options, dry-run listing, user errors."""

from __future__ import annotations

import pytest
import typer
from sweep_fixtures import QUICK_STUDY, SWEEP_STUDY
from typer.testing import CliRunner

import vppsim.cli
from vppsim.sweep.commands import status, sweep
from vppsim.sweep.plan import plan_sweep


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    """The sweep commands on an app with the vppsim CLI's error handling (user errors -> exit 2)."""
    application = typer.Typer(cls=vppsim.cli.app.info.cls)
    application.command("sweep")(sweep)
    application.command("status")(status)
    return application


def test_dry_run_of_the_sweep_block_lists_every_point(app, tmp_path):
    result = CliRunner().invoke(app, ["sweep", str(SWEEP_STUDY), "--dry-run", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    for point in plan_sweep(SWEEP_STUDY, results_root=tmp_path).points:
        line = next(line for line in result.output.splitlines() if point.run_id in line)
        assert f"{point.spec.loading.underpressure:.6g}" in line and " missing " in line
    assert "dry run: 5 to run" in result.output
    assert not tmp_path.joinpath("sweep_underpressure").exists()


def test_dry_run_with_command_line_axes_and_zip(app, tmp_path):
    arguments = ["sweep", str(QUICK_STUDY), "numerics.seed=range(1,4)", "excitation.cycles=2,3,4", "--combine", "zip",
                 "--dry-run", "--out", str(tmp_path)]
    result = CliRunner().invoke(app, arguments)
    assert result.exit_code == 0, result.output
    assert "(zip, 3 runs)" in result.output


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--cluster", "local", "--scheduler", "tcp://127.0.0.1:9"], "leave out --scheduler"),
        (["--scheduler", "tcp://127.0.0.1:9", "--scheduler-file", "s.json"], "not both"),
        (["loading.underpressure=1,x"], "sweep point 1"),
        (["loading.underpressure=linspace(1,2)"], "takes 3 arguments"),
    ],
)
def test_user_errors_exit_2_with_the_reason(app, tmp_path, options, message):
    result = CliRunner().invoke(app, ["sweep", str(QUICK_STUDY), *options, "--dry-run", "--out", str(tmp_path)])
    assert result.exit_code == 2, result.output
    assert message in result.output


def test_help_names_every_option(app):
    result = CliRunner().invoke(app, ["sweep", "--help"], env={"COLUMNS": "200"})
    for option in ("--workers", "--scheduler", "--scheduler-file", "--cluster", "--combine", "--retries", "--out",
                   "--backend", "--dry-run", "--force"):
        assert option in result.output

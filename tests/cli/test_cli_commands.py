"""The vppsim commands on good input, global options and the console script."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vppsim.cli import USER_ERROR_EXIT_CODE, app
from vppsim.spec.load import json_schema, load_spec, spec_hash

REPO = Path(__file__).resolve().parents[2]
STUDIES = REPO / "studies"
VPPSIM_SCRIPT = Path(sys.executable).with_name("vppsim")

runner = CliRunner()


@pytest.mark.parametrize("name", ["paper_table1", "quick", "sweep_underpressure"])
def test_validate_accepts_the_shipped_studies(name):
    study = STUDIES / f"{name}.yaml"

    result = runner.invoke(app, ["validate", str(study)])

    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"OK {study}: study '{name}'")
    assert spec_hash(load_spec(study)) in result.stdout


def test_validate_summary_reflects_overrides():
    result = runner.invoke(app, ["validate", str(STUDIES / "quick.yaml"), "excitation.cycles=7", "granules.count=none"])

    assert result.exit_code == 0, result.output
    assert "7 cycles" in result.stdout and "(none)" in result.stdout


def test_validate_reports_a_sweep():
    result = runner.invoke(app, ["validate", str(STUDIES / "sweep_underpressure.yaml")])

    assert "sweep of 5 runs over loading.underpressure" in result.stdout


def test_show_json_gives_the_paper_lattice():
    result = runner.invoke(app, ["show", str(STUDIES / "paper_table1.yaml"), "--json"])

    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    derived = document["derived"]
    assert (derived["n_kfc"], derived["n_kfh"]) == (125, 100)
    assert (derived["foil_particles"], derived["centre_particles"]) == (9163, 3038)
    required = {"s_rm", "phi", "foil_links", "E_kf", "granules_estimate", "critical_time_step", "time_step",
                "steps_per_cycle", "particle_steps_estimate"}
    assert required <= derived.keys()
    assert document["study"] == "paper_table1"
    assert document["spec_hash"] == spec_hash(load_spec(STUDIES / "paper_table1.yaml"))


def test_show_applies_overrides():
    study = str(STUDIES / "paper_table1.yaml")

    result = runner.invoke(app, ["show", study, "--json", "geometry.envelope_height=0.025"])

    assert json.loads(result.stdout)["derived"]["n_kfh"] == 50


def test_quick_study_stays_small():
    derived = json.loads(runner.invoke(app, ["show", str(STUDIES / "quick.yaml"), "--json"]).stdout)["derived"]

    # seeded granules over-fill by 30 %; the excess is removed after filling
    assert derived["foil_particles"] + derived["granules_seeded"] < 1200


def test_show_prints_a_readable_table():
    result = runner.invoke(app, ["show", str(STUDIES / "paper_table1.yaml")])

    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert "study 'paper_table1'" in lines[0]
    rows = dict(line.split() for line in lines[1:])
    assert rows["n_kfc"] == "125" and rows["foil_particles"] == "9163"


def test_schema_prints_the_json_schema():
    result = runner.invoke(app, ["schema"])

    assert result.exit_code == 0
    assert json.loads(result.stdout) == json_schema()


def test_schema_out_writes_the_file(tmp_path):
    target = tmp_path / "schema.json"

    result = runner.invoke(app, ["schema", "--out", str(target)])

    assert result.exit_code == 0
    assert json.loads(target.read_text()) == json_schema()
    assert result.stdout == ""


def test_spec_warning_is_printed_as_a_paragraph(tmp_path):
    study = tmp_path / "thin.yaml"
    study.write_text("geometry:\n  foil_thickness: 0.0004\nfoil:\n  compression_factor: 0.1\n")

    result = runner.invoke(app, ["validate", str(study)])

    assert result.exit_code == 0
    assert result.stderr.startswith(f"warning: {study}:2:19: geometry.foil_thickness = 0.0004: Eq 1")
    assert "SpecWarning" not in result.stderr


def test_debug_shows_the_traceback(tmp_path):
    study = tmp_path / "bad.yaml"
    study.write_text("granules:\n  radius: -1\n")

    plain = runner.invoke(app, ["validate", str(study)])
    debug = runner.invoke(app, ["--debug", "validate", str(study)])

    assert plain.exit_code == debug.exit_code == USER_ERROR_EXIT_CODE
    assert "Traceback" not in plain.stderr
    assert "Traceback" in debug.stderr and "SpecError" in debug.stderr
    assert f"{study}:2:11: granules.radius = -1" in debug.stderr


@pytest.mark.parametrize("command", [[], ["validate"], ["show"], ["schema"]])
def test_help_describes_each_command(command):
    result = runner.invoke(app, [*command, "--help"])

    assert result.exit_code == 0
    assert "Usage" in result.stdout
    if command == ["validate"]:
        assert "KEY.PATH=VALUE" in result.stdout


def test_console_script_exits_2_on_a_bad_study(tmp_path):
    study = tmp_path / "bad.yaml"
    study.write_text("geometry:\n  envelope_radius: abc\n")

    completed = subprocess.run([str(VPPSIM_SCRIPT), "validate", str(study)], capture_output=True, text=True, timeout=60)

    assert completed.returncode == USER_ERROR_EXIT_CODE
    assert f"{study}:2:20: geometry.envelope_radius = 'abc'" in completed.stderr
    assert completed.stdout == ""
    assert [path.name for path in tmp_path.iterdir()] == ["bad.yaml"]


def test_console_script_validates_a_good_study():
    completed = subprocess.run(
        [str(VPPSIM_SCRIPT), "validate", str(STUDIES / "quick.yaml")], capture_output=True, text=True, timeout=60
    )

    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.startswith("OK ")

"""vppsim.accuracy: ladders, spec variants, the inertial number, and a two-rung study run end to end."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from vppsim.accuracy import accuracy_study, build_ladder, spec_with
from vppsim.accuracy.command import accuracy
from vppsim.accuracy.study import measure_run
from vppsim.analysis.inertia import inertial_number, shear_rate
from vppsim.errors import UserError
from vppsim.scene.build import derived_quantities
from vppsim.spec.load import load_spec
from vppsim.store.runs import RunWriter

QUICK_STUDY = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"

#: A foil-only envelope of 8 mm x 12 mm, 2 drive cycles at 80 Hz: a whole run in seconds.
TINY = (
    "geometry.envelope_radius=0.004",
    "geometry.envelope_height=0.012",
    "granules.count=none",
    "loading.ramp_time=0.004",
    "loading.hold_time=0.002",
    "loading.hold_max_time=0.004",
    "excitation.frequency=80",
    "excitation.cycles=2",
)


def test_ladders_run_coarse_to_fine_with_the_finest_last():
    rungs = build_ladder("dt", [0.2, 0.8, 0.4, 0.4])
    assert [rung.value for rung in rungs] == [0.8, 0.4, 0.2]
    assert rungs[-1].overrides == {"numerics.time_step_safety": 0.2}
    assert [rung.value for rung in build_ladder("scaling")] == [100.0, 30.0, 10.0, 3.0, 1.0]  # finest: physical
    assert [rung.value for rung in build_ladder("scaling", field="numerics.time_scaling")] == [4.0, 2.0, 1.0, 0.5]


def test_resolution_rungs_keep_the_foil_thickness_and_rederive_the_lattice():
    """The default rungs are r_kf x (1, 7/8, 3/4, 5/8) of the study; t_f stays the study's (Eq 1 keeps holding, and
    E_kf of Eq 2 keeps the link stiffness E_f t_f); Eqs 7-10 give n_kfc = floor(2 pi s_r / 2 r_kf), n_kfh =
    floor(s_h / 2 r_kf)."""
    spec = load_spec(QUICK_STUDY)
    rungs = build_ladder("resolution", study_value=spec.geometry.foil_sphere_radius)
    assert [rung.value for rung in rungs] == pytest.approx([0.0004, 0.00035, 0.0003, 0.00025])
    for rung in rungs:
        assert set(rung.overrides) == {"geometry.foil_sphere_radius"}
        rung_spec = spec_with(spec, dict(rung.overrides))
        assert rung_spec.geometry.foil_thickness == spec.geometry.foil_thickness
        derived = derived_quantities(rung_spec)
        assert derived["n_kfc"] == math.floor(2 * math.pi * 0.006 / (2 * rung.value) + 1e-9)
        assert derived["n_kfh"] == math.floor(0.02 / (2 * rung.value) + 1e-9)
        assert derived["link_normal_stiffness"] == pytest.approx(
            spec.foil.young_modulus * spec.geometry.foil_thickness, rel=1e-12
        )
    assert derived_quantities(spec)["n_kfc"] == 47  # quick.yaml: r_kf = 0.4 mm


def test_bad_axes_and_ladders_are_user_errors():
    with pytest.raises(UserError, match="unknown accuracy axis 'cfl'"):
        build_ladder("cfl")
    with pytest.raises(UserError, match="at least two distinct values"):
        build_ladder("dt", [0.3, 0.3])
    with pytest.raises(UserError, match="'geometry.envelope_radius' is not one of them"):
        build_ladder("resolution", field="geometry.envelope_radius")


def test_inertial_number_of_the_quick_study():
    """f = 20 Hz, A = 0.4 mm, h = 20 mm: γ̇ = 2π·20·0.0004/0.02 = 2.513 1/s; d = 2 mm, ρ = 1050, p = 60 kPa:
    I = 2.513 × 0.002 × √(1050/60000) = 6.65e-4 (6.65e-3 with the granules 100 times heavier)."""
    spec = load_spec(QUICK_STUDY)
    assert shear_rate(spec) == pytest.approx(2 * math.pi * 20 * 0.0004 / 0.02)
    assert inertial_number(spec) == pytest.approx(6.649e-4, rel=1e-3)
    assert inertial_number(spec, 100.0) == pytest.approx(6.649e-3, rel=1e-3)
    assert inertial_number(spec_with(spec, {"numerics.time_scaling": 2.0})) == pytest.approx(2 * 6.649e-4, rel=1e-3)


def test_the_rate_study_uses_the_one_inertial_number():
    """accuracy.rate has no inertial number of its own: without an underpressure it is the gravity one (not NaN),
    and with nothing confining the granules +inf, as in the run's own attribute."""
    import vppsim.accuracy.rate
    import vppsim.analysis.inertia

    assert vppsim.accuracy.rate.inertial_number is vppsim.analysis.inertia.inertial_number
    spec = load_spec(QUICK_STUDY, ["loading.underpressure=0"])
    assert math.isfinite(inertial_number(spec)) and inertial_number(spec) > 0
    # the weight is physical whatever the mass scaling: I grows with √S_g through the inertia alone
    assert inertial_number(spec, 4.0) == pytest.approx(2 * inertial_number(spec), rel=1e-12)
    floating = spec_with(spec, {"stages.fill.gravity_in_drive": False})
    assert inertial_number(floating) == inertial_number(floating, 100.0) == math.inf


def test_a_rung_is_measured_from_the_metrics_its_run_nc_stores(synthetic, tmp_path):
    """E_d halved in run.nc only: measure_run reports the stored value, not one recomputed from the histories."""
    writer = RunWriter.create(tmp_path, "demo", spec_yaml="name: demo\n", spec_hash="h", seed=1,
                              backend="synthetic", engine_version="t")
    writer.finish(synthetic.synthetic_run_result(60e3), enrich=synthetic.store_metrics)
    before = measure_run(writer.directory)
    synthetic.scale_stored_metric(writer.run_path, "dissipated_energy", 0.5)
    after = measure_run(writer.directory)
    assert before["completed"] and before["steady_cycles"] > 0 and before["dissipated_energy"] > 0
    assert after["dissipated_energy"] == pytest.approx(0.5 * before["dissipated_energy"], rel=1e-12)
    assert after["dissipated_energy_std"] == pytest.approx(0.5 * before["dissipated_energy_std"], rel=1e-12)
    assert after["peak_force"] == before["peak_force"]


@pytest.fixture(scope="module")
def tiny_table(tmp_path_factory):
    root = tmp_path_factory.mktemp("accuracy")
    return accuracy_study(load_spec(QUICK_STUDY, TINY), "dt", [0.6, 0.3], tolerance=0.05, results_root=root), root


def test_two_rung_study_measures_cost_and_error_against_the_finest(tiny_table, real_runs):
    table, _ = tiny_table
    coarse, finest = table.rows
    assert (coarse.label, finest.label) == ("time_step_safety=0.6", "time_step_safety=0.3")
    assert table.reference is finest and finest.dissipated_energy_error == 0.0 and finest.peak_force_error == 0.0
    assert coarse.completed and finest.completed
    # Half the step safety, twice the steps: the engine work doubles (to within the stage-end rounding).
    assert finest.time_step == pytest.approx(0.5 * coarse.time_step, rel=1e-12)
    assert finest.particle_steps / coarse.particle_steps == pytest.approx(2.0, rel=0.05)
    assert coarse.wall_time > 0 and finest.wall_time > 0
    # The table's energies and error are those of the runs as run.nc stores them.
    stored = [real_runs.stored_steady_means(row.run_directory)["dissipated_energy"] for row in (coarse, finest)]
    assert [coarse.dissipated_energy, finest.dissipated_energy] == pytest.approx(stored, rel=1e-9)
    assert stored[0] > 0 and stored[1] > 0
    assert coarse.dissipated_energy_error == pytest.approx(abs(stored[0] - stored[1]) / stored[1], rel=1e-9)
    assert "cheapest within 0.05" in table.format()


def test_the_recommendation_at_a_vanishing_tolerance_is_the_reference(tiny_table):
    """No coarse rung is exact, so with a tolerance of 1e-12 only the reference qualifies (the finished runs are
    reused)."""
    _, root = tiny_table
    strict = accuracy_study(load_spec(QUICK_STUDY, TINY), "dt", [0.6, 0.3], tolerance=1e-12, results_root=root)
    coarse, finest = strict.rows
    assert coarse.dissipated_energy_error > 0.0 and not coarse.within_tolerance
    assert strict.recommended == finest.label == "time_step_safety=0.3"


def test_a_finished_ladder_is_reused_with_its_recorded_wall_times(tiny_table):
    table, root = tiny_table
    again = accuracy_study(load_spec(QUICK_STUDY, TINY), "dt", [0.6, 0.3], tolerance=0.05, results_root=root)
    assert [row.wall_time for row in again.rows] == [row.wall_time for row in table.rows]
    assert [row.run_directory for row in again.rows] == [row.run_directory for row in table.rows]


def test_command_writes_the_table_and_the_cost_frontier(tiny_table):
    """``vppsim accuracy --json`` on the finished ladder: CSV with one row per rung, a PNG, the recommendation."""
    table, root = tiny_table
    app = typer.Typer()
    app.command()(accuracy)
    result = CliRunner().invoke(
        app, [str(QUICK_STUDY), *TINY, "--axis", "dt", "--ladder", "0.6,0.3", "--tolerance", "0.05", "--json",
              "--out", str(root)]
    )
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    assert document["reference"] == "time_step_safety=0.3"
    assert document["recommended"] == table.recommended
    with open(document["csv"], newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [row["label"] for row in rows] == ["time_step_safety=0.6", "time_step_safety=0.3"]
    assert float(rows[0]["dissipated_energy_error"]) == pytest.approx(table.rows[0].dissipated_energy_error)
    png = Path(document["plot"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_noise_floor_of_a_scene_without_granules_is_zero(tiny_table):
    """The seed only places granules: the foil-only reference rerun with seed 2 gives the same loop bit for bit."""
    table, root = tiny_table
    again = accuracy_study(
        load_spec(QUICK_STUDY, TINY), "dt", [0.6, 0.3], tolerance=0.05, results_root=root, noise_seeds=1
    )
    assert sorted(again.noise_runs) == [1, 2]
    assert again.noise_floor == (0.0, 0.0)
    assert "noise floor (reference rerun with seeds [1, 2]): E_d 0.00%" in again.format()

"""Sweep plans: points from the spec's sweep block or the command line, grid and zip, validation through the
spec machinery, run-ids equal to the plain runs', and the state of each point's run directory."""

from __future__ import annotations

import warnings

import pytest
from sweep_fixtures import QUICK_STUDY, SWEEP_STUDY, write_run

from vppsim.pipeline import run_identifier
from vppsim.spec.errors import SpecError, SpecWarning
from vppsim.spec.load import load_spec
from vppsim.spec.study import SweepAxis
from vppsim.sweep.axes import AxisSyntaxError
from vppsim.sweep.plan import PointState, SweepPlanError, plan_sweep


def test_sweep_block_gives_one_point_per_value():
    plan = plan_sweep(SWEEP_STUDY)
    assert plan.fields == ("loading.underpressure",)
    assert plan.combine == "grid"
    assert [point.values for point in plan.points] == [
        (("loading.underpressure", pressure),) for pressure in (10e3, 30e3, 50e3, 70e3, 90e3)
    ]
    assert [point.index for point in plan.points] == list(range(5))
    for point in plan.points:
        assert point.spec.sweep is None
        assert point.spec.loading.underpressure == point.values[0][1]


def test_point_run_id_is_the_plain_run_of_the_same_study(tmp_path):
    """A point is the run `vppsim run` makes of the study without its sweep block and with the value set."""
    plain_study = tmp_path / "plain.yaml"
    text = SWEEP_STUDY.read_text(encoding="utf-8")
    plain_study.write_text(text[: text.index("sweep:")], encoding="utf-8")
    point = plan_sweep(SWEEP_STUDY).points[1]
    plain = load_spec(plain_study, ["loading.underpressure=30000"])
    assert point.spec == plain
    assert point.run_id == run_identifier(plain)


def test_grid_varies_the_first_axis_slowest():
    plan = plan_sweep(QUICK_STUDY, ["loading.underpressure=1e4,2e4", "excitation.cycles=range(2, 5)"])
    assert plan.fields == ("loading.underpressure", "excitation.cycles")
    assert [tuple(value for _, value in point.values) for point in plan.points] == [
        (1e4, 2), (1e4, 3), (1e4, 4), (2e4, 2), (2e4, 3), (2e4, 4)
    ]
    assert len({point.run_id for point in plan.points}) == 6


def test_zip_pairs_the_values():
    plan = plan_sweep(QUICK_STUDY, ["loading.underpressure=1e4,2e4", "excitation.cycles=2,3"], combine="zip")
    assert [(point.spec.loading.underpressure, point.spec.excitation.cycles) for point in plan.points] == [
        (1e4, 2),
        (2e4, 3),
    ]


def test_zip_from_the_sweep_block(tmp_path):
    study = tmp_path / "zipped.yaml"
    study.write_text(
        QUICK_STUDY.read_text(encoding="utf-8")
        + "sweep:\n  combine: zip\n  axes:\n"
        + "    - {field: loading.underpressure, values: [1.0e4, 2.0e4]}\n"
        + "    - {field: numerics.seed, values: [5, 6]}\n",
        encoding="utf-8",
    )
    plan = plan_sweep(study)
    assert plan.combine == "zip"
    assert [(point.spec.loading.underpressure, point.spec.numerics.seed) for point in plan.points] == [
        (1e4, 5),
        (2e4, 6),
    ]


def test_command_line_axes_replace_the_block_and_single_values_override_every_point():
    plan = plan_sweep(SWEEP_STUDY, ["numerics.seed=1,2,3", "excitation.cycles=2"])
    assert plan.fields == ("numerics.seed",)
    assert [point.spec.numerics.seed for point in plan.points] == [1, 2, 3]
    assert all(point.spec.excitation.cycles == 2 for point in plan.points)
    assert all(point.spec.loading.underpressure == 60e3 for point in plan.points)


def test_single_value_overrides_keep_the_block_axes():
    plan = plan_sweep(SWEEP_STUDY, ["excitation.cycles=2"])
    assert len(plan.points) == 5
    assert all(point.spec.excitation.cycles == 2 for point in plan.points)


def test_sweep_axis_objects_are_accepted():
    plan = plan_sweep(QUICK_STUDY, [SweepAxis(field="numerics.seed", values=[3, 4])])
    assert [point.spec.numerics.seed for point in plan.points] == [3, 4]


def test_no_axes_is_the_single_base_run():
    plan = plan_sweep(QUICK_STUDY)
    assert len(plan.points) == 1
    assert plan.points[0].label == "(base study)"
    assert plan.points[0].run_id == run_identifier(load_spec(QUICK_STUDY))


def test_backend_choice_gives_the_pipeline_run_id():
    """run_study(spec, backend_name=...) swaps the backend (options cleared) before hashing; so does the plan."""
    point = plan_sweep(QUICK_STUDY, backend_name="yade").points[0]
    spec = load_spec(QUICK_STUDY)
    swapped = spec.model_copy(update={"backend": spec.backend.model_copy(update={"name": "yade", "options": {}})})
    assert point.spec.backend.name == "yade"
    assert point.run_id == run_identifier(swapped)


def test_invalid_value_names_the_point_and_the_axis():
    with pytest.raises(SweepPlanError) as raised:
        plan_sweep(QUICK_STUDY, ["excitation.cycles=2,2.5"])
    message = str(raised.value)
    assert "sweep point 1 (excitation.cycles=2.5)" in message
    assert "excitation.cycles" in message and "whole number" in message


def test_value_breaking_a_cross_field_rule_is_refused():
    with pytest.raises(SweepPlanError) as raised:
        plan_sweep(QUICK_STUDY, ["granules.radius=0.001,0.01"])
    assert "sweep point 1 (granules.radius=0.01)" in str(raised.value)


@pytest.mark.parametrize(
    ("items", "expected"),
    [
        (["loading.underpresure=1,2"], "Did you mean 'underpressure'"),
        (["loading=1,2"], "must name a single value, not a whole section"),
        (["name=a,b"], "not the name"),
        (["numerics.seed=1,2", "numerics.seed=[3, 4]"], "both vary numerics.seed"),
        (["numerics.seed=1,2", "numerics.seed=3"], "the override would be ignored"),
        (["loading.underpressure=1e4,10000"], "are the same run"),
    ],
)
def test_bad_axes_are_refused_with_the_reason(items, expected):
    with pytest.raises(SweepPlanError) as raised:
        plan_sweep(QUICK_STUDY, items)
    assert expected in str(raised.value)


def test_zip_of_unequal_axes_is_refused():
    with pytest.raises(SweepPlanError, match="different lengths"):
        plan_sweep(QUICK_STUDY, ["numerics.seed=1,2", "excitation.cycles=2,3,4"], combine="zip")


def test_bad_item_syntax_and_bad_study_raise_user_errors(tmp_path):
    with pytest.raises(AxisSyntaxError):
        plan_sweep(QUICK_STUDY, ["numerics.seed"])
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: broken\nloading:\n  underpressure: high\n", encoding="utf-8")
    with pytest.raises(SpecError, match="broken.yaml:3"):
        plan_sweep(broken, ["numerics.seed=1,2"])


def test_spec_warnings_show_once_for_the_whole_sweep():
    thinner_than_eq_1 = ["geometry.foil_sphere_radius=0.0005", "geometry.foil_thickness=0.0008"]
    items = [*thinner_than_eq_1, "foil.compression_factor=0.5", "numerics.seed=1,2,3"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plan_sweep(QUICK_STUDY, items)
    spec_warnings = [warning for warning in caught if issubclass(warning.category, SpecWarning)]
    assert len(spec_warnings) == 1
    assert "Eq 1" in str(spec_warnings[0].message)


def test_point_states_follow_the_run_directories(tmp_path):
    plan = plan_sweep(QUICK_STUDY, ["numerics.seed=range(1, 6)"], results_root=tmp_path)
    assert {plan.state(point) for point in plan.points} == {PointState.MISSING}
    for point, state in zip(plan.points, ("done", "failed", "running", "stale")):
        directory = write_run(tmp_path, point.spec, state)
        assert directory == plan.directory(point)
    assert [plan.state(point) for point in plan.points] == [
        PointState.DONE,
        PointState.FAILED,
        PointState.RUNNING,
        PointState.STALE,
        PointState.MISSING,
    ]


def test_done_run_with_an_unreadable_dataset_counts_as_failed(tmp_path):
    plan = plan_sweep(QUICK_STUDY, results_root=tmp_path)
    point = plan.points[0]
    directory = write_run(tmp_path, point.spec, "done")
    (directory / "run.nc").write_bytes(b"not a netCDF file")
    assert plan.state(point) is PointState.FAILED

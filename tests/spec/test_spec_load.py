"""Loading, dumping, hashing and the JSON schema of study specs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ruamel.yaml import YAML

from vppsim.spec.errors import SpecError, SpecWarning
from vppsim.spec.load import dump_spec, json_schema, load_spec, load_spec_text, spec_hash
from vppsim.spec.study import GeometrySpec, StudySpec

STUDIES = Path(__file__).resolve().parents[2] / "studies"
STUDY_FILES = sorted(STUDIES.glob("*.yaml"))
SCHEMA_COMMENT = "# yaml-language-server: $schema=vppsim.schema.json"


def test_studies_directory_has_the_three_studies():
    assert {path.stem for path in STUDY_FILES} >= {"paper_table1", "quick", "sweep_underpressure"}


@pytest.mark.parametrize("study", STUDY_FILES, ids=lambda path: path.stem)
def test_study_round_trips_through_yaml(study):
    spec = load_spec(study)

    text = dump_spec(spec)
    again = load_spec_text(text)

    assert again == spec
    assert dump_spec(again) == text


def test_dump_writes_every_field():
    dumped = YAML(typ="safe").load(dump_spec(StudySpec()))

    assert dumped == StudySpec().model_dump(mode="json")


@settings(max_examples=40, deadline=None)
@given(
    underpressure=st.floats(-1e6, 1e6),
    friction=st.floats(0, 1.5),
    damping=st.floats(0, 0.99),
    name=st.from_regex(r"\A[A-Za-z0-9_.-]{1,20}\Z"),
    description=st.text(max_size=40),
    options=st.fixed_dictionaries({}, optional={"parallel_threshold": st.integers(1, 10**9)}),
)
def test_any_valid_spec_round_trips(underpressure, friction, damping, name, description, options):
    spec = StudySpec.model_validate(
        {
            "name": name,
            "description": description,
            "loading": {"underpressure": underpressure},
            "granules": {"friction_angle": friction},
            "numerics": {"local_damping": damping},
            "backend": {"options": options},
        }
    )

    assert load_spec_text(dump_spec(spec)) == spec


def test_paper_study_is_table_1():
    spec = load_spec(STUDIES / "paper_table1.yaml")

    table_1 = (0.00025, 0.001, 0.01, 0.05, 100e6, 1.0e9, 0.25, 0.25)
    assert (
        spec.geometry.foil_sphere_radius,
        spec.granules.radius,
        spec.geometry.envelope_radius,
        spec.geometry.envelope_height,
        spec.foil.young_modulus,
        spec.granules.young_modulus,
        spec.foil.poisson_ratio,
        spec.granules.poisson_ratio,
    ) == table_1
    assert spec.excitation.cycles == 15
    assert (spec.excitation.driven_rows, spec.excitation.fixed_rows) == (3, 1)


def test_paper_study_writes_out_the_defaults():
    spec = load_spec(STUDIES / "paper_table1.yaml")

    assert spec.model_copy(update={"name": "study", "description": ""}) == StudySpec()
    written = YAML(typ="safe").load((STUDIES / "paper_table1.yaml").read_text())
    assert set(written) == set(StudySpec.model_fields) - {"sweep"}


def test_quick_study_is_the_reduced_scene():
    spec = load_spec(STUDIES / "quick.yaml")

    geometry = spec.geometry
    assert (geometry.envelope_radius, geometry.envelope_height) == (0.006, 0.02)
    assert (geometry.foil_sphere_radius, geometry.foil_thickness) == (0.0004, 0.0008)
    assert (spec.granules.radius, spec.excitation.cycles) == (0.001, 5)


def test_sweep_study_sweeps_underpressure_in_five_levels():
    spec = load_spec(STUDIES / "sweep_underpressure.yaml")

    assert [axis.field for axis in spec.sweep.axes] == ["loading.underpressure"]
    assert spec.sweep.axes[0].values == pytest.approx([0.01e6, 0.03e6, 0.05e6, 0.07e6, 0.09e6])
    assert spec.geometry == load_spec(STUDIES / "quick.yaml").geometry


@pytest.mark.parametrize("study", STUDY_FILES, ids=lambda path: path.stem)
def test_study_starts_with_the_schema_comment(study):
    assert study.read_text().splitlines()[0] == SCHEMA_COMMENT


def test_schema_file_is_in_sync():
    assert json.loads((STUDIES / "vppsim.schema.json").read_text()) == json_schema()


@pytest.mark.parametrize("study", STUDY_FILES, ids=lambda path: path.stem)
def test_schema_accepts_every_study(study):
    jsonschema.Draft202012Validator(json_schema()).validate(YAML(typ="safe").load(study.read_text()))


def test_schema_rejects_what_the_loader_rejects():
    validator = jsonschema.Draft202012Validator(json_schema())

    assert not validator.is_valid({"geometry": {"envelope_radus": 0.01}})
    assert not validator.is_valid({"geometry": {"envelope_radius": -0.01}})
    assert not validator.is_valid({"granules": {"count": "lots"}})


def test_hash_ignores_layout_comments_and_number_spelling():
    plain = load_spec_text("foil:\n  density: 920\nloading:\n  underpressure: 60000\n")
    spelled = load_spec_text("# a comment\nloading: {underpressure: 0.06e6}\nfoil: {density: 920.0}\n")

    assert spec_hash(plain) == spec_hash(spelled) == spec_hash(StudySpec())
    assert len(spec_hash(plain)) == 16 and int(spec_hash(plain), 16) >= 0


def test_hash_changes_with_any_value():
    base = load_spec(STUDIES / "quick.yaml")

    changed = load_spec(STUDIES / "quick.yaml", ["numerics.seed=2"])

    assert spec_hash(changed) != spec_hash(base)


@pytest.mark.parametrize(
    ("override", "path", "expected"),
    [
        ("loading.underpressure=1e5", ("loading", "underpressure"), 100000.0),
        ("stages.fill.gravity_in_drive=false", ("stages", "fill", "gravity_in_drive"), False),
        ("granules.count=fill", ("granules", "count"), "fill"),
        ("granules.count=250", ("granules", "count"), 250),
        ("numerics.time_step=null", ("numerics", "time_step"), None),
        ("numerics.time_step=2e-6", ("numerics", "time_step"), 2e-6),
        ("backend.options.parallel_threshold=500", ("backend", "options", "parallel_threshold"), 500),
        ("backend.name=yade", ("backend", "name"), "yade"),
    ],
)
def test_override_values_are_yaml(override, path, expected):
    spec = load_spec(STUDIES / "quick.yaml", [override])

    value = spec
    for segment in path:
        value = value[segment] if isinstance(value, dict) else getattr(value, segment)
    assert value == expected and type(value) is type(expected)


def test_overrides_apply_in_order_and_reach_list_items():
    spec = load_spec(
        STUDIES / "sweep_underpressure.yaml",
        ["excitation.cycles=2", "excitation.cycles=3", "sweep.axes.0.values=[1e4, 2e4]"],
    )

    assert spec.excitation.cycles == 3
    assert spec.sweep.axes[0].values == [1e4, 2e4]


def test_override_error_names_the_override_not_the_file():
    with pytest.raises(SpecError) as caught:
        load_spec(STUDIES / "quick.yaml", ["excitation.cycles=3", "geometry.envelope_radius=-1"])

    message = str(caught.value)
    assert message.startswith("command line override #2 'geometry.envelope_radius=-1': geometry.envelope_radius = -1")
    assert "quick.yaml" not in message


def test_file_error_points_at_the_value(tmp_path):
    study = tmp_path / "s.yaml"
    study.write_text("name: ok\n\nnumerics:\n  seed: 1\n  local_damping:    1.5\n")

    with pytest.raises(SpecError) as caught:
        load_spec(study)

    assert str(caught.value).startswith(f"{study}:5:21: numerics.local_damping = 1.5: it should be less than 1")
    assert caught.value.problems[0].path == ("numerics", "local_damping")


def test_rule_error_on_a_default_points_at_its_section(tmp_path):
    study = tmp_path / "s.yaml"
    study.write_text("name: ok\ngeometry:\n  foil_sphere_radius: 0.0011\n")

    with pytest.raises(SpecError) as caught:
        load_spec(study)

    message = str(caught.value)
    assert message.startswith(f"{study}:1:1: granules.radius = 0.001 (the default; not written there)")
    assert f"geometry.foil_sphere_radius (at {study}:3:23)" in message


def test_eq1_with_eq6_warns_with_the_location(tmp_path):
    study = tmp_path / "s.yaml"
    study.write_text("geometry:\n  foil_thickness: 0.0004\nfoil:\n  compression_factor: 0.2\n")

    with pytest.warns(SpecWarning) as caught:
        spec = load_spec(study)

    assert spec.foil.compression_factor == 0.2
    assert str(caught[0].message).startswith(f"{study}:2:19: geometry.foil_thickness = 0.0004: Eq 1")
    assert caught[0].message.problem.path == ("geometry", "foil_thickness")


def test_models_built_in_code_enforce_the_rules_too():
    with pytest.raises(SpecError) as caught:
        StudySpec(geometry=GeometrySpec(foil_thickness=0.0004))

    assert caught.value.problems[0].path == ("geometry", "foil_thickness")
    assert str(caught.value).startswith("geometry.foil_thickness = 0.0004: Eq 1")


def test_loading_is_strict_but_code_may_pass_int_for_float():
    assert StudySpec.model_validate({"loading": {"underpressure": 50000}}).loading.underpressure == 50000.0
    with pytest.raises(SpecError):
        load_spec_text("loading:\n  underpressure: '50000'\n")


def test_spec_imports_no_numpy_and_nothing_downstream():
    code = (
        "import sys, vppsim.spec, vppsim.spec.load;"
        "print(sorted(m for m in sys.modules if m == 'numpy' or m.startswith('vppsim')))"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    modules = json.loads(completed.stdout.replace("'", '"'))

    assert "numpy" not in modules
    assert [module for module in modules if not module.startswith("vppsim.spec")] == ["vppsim", "vppsim.errors"]

"""Cross-field rules: each fires just past its limit and stays quiet just inside it."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pytest

from vppsim.scene.build import derived_quantities
from vppsim.spec.errors import SpecError, SpecWarning
from vppsim.spec.load import load_spec, load_spec_text
from vppsim.spec.rules import circumference_count, height_count, inner_diameter
from vppsim.spec.study import GeometrySpec, StudySpec

STUDIES = Path(__file__).resolve().parents[2] / "studies"


def _refusal_paths(text: str, overrides: list[str] = ()) -> list[tuple]:
    """Field paths of the problems a study is refused for ([] when it is accepted)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SpecWarning)
            load_spec_text(text, overrides)
    except SpecError as error:
        return [problem.path for problem in error.problems]
    return []


def test_lattice_counts_of_table_1():
    geometry = GeometrySpec()

    assert (circumference_count(geometry), height_count(geometry)) == (125, 100)
    # Eq 7: s_rm = r_kf / sin(pi / n_kfc); the clear diameter is 2 (s_rm - r_kf).
    assert inner_diameter(geometry) == pytest.approx(2 * (0.00025 / math.sin(math.pi / 125) - 0.00025), rel=1e-12)
    assert inner_diameter(GeometrySpec(envelope="rigid")) == 0.02


@pytest.mark.parametrize("study", ["paper_table1", "quick"])
def test_lattice_counts_agree_with_the_scene(study):
    spec = load_spec(STUDIES / f"{study}.yaml")

    derived = derived_quantities(spec)

    assert (circumference_count(spec.geometry), height_count(spec.geometry)) == (derived["n_kfc"], derived["n_kfh"])


@pytest.mark.parametrize(
    ("radius", "refused"),
    [(0.00025, True), (0.000251, False), (0.0097, True), (0.0096, False)],
    ids=["equal_to_r_kf", "just_above_r_kf", "wider_than_envelope", "just_fits"],
)
def test_granule_size_limits(radius, refused):
    paths = _refusal_paths(f"granules:\n  radius: {radius}\n")

    assert (("granules", "radius") in paths) is refused


def test_radius_spread_counts_for_both_limits():
    assert _refusal_paths("granules:\n  radius: 0.0003\n  radius_spread: 0.1\n") == []
    assert _refusal_paths("granules:\n  radius: 0.0003\n  radius_spread: 0.2\n") == [("granules", "radius")]


def test_granules_taller_than_the_envelope():
    text = "geometry:\n  envelope: rigid\n  envelope_height: 0.0019\ngranules:\n  radius: 0.001\n"

    assert _refusal_paths(text) == [("granules", "radius")]


def test_rigid_envelope_has_no_net_to_pass():
    assert _refusal_paths("geometry:\n  envelope: rigid\ngranules:\n  radius: 0.0002\n") == []


def test_an_envelope_without_granules_skips_granule_rules():
    assert _refusal_paths("granules:\n  radius: 0.0002\n  count: none\n") == []


def test_eq1_equality_is_allowed():
    assert _refusal_paths("geometry:\n  foil_sphere_radius: 0.0005\n  foil_thickness: 0.001\n") == []


def test_eq1_violation_needs_eq6():
    text = "geometry:\n  foil_thickness: 0.0004\n"

    assert _refusal_paths(text) == [("geometry", "foil_thickness")]
    assert _refusal_paths(text, ["foil.compression_factor=0.5"]) == []
    with pytest.warns(SpecWarning, match="Eq 6 treatment is on"):
        load_spec_text(text, ["foil.compression_factor=0.5"])


def test_eq1_holds_without_warning_for_the_shipped_studies():
    with warnings.catch_warnings():
        warnings.simplefilter("error", SpecWarning)
        for study in STUDIES.glob("*.yaml"):
            load_spec(study)


@pytest.mark.parametrize(
    ("text", "refused_path"),
    [
        # 2 pi s_r / (2 r_kf) = 8.04 and 7.54 around; the granules are dropped so only the lattice rule speaks.
        ("geometry:\n  envelope_radius: 0.00064\n", None),
        ("geometry:\n  envelope_radius: 0.0006\n", ("geometry", "envelope_radius")),
        ("geometry:\n  envelope_height: 0.004\n", None),
        ("geometry:\n  envelope_height: 0.0039\n", ("geometry", "envelope_height")),
    ],
    ids=["8_columns", "7_columns", "8_rows", "7_rows"],
)
def test_lattice_needs_eight_columns_and_rows(text, refused_path):
    paths = _refusal_paths(text + "granules:\n  count: none\n", ["excitation.driven_rows=1"])

    assert paths == ([refused_path] if refused_path else [])


def test_held_rows_must_leave_a_free_row():
    # Table 1: n_kfh = 100, rows 2..99, so 98 rows; 97 held rows leave one free (its rings 1 mm apart, so the
    # drive must stay below 0.5 mm).
    text = "excitation:\n  amplitude: 0.0004\n  driven_rows: {driven}\n  fixed_rows: 48\n"
    assert _refusal_paths(text.format(driven=49)) == []
    assert _refusal_paths(text.format(driven=50)) == [("excitation", "driven_rows")]


def test_sweep_axes_over_leaf_fields_are_accepted():
    text = (
        "sweep:\n  combine: zip\n  axes:\n"
        "    - {field: loading.underpressure, values: [1.0e4, 2.0e4]}\n"
        "    - {field: backend.options.parallel_threshold, values: [32, 64]}\n"
    )

    assert _refusal_paths(text) == []


def test_duplicate_sweep_axes_are_refused():
    text = (
        "sweep:\n  axes:\n"
        "    - {field: loading.underpressure, values: [1.0e4]}\n"
        "    - {field: loading.underpressure, values: [2.0e4]}\n"
    )

    assert _refusal_paths(text) == [("sweep", "axes", 1, "field")]


def test_sweep_value_breaking_a_cross_field_rule_is_refused():
    text = "sweep:\n  axes:\n    - {field: granules.radius, values: [0.001, 0.0002]}\n"

    assert _refusal_paths(text) == [("sweep", "axes", 0, "values", 1)]


def test_sweep_values_are_not_blamed_for_a_broken_base_study():
    text = "granules:\n  radius: 0.0002\nsweep:\n  axes:\n    - {field: loading.underpressure, values: [1.0e4]}\n"

    assert _refusal_paths(text) == [("granules", "radius")]


def test_stage_time_rules():
    assert _refusal_paths("stages:\n  fill:\n    quiet_time: 0.5\n") == [("stages", "fill", "max_time")]
    assert _refusal_paths("loading:\n  hold_time: 0.05\n") == []


def test_granule_count_must_be_positive():
    assert StudySpec.model_validate({"granules": {"count": 1}}).granules.count == 1
    assert _refusal_paths("granules:\n  count: 0\n") == [("granules", "count")]

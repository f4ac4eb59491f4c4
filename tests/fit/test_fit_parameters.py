"""``--param FIELD=LOW:HIGH`` items: bounds, scale, and the refusals of fields and bounds that cannot be fitted."""

from __future__ import annotations

import math

import pytest

from vppsim.fit.parameters import ParameterRangeError, parse_parameter_range, parse_parameter_ranges


def test_a_narrow_range_is_linear_and_a_decade_is_logarithmic():
    friction = parse_parameter_range("granules.friction_angle=0.3:0.7")
    assert (friction.field, friction.low, friction.high, friction.log) == ("granules.friction_angle", 0.3, 0.7, False)
    modulus = parse_parameter_range("granules.young_modulus=1e8:1e10")
    assert modulus.log
    assert modulus.from_unit(0.5) == pytest.approx(1e9, rel=1e-12)
    assert not parse_parameter_range("granules.young_modulus=1e8:1e10:linear").log
    assert parse_parameter_range("loading.underpressure=3e4:9e4:log").log
    assert friction.from_unit(0.5) == pytest.approx(0.5, rel=1e-12)
    assert math.isclose(friction.from_unit(1.0), 0.7)


@pytest.mark.parametrize(
    ("item", "expected"),
    [
        ("granules.friction_angle", "has no '='"),
        ("granules.friction_angle=0.7:0.3", "must be below"),
        ("granules.friction_angle=0.3", "two bounds"),
        ("granules.friction_angle=a:0.3", "'a' is not a number"),
        ("granules.friction_angle=0.3:0.7:cubic", "neither 'log' nor 'linear'"),
        ("granules.fricton_angle=0.3:0.7", "granules.fricton_angle"),
        ("granules=0.3:0.7", "not a number of the study"),
        ("granules.contact_law=0.3:0.7", "not a number of the study"),
        ("loading.underpressure=-1e4:1e4:log", "positive low bound"),
    ],
)
def test_bad_items_are_refused_naming_what_to_write(item, expected):
    with pytest.raises(ParameterRangeError) as raised:
        parse_parameter_range(item)
    assert expected in str(raised.value)
    assert item in str(raised.value)


def test_a_field_given_twice_or_no_field_is_refused():
    with pytest.raises(ParameterRangeError, match="more than once"):
        parse_parameter_ranges(["granules.friction_angle=0.3:0.7", "granules.friction_angle=0.2:0.4"])
    with pytest.raises(ParameterRangeError, match="at least one"):
        parse_parameter_ranges([])

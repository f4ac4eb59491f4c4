"""Command line sweep items: lists, YAML lists, linspace, range, single values, and their syntax errors."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vppsim.sweep.axes import AxisSyntaxError, parse_axis_item


def test_comma_list_of_yaml_scalars():
    item = parse_axis_item("loading.underpressure=10e3,30e3,50e3")
    assert item.field == "loading.underpressure"
    assert item.values == (10000.0, 30000.0, 50000.0)
    assert all(isinstance(value, float) for value in item.values)
    assert item.is_axis


def test_mixed_scalars_keep_their_yaml_types():
    item = parse_axis_item("granules.count=fill, 200, none, 'a,b', true, null")
    assert item.values == ("fill", 200, "none", "a,b", True, None)


def test_bracketed_list_means_the_same_values():
    assert parse_axis_item("excitation.cycles=[2, 3]").values == parse_axis_item("excitation.cycles=2,3").values


def test_single_value_is_an_override_not_an_axis():
    item = parse_axis_item("excitation.cycles=2")
    assert item.values == (2,)
    assert not item.is_axis


def test_linspace_includes_both_ends():
    assert parse_axis_item("loading.underpressure=linspace(10e3, 90e3, 5)").values == (
        10000.0,
        30000.0,
        50000.0,
        70000.0,
        90000.0,
    )
    assert parse_axis_item("x.y=linspace(1,2,1)").values == (1.0,)


def test_integer_range_is_pythons():
    item = parse_axis_item("numerics.seed=range(1, 7, 2)")
    assert item.values == (1, 3, 5)
    assert all(isinstance(value, int) for value in item.values)
    assert parse_axis_item("numerics.seed=range(3,0,-1)").values == (3, 2, 1)


def test_float_range_excludes_stop_without_drift():
    assert parse_axis_item("loading.underpressure=range(10e3, 50e3, 10e3)").values == (
        10000.0,
        20000.0,
        30000.0,
        40000.0,
    )
    values = parse_axis_item("a.b=range(0, 1, 0.1)").values
    assert values == tuple(0 + index * 0.1 for index in range(10))  # start + k step: no running-sum drift


@settings(deadline=None)  # YAML parsing on a loaded machine can take longer than the default 200 ms
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1, max_size=8))
def test_any_list_of_floats_round_trips(numbers):
    item = parse_axis_item("loading.underpressure=" + ",".join(repr(number) for number in numbers))
    assert item.values == tuple(numbers)


@settings(deadline=None)
@given(
    st.floats(-1e6, 1e6, allow_nan=False),
    st.floats(-1e6, 1e6, allow_nan=False),
    st.integers(1, 50),
)
def test_linspace_has_n_values_from_a_to_b(start, stop, count):
    values = parse_axis_item(f"a.b=linspace({start!r}, {stop!r}, {count})").values
    assert len(values) == count
    assert values[0] == start
    if count > 1:
        assert math.isclose(values[-1], stop, rel_tol=1e-12, abs_tol=1e-9)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("loading.underpressure", "no '='"),
        ("=1,2", "no '='"),
        ("loading.underpressure=", "no values"),
        ("a.b=1,,2", "not valid YAML"),
        ("a.b=1,2,", "missing"),
        ("a.b=[]", "missing"),
        ("a.b=linspace(1, 2)", "takes 3 arguments"),
        ("a.b=linspace(1, 2, 0)", "at least 1"),
        ("a.b=linspace(1, 2, 2.5)", "whole number"),
        ("a.b=linspace(1, x, 3)", "must be numbers"),
        ("a.b=range(1)", "2 or 3 arguments"),
        ("a.b=range(1, 5, 0)", "must not be 0"),
        ("a.b=range(5, 1)", "holds no values"),
        ("a.b=lin(1, 5, 3)", "not a value generator"),
    ],
)
def test_syntax_errors_say_what_is_wrong_and_show_the_forms(text, reason):
    with pytest.raises(AxisSyntaxError) as raised:
        parse_axis_item(text)
    message = str(raised.value)
    assert f"'{text}'" in message
    assert reason in message
    assert "linspace(a, b, n)" in message

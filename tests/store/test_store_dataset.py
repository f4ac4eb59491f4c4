"""run.nc schema: CF attributes, netCDF-safe types, round trip through an atomic write (property test)."""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vppsim.engine.result import HISTORY_VARIABLES, LATER_HISTORIES, STAGE_NAMES, RunResult, StageRecord
from vppsim.store.dataset import (
    RESERVED_ATTRIBUTES,
    DatasetSchemaError,
    dataset_to_result,
    netcdf_safe,
    result_to_dataset,
)
from vppsim.store.runs import write_netcdf_atomic

SPEC_YAML = "name: demo\nloading:\n  underpressure: 60000.0\n"


def to_dataset(result: RunResult) -> xr.Dataset:
    return result_to_dataset(result, spec_yaml=SPEC_YAML, spec_hash="0123abcd", study_name="demo", seed=3)


def test_every_history_has_cf_units_and_long_name(synthetic):
    dataset = to_dataset(synthetic.synthetic_run_result())
    for name, (units, long_name) in HISTORY_VARIABLES.items():
        assert dataset[name].attrs["units"] == units
        assert dataset[name].attrs["long_name"] == long_name
        assert dataset[name].dims == ("time",)
    assert dataset["time"].attrs["units"] == "s"
    assert dataset["stage"].dtype == np.int8
    assert dataset["stage"].attrs["flag_meanings"].split() == list(STAGE_NAMES)
    np.testing.assert_array_equal(dataset["stage"].attrs["flag_values"], np.arange(len(STAGE_NAMES)))


def test_global_attributes_carry_provenance(synthetic):
    dataset = to_dataset(synthetic.synthetic_run_result(completed=False))
    attributes = dataset.attrs
    assert attributes["Conventions"] == "CF-1.10"
    assert attributes["spec"] == SPEC_YAML and attributes["spec_hash"] == "0123abcd" and attributes["seed"] == 3
    assert attributes["completed"] == 0 and attributes["failure"] == "stopped by the test"
    for name in ("title", "history", "source", "backend", "vppsim_version", "time_step", "threads", "wall_time",
                 "particle_steps", "host", "python_version", "numba_version"):
        assert name in attributes
    assert attributes["drive_frequency"] == 20.0  # backend attributes are kept
    assert list(dataset["stage_name"].values) == list(STAGE_NAMES)
    assert dataset["stage_steps"].dims == ("stage_index",)


def test_files_open_without_vppsim(synthetic, tmp_path):
    path = write_netcdf_atomic(to_dataset(synthetic.synthetic_run_result()), tmp_path / "run.nc")
    with netCDF4.Dataset(path) as plain:
        assert plain.Conventions == "CF-1.10"
        assert plain.completed == 1
        assert plain["force"].units == "N"
        assert list(plain["stage"].flag_values) == [0, 1, 2, 3]
        assert plain["stage_name"][0] == "build"
    with xr.open_dataset(path) as opened:
        assert opened["time"].dtype == np.float64  # "s" is not decoded to timedeltas


def test_a_run_file_of_an_older_version_reads_back_without_the_later_histories(synthetic):
    """run.nc of a vppsim before force_fixed existed: read back with NaN there, and its loops keep every metric
    but the quasi-static indicator, which is NaN."""
    from vppsim.analysis.loops import cycle_metrics

    older = to_dataset(synthetic.synthetic_run_result()).drop_vars(sorted(LATER_HISTORIES))
    result = dataset_to_result(older)
    assert all(np.isnan(result.series[name]).all() for name in LATER_HISTORIES)
    metrics = cycle_metrics(older)
    assert np.isnan(metrics["quasi_static_indicator"].values).all()
    assert np.isfinite(metrics["dissipated_energy"].values).all()
    # the same run with force_fixed = force (a massless quasi-static sample) has the indicator 0
    assert np.all(cycle_metrics(to_dataset(synthetic.synthetic_run_result()))["quasi_static_indicator"].values == 0.0)
    with pytest.raises(DatasetSchemaError, match="force"):
        dataset_to_result(older.drop_vars("force"))


def test_missing_history_or_attribute_is_a_schema_error(synthetic):
    result = synthetic.synthetic_run_result()
    del result.series["force"]
    with pytest.raises(DatasetSchemaError, match="force"):
        to_dataset(result)
    result = synthetic.synthetic_run_result()
    del result.attrs["wall_time"]
    with pytest.raises(DatasetSchemaError, match="wall_time"):
        to_dataset(result)
    result = synthetic.synthetic_run_result()
    result.series["force"] = result.series["force"][:-1]
    with pytest.raises(DatasetSchemaError, match="shape"):
        to_dataset(result)


@pytest.mark.parametrize(
    ("value", "expected"),
    [(True, 1), (None, ""), (np.float32(1.5), 1.5), ({"a": [1, 2]}, '{"a": [1, 2]}'), ([], "[]"), ("x", "x")],
)
def test_netcdf_safe_values(value, expected):
    assert netcdf_safe(value) == expected


def test_numeric_lists_become_arrays():
    np.testing.assert_array_equal(netcdf_safe([1.0, 2.0]), [1.0, 2.0])
    np.testing.assert_array_equal(netcdf_safe([True, False]), [1, 0])


text = st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc")), max_size=20)
attribute_names = st.from_regex(r"[a-z][a-z0-9_]{0,10}", fullmatch=True).filter(
    lambda name: name not in RESERVED_ATTRIBUTES
)
attribute_values = st.one_of(
    st.integers(-(2**53), 2**53),
    st.floats(allow_nan=False, width=64),
    text,
    st.booleans(),
    st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=4),
    st.none(),
)


@st.composite
def run_results(draw):
    """Random RunResults: 0–40 samples, float or integer histories (NaN allowed), random stage log and attrs."""
    length = draw(st.integers(0, 40))
    time = np.cumsum(np.asarray(draw(st.lists(st.floats(1e-6, 1.0), min_size=length, max_size=length))))
    series = {}
    for name in HISTORY_VARIABLES:
        if draw(st.booleans()):
            values = draw(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=length, max_size=length))
            series[name] = np.asarray(values, dtype=np.int64)
        else:
            values = draw(st.lists(st.floats(width=64), min_size=length, max_size=length))
            series[name] = np.asarray(values, dtype=np.float64)
    stage = np.asarray(
        draw(st.lists(st.integers(0, len(STAGE_NAMES) - 1), min_size=length, max_size=length)), dtype=np.int8
    )
    stages = [
        StageRecord(
            name=draw(text), steps=draw(st.integers(0, 10**9)), simulated_time=draw(st.floats(0, 10)),
            wall_time=draw(st.floats(0, 1e5)), note=draw(text),
        )
        for _ in range(draw(st.integers(0, 4)))
    ]
    attrs = {
        "backend": draw(text),
        "time_step": draw(st.floats(1e-12, 1e-3)),
        "threads": draw(st.integers(1, 256)),
        "wall_time": draw(st.floats(0, 1e6)),
        "particle_steps": draw(st.integers(0, 2**62)),
        **draw(st.dictionaries(attribute_names, attribute_values, max_size=5)),
    }
    completed = draw(st.booleans())
    return RunResult(time=time, series=series, stage=stage, attrs=attrs, stages=stages, completed=completed,
                     failure="" if completed else draw(text))


def assert_attributes_equal(actual: dict, expected: dict) -> None:
    assert set(actual) == set(expected)
    for name, value in expected.items():
        if isinstance(value, str):
            assert actual[name] == value, name
        else:
            np.testing.assert_array_equal(actual[name], value, err_msg=name)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(result=run_results())
def test_netcdf_round_trip(result, tmp_path):
    dataset = to_dataset(result)
    path = write_netcdf_atomic(dataset, tmp_path / "run.nc")
    with xr.open_dataset(path) as opened:
        opened.load()
    assert [entry.name for entry in tmp_path.iterdir()] == ["run.nc"]
    for name, variable in dataset.variables.items():
        np.testing.assert_array_equal(opened[name].values, variable.values, err_msg=name)
        assert_attributes_equal(opened[name].attrs, variable.attrs)
    assert_attributes_equal(opened.attrs, dataset.attrs)
    back = dataset_to_result(opened)
    assert back.completed == result.completed and back.failure == result.failure
    assert [record.name for record in back.stages] == [record.name for record in result.stages]
    for name in HISTORY_VARIABLES:
        np.testing.assert_array_equal(back.series[name], result.series[name])

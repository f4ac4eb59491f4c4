"""snapshots.nc: schema and CF attributes, round trip (property test), written by RunWriter next to run.nc."""

from __future__ import annotations

import os

import netCDF4
import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vppsim.engine.result import Snapshot
from vppsim.store.dataset import DatasetSchemaError
from vppsim.store.runs import DONE_MARKER, RUN_FILE, RunState, RunWriter, run_state, write_netcdf_atomic
from vppsim.store.snapshots import (
    SNAPSHOT_FILE,
    SNAPSHOT_VARIABLES,
    dataset_to_snapshots,
    snapshot_encoding,
    snapshots_to_dataset,
)


def create_writer(root, spec_hash="snap"):
    return RunWriter.create(root, "demo", spec_yaml="name: demo\n", spec_hash=spec_hash, seed=4, backend="synthetic",
                            engine_version="0.0-test")


def assert_snapshots_equal(actual: list[Snapshot], expected: list[Snapshot]) -> None:
    assert len(actual) == len(expected)
    for back, original in zip(actual, expected):
        assert back.time == original.time
        for field in ("positions", "velocities", "radii", "kind", "friction_dissipation", "contact_count"):
            np.testing.assert_array_equal(getattr(back, field), getattr(original, field), err_msg=field)


def test_layout_dimensions_and_cf_attributes(synthetic):
    snapshots = synthetic.synthetic_snapshots(frames=4, particles=30)
    dataset = snapshots_to_dataset(snapshots, attributes={"study_name": "demo", "completed": 1})
    assert dict(dataset.sizes) == {"frame": 4, "particle": 30, "xyz": 3}
    assert dataset["position"].dims == ("frame", "particle", "xyz")
    assert dataset["velocity"].dims == ("frame", "particle", "xyz")
    for name in ("radius", "kind", "friction_dissipation", "contact_count"):
        assert dataset[name].dims == ("frame", "particle")
    for name in SNAPSHOT_VARIABLES:
        assert dataset[name].attrs["long_name"]
        if name != "kind":  # a flag variable has no units (CF)
            assert dataset[name].attrs["units"] in ("m", "m s-1", "J", "1")
    assert dataset["kind"].dtype == np.int8
    assert dataset["kind"].attrs["flag_meanings"] == "granule foil foil_centre"
    np.testing.assert_array_equal(dataset["kind"].attrs["flag_values"], [0, 1, 2])
    np.testing.assert_array_equal(dataset["frame_time"].values, [snapshot.time for snapshot in snapshots])
    assert dataset["frame_time"].attrs["units"] == "s"
    assert list(dataset["xyz"].values) == ["x", "y", "z"]
    assert dataset.attrs["Conventions"] == "CF-1.10" and dataset.attrs["frames"] == 4
    assert dataset.attrs["particles"] == 30 and dataset.attrs["study_name"] == "demo"


def test_snapshots_with_different_particle_counts_are_a_schema_error(synthetic):
    snapshots = synthetic.synthetic_snapshots(frames=2, particles=10)
    snapshots[1].positions = snapshots[1].positions[:9]
    with pytest.raises(DatasetSchemaError, match=r"Snapshot 1 .* shape \(9, 3\), expected \(10, 3\)"):
        snapshots_to_dataset(snapshots)
    with pytest.raises(DatasetSchemaError, match="no snapshots"):
        snapshots_to_dataset([])


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def snapshot_lists(draw):
    """1–4 frames of 1–12 particles with arbitrary finite values, kinds and counts."""
    frames, particles = draw(st.integers(1, 4)), draw(st.integers(1, 12))

    def array(shape, elements):
        size = int(np.prod(shape))
        return np.asarray(draw(st.lists(elements, min_size=size, max_size=size))).reshape(shape)

    times = np.cumsum(array((frames,), st.floats(1e-9, 1.0)))
    return [
        Snapshot(
            time=float(times[frame]),
            positions=array((particles, 3), finite),
            velocities=array((particles, 3), finite),
            radii=array((particles,), st.floats(1e-6, 1e-2)),
            kind=array((particles,), st.integers(0, 2)).astype(np.int8),
            friction_dissipation=array((particles,), st.floats(0.0, 1.0)),
            contact_count=array((particles,), st.integers(0, 40)).astype(np.int32),
        )
        for frame in range(frames)
    ]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(snapshots=snapshot_lists())
def test_netcdf_round_trip(snapshots, tmp_path):
    dataset = snapshots_to_dataset(snapshots, attributes={"run_id": "abc", "completed": 0})
    path = write_netcdf_atomic(dataset, tmp_path / SNAPSHOT_FILE, encoding=snapshot_encoding(dataset))
    with xr.open_dataset(path) as opened:
        opened.load()
    assert opened.attrs["run_id"] == "abc" and opened.attrs["completed"] == 0
    for name in SNAPSHOT_VARIABLES:
        assert opened[name].dtype == dataset[name].dtype, name
    assert_snapshots_equal(dataset_to_snapshots(opened), snapshots)


def test_finish_writes_snapshots_next_to_run_nc(synthetic, tmp_path):
    snapshots = synthetic.synthetic_snapshots(frames=3, particles=40)
    writer = create_writer(tmp_path)
    writer.finish(synthetic.with_snapshots(synthetic.synthetic_run_result(), snapshots))
    assert run_state(writer.directory) is RunState.DONE
    path = writer.directory / SNAPSHOT_FILE
    # Plain netCDF4 (no xarray decoding, no vppsim) sees the CF attributes.
    with netCDF4.Dataset(path) as plain:
        assert plain.Conventions == "CF-1.10" and plain.completed == 1 and plain.run_id == writer.identifier
        assert plain.spec_hash == "snap" and plain.study_name == "demo" and plain.seed == 4
        assert plain["position"].units == "m" and plain["friction_dissipation"].units == "J"
        assert plain["position"].shape == (3, 40, 3)
        assert list(plain["kind"].flag_values) == [0, 1, 2]
        assert "_FillValue" not in plain["frame_time"].ncattrs()  # a coordinate has no fill value (CF)
    with xr.open_dataset(path) as opened:
        assert_snapshots_equal(dataset_to_snapshots(opened.load()), snapshots)
    leftovers = [entry.name for entry in writer.directory.iterdir() if entry.name.endswith(".tmp")]
    assert leftovers == []


def test_a_run_without_snapshots_has_no_snapshot_file(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    writer.finish(synthetic.synthetic_run_result())
    assert (writer.directory / RUN_FILE).exists() and not (writer.directory / SNAPSHOT_FILE).exists()


def test_checkpoints_write_partial_snapshots_only_when_new_ones_came(synthetic, tmp_path):
    snapshots = synthetic.synthetic_snapshots(frames=3, particles=20)
    full = synthetic.synthetic_run_result()
    writer = create_writer(tmp_path)
    path = writer.directory / SNAPSHOT_FILE

    writer.checkpoint(synthetic.with_snapshots(synthetic.truncated(full, 100), []))
    assert not path.exists()
    writer.checkpoint(synthetic.with_snapshots(synthetic.truncated(full, 200), snapshots[:1]))
    with xr.open_dataset(path) as opened:
        assert opened.sizes["frame"] == 1 and opened.attrs["completed"] == 0
    first_write = path.stat().st_ino
    writer.checkpoint(synthetic.with_snapshots(synthetic.truncated(full, 300), snapshots[:1]))
    assert path.stat().st_ino == first_write  # nothing new: the file was not rewritten
    writer.checkpoint(synthetic.with_snapshots(synthetic.truncated(full, 400), snapshots[:2]))
    with xr.open_dataset(path) as opened:
        assert opened.sizes["frame"] == 2 and opened.attrs["completed"] == 0

    writer.finish(synthetic.with_snapshots(full, snapshots))
    with xr.open_dataset(path) as opened:
        assert opened.sizes["frame"] == 3 and opened.attrs["completed"] == 1
    assert (writer.directory / DONE_MARKER).exists()


def test_a_forced_rerun_discards_the_old_snapshots(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    writer.finish(synthetic.with_snapshots(synthetic.synthetic_run_result(), synthetic.synthetic_snapshots()))
    rerun = RunWriter.create(tmp_path, "demo", spec_yaml="name: demo\n", spec_hash="snap", seed=4,
                             backend="synthetic", engine_version="0.0-test", force=True)
    assert rerun.directory == writer.directory
    assert not (rerun.directory / SNAPSHOT_FILE).exists()  # no snapshot of the previous attempt survives


def test_results_are_readable_like_any_other_file(synthetic, tmp_path):
    writer = create_writer(tmp_path)
    writer.finish(synthetic.with_snapshots(synthetic.synthetic_run_result(), synthetic.synthetic_snapshots()))
    umask = os.umask(0o022)
    os.umask(umask)
    for name in (RUN_FILE, SNAPSHOT_FILE, DONE_MARKER):
        # mkstemp makes owner-only files; the store gives them what open() would (0666 less the umask).
        assert (writer.directory / name).stat().st_mode & 0o777 == 0o666 & ~umask, name


def test_the_store_imports_no_plotting_engine_or_analysis():
    import subprocess
    import sys

    code = (
        "import sys, vppsim.store; "
        "print(*(name in sys.modules for name in ('matplotlib', 'numba', 'vppsim.analysis', 'vppsim.engine.numba')))"
    )
    output = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert output.split() == ["False", "False", "False", "False"]

"""`vppsim export vtk`: .vtp frames and the .pvd series load in VTK with the values of snapshots.nc."""

from __future__ import annotations

import base64
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest
import xarray as xr

from vppsim.errors import UserError
from vppsim.export import SnapshotExportError, export_vtk
from vppsim.export.vtk import SERIES_FILE
from vppsim.store.runs import RunWriter
from vppsim.store.snapshots import SNAPSHOT_FILE

FIELDS = ("radius", "kind", "velocity", "friction_dissipation", "contact_count")


def finished_run(root, synthetic, *, frames=3, particles=50, spec_hash="vtk"):
    writer = RunWriter.create(root, "demo", spec_yaml="name: demo\n", spec_hash=spec_hash, seed=1,
                              backend="synthetic", engine_version="0.0-test")
    snapshots = synthetic.synthetic_snapshots(frames=frames, particles=particles) if frames else []
    writer.finish(synthetic.with_snapshots(synthetic.synthetic_run_result(), snapshots))
    return writer.directory


def read_polydata(path):
    """(points (N, 3), {array name: values}, TimeValue) of a .vtp read by VTK's own XML reader."""
    import vtk  # a test dependency (pyproject [test]): a missing one fails, never skips
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    assert reader.GetErrorCode() == 0
    polydata = reader.GetOutput()
    point_data = polydata.GetPointData()
    arrays = {
        point_data.GetArrayName(index): vtk_to_numpy(point_data.GetArray(index))
        for index in range(point_data.GetNumberOfArrays())
    }
    assert polydata.GetNumberOfVerts() == polydata.GetNumberOfPoints()  # ParaView draws every point as is
    time_value = vtk_to_numpy(polydata.GetFieldData().GetArray("TimeValue"))
    return vtk_to_numpy(polydata.GetPoints().GetData()), arrays, time_value


def series_entries(pvd):
    """(timestep, file) of each DataSet of a .pvd file."""
    root = ElementTree.parse(pvd).getroot()
    assert root.get("type") == "Collection"
    return [(float(entry.get("timestep")), entry.get("file")) for entry in root.iter("DataSet")]


def assert_frames_match_snapshots(pvd, snapshot_path):
    with xr.open_dataset(snapshot_path) as opened:
        snapshots = opened.load()
    entries = series_entries(pvd)
    assert [time for time, _ in entries] == list(snapshots["frame_time"].values)
    for frame, (time, name) in enumerate(entries):
        points, arrays, time_value = read_polydata(pvd.parent / name)
        assert points.shape == (snapshots.sizes["particle"], 3)
        np.testing.assert_array_equal(points, snapshots["position"].values[frame])
        for field in FIELDS:
            np.testing.assert_array_equal(arrays[field], snapshots[field].values[frame], err_msg=field)
        assert arrays["kind"].dtype == np.int8 and arrays["contact_count"].dtype == np.int32
        np.testing.assert_array_equal(arrays["particle_index"], np.arange(snapshots.sizes["particle"]))
        assert time_value.tolist() == [time]


def test_export_loads_in_vtk_with_the_snapshot_values(synthetic, tmp_path):
    run = finished_run(tmp_path / "results", synthetic, frames=3, particles=50)
    pvd = export_vtk(run, tmp_path / "vtk")
    assert pvd == tmp_path / "vtk" / SERIES_FILE
    assert sorted(path.name for path in pvd.parent.iterdir()) == [
        "snapshot_0000.vtp", "snapshot_0001.vtp", "snapshot_0002.vtp", SERIES_FILE,
    ]
    assert_frames_match_snapshots(pvd, run / SNAPSHOT_FILE)


def test_binary_arrays_carry_their_byte_count(synthetic, tmp_path):
    """Decoded without VTK: each array is base64 of a UInt64 byte count, then exactly that many value bytes."""
    run = finished_run(tmp_path / "results", synthetic, frames=1, particles=7)
    pvd = export_vtk(run, tmp_path / "vtk")
    root = ElementTree.parse(pvd.parent / "snapshot_0000.vtp").getroot()
    assert root.get("header_type") == "UInt64" and root.get("byte_order") == "LittleEndian"
    (piece,) = root.iter("Piece")
    assert piece.get("NumberOfPoints") == "7" and piece.get("NumberOfVerts") == "7"
    item_sizes = {"Float64": 8, "Int64": 8, "Int32": 4, "Int8": 1}
    decoded = {}
    for array in root.iter("DataArray"):
        raw = base64.b64decode(array.text)
        byte_count = int(np.frombuffer(raw[:8], dtype="<u8")[0])
        assert byte_count == len(raw) - 8, array.get("Name")
        decoded[array.get("Name")] = (raw[8:], array.get("type"), int(array.get("NumberOfComponents", "1")))
    for name, (payload, vtk_type, components) in decoded.items():
        expected_count = 1 if name == "TimeValue" else 7
        assert len(payload) == expected_count * components * item_sizes[vtk_type], name
    with xr.open_dataset(run / SNAPSHOT_FILE) as snapshots:
        radius = np.frombuffer(decoded["radius"][0], dtype="<f8")
        np.testing.assert_array_equal(radius, snapshots["radius"].values[0])


def test_default_directory_and_a_shorter_re_export_leaves_no_stale_frame(synthetic, tmp_path):
    run = finished_run(tmp_path / "results", synthetic, frames=4)
    pvd = export_vtk(run)
    assert pvd == run / "vtk" / SERIES_FILE and len(list(pvd.parent.glob("*.vtp"))) == 4
    shorter = finished_run(tmp_path / "results", synthetic, frames=2, spec_hash="shorter")
    export_vtk(shorter / SNAPSHOT_FILE, pvd.parent)  # the snapshots.nc itself names the run too
    assert sorted(path.name for path in pvd.parent.glob("*.vtp")) == ["snapshot_0000.vtp", "snapshot_0001.vtp"]
    assert len(series_entries(pvd)) == 2


def test_a_run_without_snapshots_says_how_to_get_them(synthetic, tmp_path):
    run = finished_run(tmp_path / "results", synthetic, frames=0)
    with pytest.raises(SnapshotExportError, match=r"output\.snapshot_frames") as caught:
        export_vtk(run, tmp_path / "vtk")
    assert isinstance(caught.value, UserError)
    assert not (tmp_path / "vtk").exists()


def test_a_missing_or_foreign_directory_is_a_user_error(tmp_path):
    with pytest.raises(SnapshotExportError, match="does not exist"):
        export_vtk(tmp_path / "absent")
    with pytest.raises(SnapshotExportError, match="not a run directory"):
        export_vtk(tmp_path)


CLI_WITH_EXPORT = (
    "import sys; from vppsim.cli import app; from vppsim.export.command import export_app; "
    "app.add_typer(export_app, name='export'); app(sys.argv[1:], prog_name='vppsim')"
)


def run_cli(*arguments):
    """`vppsim ARGUMENTS` with the export sub-app registered as the lead will register it."""
    return subprocess.run([sys.executable, "-c", CLI_WITH_EXPORT, *arguments], capture_output=True, text=True)


def test_command_writes_the_series_and_reports_user_errors(synthetic, tmp_path):
    run = finished_run(tmp_path / "results", synthetic, frames=2)
    done = run_cli("export", "vtk", str(run), "--out", str(tmp_path / "vtk"))
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"wrote 2 frame(s): {tmp_path / 'vtk' / SERIES_FILE}"
    bare = finished_run(tmp_path / "results", synthetic, frames=0, spec_hash="bare")
    refused = run_cli("export", "vtk", str(bare))
    assert refused.returncode == 2
    assert refused.stderr.startswith("error: The run in") and "output.snapshot_frames" in refused.stderr
    assert "Traceback" not in refused.stderr
    listed = run_cli("export", "--help")
    assert listed.returncode == 0 and "vtk" in listed.stdout


@pytest.mark.xdist_group("tiny_real_runs")  # one worker, one results root: the tiny run is shared
def test_export_of_a_real_run(real_runs, real_results_root, tmp_path):
    run = real_runs.tiny_run(real_results_root)
    pvd = export_vtk(run, tmp_path / "vtk")
    entries = series_entries(pvd)
    assert len(entries) == 3  # output.snapshot_frames=3 of the tiny run
    assert_frames_match_snapshots(pvd, run / SNAPSHOT_FILE)
    frames = [read_polydata(pvd.parent / entry[1])[1] for entry in entries]
    # Every kind of particle is there, and during the drive some granules touch something and friction works.
    # (The 40 loose granules rattle in and out of contact: any one frame may hold none touching, so all count.)
    assert set(np.unique(frames[-1]["kind"])) == {0, 1, 2}
    assert max(frame["contact_count"][frame["kind"] == 0].max() for frame in frames) >= 1
    assert frames[-1]["friction_dissipation"].max() > 0.0
    # Per-particle friction work adds up to the run's ledger, less a constant: the share of the granules removed
    # above the membrane during the fill, which left the particle arrays.
    with xr.open_dataset(run / SNAPSHOT_FILE) as snapshots, xr.open_dataset(run / "run.nc") as histories:
        particle_sum = snapshots["friction_dissipation"].values.sum(axis=1)
        ledger = np.interp(snapshots["frame_time"].values, histories["time"].values,
                           histories["friction_dissipation"].values)
    deficit = ledger - particle_sum
    assert np.all(deficit >= -1e-9 * ledger.max())
    np.testing.assert_allclose(deficit, deficit[0], atol=1e-6 * ledger.max())

"""Particle snapshots as VTK XML PolyData for ParaView: one ``.vtp`` per frame and a ``.pvd`` time series.

Written with numpy and the standard library only (no VTK at run time). Each ``snapshot_<frame>.vtp`` holds the
particles of one frame of ``snapshots.nc`` as points with a vertex cell each (so ParaView draws them without a
filter; apply "Glyph" with scale array ``radius`` and scale factor 2 to see spheres), and as point data:

* ``radius`` [m], ``kind`` (0 granule, 1 foil, 2 foil centre), ``velocity`` (3 components) [m/s],
  ``friction_dissipation`` [J, cumulative], ``contact_count`` and ``particle_index`` (the particle's row in
  snapshots.nc, the same particle in every frame);
* field data ``TimeValue`` [s], the simulated time of the frame.

Arrays are inline base64 "binary" (little endian, UInt64 headers): exact values, a third larger than raw bytes.
``snapshots.pvd`` lists the frames with their times, so ParaView opens the whole series at once.
"""

from __future__ import annotations

import base64
import os
import tempfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import xarray as xr

from vppsim.errors import UserError
from vppsim.store.runs import RUN_FILE
from vppsim.store.snapshots import FRAME_TIME, SNAPSHOT_FILE

SERIES_FILE = "snapshots.pvd"
FRAME_FILE_PATTERN = "snapshot_{frame:04d}.vtp"
DEFAULT_EXPORT_DIRECTORY = "vtk"

#: VTK type names of the numpy dtypes written (little endian).
_VTK_TYPES: dict[str, str] = {
    "<f8": "Float64",
    "<f4": "Float32",
    "|i1": "Int8",
    "<i4": "Int32",
    "<i8": "Int64",
}

#: Point-data arrays: VTK name -> (snapshots.nc variable, little-endian dtype).
POINT_DATA: dict[str, tuple[str, str]] = {
    "radius": ("radius", "<f8"),
    "kind": ("kind", "|i1"),
    "velocity": ("velocity", "<f8"),
    "friction_dissipation": ("friction_dissipation", "<f8"),
    "contact_count": ("contact_count", "<i4"),
}


class SnapshotExportError(UserError):
    """A run cannot be exported: it does not exist or took no snapshots."""


def _data_array(name: str, values: np.ndarray, dtype: str, *, components: int = 1, count_tuples: bool = False) -> str:
    """One inline binary ``<DataArray>``: base64 of a UInt64 byte count followed by the little-endian values.

    ``count_tuples`` writes NumberOfTuples, which field data need (point data take their size from the piece).
    """
    raw = np.ascontiguousarray(values, dtype=np.dtype(dtype)).tobytes()
    header = np.array([len(raw)], dtype="<u8").tobytes()
    encoded = base64.b64encode(header + raw).decode("ascii")
    size_attributes = f' NumberOfComponents="{components}"' if components != 1 else ""
    if count_tuples:
        size_attributes += f' NumberOfTuples="{np.size(values) // components}"'
    return (
        f'<DataArray type="{_VTK_TYPES[dtype]}" Name={quoteattr(name)}{size_attributes} format="binary">'
        f"{encoded}</DataArray>"
    )


def polydata_xml(
    positions: np.ndarray, point_data: dict[str, tuple[np.ndarray, str]], *, time: float | None = None
) -> str:
    """VTK XML PolyData text of N points ``positions`` (N, 3) [m] with one vertex cell each.

    ``point_data`` maps an array name to (values (N,) or (N, k), little-endian dtype string such as "<f8");
    ``time`` [s] is stored as the ``TimeValue`` field datum when given.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    count = positions.shape[0]
    arrays = []
    for name, (values, dtype) in point_data.items():
        values = np.asarray(values)
        if values.shape[0] != count:
            raise ValueError(f"Point data '{name}' has {values.shape[0]} rows for {count} points.")
        components = 1 if values.ndim == 1 else int(np.prod(values.shape[1:]))
        arrays.append(_data_array(name, values, dtype, components=components))
    vectors = next((name for name, (values, _) in point_data.items() if np.ndim(values) == 2), None)
    scalars = next((name for name, (values, _) in point_data.items() if np.ndim(values) == 1), None)
    active = "".join(
        f" {role}={quoteattr(name)}" for role, name in (("Scalars", scalars), ("Vectors", vectors)) if name
    )
    field_data = ""
    if time is not None:
        field_data = f"<FieldData>{_data_array('TimeValue', np.array([time]), '<f8', count_tuples=True)}</FieldData>"
    # One vertex per point: connectivity 0..N-1 and offsets 1..N.
    vertices = (
        f"<Verts>{_data_array('connectivity', np.arange(count), '<i8')}"
        f"{_data_array('offsets', np.arange(1, count + 1), '<i8')}</Verts>"
    )
    return (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n'
        f"<PolyData>{field_data}\n"
        f'<Piece NumberOfPoints="{count}" NumberOfVerts="{count}" NumberOfLines="0" NumberOfStrips="0" '
        'NumberOfPolys="0">\n'
        f"<PointData{active}>\n" + "\n".join(arrays) + "\n</PointData>\n"
        f"<Points>{_data_array('Points', positions, '<f8', components=3)}</Points>\n"
        f"{vertices}\n"
        "</Piece>\n</PolyData>\n</VTKFile>\n"
    )


def series_xml(frames: list[tuple[float, str]]) -> str:
    """ParaView data-set collection (``.pvd``) text of (time [s], relative file name) pairs."""
    entries = "\n".join(
        f'    <DataSet timestep="{time!r}" group="" part="0" file={quoteattr(name)}/>' for time, name in frames
    )
    return (
        '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
        f"  <Collection>\n{entries}\n  </Collection>\n</VTKFile>\n"
    )


def _write_atomic(text: str, path: Path) -> None:
    """Write ``text`` to ``path`` through a temporary sibling, so ParaView never opens a half-written frame."""
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(descriptor, "w", encoding="ascii") as handle:
            handle.write(text)
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def snapshot_file(run: Path | str) -> Path:
    """The snapshots.nc of a run given as its directory, its run.nc or the snapshots.nc itself.

    Raises :class:`SnapshotExportError` (a UserError) when the run does not exist or took no snapshots.
    """
    run = Path(run)
    directory = run.parent if run.is_file() else run
    if not directory.is_dir():
        raise SnapshotExportError(
            f"{run} does not exist. Pass a run directory (results/<study>/<run-id>, as printed by `vppsim run` and "
            "listed by `vppsim ls`), its run.nc or its snapshots.nc."
        )
    path = directory / SNAPSHOT_FILE
    if path.is_file():
        return path
    if not (directory / RUN_FILE).exists():
        raise SnapshotExportError(
            f"{directory} is not a run directory (it has no {RUN_FILE} and no {SNAPSHOT_FILE}). Pass a run "
            "directory results/<study>/<run-id> as printed by `vppsim run`."
        )
    raise SnapshotExportError(
        f"The run in {directory} has no particle snapshots ({SNAPSHOT_FILE}): it was run with "
        "output.snapshot_frames = 0. Run the study again with snapshots, e.g. `vppsim run STUDY.yaml "
        "output.snapshot_frames=20` (a new run next to this one, since the spec differs), then export that run."
    )


def export_vtk_series(run: Path | str, out_dir: Path | str | None = None) -> tuple[Path, int]:
    """Like :func:`export_vtk`, also returning the number of frames written."""
    path = snapshot_file(run)
    out = Path(out_dir) if out_dir is not None else path.parent / DEFAULT_EXPORT_DIRECTORY
    with xr.open_dataset(path) as opened:
        snapshots = opened.load()
    frame_count = snapshots.sizes.get("frame", 0)
    if frame_count == 0:
        raise SnapshotExportError(
            f"{path} holds no frame. Run the study again with output.snapshot_frames=N (N > 0), then export that run."
        )
    out.mkdir(parents=True, exist_ok=True)
    # Frames of an earlier export of a longer series would otherwise linger next to the new series.
    for stale in out.glob("snapshot_*.vtp"):
        stale.unlink()
    times = np.asarray(snapshots[FRAME_TIME].values, dtype=np.float64)
    particle_index = np.arange(snapshots.sizes["particle"])
    frames = []
    for frame in range(frame_count):
        point_data = {
            name: (np.asarray(snapshots[variable].values[frame]), dtype)
            for name, (variable, dtype) in POINT_DATA.items()
        }
        point_data["particle_index"] = (particle_index, "<i4")
        name = FRAME_FILE_PATTERN.format(frame=frame)
        text = polydata_xml(snapshots["position"].values[frame], point_data, time=float(times[frame]))
        _write_atomic(text, out / name)
        frames.append((float(times[frame]), name))
    series = out / SERIES_FILE
    _write_atomic(series_xml(frames), series)
    return series, frame_count


def export_vtk(run_dir: Path | str, out_dir: Path | str | None = None) -> Path:
    """Write the particle snapshots of a run as ParaView files; return the path of the ``.pvd`` series.

    ``run_dir`` is a run directory (or its run.nc / snapshots.nc); ``out_dir`` defaults to ``<run_dir>/vtk``.
    Writes ``snapshot_0000.vtp`` ... (one per frame of snapshots.nc, fields listed in the module docstring) and
    ``snapshots.pvd``. Raises :class:`SnapshotExportError` (a UserError) when the run took no snapshots.
    """
    return export_vtk_series(run_dir, out_dir)[0]

"""The snapshots.nc schema: particle states at chosen frames of a run, as a CF-1.10 :class:`xarray.Dataset`.

A run with ``output.snapshot_frames > 0`` gets ``snapshots.nc`` next to its ``run.nc``. Layout (names are a public
interface; plain ``xarray.open_dataset`` or ``netCDF4.Dataset`` read it without vppsim):

* dimensions ``frame`` (F), ``particle`` (N, the same particles in the same order in every frame), ``xyz`` (3);
* coordinates ``frame_time`` (F,) in s (simulated time of each frame, same clock as run.nc's ``time``) and
  ``xyz`` (3,) the labels "x", "y", "z";
* ``position`` and ``velocity`` (F, N, 3) in m and m s-1;
* ``radius`` (F, N) in m; ``kind`` (F, N) int8 with CF ``flag_values`` / ``flag_meanings``
  (granule, foil, foil_centre: :class:`vppsim.scene.scene.ParticleKind`);
* ``friction_dissipation`` (F, N) in J, energy dissipated by friction in the particle's contacts since the start
  of the run (cumulative; summed over particles it is run.nc's ``friction_dissipation`` less the share of granules
  removed during the fill, which are not in the snapshots); ``contact_count`` (F, N) int32, touching neighbours
  and walls at that instant;
* global attributes: CF ``Conventions``/``title``/``history``/``source`` and the run's provenance (study, run id,
  spec hash, seed, backend, vppsim version, ``completed``).

Per-particle fields keep the frame dimension even where they do not change (radius, kind) so that every frame is
self-contained; compression makes the repetition cost next to nothing.
"""

from __future__ import annotations

import datetime as _datetime
from typing import Any

import numpy as np
import xarray as xr

from vppsim import __version__
from vppsim.engine.result import Snapshot
from vppsim.scene.scene import ParticleKind
from vppsim.store.dataset import CONVENTIONS, DatasetSchemaError

SNAPSHOT_FILE = "snapshots.nc"

FRAME_DIMENSION = "frame"
PARTICLE_DIMENSION = "particle"
COMPONENT_DIMENSION = "xyz"
FRAME_TIME = "frame_time"

#: Snapshot variables: name -> (Snapshot field, dtype, trailing dimensions, units, long name).
SNAPSHOT_VARIABLES: dict[str, tuple[str, type, tuple[str, ...], str, str]] = {
    "position": ("positions", np.float64, (COMPONENT_DIMENSION,), "m", "particle centre position"),
    "velocity": ("velocities", np.float64, (COMPONENT_DIMENSION,), "m s-1", "particle translational velocity"),
    "radius": ("radii", np.float64, (), "m", "particle radius"),
    "kind": ("kind", np.int8, (), "", "particle kind"),
    "friction_dissipation": (
        "friction_dissipation",
        np.float64,
        (),
        "J",
        "energy dissipated by contact friction at the particle since the start of the run (cumulative)",
    ),
    "contact_count": ("contact_count", np.int32, (), "1", "number of touching neighbours and walls"),
}

#: CF flag meanings of ``kind``, in code order (ParticleKind names, lower case).
KIND_MEANINGS: tuple[str, ...] = tuple(kind.name.lower() for kind in sorted(ParticleKind))


def _stacked(snapshots: list[Snapshot], field: str, dtype: type, components: int | None) -> np.ndarray:
    """(F, N) or (F, N, 3) array of one Snapshot field, checking every frame has the first frame's N."""
    particle_count = np.asarray(snapshots[0].radii).shape[0]
    expected_shape = (particle_count,) if components is None else (particle_count, components)
    frames = []
    for index, snapshot in enumerate(snapshots):
        values = np.asarray(getattr(snapshot, field))
        if values.shape != expected_shape:
            raise DatasetSchemaError(
                f"Snapshot {index} (t = {snapshot.time:g} s) has '{field}' of shape {values.shape}, expected "
                f"{expected_shape}: every snapshot of a run must hold the same {particle_count} particles."
            )
        frames.append(values)
    return np.stack(frames).astype(dtype, copy=False)


def snapshots_to_dataset(snapshots: list[Snapshot], *, attributes: dict[str, Any] | None = None) -> xr.Dataset:
    """Build the snapshots.nc dataset (see the module docstring) of a non-empty list of snapshots.

    ``attributes`` (run provenance: study_name, run_id, spec_hash, seed, backend, completed ...) are added to the
    global attributes. Raises :class:`DatasetSchemaError` when there is no snapshot or their shapes disagree.
    """
    if not snapshots:
        raise DatasetSchemaError("There are no snapshots to store; snapshots.nc is written only for runs with some.")
    data_vars: dict[str, xr.Variable] = {}
    for name, (field, dtype, trailing, units, long_name) in SNAPSHOT_VARIABLES.items():
        values = _stacked(snapshots, field, dtype, 3 if trailing else None)
        variable_attributes: dict[str, Any] = {"long_name": long_name}
        if units:
            variable_attributes["units"] = units
        if name == "kind":
            variable_attributes["flag_values"] = np.array([int(kind) for kind in sorted(ParticleKind)], dtype=np.int8)
            variable_attributes["flag_meanings"] = " ".join(KIND_MEANINGS)
        data_vars[name] = xr.Variable((FRAME_DIMENSION, PARTICLE_DIMENSION, *trailing), values, variable_attributes)
    frame_time = np.array([float(snapshot.time) for snapshot in snapshots], dtype=np.float64)
    coords = {
        FRAME_TIME: xr.Variable(
            (FRAME_DIMENSION,), frame_time, {"units": "s", "long_name": "simulated time of the frame since the start"}
        ),
        COMPONENT_DIMENSION: xr.Variable(
            (COMPONENT_DIMENSION,), np.array(["x", "y", "z"], dtype=object), {"long_name": "Cartesian component"}
        ),
    }
    created = _datetime.datetime.now(_datetime.timezone.utc).isoformat(timespec="seconds")
    provenance = dict(attributes or {})
    study_name = provenance.get("study_name", "")
    global_attributes: dict[str, Any] = {
        "Conventions": CONVENTIONS,
        "title": f"VPP damper DEM particle snapshots{', study ' + str(study_name) if study_name else ''}",
        "history": f"{created} created by vppsim {__version__}",
        "source": f"vppsim {__version__} discrete element simulation",
        "vppsim_version": __version__,
        "frames": len(snapshots),
        "particles": int(data_vars["radius"].shape[1]),
        **provenance,
    }
    return xr.Dataset(data_vars, coords=coords, attrs=global_attributes)


def dataset_to_snapshots(dataset: xr.Dataset) -> list[Snapshot]:
    """The snapshots held by a snapshots.nc dataset (inverse of :func:`snapshots_to_dataset`)."""
    missing = [name for name in (*SNAPSHOT_VARIABLES, FRAME_TIME) if name not in dataset.variables]
    if missing:
        raise DatasetSchemaError(f"The dataset lacks the snapshot variables {missing}; is it a vppsim snapshots.nc?")
    arrays = {name: np.asarray(dataset[name].values) for name in SNAPSHOT_VARIABLES}
    snapshots = []
    for frame, time in enumerate(np.asarray(dataset[FRAME_TIME].values, dtype=np.float64)):
        fields = {field: arrays[name][frame] for name, (field, *_rest) in SNAPSHOT_VARIABLES.items()}
        snapshots.append(Snapshot(time=float(time), **fields))
    return snapshots


def snapshot_encoding(dataset: xr.Dataset) -> dict[str, dict[str, Any]]:
    """netCDF encoding: compress every numeric per-particle array (one chunk per frame, so a frame reads alone)."""
    encoding: dict[str, dict[str, Any]] = {}
    for name, variable in dataset.data_vars.items():
        if variable.dtype.kind in "iuf" and variable.size > 0:
            chunks = (1, *variable.shape[1:])
            encoding[name] = {"zlib": True, "complevel": 4, "chunksizes": chunks}
    encoding[FRAME_TIME] = {"_FillValue": None}
    return encoding

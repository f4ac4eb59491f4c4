"""The run.nc schema: a :class:`~vppsim.engine.result.RunResult` as a CF-1.10 :class:`xarray.Dataset` and back.

Layout of a run dataset (names are a public interface; plain ``xarray.open_dataset`` or ``netCDF4.Dataset``
read it without vppsim):

* coordinate ``time`` (T,) in s;
* one (T,) variable per name of :data:`~vppsim.engine.result.HISTORY_VARIABLES`, with CF ``units`` and
  ``long_name``;
* ``stage`` (T,) int8 with CF ``flag_values`` / ``flag_meanings`` (codes of
  :data:`~vppsim.engine.result.STAGE_NAMES`);
* the stage log on a ``stage_index`` dimension: ``stage_name``, ``stage_steps``, ``stage_simulated_time``,
  ``stage_wall_time``, ``stage_note`` (absent when the backend reported no stage);
* global attributes: CF ``Conventions``/``title``/``history``/``source``, provenance (backend, versions, host,
  time step, threads, wall time, particle steps), the spec YAML and its hash, the seed, ``completed`` (0/1) and
  ``failure``; any further backend attributes are kept under their own names.

Attribute values are converted to netCDF-safe types: bools become 0/1 ints, None becomes "", and containers
that are not flat numeric sequences become JSON text.
"""

from __future__ import annotations

import datetime as _datetime
import importlib.metadata
import json
import platform
import socket
from typing import Any

import numpy as np
import xarray as xr

from vppsim import __version__
from vppsim.engine.result import HISTORY_VARIABLES, LATER_HISTORIES, STAGE_NAMES, RunResult, StageRecord

CONVENTIONS = "CF-1.10"

#: Attributes every RunResult must carry (see the RunResult docstring).
REQUIRED_RESULT_ATTRIBUTES: tuple[str, ...] = ("backend", "time_step", "threads", "wall_time", "particle_steps")

#: Global attributes of a run dataset that say where it came from (study, software versions, spec hash, seed,
#: numerics, machine, outcome, CF history), in the order tools show them (report table, ``vppsim metrics``).
PROVENANCE_ATTRIBUTES: tuple[str, ...] = (
    "study_name",
    "backend",
    "vppsim_version",
    "engine_version",
    "spec_hash",
    "seed",
    "time_step",
    "threads",
    "wall_time",
    "particle_steps",
    "host",
    "python_version",
    "numba_version",
    "completed",
    "failure",
    "history",
)

#: Provenance attributes the backend reports in ``RunResult.attrs`` and :func:`result_to_dataset` passes through.
BACKEND_PROVENANCE_ATTRIBUTES: frozenset[str] = frozenset({"engine_version"})

#: Global attributes written by :func:`result_to_dataset` itself; backend attributes may not override them.
RESERVED_ATTRIBUTES: frozenset[str] = (
    frozenset({"Conventions", "title", "source", "spec", *PROVENANCE_ATTRIBUTES}) - BACKEND_PROVENANCE_ATTRIBUTES
)

STAGE_LOG_DIMENSION = "stage_index"

#: Stage-log variables: name -> (StageRecord field, units, long name).
STAGE_LOG_VARIABLES: dict[str, tuple[str, str, str]] = {
    "stage_name": ("name", "", "name of the stage"),
    "stage_steps": ("steps", "1", "time steps integrated in the stage"),
    "stage_simulated_time": ("simulated_time", "s", "simulated time spent in the stage"),
    "stage_wall_time": ("wall_time", "s", "wall-clock time spent in the stage"),
    "stage_note": ("note", "", "backend note on the stage (e.g. why it ended)"),
}


class DatasetSchemaError(ValueError):
    """A RunResult or dataset does not follow the run.nc schema."""


def netcdf_safe(value: Any) -> Any:
    """Return ``value`` as a type netCDF can store as an attribute (str, number, or 1-D numeric array).

    bool -> int 0/1; None -> ""; numpy scalars -> Python numbers; flat sequences of numbers -> 1-D arrays;
    anything else (dicts, nested or mixed lists, paths, ...) -> JSON (or ``str``) text.
    """
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (int, float, str)):
        return value
    if isinstance(value, np.generic):
        return value.item() if not isinstance(value, np.str_) else str(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        array = np.asarray(value)
        if array.ndim == 1 and array.size > 0 and array.dtype.kind in "iuf":
            return array
        if array.ndim == 1 and array.size > 0 and array.dtype.kind == "b":
            return array.astype(np.int8)
    try:
        return json.dumps(value, default=str, sort_keys=True)
    except (TypeError, ValueError):
        return str(value)


def _package_version(name: str) -> str:
    """Installed version of a distribution without importing it ("" when absent)."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return ""


def _history_variable(name: str, values: np.ndarray, length: int) -> xr.Variable:
    array = np.asarray(values)
    if array.shape != (length,):
        raise DatasetSchemaError(
            f"History '{name}' has shape {array.shape} but the time axis has {length} samples; every series of a "
            f"RunResult must have shape (T,) like RunResult.time."
        )
    units, long_name = HISTORY_VARIABLES[name]
    return xr.Variable(("time",), array, {"units": units, "long_name": long_name})


def _stage_variable(stage: np.ndarray, length: int, stage_names: tuple[str, ...]) -> xr.Variable:
    codes = np.asarray(stage)
    if codes.shape != (length,):
        raise DatasetSchemaError(
            f"The stage history has shape {codes.shape} but the time axis has {length} samples."
        )
    if codes.size and (codes.min() < 0 or codes.max() >= len(stage_names)):
        raise DatasetSchemaError(
            f"The stage history holds codes outside 0..{len(stage_names) - 1} (the codes of the stages {stage_names})."
        )
    return xr.Variable(
        ("time",),
        codes.astype(np.int8),
        {
            "long_name": "simulation stage",
            "flag_values": np.arange(len(stage_names), dtype=np.int8),
            "flag_meanings": " ".join(stage_names),
        },
    )


def _stage_log_variables(stages: list[StageRecord]) -> dict[str, xr.Variable]:
    if not stages:
        return {}
    variables = {}
    for variable_name, (field, units, long_name) in STAGE_LOG_VARIABLES.items():
        values = [getattr(record, field) for record in stages]
        if field in ("name", "note"):
            array = np.array([str(value) for value in values], dtype=object)
        elif field == "steps":
            array = np.array(values, dtype=np.int64)
        else:
            array = np.array(values, dtype=np.float64)
        attributes = {"long_name": long_name}
        if units:
            attributes["units"] = units
        variables[variable_name] = xr.Variable((STAGE_LOG_DIMENSION,), array, attributes)
    return variables


def result_to_dataset(
    result: RunResult, *, spec_yaml: str, spec_hash: str, study_name: str, seed: int
) -> xr.Dataset:
    """Build the run.nc dataset of ``result`` (see the module docstring for the layout).

    ``spec_yaml`` is the full spec text of the run, ``spec_hash`` its content hash, ``seed`` the granule placement
    seed. Raises :class:`DatasetSchemaError` when a required history, shape or attribute is missing.
    """
    time = np.asarray(result.time, dtype=np.float64)
    if time.ndim != 1:
        raise DatasetSchemaError(f"RunResult.time must be 1-D (T,), got shape {time.shape}.")
    missing_series = [name for name in HISTORY_VARIABLES if name not in result.series]
    if missing_series:
        raise DatasetSchemaError(
            f"RunResult.series lacks the histories {missing_series}; every backend records all names of "
            f"vppsim.engine.result.HISTORY_VARIABLES."
        )
    missing_attributes = [name for name in REQUIRED_RESULT_ATTRIBUTES if name not in result.attrs]
    if missing_attributes:
        raise DatasetSchemaError(
            f"RunResult.attrs lacks {missing_attributes}; a backend must report at least "
            f"{list(REQUIRED_RESULT_ATTRIBUTES)}."
        )

    data_vars: dict[str, xr.Variable] = {
        name: _history_variable(name, result.series[name], time.size) for name in HISTORY_VARIABLES
    }
    data_vars["stage"] = _stage_variable(result.stage, time.size, tuple(result.stage_names))
    data_vars.update(_stage_log_variables(result.stages))
    time_attributes = {"units": "s", "long_name": "simulated time since the start of the run"}
    coords = {"time": xr.Variable(("time",), time, time_attributes)}

    backend = str(result.attrs["backend"])
    created = _datetime.datetime.now(_datetime.timezone.utc).isoformat(timespec="seconds")
    attributes: dict[str, Any] = {
        "Conventions": CONVENTIONS,
        "title": f"VPP damper DEM simulation, study {study_name}",
        "history": f"{created} created by vppsim {__version__} (backend {backend})",
        "source": f"vppsim {__version__} discrete element simulation, backend {backend}",
        "backend": backend,
        "vppsim_version": __version__,
        "spec": spec_yaml,
        "spec_hash": spec_hash,
        "study_name": study_name,
        "seed": int(seed),
        "time_step": float(result.attrs["time_step"]),
        "threads": int(result.attrs["threads"]),
        "wall_time": float(result.attrs["wall_time"]),
        "particle_steps": int(result.attrs["particle_steps"]),
        "host": str(result.attrs.get("host", socket.gethostname())),
        "python_version": str(result.attrs.get("python_version", platform.python_version())),
        "numba_version": str(result.attrs.get("numba_version", _package_version("numba"))),
        "completed": int(bool(result.completed)),
        "failure": str(result.failure),
    }
    for name, value in result.attrs.items():
        if name not in RESERVED_ATTRIBUTES:
            attributes[name] = netcdf_safe(value)
    return xr.Dataset(data_vars, coords=coords, attrs=attributes)


def dataset_to_result(dataset: xr.Dataset) -> RunResult:
    """Rebuild a :class:`RunResult` (without snapshots) from a run dataset written by :func:`result_to_dataset`.

    ``attrs`` of the result holds every global attribute except the spec text; ``completed``/``failure`` come back
    as bool/str.
    """
    missing = [name for name in (*HISTORY_VARIABLES, "stage")
               if name not in dataset.variables and name not in LATER_HISTORIES]
    if missing:
        raise DatasetSchemaError(f"The dataset lacks the run variables {missing}; is it a vppsim run.nc?")
    stages = []
    if "stage_name" in dataset.variables:
        for index in range(dataset.sizes[STAGE_LOG_DIMENSION]):
            stages.append(
                StageRecord(
                    name=str(dataset["stage_name"].values[index]),
                    steps=int(dataset["stage_steps"].values[index]),
                    simulated_time=float(dataset["stage_simulated_time"].values[index]),
                    wall_time=float(dataset["stage_wall_time"].values[index]),
                    note=str(dataset["stage_note"].values[index]),
                )
            )
    attributes = {name: value for name, value in dataset.attrs.items() if name not in ("spec", "completed", "failure")}
    return RunResult(
        time=np.asarray(dataset["time"].values, dtype=np.float64),
        series={
            name: np.asarray(dataset[name].values) if name in dataset.variables else np.full(dataset.sizes["time"], np.nan)
            for name in HISTORY_VARIABLES
        },
        stage=np.asarray(dataset["stage"].values, dtype=np.int8),
        attrs=attributes,
        stages=stages,
        completed=bool(int(dataset.attrs.get("completed", 0))),
        failure=str(dataset.attrs.get("failure", "")),
        stage_names=tuple(str(dataset["stage"].attrs.get("flag_meanings", " ".join(STAGE_NAMES))).split()),
    )

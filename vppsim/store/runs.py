"""Run directories ``results/<study>/<run-id>/``: atomic netCDF writes, checkpoints, status, reuse.

A run directory holds:

* ``spec.yaml``   the full spec of the run (written first);
* ``run.nc``      the run dataset, rewritten atomically by every checkpoint (``completed = 0``) and at the end;
* ``snapshots.nc`` particle snapshots (only when the run takes some), written like run.nc, before it;
* ``run.log``     a human-readable log, one timestamped line per event;
* ``status.json`` state (running / done / failed), pid, host, times, failure;
* ``heartbeat``   touched by every checkpoint; an old heartbeat or a dead pid means the run was killed (stale);
* ``restart/``    the protocol driver's restart checkpoints while the run is unfinished (the engine's whole state,
                  the driver's position and recorder); removed when the run ends, completed or stopped by the guard;
* ``DONE``        written last, only after a completed run.nc is in place: its presence is what "finished" means.

A killed run therefore leaves a readable run.nc of its last checkpoint, marked ``completed = 0``, and a restart
checkpoint: the next run of the same spec resumes from it (``restart=True`` starts from zero instead).
"""

from __future__ import annotations

import datetime as _datetime
import enum
import hashlib
import json
import os
import shutil
import socket
import tempfile
import time as _time
from pathlib import Path
from collections.abc import Callable
from types import TracebackType
from typing import Any

import numpy as np
import xarray as xr

from vppsim.engine.driver import latest_checkpoint
from vppsim.engine.result import RunResult
from vppsim.store.dataset import result_to_dataset
from vppsim.store.snapshots import SNAPSHOT_FILE, snapshot_encoding, snapshots_to_dataset

RUN_FILE = "run.nc"
SPEC_FILE = "spec.yaml"
LOG_FILE = "run.log"
STATUS_FILE = "status.json"
HEARTBEAT_FILE = "heartbeat"
DONE_MARKER = "DONE"
RESTART_DIRECTORY = "restart"

#: A running run whose heartbeat is older than this [s] is reported stale (killed or hung).
DEFAULT_STALE_AFTER = 600.0


class RunState(str, enum.Enum):
    """State of a run directory, as shown by ``vppsim status``."""

    DONE = "done"
    RUNNING = "running"
    FAILED = "failed"
    STALE = "stale"


class RunDirectoryError(RuntimeError):
    """A run directory cannot be (re)used as asked."""


def _now_iso() -> str:
    return _datetime.datetime.now(_datetime.timezone.utc).isoformat(timespec="seconds")


def run_id(spec_hash: str, backend: str, engine_version: str) -> str:
    """Content hash naming a run: identical spec, backend and engine version give the same id (16 hex digits)."""
    digest = hashlib.sha256(f"{spec_hash}\n{backend}\n{engine_version}".encode()).hexdigest()
    return digest[:16]


def run_directory(results_root: Path | str, study_name: str, identifier: str) -> Path:
    """``results_root/<study_name>/<identifier>``."""
    return Path(results_root) / study_name / identifier


def _netcdf_encoding(dataset: xr.Dataset) -> dict[str, dict[str, Any]]:
    """Compress the numeric time series; keep the time coordinate free of a fill value (CF: coordinates have none)."""
    encoding: dict[str, dict[str, Any]] = {}
    for name, variable in dataset.variables.items():
        if variable.dtype.kind in "iuf" and variable.ndim == 1 and variable.size > 0:
            encoding[name] = {"zlib": True, "complevel": 4}
    if "time" in dataset.variables:
        encoding.setdefault("time", {})["_FillValue"] = None
    return encoding


def _umask() -> int:
    # os.umask can only be read by setting it; put it straight back.
    current = os.umask(0o022)
    os.umask(current)
    return current


def _temporary_sibling(path: Path) -> Path:
    """A fresh empty file next to ``path`` (same file system, so os.replace is atomic).

    mkstemp creates it readable by its owner only; it gets the permissions of a file made by ``open`` (0666 less
    the umask), so results stay readable by the group and colleagues as any other output would be.
    """
    descriptor, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(descriptor, 0o666 & ~_umask())
    finally:
        os.close(descriptor)
    return Path(name)


def _fsync(path: Path) -> None:
    with open(path, "rb") as handle:
        os.fsync(handle.fileno())


def write_netcdf_atomic(
    dataset: xr.Dataset, path: Path | str, *, encoding: dict[str, dict[str, Any]] | None = None
) -> Path:
    """Write ``dataset`` to ``path`` (NETCDF4 format) so that readers see either the old file or the new one.

    The data go to a temporary file in the same directory, are flushed to disk, then ``os.replace`` puts them in
    place. If writing fails, the temporary file is removed and an existing ``path`` is left untouched.
    ``encoding`` (xarray's per-variable netCDF encoding) defaults to the run.nc one: compressed time series.
    """
    path = Path(path)
    temporary = _temporary_sibling(path)
    try:
        chosen_encoding = _netcdf_encoding(dataset) if encoding is None else encoding
        dataset.to_netcdf(temporary, engine="netcdf4", format="NETCDF4", encoding=chosen_encoding)
        _fsync(temporary)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(text: str, path: Path | str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary sibling + ``os.replace``)."""
    path = Path(path)
    temporary = _temporary_sibling(path)
    try:
        temporary.write_text(text, encoding="utf-8")
        _fsync(temporary)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


def read_status(directory: Path | str) -> dict[str, Any]:
    """The parsed ``status.json`` of a run directory ({} when absent or unreadable)."""
    try:
        return json.loads((Path(directory) / STATUS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _process_alive(pid: int) -> bool:
    """Whether a process with this id exists on this host (signal 0 only checks, it sends nothing)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_state(directory: Path | str, *, stale_after: float = DEFAULT_STALE_AFTER, now: float | None = None) -> RunState:
    """State of a run directory.

    DONE: the DONE marker and run.nc exist. FAILED: the run reported a failure (runtime guard or exception).
    STALE: it claims to be running but its heartbeat is older than ``stale_after`` seconds, its process is gone
    (same host), or it never wrote a status. RUNNING otherwise.
    """
    directory = Path(directory)
    if (directory / DONE_MARKER).exists() and (directory / RUN_FILE).exists():
        return RunState.DONE
    status = read_status(directory)
    state = status.get("state")
    if state == RunState.FAILED.value:
        return RunState.FAILED
    if state != RunState.RUNNING.value:
        return RunState.STALE
    heartbeat = directory / HEARTBEAT_FILE
    reference_time = _time.time() if now is None else now
    try:
        age = reference_time - heartbeat.stat().st_mtime
    except OSError:
        return RunState.STALE
    if age > stale_after:
        return RunState.STALE
    if status.get("host") == socket.gethostname() and isinstance(status.get("pid"), int):
        if not _process_alive(status["pid"]):
            return RunState.STALE
    return RunState.RUNNING


def _dataset_completed(path: Path) -> bool:
    try:
        with xr.open_dataset(path, engine="netcdf4") as dataset:
            return int(dataset.attrs.get("completed", 0)) == 1
    except (OSError, ValueError):
        return False


def find_finished_run(results_root: Path | str, study_name: str, identifier: str) -> Path | None:
    """The directory of a finished run with this id (DONE marker and a readable, completed run.nc), else None.

    The pipeline calls this before running: an identical request (same :func:`run_id`) reuses the finished run
    unless the user forces a rerun.
    """
    directory = run_directory(results_root, study_name, identifier)
    if run_state(directory) is not RunState.DONE:
        return None
    return directory if _dataset_completed(directory / RUN_FILE) else None


def checkpoint_position(checkpoint: Path | str) -> str:
    """Where a restart checkpoint stands, in words: 'stage oscillate, t = 0.31 s'."""
    try:
        position = json.loads((Path(checkpoint) / "driver.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return "position unreadable"
    return f"stage {position['stage_name']}, t = {position['time']:.6g} s"


class RunWriter:
    """Writes one run directory: spec and status at the start, checkpoints while running, the result at the end.

    Typical use by the pipeline::

        identifier = run_id(spec_hash, backend, engine_version)
        if not force and (finished := find_finished_run(root, study, identifier)):
            return finished
        with RunWriter.create(root, study, spec_yaml=..., spec_hash=..., seed=..., backend=...,
                              engine_version=..., force=force) as writer:
            result = backend.run(scene, checkpoint=writer.checkpoint)
            writer.finish(result)

    Leaving the ``with`` block by an exception before :meth:`finish` marks the run failed (keeping the last
    checkpoint). A process killed outright leaves status "running" with an ageing heartbeat: :func:`run_state`
    then reports it stale.
    """

    def __init__(
        self,
        directory: Path | str,
        *,
        study_name: str,
        identifier: str,
        spec_yaml: str,
        spec_hash: str,
        seed: int,
        backend: str,
        engine_version: str,
    ) -> None:
        self.directory = Path(directory)
        self.study_name = study_name
        self.identifier = identifier
        self.spec_yaml = spec_yaml
        self.spec_hash = spec_hash
        self.seed = seed
        self.backend = backend
        self.engine_version = engine_version
        self.finished = False
        #: the restart checkpoint this run resumes from (None: it starts from zero)
        self.resumed_checkpoint: Path | None = None
        self._started = _now_iso()
        # Snapshots only accumulate during a run: a checkpoint rewrites snapshots.nc only when new ones came.
        self._snapshots_written = 0

    @property
    def run_path(self) -> Path:
        """Path of run.nc."""
        return self.directory / RUN_FILE

    @property
    def restart_directory(self) -> Path:
        """Where the backend keeps its restart checkpoints while the run is unfinished."""
        return self.directory / RESTART_DIRECTORY

    @property
    def snapshot_path(self) -> Path:
        """Path of snapshots.nc (present only for runs that took snapshots)."""
        return self.directory / SNAPSHOT_FILE

    @classmethod
    def create(
        cls,
        results_root: Path | str,
        study_name: str,
        *,
        spec_yaml: str,
        spec_hash: str,
        seed: int,
        backend: str,
        engine_version: str,
        force: bool = False,
        restart: bool = False,
        stale_after: float = DEFAULT_STALE_AFTER,
    ) -> RunWriter:
        """Create (or, for a failed, stale or forced run, reset) the run directory and mark it running.

        A stale or failed run that left a restart checkpoint is resumed instead of reset (its partial run.nc and
        checkpoint stay; :attr:`resumed_checkpoint` names the checkpoint), unless ``restart`` or ``force``.

        Raises :class:`RunDirectoryError` when the same run is finished (reuse it with :func:`find_finished_run`,
        or pass ``force=True``) or still running in another process (``force=True`` takes it over).
        """
        identifier = run_id(spec_hash, backend, engine_version)
        directory = run_directory(results_root, study_name, identifier)
        writer = cls(
            directory,
            study_name=study_name,
            identifier=identifier,
            spec_yaml=spec_yaml,
            spec_hash=spec_hash,
            seed=seed,
            backend=backend,
            engine_version=engine_version,
        )
        if directory.exists():
            state = run_state(directory, stale_after=stale_after)
            if not force and state is RunState.DONE:
                raise RunDirectoryError(
                    f"Run {identifier} of study '{study_name}' is already finished in {directory}. Reuse it (the same "
                    f"spec, backend and engine version give the same result), or rerun with --force."
                )
            if not force and state is RunState.RUNNING:
                raise RunDirectoryError(
                    f"Run {identifier} of study '{study_name}' is running in another process (pid "
                    f"{read_status(directory).get('pid')}, heartbeat in {directory / HEARTBEAT_FILE}). Wait for it, "
                    f"or take it over with --force."
                )
            checkpoint = latest_checkpoint(str(writer.restart_directory))
            if checkpoint is not None and not (force or restart) and state in (RunState.STALE, RunState.FAILED):
                writer.resumed_checkpoint = Path(checkpoint)
                writer._remove_temporaries()
            else:
                writer._reset(state)
        directory.mkdir(parents=True, exist_ok=True)
        write_text_atomic(spec_yaml, directory / SPEC_FILE)
        writer._write_status(RunState.RUNNING)
        writer._beat()
        if writer.resumed_checkpoint is not None:
            writer.log(f"run {identifier} resumed from its restart checkpoint {writer.resumed_checkpoint.name} "
                       f"({checkpoint_position(writer.resumed_checkpoint)}); run with --restart to start from zero")
        else:
            writer.log(f"run {identifier} started: study {study_name}, backend {backend} {engine_version}, seed {seed}")
        return writer

    def _reset(self, previous: RunState) -> None:
        """Remove the previous attempt's outputs, the DONE marker first so no reader sees a stale 'finished'."""
        for name in (DONE_MARKER, RUN_FILE, SNAPSHOT_FILE, STATUS_FILE, HEARTBEAT_FILE):
            (self.directory / name).unlink(missing_ok=True)
        shutil.rmtree(self.restart_directory, ignore_errors=True)
        self._remove_temporaries()
        self.log(f"previous attempt ({previous.value}) discarded; starting again")

    def _remove_temporaries(self) -> None:
        """Remove the temporary files of a previous attempt's writer: a process killed in the middle of an atomic
        write (run.nc, the status, the heartbeat) leaves its temporary file behind. Called when a rerun takes the
        directory over: a stale or failed run, or with ``force`` a running one."""
        for temporary in self.directory.glob(".*.tmp"):
            temporary.unlink(missing_ok=True)

    def log(self, message: str) -> None:
        """Append one timestamped line to run.log."""
        self.directory.mkdir(parents=True, exist_ok=True)
        with open(self.directory / LOG_FILE, "a", encoding="utf-8") as handle:
            handle.write(f"{_now_iso()} {message}\n")

    def _write_status(self, state: RunState, **extra: Any) -> None:
        status = {
            "state": state.value,
            "run_id": self.identifier,
            "study_name": self.study_name,
            "spec_hash": self.spec_hash,
            "backend": self.backend,
            "engine_version": self.engine_version,
            "seed": self.seed,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": self._started,
            "updated": _now_iso(),
            **extra,
        }
        write_text_atomic(json.dumps(status, indent=2, sort_keys=True) + "\n", self.directory / STATUS_FILE)

    def _beat(self) -> None:
        write_text_atomic(f"{_now_iso()}\n", self.directory / HEARTBEAT_FILE)

    def _dataset(self, result: RunResult) -> xr.Dataset:
        return result_to_dataset(
            result, spec_yaml=self.spec_yaml, spec_hash=self.spec_hash, study_name=self.study_name, seed=self.seed
        )

    def _write_snapshots(self, result: RunResult, *, completed: bool) -> None:
        """Atomically (re)write snapshots.nc when ``result`` holds snapshots not yet on disk (or at the end, to mark
        the file completed)."""
        count = len(result.snapshots)
        if count == 0 or (count == self._snapshots_written and not completed):
            return
        provenance = {
            "study_name": self.study_name,
            "run_id": self.identifier,
            "spec_hash": self.spec_hash,
            "seed": int(self.seed),
            "backend": self.backend,
            "engine_version": self.engine_version,
            "completed": int(completed),
        }
        dataset = snapshots_to_dataset(result.snapshots, attributes=provenance)
        write_netcdf_atomic(dataset, self.snapshot_path, encoding=snapshot_encoding(dataset))
        self._snapshots_written = count

    @staticmethod
    def _progress(result: RunResult) -> dict[str, Any]:
        time = np.asarray(result.time)
        return {"samples": int(time.size), "simulated_time": float(time[-1]) if time.size else 0.0}

    def checkpoint(self, result: RunResult) -> Path:
        """Atomically rewrite run.nc with the partial ``result`` (always ``completed = 0``) and beat the heartbeat."""
        dataset = self._dataset(result)
        dataset.attrs["completed"] = 0
        self._write_snapshots(result, completed=False)
        write_netcdf_atomic(dataset, self.run_path)
        self._write_status(RunState.RUNNING, **self._progress(result))
        self._beat()
        return self.run_path

    def finish(self, result: RunResult, enrich: Callable[[xr.Dataset], xr.Dataset] | None = None) -> Path:
        """Write the final run.nc. A completed result gets status done and the DONE marker; one stopped by the
        runtime guard (``completed`` False) gets status failed with its ``failure``, and no DONE marker.

        ``enrich`` (e.g. the analysis' cycle metrics) may add variables to a completed run's dataset before it
        is written, so the metrics land in the same atomic write as the histories. The snapshots, if any, go to
        snapshots.nc first, so a DONE run has both files.
        """
        dataset = self._dataset(result)
        if enrich is not None and result.completed:
            dataset = enrich(dataset)
        self._write_snapshots(result, completed=bool(result.completed))
        write_netcdf_atomic(dataset, self.run_path)
        self.finished = True
        for warning in str(dataset.attrs.get("warnings", "")).splitlines():
            self.log(f"warning: {warning}")
        # the run ended (completed, or stopped by the guard, which a resumed run would only repeat)
        shutil.rmtree(self.restart_directory, ignore_errors=True)
        if result.completed:
            self._write_status(RunState.DONE, **self._progress(result))
            write_text_atomic(
                json.dumps({"run_id": self.identifier, "finished": _now_iso()}) + "\n", self.directory / DONE_MARKER
            )
            self.log(f"run finished: {self._progress(result)['samples']} samples written to {RUN_FILE}")
        else:
            self._write_status(RunState.FAILED, failure=result.failure, **self._progress(result))
            self.log(f"run stopped incomplete: {result.failure}")
        return self.run_path

    def fail(self, message: str) -> None:
        """Mark the run failed (the last checkpoint, if any, stays as a readable partial run.nc)."""
        self.finished = True
        self._write_status(RunState.FAILED, failure=message)
        self.log(f"run failed: {message}")

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(
        self,
        exception_type: type[BaseException] | None,
        exception: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exception is not None and not self.finished:
            self.fail(f"{exception_type.__name__}: {exception}")


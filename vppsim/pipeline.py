"""The whole flow of one run in a few lines: spec -> scene -> backend -> store -> metrics."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import xarray as xr

from vppsim.sources import engine_version
from vppsim.analysis.inertia import inertial_number
from vppsim.analysis.loops import LoopDataError, add_cycle_metrics
from vppsim.engine.backend import StageProgress
from vppsim.preflight import preflight
from vppsim.spec.load import dump_spec, spec_hash
from vppsim.spec.study import StudySpec
from vppsim.store.runs import RunWriter, find_finished_run, run_id


@dataclasses.dataclass(frozen=True)
class RunOutcome:
    """Where a run landed and how it ended."""

    directory: Path
    reused: bool
    completed: bool
    failure: str = ""
    resumed_from: str = ""  # the restart checkpoint the run resumed from, "" when it started from zero


def _with_cycle_metrics(dataset: xr.Dataset) -> xr.Dataset:
    """The run dataset with its per-cycle loop metrics (on a ``cycle`` dimension), when it has cycles."""
    try:
        return add_cycle_metrics(dataset)
    except LoopDataError as error:
        dataset.attrs["cycle_metrics"] = f"not computed: {error}"
        return dataset


def run_identifier(spec: StudySpec, backend_name: str | None = None) -> str:
    """Content address of the run a spec asks for (spec hash, backend, vppsim version and physics digest)."""
    return run_id(spec_hash(spec), backend_name or spec.backend.name, engine_version())


def run_study(
    spec: StudySpec,
    *,
    results_root: Path | str = "results",
    backend_name: str | None = None,
    force: bool = False,
    restart: bool = False,
    progress: StageProgress | None = None,
) -> RunOutcome:
    """Run ``spec`` (or reuse its finished run) into ``results_root/<study>/<run-id>/``.

    A killed run of the same spec is resumed from its last restart checkpoint; ``restart`` starts it from zero.
    """
    if backend_name and backend_name != spec.backend.name:
        spec = spec.model_copy(update={"backend": spec.backend.model_copy(update={"name": backend_name, "options": {}})})
    identifier = run_identifier(spec)
    finished = find_finished_run(results_root, spec.name, identifier)
    if finished is not None and not force:
        return RunOutcome(finished, reused=True, completed=True)
    backend, scene, protocol = preflight(spec)
    with RunWriter.create(
        results_root,
        spec.name,
        spec_yaml=dump_spec(spec),
        spec_hash=spec_hash(spec),
        seed=spec.numerics.seed,
        backend=backend.name,
        engine_version=engine_version(),
        force=force,
        restart=restart,
    ) as writer:
        result = backend.run(
            scene, protocol, progress=progress, checkpoint=writer.checkpoint, restart=writer.restart_directory
        )
        result.attrs["inertial_number"] = inertial_number(spec)
        writer.finish(result, enrich=_with_cycle_metrics)
    resumed = "" if writer.resumed_checkpoint is None else writer.resumed_checkpoint.name
    return RunOutcome(
        writer.directory, reused=False, completed=result.completed, failure=result.failure, resumed_from=resumed
    )

"""The whole flow of one run in a few lines: spec -> scene -> backend -> store -> metrics."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import xarray as xr

from vppsim.sources import engine_version
from vppsim.analysis.inertia import inertial_number
from vppsim.analysis.loops import LoopDataError, add_cycle_metrics, quasi_static_warnings
from vppsim.engine.backend import StageProgress
from vppsim.preflight import preflight
from vppsim.scene.protocol import Protocol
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
    """The run dataset with its per-cycle loop metrics (on a ``cycle`` dimension), when it has cycles, and the
    warnings of a drive that was not quasi-static appended to its ``warnings`` attribute."""
    try:
        dataset = add_cycle_metrics(dataset)
    except LoopDataError as error:
        dataset.attrs["cycle_metrics"] = f"not computed: {error}"
        return dataset
    warnings = [*str(dataset.attrs.get("warnings", "")).splitlines(), *quasi_static_warnings(dataset)]
    dataset.attrs["warnings"] = "\n".join(dict.fromkeys(warnings))
    return dataset


def numerics_attributes(spec: StudySpec, protocol: Protocol) -> dict[str, float]:
    """Run attributes of the stages' numerics: the mass scaling per class of the drive and the fill, the local
    damping per stage, the fill's time step [s] and the drive's inertial number at S_g (and at S = 1). (The ports
    set the drive's own attributes: frequency, amplitude, ramp cycles.)"""
    fill, drive = protocol.numerics_of("fill"), protocol.numerics_of("oscillate")
    return {
        "granule_mass_scaling": drive.granule_mass_scaling,
        "foil_mass_scaling": drive.foil_mass_scaling,
        "fill_granule_mass_scaling": fill.granule_mass_scaling,
        "fill_foil_mass_scaling": fill.foil_mass_scaling,
        "fill_time_step": fill.time_step,
        **{f"local_damping_{name}": protocol.numerics_of(name).local_damping
           for name in ("fill", "pressurise", "oscillate")},
        "inertial_number": inertial_number(spec, drive.granule_mass_scaling),
        "physical_inertial_number": inertial_number(spec),
    }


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
        result.attrs.update(numerics_attributes(spec, protocol))
        warnings = [*protocol.warnings, *result.attrs.get("warnings", "").splitlines()]
        result.attrs["warnings"] = "\n".join(dict.fromkeys(warnings))
        writer.finish(result, enrich=_with_cycle_metrics)
    resumed = "" if writer.resumed_checkpoint is None else writer.resumed_checkpoint.name
    return RunOutcome(
        writer.directory, reused=False, completed=result.completed, failure=result.failure, resumed_from=resumed
    )

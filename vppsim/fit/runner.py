"""Running variants of one study — parameter values and seeds — through the sweep machinery.

A variant is the study file with the command line overrides, then the variant's parameter values, then its
placement seed (``numerics.seed``), validated by the spec machinery like any run. Each variant is a sweep task
(:func:`vppsim.sweep.tasks.run_point`) on a sweep executor (local processes or a Dask cluster) and lands in the
run store under its content address, so a variant asked for again — by a resumed calibration, a repeated
sensitivity study or a sweep — reuses the finished run instead of running it again.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vppsim.errors import UserError
from vppsim.pipeline import run_identifier
from vppsim.spec.load import validate_raw
from vppsim.spec.overrides import apply_overrides
from vppsim.spec.source import RawStudy, load_raw
from vppsim.spec.study import StudySpec
from vppsim.sweep.executors import DaskExecutor, LocalProcessExecutor, TaskOutcome, default_workers
from vppsim.sweep.tasks import PointRequest, PointResult, run_point


def value_override(field: str, value: Any) -> str:
    """The override ``field=value`` with ``value`` written so that it loads back exactly (repr of a float)."""
    return f"{field}={value!r}"


@dataclasses.dataclass(frozen=True)
class Variant:
    """One run of a family: the ``values`` of the varied fields ({dotted field: value}) and the placement ``seed``."""

    values: tuple[tuple[str, float], ...]
    seed: int


@dataclasses.dataclass(frozen=True)
class VariantRun:
    """How one variant's run ended: its ``directory``, whether it ``completed`` (else ``failure``), and whether the
    finished run was ``reused``."""

    variant: Variant
    run_id: str
    directory: Path | None
    completed: bool
    reused: bool
    failure: str = ""


@dataclasses.dataclass(frozen=True)
class ExecutorChoice:
    """Where the runs go: ``workers`` local processes (None: one per core, at most one per run), a Dask
    LocalCluster of ``workers`` processes (``local_cluster``), or an existing Dask cluster at ``scheduler``."""

    workers: int | None = None
    local_cluster: bool = False
    scheduler: str | None = None

    def open(self, runs_per_batch: int) -> LocalProcessExecutor | DaskExecutor:
        """A started executor for batches of ``runs_per_batch`` runs (close it, or use it as a context manager)."""
        if self.local_cluster and self.scheduler:
            raise UserError("--cluster local starts its own cluster; leave out --scheduler with it.")
        if self.scheduler:
            return DaskExecutor.connect(self.scheduler)
        workers = self.workers or default_workers(runs_per_batch)
        if self.local_cluster:
            return DaskExecutor.local_cluster(workers)
        return LocalProcessExecutor(workers)


class StudyVariants:
    """Variants of the study at ``study_path`` plus ``overrides`` (``key.path=value`` strings), run into
    ``results_root``."""

    def __init__(self, study_path: Path | str, overrides: Sequence[str], results_root: Path | str) -> None:
        self.study_path = Path(study_path)
        self.overrides = tuple(overrides)
        self.results_root = Path(results_root)
        self.raw: RawStudy = load_raw(self.study_path)
        self.base_spec: StudySpec = validate_raw(apply_overrides(self.raw, self.overrides))

    def variant_overrides(self, variant: Variant) -> list[str]:
        """The overrides that make ``variant`` of the study: the command line's, its values, its seed."""
        values = [value_override(field, value) for field, value in variant.values]
        return [*self.overrides, *values, value_override("numerics.seed", variant.seed)]

    def spec(self, variant: Variant) -> StudySpec:
        """The validated spec of ``variant``; a value the field refuses raises the spec's SpecError."""
        return validate_raw(apply_overrides(self.raw, self.variant_overrides(variant)))

    def run(self, variants: Sequence[Variant], executor: LocalProcessExecutor | DaskExecutor) -> list[VariantRun]:
        """Run every variant on ``executor`` (each distinct run once; finished runs reused); their runs in order."""
        specs = [self.spec(variant) for variant in variants]
        run_ids = [run_identifier(spec) for spec in specs]
        requests: dict[str, PointRequest] = {}
        for run_id, spec in zip(run_ids, specs):
            requests.setdefault(run_id, PointRequest(spec, str(self.results_root)))
        outcomes: Mapping[str, TaskOutcome] = executor.run(run_point, requests)
        return [_variant_run(variant, run_id, outcomes[run_id]) for variant, run_id in zip(variants, run_ids)]


def csv_text(records: Sequence[Mapping[str, Any]]) -> str:
    """Rows with the same keys as CSV text, a header row of the keys first."""
    import csv
    import io

    stream = io.StringIO()
    writer = csv.DictWriter(stream, fieldnames=list(records[0]))
    writer.writeheader()
    writer.writerows(records)
    return stream.getvalue()


def recorded_wall_time(directories: Sequence[Path]) -> float:
    """The wall time [s] the runs in ``directories`` took when they ran, summed (each run.nc's own clock: a run
    reused now reports what it cost then)."""
    from vppsim.store.catalog import read_run

    return float(sum(float(read_run(directory).attrs.get("wall_time", 0.0)) for directory in directories))


def parallel_slots(executor: LocalProcessExecutor | DaskExecutor) -> int:
    """How many runs ``executor`` runs at once: its local worker processes, or the Dask cluster's worker threads."""
    if isinstance(executor, LocalProcessExecutor):
        return executor.workers
    workers = executor.client.scheduler_info()["workers"]
    return max(1, sum(worker["nthreads"] for worker in workers.values()))


def _variant_run(variant: Variant, run_id: str, outcome: TaskOutcome) -> VariantRun:
    if not outcome.succeeded:
        return VariantRun(variant, run_id, None, False, False, outcome.error)
    result: PointResult = outcome.value
    return VariantRun(
        variant,
        run_id,
        Path(result.directory),
        result.completed,
        result.reused,
        result.failure if not result.completed else "",
    )

"""The task a sweep sends to its workers: one point's run through :func:`vppsim.pipeline.run_study`.

Requests and results are small picklable dataclasses (the spec travels validated; its run-id is recomputed
on the worker and must match the driver's).
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from pathlib import Path

from vppsim.spec.study import StudySpec
from vppsim.store.runs import find_finished_run
from vppsim.sweep.workers import reseed_claimed_slot


@dataclasses.dataclass(frozen=True)
class PointRequest:
    """Run ``spec`` into ``results_root``; ``force``: run again even when a finished run exists."""

    spec: StudySpec
    results_root: str
    force: bool = False


@dataclasses.dataclass(frozen=True)
class PointResult:
    """What a worker did with a point: the run ``directory``, whether the finished run was ``reused``, whether
    the engine ``completed`` it (else its ``failure``), the worker's ``wall_time`` [s], ``host`` and ``pid``."""

    run_id: str
    directory: str
    reused: bool
    completed: bool
    failure: str
    wall_time: float
    host: str
    pid: int


def run_point(request: PointRequest) -> PointResult:
    """Run one sweep point on this worker (reusing its finished run unless forced).

    The driver sends only points whose run was not finished or running when it planned the sweep, so a run
    directory found unfinished here belongs to an earlier attempt of this same task (a worker that died, a
    retry) and is taken over: ``force=True`` after the finished-run check restarts it from scratch.
    """
    from vppsim.pipeline import run_identifier, run_study

    started = time.perf_counter()
    reseed_claimed_slot()
    spec = request.spec
    identifier = run_identifier(spec)
    finished = None if request.force else find_finished_run(request.results_root, spec.name, identifier)
    if finished is not None:
        directory, reused, completed, failure = finished, True, True, ""
    else:
        outcome = run_study(spec, results_root=request.results_root, force=True)
        directory, reused, completed, failure = outcome.directory, outcome.reused, outcome.completed, outcome.failure
    return PointResult(
        run_id=identifier,
        directory=str(Path(directory)),
        reused=reused,
        completed=completed,
        failure=failure,
        wall_time=time.perf_counter() - started,
        host=socket.gethostname(),
        pid=os.getpid(),
    )

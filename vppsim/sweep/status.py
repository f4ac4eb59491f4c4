"""``vppsim status DIR``: the state of every run at or below a directory (done / running / failed / stale).

A run that claims to be running is told from a dead one by its heartbeat (and, on the same host, its pid):
see :func:`vppsim.store.runs.run_state`.
"""

from __future__ import annotations

import collections
import dataclasses
from pathlib import Path
from typing import Any

from vppsim.errors import UserError
from vppsim.store.catalog import scan_runs, spec_differences
from vppsim.store.runs import DEFAULT_STALE_AFTER, RunState


@dataclasses.dataclass(frozen=True)
class RunStatus:
    """One run directory: its study, run-id, state, the spec fields that differ between the listed runs
    (``parameters``), its progress (samples written, simulated time [s]), last update and failure (if any)."""

    directory: Path
    study_name: str
    identifier: str
    state: RunState
    parameters: dict[str, Any]
    samples: int | None
    simulated_time: float | None
    updated: str
    failure: str


def runs_status(directory: Path | str, *, stale_after: float = DEFAULT_STALE_AFTER) -> list[RunStatus]:
    """The :class:`RunStatus` of every run at or below ``directory`` (a results root, a study or run directory).

    ``stale_after`` [s]: a running run whose heartbeat is older is reported stale. Raises :class:`UserError`
    when ``directory`` does not exist.
    """
    directory = Path(directory)
    if not directory.exists():
        raise UserError(
            f"{directory} does not exist. Give the results directory of a sweep (e.g. results/ or "
            "results/<study>/), or a run directory."
        )
    entries = scan_runs(directory, stale_after=stale_after)
    differences = spec_differences([entry.spec for entry in entries])
    statuses = []
    for entry, parameters in zip(entries, differences):
        status = entry.status
        statuses.append(
            RunStatus(
                directory=entry.directory,
                study_name=entry.study_name,
                identifier=entry.identifier,
                state=entry.state,
                parameters=parameters,
                samples=status.get("samples"),
                simulated_time=status.get("simulated_time"),
                updated=str(status.get("updated", "")),
                failure=str(status.get("failure", "")),
            )
        )
    return statuses


def state_counts(statuses: list[RunStatus]) -> dict[RunState, int]:
    """How many runs are in each state (every state listed, zeros included)."""
    counts = collections.Counter(status.state for status in statuses)
    return {state: counts.get(state, 0) for state in RunState}

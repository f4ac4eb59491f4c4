"""A sweep's runs: the base study plus, for each point, one value per swept field, validated like any study.

Each point is the study file with, in this order: the fixed overrides (single-value command line items), the
sweep block removed (a point is one plain run, with the run-id ``vppsim run`` would give it), the backend
choice, and the point's axis values. Every point goes through the spec machinery (``vppsim.spec``), so a value
a field does not accept is refused with the spec's own message, prefixed with the sweep point and its axes.
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import itertools
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from vppsim.errors import UserError
from vppsim.pipeline import run_identifier
from vppsim.spec.errors import SpecError, dotted
from vppsim.spec.load import validate_raw
from vppsim.spec.overrides import apply_overrides
from vppsim.spec.paths import PathError, resolve
from vppsim.spec.source import RawStudy, load_raw
from vppsim.spec.study import StudySpec, SweepAxis
from vppsim.store.runs import RunState, find_finished_run, run_directory, run_state
from vppsim.sweep.axes import AxisItem, parse_axis_item

Combine = Literal["grid", "zip"]


class SweepPlanError(UserError):
    """The axes or one of the sweep's points cannot make a valid set of runs."""


class PointState(str, enum.Enum):
    """Where a point's run stands before the sweep runs it (``vppsim sweep --dry-run``)."""

    DONE = "done"
    MISSING = "missing"
    FAILED = "failed"
    STALE = "stale"
    RUNNING = "running"


@dataclasses.dataclass(frozen=True)
class SweepPoint:
    """One run of a sweep: its position ``index``, the swept ``values`` ((field, value) in axis order), the
    validated effective ``spec`` and its content address ``run_id`` (:func:`vppsim.pipeline.run_identifier`)."""

    index: int
    values: tuple[tuple[str, Any], ...]
    spec: StudySpec
    run_id: str

    @property
    def label(self) -> str:
        """``field=value`` of every swept field, e.g. ``loading.underpressure=30000.0``."""
        return ", ".join(f"{field}={_value_text(value)}" for field, value in self.values) or "(base study)"


@dataclasses.dataclass(frozen=True)
class SweepPlan:
    """Every point of a sweep, where their runs go (``results_root/<study>/<run-id>/``) and how they combine."""

    study_path: Path
    fields: tuple[str, ...]
    combine: Combine
    points: tuple[SweepPoint, ...]
    results_root: Path

    def directory(self, point: SweepPoint) -> Path:
        """The run directory of ``point``."""
        return run_directory(self.results_root, point.spec.name, point.run_id)

    def state(self, point: SweepPoint) -> PointState:
        """Whether ``point``'s run is done (finished, readable, completed), missing, failed, stale or running.

        A directory marked done whose run.nc cannot be read counts as failed: the sweep runs it again.
        """
        directory = self.directory(point)
        if not directory.exists():
            return PointState.MISSING
        if find_finished_run(self.results_root, point.spec.name, point.run_id) is not None:
            return PointState.DONE
        state = run_state(directory)
        if state is RunState.DONE:
            return PointState.FAILED
        return PointState(state.value)


def _value_text(value: Any) -> str:
    """A value as YAML flow text that loads back to the same value (JSON is a subset of YAML)."""
    return json.dumps(value, ensure_ascii=False)


def _override_text(field: str, value: Any) -> str:
    return f"{field}={_value_text(value)}"


def _axis_items(items: Sequence[str | SweepAxis | AxisItem]) -> list[AxisItem]:
    parsed = []
    for item in items:
        if isinstance(item, AxisItem):
            parsed.append(item)
        elif isinstance(item, SweepAxis):
            parsed.append(AxisItem(item.field, tuple(item.values), f"{item.field}={_value_text(item.values)}"))
        else:
            parsed.append(parse_axis_item(item))
    return parsed


def _check_field(axis: AxisItem) -> None:
    """The axis names a single value of the spec (as the spec's own sweep block rules demand)."""
    try:
        resolved = resolve(StudySpec, axis.field.split("."))
    except PathError as error:
        raise SweepPlanError(f"sweep axis '{axis.text}': {dotted(error.path)}: {error.reason} {error.hint}") from None
    if resolved.is_section or resolved.path[0] in ("sweep", "name"):
        raise SweepPlanError(
            f"sweep axis '{axis.text}' must name a single value, not "
            f"{'a whole section' if resolved.is_section else 'the ' + str(resolved.path[0])}. Name a leaf field "
            "such as loading.underpressure or granules.radius."
        )


def _check_axes(axes: list[AxisItem], overrides: list[AxisItem], combine: Combine) -> None:
    seen: dict[str, AxisItem] = {}
    for axis in axes:
        _check_field(axis)
        if axis.field in seen:
            raise SweepPlanError(
                f"sweep items '{seen[axis.field].text}' and '{axis.text}' both vary {axis.field}. Merge their "
                "values into one item."
            )
        seen[axis.field] = axis
    for override in overrides:
        if override.field in seen:
            raise SweepPlanError(
                f"'{override.text}' sets {override.field}, which the sweep also varies "
                f"('{seen[override.field].text}'), so the override would be ignored. Drop one of them."
            )
    if combine == "zip" and len({len(axis.values) for axis in axes}) > 1:
        lengths = ", ".join(f"{axis.field}: {len(axis.values)}" for axis in axes)
        raise SweepPlanError(
            f"combine 'zip' pairs the axes value by value, but they have different lengths ({lengths}). Give "
            "every axis the same number of values, or combine them as a grid."
        )


def _combinations(axes: list[AxisItem], combine: Combine) -> list[tuple[Any, ...]]:
    value_lists = [axis.values for axis in axes]
    if combine == "zip":
        return list(zip(*value_lists))
    return list(itertools.product(*value_lists))


def _point_spec(
    raw: RawStudy,
    fixed_overrides: list[str],
    values: tuple[tuple[str, Any], ...],
    backend_overrides: list[str],
    index: int,
) -> StudySpec:
    point_overrides = [*fixed_overrides, *(_override_text(field, value) for field, value in values), *backend_overrides]
    try:
        return validate_raw(apply_overrides(raw, point_overrides))
    except SpecError as error:
        label = ", ".join(f"{field}={_value_text(value)}" for field, value in values)
        raise SweepPlanError(
            f"sweep point {index} ({label}) is not a valid study; fix or drop the value of the swept field "
            f"named below.\n{error}"
        ) from None


def plan_sweep(
    study_path: Path | str,
    items: Sequence[str | SweepAxis | AxisItem] = (),
    *,
    combine: Combine | None = None,
    results_root: Path | str = "results",
    backend_name: str | None = None,
) -> SweepPlan:
    """The runs of a sweep of the study at ``study_path``.

    ``items``: command line ``FIELD=VALUES`` strings (see :mod:`vppsim.sweep.axes`) or :class:`SweepAxis`
    objects. Items with several values are the axes; they replace the study's ``sweep:`` block when given.
    Items with one value are overrides of every run. Without axes the study's sweep block is used, and
    without one either the plan is the single base run. ``combine``: 'grid' (every combination, the first axis
    varying slowest) or 'zip' (the i-th value of every axis); default: the sweep block's, else 'grid'.
    ``backend_name`` replaces the study's backend (as ``vppsim run --backend`` does).

    Raises :class:`SpecError` for a bad study file and :class:`SweepPlanError` for bad axes or an invalid point.
    """
    study_path = Path(study_path)
    parsed = _axis_items(items)
    command_line_axes = [item for item in parsed if item.is_axis]
    fixed = [item for item in parsed if not item.is_axis]
    fixed_overrides = [_override_text(item.field, item.values[0]) for item in fixed]
    raw = load_raw(study_path)
    # Every point re-issues the base study's warnings: they are collected and shown once each, at the end.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plan = _expand(study_path, raw, command_line_axes, fixed, fixed_overrides, combine, results_root, backend_name)
    unique_warnings = {str(caught_warning.message): caught_warning for caught_warning in caught}
    for caught_warning in unique_warnings.values():
        warnings.warn(caught_warning.message, caught_warning.category, stacklevel=2)
    return plan


def _expand(
    study_path: Path,
    raw: RawStudy,
    command_line_axes: list[AxisItem],
    fixed: list[AxisItem],
    fixed_overrides: list[str],
    combine: Combine | None,
    results_root: Path | str,
    backend_name: str | None,
) -> SweepPlan:
    # The study as written (sweep block included) is validated first, so its problems show file positions.
    base = validate_raw(apply_overrides(raw, fixed_overrides))
    if command_line_axes:
        axes = command_line_axes
    elif base.sweep is not None:
        axes = _axis_items(base.sweep.axes)
    else:
        axes = []
    chosen_combine: Combine = combine or (base.sweep.combine if base.sweep is not None else "grid")
    _check_axes(axes, fixed, chosen_combine)
    # A point is a plain run: without the sweep block, its run-id is the one `vppsim run` gives the same study.
    point_raw = RawStudy(copy.deepcopy(raw.data), raw.file, raw.overrides)
    point_raw.data.pop("sweep", None)
    backend_overrides = []
    if backend_name and backend_name != base.backend.name:
        backend_overrides = [f"backend.name={_value_text(backend_name)}", "backend.options={}"]
    fields = tuple(axis.field for axis in axes)
    points = []
    seen_run_ids: dict[str, SweepPoint] = {}
    for index, combination in enumerate(_combinations(axes, chosen_combine)):
        values = tuple(zip(fields, combination))
        spec = _point_spec(point_raw, fixed_overrides, values, backend_overrides, index)
        point = SweepPoint(index, values, spec, run_identifier(spec))
        if point.run_id in seen_run_ids:
            raise SweepPlanError(
                f"sweep points {seen_run_ids[point.run_id].index} ({seen_run_ids[point.run_id].label}) and {index} "
                f"({point.label}) are the same run (run-id {point.run_id}): their values are equal once validated. "
                "Drop one of them."
            )
        seen_run_ids[point.run_id] = point
        points.append(point)
    return SweepPlan(study_path, fields, chosen_combine, tuple(points), Path(results_root))

"""Cross-field rules of a study: checks that involve more than one field.

:func:`check_rules` returns every finding; the ``StudySpec`` model validator raises on the errors and warns on
the rest. Each finding names the field to point at (``path``) and the other fields involved (``related``), so
the loader can show ``file:line`` of each.

The lattice counts here (Eqs 8 and 10) are the pure-Python ones the rules need; the scene builds the lattice
itself.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings
from typing import TYPE_CHECKING, Any, Literal

from pydantic import ValidationError

from vppsim.spec.errors import SpecError, SpecProblem, dotted
from vppsim.spec.paths import PathError, resolve

if TYPE_CHECKING:
    from vppsim.spec.study import GeometrySpec, StudySpec

MIN_LATTICE_COUNT = 8
"""Fewest spheres around the circumference (n_kfc) and along the height (n_kfh) we accept for a foil net."""

FREE_ROWS_MARGIN = 2
"""Rows j = 0, 1 of the paper's lattice hold no spheres (its loop starts at j = 2), hence n_kfh - 2 rows."""

_FLOOR_TOLERANCE = 1e-9
"""Added before floor() so that e.g. 0.05 / 0.0005 = 99.99999999999999 still counts as 100 rows."""


@dataclasses.dataclass(frozen=True)
class Finding:
    """One rule outcome: ``severity`` 'error' (the spec is refused) or 'warning' (usable, but questionable)."""

    severity: Literal["error", "warning"]
    problem: SpecProblem


def circumference_count(geometry: GeometrySpec) -> int:
    """n_kfc = floor(2 pi s_r / (2 r_kf)), Eq 8: spheres around the envelope."""
    ratio = 2 * math.pi * geometry.envelope_radius / (2 * geometry.foil_sphere_radius)
    return math.floor(ratio + _FLOOR_TOLERANCE)


def height_count(geometry: GeometrySpec) -> int:
    """n_kfh = floor(s_h / (2 r_kf)), Eq 10: sphere rows along the height."""
    return math.floor(geometry.envelope_height / (2 * geometry.foil_sphere_radius) + _FLOOR_TOLERANCE)


def sphere_ring_radius(geometry: GeometrySpec) -> float:
    """s_rm = r_kf / sin(pi / n_kfc), Eq 7 [m]: radius of the circle through the foil sphere centres."""
    return geometry.foil_sphere_radius / math.sin(math.pi / max(circumference_count(geometry), 2))


def inner_diameter(geometry: GeometrySpec) -> float:
    """Clear inner diameter of the envelope [m]: 2 (s_rm - r_kf) for the foil net, 2 s_r for a rigid wall."""
    if geometry.envelope == "rigid":
        return 2 * geometry.envelope_radius
    return 2 * (sphere_ring_radius(geometry) - geometry.foil_sphere_radius)


def _error(path: tuple, value: Any, rule: str, hint: str, related: tuple = ()) -> Finding:
    return Finding("error", SpecProblem(path, value, rule, hint, related=related))


def _granule_rules(spec: StudySpec) -> list[Finding]:
    granules, geometry = spec.granules, spec.geometry
    if granules.count == "none":
        return []
    findings = []
    largest_diameter = 2 * granules.radius * (1 + granules.radius_spread)
    smallest_radius = granules.radius * (1 - granules.radius_spread)
    spread_note = f" (with radius_spread {granules.radius_spread:g})" if granules.radius_spread else ""
    clear_diameter = inner_diameter(geometry)
    if largest_diameter >= clear_diameter:
        findings.append(
            _error(
                ("granules", "radius"),
                granules.radius,
                f"the largest granule{spread_note} is {largest_diameter:g} m across, which does not fit inside "
                f"the envelope's clear inner diameter of {clear_diameter:g} m.",
                "Use smaller granules or a wider envelope (geometry.envelope_radius).",
                related=(("granules", "radius_spread"), ("geometry", "envelope_radius")),
            )
        )
    if largest_diameter >= geometry.envelope_height:
        findings.append(
            _error(
                ("granules", "radius"),
                granules.radius,
                f"the largest granule{spread_note} is {largest_diameter:g} m across, not less than the envelope "
                f"height of {geometry.envelope_height:g} m.",
                "Use smaller granules or a taller envelope (geometry.envelope_height).",
                related=(("granules", "radius_spread"), ("geometry", "envelope_height")),
            )
        )
    if geometry.envelope == "foil" and smallest_radius <= geometry.foil_sphere_radius:
        findings.append(
            _error(
                ("granules", "radius"),
                granules.radius,
                f"the smallest granule radius{spread_note}, {smallest_radius:g} m, is not larger than the foil "
                f"sphere radius r_kf = {geometry.foil_sphere_radius:g} m, so granules can slip through the "
                "holes of the foil net (the lattice's empty sites leave gaps of radius r_kf).",
                "Make granules.radius x (1 - radius_spread) larger than geometry.foil_sphere_radius, or use "
                "smaller foil spheres.",
                related=(("granules", "radius_spread"), ("geometry", "foil_sphere_radius")),
            )
        )
    return findings


def _foil_rules(spec: StudySpec) -> list[Finding]:
    geometry, foil, excitation = spec.geometry, spec.foil, spec.excitation
    if geometry.envelope != "foil":
        return []
    findings = []
    sphere_diameter = 2 * geometry.foil_sphere_radius
    if geometry.foil_thickness < sphere_diameter * (1 - _FLOOR_TOLERANCE):
        eq1 = (
            f"Eq 1 (t_f >= 2 r_kf) is violated: the foil is {geometry.foil_thickness:g} m thick but its spheres "
            f"are {sphere_diameter:g} m across, so the net is too stiff in in-plane compression"
        )
        if foil.compression_factor < 1:
            findings.append(
                Finding(
                    "warning",
                    SpecProblem(
                        ("geometry", "foil_thickness"),
                        geometry.foil_thickness,
                        eq1 + f"; the Eq 6 treatment is on (foil.compression_factor = {foil.compression_factor:g}).",
                        "Check that the loop does not depend on alpha, or use smaller foil spheres.",
                        related=(("geometry", "foil_sphere_radius"), ("foil", "compression_factor")),
                    ),
                )
            )
        else:
            findings.append(
                _error(
                    ("geometry", "foil_thickness"),
                    geometry.foil_thickness,
                    eq1 + ", and the Eq 6 treatment that compensates for it is off (foil.compression_factor = 1).",
                    "Set foil.compression_factor below 1 (Eq 6, e.g. 0.1), or make geometry.foil_thickness at "
                    f"least 2 x foil_sphere_radius = {sphere_diameter:g} m.",
                    related=(("geometry", "foil_sphere_radius"), ("foil", "compression_factor")),
                )
            )
    columns, rows = circumference_count(geometry), height_count(geometry)
    if columns < MIN_LATTICE_COUNT:
        findings.append(
            _error(
                ("geometry", "envelope_radius"),
                geometry.envelope_radius,
                f"the foil net has only n_kfc = floor(2 pi s_r / (2 r_kf)) = {columns} spheres around the "
                f"circumference (Eq 8); at least {MIN_LATTICE_COUNT} are needed for a closed envelope.",
                "Use a larger geometry.envelope_radius or a smaller geometry.foil_sphere_radius.",
                related=(("geometry", "foil_sphere_radius"),),
            )
        )
    if rows < MIN_LATTICE_COUNT:
        findings.append(
            _error(
                ("geometry", "envelope_height"),
                geometry.envelope_height,
                f"the foil net has only n_kfh = floor(s_h / (2 r_kf)) = {rows} rows (Eq 10); at least "
                f"{MIN_LATTICE_COUNT} are needed.",
                "Use a larger geometry.envelope_height or a smaller geometry.foil_sphere_radius.",
                related=(("geometry", "foil_sphere_radius"),),
            )
        )
    held_rows = excitation.driven_rows + excitation.fixed_rows
    if rows >= MIN_LATTICE_COUNT and held_rows >= rows - FREE_ROWS_MARGIN:
        findings.append(
            _error(
                ("excitation", "driven_rows"),
                excitation.driven_rows,
                f"driven_rows + fixed_rows = {held_rows} leaves no free row: the net has n_kfh - 2 = "
                f"{rows - FREE_ROWS_MARGIN} rows (Eq 10), and driven_rows + fixed_rows must be fewer.",
                "Drive or hold fewer rows (paper: 3 driven, 1 fixed), or use a taller envelope.",
                related=(("excitation", "fixed_rows"), ("geometry", "envelope_height")),
            )
        )
    return findings


def _stage_rules(spec: StudySpec) -> list[Finding]:
    findings = []
    if spec.loading.hold_max_time < spec.loading.hold_time:
        findings.append(
            _error(
                ("loading", "hold_max_time"),
                spec.loading.hold_max_time,
                f"the longest hold ({spec.loading.hold_max_time:g} s) is shorter than the minimum hold "
                f"loading.hold_time ({spec.loading.hold_time:g} s).",
                "Make hold_max_time at least hold_time.",
                related=(("loading", "hold_time"),),
            )
        )
    fill = spec.stages.fill
    if fill.max_time <= fill.quiet_time:
        findings.append(
            _error(
                ("stages", "fill", "max_time"),
                fill.max_time,
                f"filling would give up ({fill.max_time:g} s) before the quiet time that says 'full' "
                f"({fill.quiet_time:g} s) could pass.",
                "Make stages.fill.max_time longer than stages.fill.quiet_time.",
                related=(("stages", "fill", "quiet_time"),),
            )
        )
    return findings


def _set_at(data: dict, path: tuple, value: Any) -> None:
    node = data
    for segment in path[:-1]:
        node = node.setdefault(segment, {}) if isinstance(node, dict) else node[segment]
    node[path[-1]] = value


def _first_reason(error: Exception) -> str:
    if isinstance(error, SpecError) and error.problems:
        problem = error.problems[0]
        return f"{dotted(problem.path)}: {problem.rule}"
    if isinstance(error, ValidationError):
        detail = error.errors()[0]
        return f"{dotted(tuple(detail['loc']))}: {detail['msg']}"
    return str(error)


def _sweep_rules(spec: StudySpec, check_values: bool) -> list[Finding]:
    """Sweep axes must name single spec values; with ``check_values``, each value must give a valid study."""
    from vppsim.spec.study import StudySpec

    if spec.sweep is None:
        return []
    findings = []
    seen: dict[str, int] = {}
    base = spec.model_dump(mode="python", exclude={"sweep"})
    for axis_index, axis in enumerate(spec.sweep.axes):
        field_path = ("sweep", "axes", axis_index, "field")
        try:
            resolved = resolve(StudySpec, axis.field.split("."))
        except PathError as error:
            findings.append(
                _error(
                    field_path,
                    axis.field,
                    f"sweep axis {axis_index} names no spec field: {error.reason}",
                    error.hint.replace("Rename or remove it", "Fix the field path"),
                )
            )
            continue
        if resolved.is_section or resolved.path[0] in ("sweep", "name"):
            findings.append(
                _error(
                    field_path,
                    axis.field,
                    f"sweep axis {axis_index} must name a single value, not "
                    f"{'a whole section' if resolved.is_section else 'the ' + str(resolved.path[0])}.",
                    "Name a leaf field such as loading.underpressure or granules.radius.",
                )
            )
            continue
        if axis.field in seen:
            findings.append(
                _error(
                    field_path,
                    axis.field,
                    f"sweep axes {seen[axis.field]} and {axis_index} both vary {axis.field}.",
                    "Merge their values into one axis.",
                )
            )
            continue
        seen[axis.field] = axis_index
        if check_values:
            findings.extend(_sweep_value_rules(StudySpec, base, axis_index, resolved.path, axis.values))
    axes = spec.sweep.axes
    if spec.sweep.combine == "zip" and len({len(axis.values) for axis in axes}) > 1:
        lengths = ", ".join(f"{axis.field}: {len(axis.values)}" for axis in axes)
        findings.append(
            _error(
                ("sweep", "combine"),
                "zip",
                f"'zip' pairs the axes value by value, but they have different lengths ({lengths}).",
                "Give every axis the same number of values, or use combine: grid.",
            )
        )
    return findings


def _sweep_value_rules(
    model: type[StudySpec], base: dict, axis_index: int, path: tuple, values: list[Any]
) -> list[Finding]:
    findings = []
    for value_index, value in enumerate(values):
        candidate = copy.deepcopy(base)
        _set_at(candidate, path, value)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.model_validate(candidate)
        except (ValidationError, SpecError) as error:
            findings.append(
                _error(
                    ("sweep", "axes", axis_index, "values", value_index),
                    value,
                    f"as a value of {dotted(path)} it makes an invalid study: {_first_reason(error)}",
                    f"Change or drop this value of sweep axis {axis_index}.",
                )
            )
    return findings


def check_rules(spec: StudySpec) -> list[Finding]:
    """Every cross-field finding for ``spec`` (fields already valid on their own), errors and warnings."""
    findings = [*_granule_rules(spec), *_foil_rules(spec), *_stage_rules(spec)]
    # Sweep values are checked on variants of the base study, which only makes sense once the base is valid.
    base_valid = all(finding.severity != "error" for finding in findings)
    return [*findings, *_sweep_rules(spec, check_values=base_valid)]

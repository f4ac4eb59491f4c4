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
import functools
import math
import warnings
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ValidationError, create_model

from vppsim.spec.errors import SpecError, SpecProblem, dotted
from vppsim.spec.messages import problems_from_validation_error
from vppsim.spec.paths import PathError, closest_key, resolve

if TYPE_CHECKING:
    from vppsim.spec.study import GeometrySpec, StudySpec

MIN_LATTICE_COUNT = 8
"""Fewest spheres around the circumference (n_kfc) and along the height (n_kfh) we accept for a foil net."""

FREE_ROWS_MARGIN = 2
"""Rows j = 0, 1 of the paper's lattice hold no spheres (its loop starts at j = 2), hence n_kfh - 2 rows."""

_FLOOR_TOLERANCE = 1e-9
"""Added before floor() so that e.g. 0.05 / 0.0005 = 99.99999999999999 still counts as 100 rows."""

HERTZ_MAX_POISSON_RATIO = 0.5
"""Largest Poisson ratio of an isotropic elastic solid; the Hertz-Mindlin law takes nu as a true Poisson ratio."""

MAX_AMPLITUDE_FRACTION = 0.5
"""The drive amplitude must stay below this fraction of the free height it compresses (see _drive_rules)."""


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


def free_height(spec: StudySpec) -> tuple[float, str] | None:
    """The height the drive compresses [m] and how it is measured, None when the lattice leaves none.

    Foil envelope: from the highest fixed ring to the lowest driven ring, 2 r_kf (n_kfh - driven_rows -
    fixed_rows - 1) (rings at z = 2 j r_kf, fixed rows j = 2 ..., driven rows ... n_kfh - 1). Rigid envelope:
    from the bottom plate (3 r_kf) to the top plate (2 (n_kfh - 1) r_kf + r_kf), 2 r_kf (n_kfh - 2).
    """
    geometry, excitation = spec.geometry, spec.excitation
    rows = height_count(geometry)
    sphere_diameter = 2 * geometry.foil_sphere_radius
    if geometry.envelope == "rigid":
        if rows <= FREE_ROWS_MARGIN:
            return None
        return sphere_diameter * (rows - FREE_ROWS_MARGIN), "between the bottom and the top plate, 2 r_kf (n_kfh - 2)"
    held_rows = excitation.driven_rows + excitation.fixed_rows
    if rows < MIN_LATTICE_COUNT or held_rows >= rows - FREE_ROWS_MARGIN:
        return None  # _foil_rules refuses these lattices
    return (
        sphere_diameter * (rows - held_rows - 1),
        "between the highest fixed ring and the lowest driven ring, 2 r_kf (n_kfh - driven_rows - fixed_rows - 1)",
    )


def _drive_rules(spec: StudySpec) -> list[Finding]:
    """The drive amplitude A must be below half the free height h the top's stroke compresses.

    At the bottom of each stroke the free part of the envelope is h - A high; A >= h would push the driven
    rings (the top plate) through the fixed ones (the bottom plate), and past A = h / 2 the free foil or
    granular column would be squeezed to less than half its height, a 50 % strain no foil net or packing of
    stiff granules takes. Physical VPP drives are a few per cent of the height (the shipped studies: 2 %).
    """
    measured = free_height(spec)
    if measured is None:
        return []
    height, how = measured
    amplitude = spec.excitation.amplitude
    limit = MAX_AMPLITUDE_FRACTION * height
    if amplitude < limit:
        return []
    related = [("geometry", "envelope_height"), ("geometry", "foil_sphere_radius")]
    if spec.geometry.envelope == "foil":
        related += [("excitation", "driven_rows"), ("excitation", "fixed_rows")]
    return [
        _error(
            ("excitation", "amplitude"),
            amplitude,
            f"the drive moves the top by +-A, and the free height it compresses, measured {how}, is "
            f"{height:g} m; A must be less than half of it ({limit:g} m), so that at the bottom of each stroke "
            f"the free part keeps at least half its height (A >= {height:g} m would push the driven top through "
            "the fixed bottom).",
            f"Use an excitation.amplitude below {limit:g} m (the shipped studies drive 2 % of the envelope "
            "height), or make the envelope taller.",
            related=tuple(related),
        )
    ]


def _material_rules(spec: StudySpec) -> list[Finding]:
    """Material parameters outside the range of the contact law that uses them.

    The fields' own bounds cover what every law needs (E > 0, density > 0, friction angle in [0, 90 deg),
    0 < nu <= 1 as Yade's k_s/k_n ratio of the linear law). The Hertz-Mindlin law takes nu as a true Poisson
    ratio (E* = E / (1 - nu^2), G = E / (2 (1 + nu))), which an isotropic elastic solid has in (-1, 0.5]; it acts
    on every sphere-sphere contact, so on the foil spheres' material as well when the envelope is a foil net.
    """
    if spec.granules.contact_law != "hertz-mindlin":
        return []
    materials = [("granules", spec.granules.poisson_ratio)]
    if spec.geometry.envelope == "foil":
        materials.append(("foil", spec.foil.poisson_ratio))
    findings = []
    for section, ratio in materials:
        if ratio > HERTZ_MAX_POISSON_RATIO:
            findings.append(
                _error(
                    (section, "poisson_ratio"),
                    ratio,
                    "with granules.contact_law 'hertz-mindlin' it is a true Poisson ratio "
                    "(E* = E / (1 - nu^2), G = E / (2 (1 + nu))), which for an isotropic elastic solid lies in "
                    f"(-1, {HERTZ_MAX_POISSON_RATIO:g}]; at 1 the contact stiffness is infinite. Above "
                    f"{HERTZ_MAX_POISSON_RATIO:g} it is only meaningful as the k_s/k_n ratio of the linear law.",
                    f"Use a {section}.poisson_ratio of at most {HERTZ_MAX_POISSON_RATIO:g} (Table 1: 0.25), or "
                    "granules.contact_law: linear.",
                    related=(("granules", "contact_law"),),
                )
            )
    return findings


@functools.cache
def _options_root(model: type[BaseModel]) -> type[BaseModel]:
    """A model ``{backend: {options: <model>}}``, so pydantic errors on options carry their study paths."""
    section = create_model(f"_{model.__name__}Section", options=(model, ...))
    return create_model(f"_{model.__name__}Root", backend=(section, ...))


def backend_option_problems(name: str, options: dict[str, Any]) -> list[SpecProblem]:
    """What is wrong with ``options`` as the options of backend ``name`` (at paths ``backend.options.*``).

    Empty when they are valid or when ``name`` is no backend (that is a problem of ``backend.name``).
    Validation is strict, as for the rest of a study file: a quoted number is not a number.
    """
    # The option models are pydantic only (no numpy, no engine); imported here to keep the spec's import light.
    from vppsim.engine.options import options_model

    model = options_model(name)
    if model is None:
        return []
    root = _options_root(model)
    data = {"backend": {"options": options}}
    try:
        root.model_validate(data, strict=True)
    except ValidationError as error:
        problems = problems_from_validation_error(error, data, root)
        return [
            dataclasses.replace(problem, rule=f"'{problem.path[-1]}' is not an option of backend '{name}'")
            if problem.at_key and len(problem.path) == 3 and problem.path[-1] not in model.model_fields
            else problem
            for problem in problems
        ]
    return []


def _backend_rules(spec: StudySpec) -> list[Finding]:
    """backend.name must name a backend, and backend.options must be that backend's options."""
    from vppsim.engine.options import backend_names

    name, known = spec.backend.name, backend_names()
    if name not in known:
        suggestion = closest_key(name, known)
        advice = f"Did you mean '{suggestion}'? " if suggestion else ""
        return [
            _error(
                ("backend", "name"),
                name,
                f"there is no backend '{name}'; the backends are {', '.join(repr(each) for each in known)}.",
                f"{advice}Set backend.name to one of them ('vppsim backends' says which are usable here).",
            )
        ]
    return [Finding("error", problem) for problem in backend_option_problems(name, spec.backend.options)]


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
    findings = [*_granule_rules(spec), *_foil_rules(spec)]
    # The drive is judged against the free height of a geometry that is valid itself.
    if all(finding.severity != "error" for finding in findings):
        findings += _drive_rules(spec)
    findings += [*_material_rules(spec), *_stage_rules(spec), *_backend_rules(spec)]
    # Sweep values are checked on variants of the base study, which only makes sense once the base is valid.
    base_valid = all(finding.severity != "error" for finding in findings)
    return [*findings, *_sweep_rules(spec, check_values=base_valid)]

"""Fidelity ladders: which spec fields an accuracy axis varies, the default rungs, and which rung is finest.

An *axis* is one way of buying speed with accuracy (ARCHITECTURE §3 "Time and mass scaling"):

* ``dt``          numerics.time_step_safety — the time step as a fraction of the critical step;
* ``scaling``     numerics.mass_scaling (default; both classes), numerics.mass_scaling.granules or .foil (one
                  class), or numerics.time_scaling / excitation.frequency — heavier particles raise the critical
                  step by √(mass scaling), a faster drive shortens the run; the finest mass-scaling rung is 1, the
                  physical masses;
* ``resolution``  geometry.foil_sphere_radius r_kf, with foil_thickness = 2 r_kf so Eq 1 holds; the lattice
                  (n_kfc, n_kfh, s_rm) is re-derived by Eqs 7–10 when the scene is built. With t_f = 2 r_kf,
                  Eq 2 gives E_kf = E_f and a link stiffness E_f t_f: the foil gets thinner with r_kf, as in the
                  paper's model.

A rung is a mapping of dotted spec paths to values. The *finest* rung — the reference every other rung is
compared with — is the one with the smallest value of the axis's field (smaller step safety, less scaling,
smaller spheres are all more faithful).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

from vppsim.errors import UserError

AXES: tuple[str, ...] = ("dt", "scaling", "resolution")

#: The field each axis varies by default, and the other fields it may vary instead.
AXIS_FIELDS: dict[str, tuple[str, ...]] = {
    "dt": ("numerics.time_step_safety",),
    "scaling": ("numerics.mass_scaling", "numerics.mass_scaling.granules", "numerics.mass_scaling.foil",
                "numerics.time_scaling", "excitation.frequency"),
    "resolution": ("geometry.foil_sphere_radius",),
}

#: Default rungs, coarse to fine. Chosen so the whole ladder on studies/quick.yaml (5 cycles, ~1100 particles)
#: costs about 10 minutes on 2 cores: the particle-step estimates of ``vppsim show`` are 1.2e9 (dt), 1.3e9
#: (scaling) and 1.0e9 (resolution), at about 2e6 particle-steps per second.
DEFAULT_LADDERS: dict[str, dict[str, tuple[float, ...]]] = {
    "dt": {"numerics.time_step_safety": (0.8, 0.5, 0.3, 0.2, 0.1)},
    "scaling": {
        "numerics.mass_scaling": (100.0, 30.0, 10.0, 3.0, 1.0),
        "numerics.mass_scaling.granules": (100.0, 30.0, 10.0, 3.0, 1.0),
        "numerics.mass_scaling.foil": (100.0, 30.0, 10.0, 3.0, 1.0),
        # Faster drives are cheaper: finest = slowest (these are factors on the study's frequency).
        "numerics.time_scaling": (4.0, 2.0, 1.0, 0.5),
        "excitation.frequency": (80.0, 40.0, 20.0, 10.0),
    },
    # Factors on the study's r_kf (a resolution ladder only refines): the foil keeps its thickness t_f, so Eq 1
    # (t_f >= 2 r_kf) holds on every rung when it holds for the study, and E_kf of Eq 2 keeps E_f t_f fixed.
    "resolution": {"geometry.foil_sphere_radius": (1.0, 0.875, 0.75, 0.625)},
}

#: Axes whose default rungs are factors on the study's own value of the field.
RELATIVE_DEFAULTS: frozenset[str] = frozenset({"resolution"})


@dataclasses.dataclass(frozen=True)
class Rung:
    """One setting of a ladder: ``label`` (e.g. ``time_step_safety=0.4``), the axis value, and the overrides
    (dotted spec path → value) that make it."""

    label: str
    value: float
    overrides: Mapping[str, Any]


def _rung(field: str, value: float) -> Rung:
    value = float(value)
    return Rung(label=f"{field.rsplit('.', 1)[-1]}={value:.6g}", value=value, overrides={field: value})


def axis_field(axis: str, field: str | None = None) -> str:
    """The spec field ``axis`` varies: ``field`` when given (it must belong to the axis), else the default."""
    if axis not in AXES:
        raise UserError(f"unknown accuracy axis '{axis}'; choose one of {', '.join(AXES)}.")
    allowed = AXIS_FIELDS[axis]
    if field is None:
        return allowed[0]
    if field not in allowed:
        raise UserError(f"the '{axis}' axis varies {', '.join(allowed)}; '{field}' is not one of them.")
    return field


def build_ladder(
    axis: str, values: Sequence[float] | None = None, *, field: str | None = None, study_value: float | None = None
) -> list[Rung]:
    """The rungs of ``axis``, ordered coarse → fine (the last is the reference).

    ``values``: the axis field's values (default: :data:`DEFAULT_LADDERS`; for the axes in
    :data:`RELATIVE_DEFAULTS` the defaults are factors on ``study_value``, the study's own value of the field,
    which is then required); they are sorted by fidelity, so any order works. At least two distinct values are
    needed. Raises UserError otherwise.
    """
    field = axis_field(axis, field)
    if values is not None:
        chosen = tuple(values)
    elif axis in RELATIVE_DEFAULTS:
        if study_value is None:
            raise ValueError(f"the default {axis} ladder is relative: pass the study's {field} as study_value")
        chosen = tuple(factor * study_value for factor in DEFAULT_LADDERS[axis][field])
    else:
        chosen = DEFAULT_LADDERS[axis][field]
    distinct = sorted({float(value) for value in chosen}, reverse=True)
    if len(distinct) < 2:
        raise UserError(f"an accuracy ladder needs at least two distinct values of {field}, got {list(chosen)}.")
    if any(value <= 0.0 for value in distinct):
        raise UserError(f"the values of {field} must be positive, got {list(chosen)}.")
    return [_rung(field, value) for value in distinct]

"""The parameters a calibration fits or a sensitivity study varies: ``FIELD=LOW:HIGH[:log|:linear]`` items.

``FIELD`` is the dotted path of one number of the study (``granules.friction_angle``, ``loading.underpressure``),
checked against the spec models; ``LOW`` and ``HIGH`` are its bounds in the field's SI units. A range is searched
on a log scale when it spans a decade or more (HIGH / LOW >= :data:`LOG_SCALE_RATIO`, both > 0), else linearly;
``:log`` or ``:linear`` after the bounds chooses explicitly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from vppsim.errors import UserError
from vppsim.spec.errors import dotted
from vppsim.spec.paths import PathError, resolve
from vppsim.spec.study import StudySpec

LOG_SCALE_RATIO = 10.0
"""A range with HIGH / LOW at least this (one decade) is searched on a log scale unless ``:linear`` is given."""

_FORMS = "Write FIELD=LOW:HIGH, e.g. granules.friction_angle=0.3:0.7 or granules.young_modulus=1e8:1e10:log."


class ParameterRangeError(UserError):
    """A ``--param`` item that cannot be read or names no number of the study."""


@dataclasses.dataclass(frozen=True)
class ParameterRange:
    """One fitted or varied field: its dotted ``field``, bounds ``low`` < ``high`` (the field's SI units) and
    whether it is searched on a ``log`` scale."""

    field: str
    low: float
    high: float
    log: bool

    def from_unit(self, fraction: float) -> float:
        """The value at ``fraction`` (0 = low, 1 = high) of the range, along its (log or linear) scale."""
        if self.log:
            return math.exp(math.log(self.low) + fraction * (math.log(self.high) - math.log(self.low)))
        return self.low + fraction * (self.high - self.low)

    @property
    def text(self) -> str:
        """The item as written back: ``FIELD=LOW:HIGH:log`` or ``...:linear``."""
        return f"{self.field}={self.low!r}:{self.high!r}:{'log' if self.log else 'linear'}"


def study_value(spec: StudySpec, parameter: ParameterRange) -> float:
    """The study's own value of ``parameter``'s field, clipped into the range (the range's middle where unset)."""
    value: Any = spec
    for part in parameter.field.split("."):
        value = getattr(value, part)
    if value is None:
        return parameter.from_unit(0.5)
    return min(max(float(value), parameter.low), parameter.high)


def _number(item: str, text: str, which: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ParameterRangeError(f"--param '{item}': the {which} bound '{text}' is not a number. {_FORMS}") from None
    if not math.isfinite(value):
        raise ParameterRangeError(f"--param '{item}': the {which} bound must be finite, got {text}. {_FORMS}")
    return value


def _check_field(item: str, field: str) -> None:
    """The field names one number of the study (not a section, a text or a list)."""
    try:
        resolved = resolve(StudySpec, field.split("."))
    except PathError as error:
        raise ParameterRangeError(f"--param '{item}': {dotted(error.path)}: {error.reason} {error.hint}") from None
    members = getattr(resolved.annotation, "__args__", (resolved.annotation,))
    if resolved.is_section or not any(member in (float, int) for member in members):
        raise ParameterRangeError(
            f"--param '{item}': {field} is not a number of the study ({resolved.annotation}). Name a numeric leaf "
            "field such as granules.friction_angle or loading.underpressure."
        )


def parse_parameter_range(item: str) -> ParameterRange:
    """One ``FIELD=LOW:HIGH[:log|:linear]`` item (see the module docstring); raises :class:`ParameterRangeError`."""
    field, separator, bounds = item.partition("=")
    field = field.strip()
    if not separator or not field:
        raise ParameterRangeError(f"--param '{item}' has no '='. {_FORMS}")
    parts = [part.strip() for part in bounds.split(":")]
    if len(parts) not in (2, 3):
        raise ParameterRangeError(
            f"--param '{item}': give two bounds LOW:HIGH, then optionally :log or :linear. {_FORMS}"
        )
    _check_field(item, field)
    low, high = _number(item, parts[0], "low"), _number(item, parts[1], "high")
    if not low < high:
        raise ParameterRangeError(
            f"--param '{item}': the low bound {low!r} must be below the high bound {high!r}. {_FORMS}"
        )
    if len(parts) == 3:
        if parts[2] not in ("log", "linear"):
            raise ParameterRangeError(
                f"--param '{item}': the scale '{parts[2]}' is neither 'log' nor 'linear'. {_FORMS}"
            )
        log = parts[2] == "log"
    else:
        log = low > 0.0 and high / low >= LOG_SCALE_RATIO
    if log and low <= 0.0:
        raise ParameterRangeError(
            f"--param '{item}': a log scale needs a positive low bound, got {low!r}. Raise it or use :linear."
        )
    return ParameterRange(field, low, high, log)


def parse_parameter_ranges(items: Sequence[str]) -> tuple[ParameterRange, ...]:
    """Every ``--param`` item, parsed; at least one, each field once."""
    if not items:
        raise ParameterRangeError(f"give at least one parameter with --param. {_FORMS}")
    ranges = tuple(parse_parameter_range(item) for item in items)
    fields = [parameter.field for parameter in ranges]
    repeated = sorted({field for field in fields if fields.count(field) > 1})
    if repeated:
        raise ParameterRangeError(f"--param names {', '.join(repeated)} more than once. Give each field one range.")
    return ranges

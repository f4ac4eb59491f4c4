"""Sweep axes written on the command line: ``FIELD=VALUES`` items.

``VALUES`` is one of

* a comma-separated list of YAML scalars: ``loading.underpressure=10e3,30e3,50e3``, ``granules.count=fill,200``;
* a YAML flow list: ``loading.underpressure=[10e3, 30e3]`` (the same values as without the brackets);
* ``linspace(a, b, n)``: n evenly spaced numbers from a to b, both included (numpy.linspace);
* ``range(start, stop[, step])``: like Python's range, stop excluded; floats allowed (start + k step).

An item with a single value (``excitation.cycles=2``) is not an axis but an override applied to every run.
Values are parsed as YAML 1.2, as in a study file, so ``10e3`` is a float and ``fill`` a string.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import numpy as np
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from vppsim.errors import UserError

_GENERATOR_PATTERN = re.compile(r"^\s*([A-Za-z_]\w*)\s*\((.*)\)\s*$", re.DOTALL)
_GENERATORS = ("linspace", "range")

#: ``range`` with float arguments stops this fraction of a step before ``stop``, so that rounding in
#: start + k step cannot let ``stop`` itself in (it is excluded, as in Python).
_RANGE_STOP_TOLERANCE = 1e-9


class AxisSyntaxError(UserError):
    """A command line sweep item that cannot be read; the message shows the accepted forms."""


@dataclasses.dataclass(frozen=True)
class AxisItem:
    """One parsed ``FIELD=VALUES`` item: the dotted ``field``, its ``values`` and the item ``text`` as written."""

    field: str
    values: tuple[Any, ...]
    text: str

    @property
    def is_axis(self) -> bool:
        """True for several values (a swept field); False for one value (an override of every run)."""
        return len(self.values) > 1


def _syntax_error(text: str, reason: str) -> AxisSyntaxError:
    return AxisSyntaxError(
        f"sweep item '{text}': {reason} Write FIELD=VALUES with VALUES one of: a comma-separated list "
        "(loading.underpressure=10e3,30e3,50e3), a YAML list ([10e3, 30e3]), linspace(a, b, n) or "
        "range(start, stop, step)."
    )


def _load_yaml(text: str) -> Any:
    return YAML(typ="safe", pure=True).load(text)


def _number_arguments(text: str, function: str, arguments_text: str) -> list[float | int]:
    try:
        arguments = _load_yaml(f"[{arguments_text}]")
    except YAMLError:
        raise _syntax_error(text, f"the arguments of {function}() are not numbers.") from None
    if not isinstance(arguments, list) or not all(
        isinstance(argument, (int, float)) and not isinstance(argument, bool) for argument in arguments
    ):
        raise _syntax_error(text, f"the arguments of {function}() must be numbers.")
    if not all(math.isfinite(argument) for argument in arguments):
        raise _syntax_error(text, f"the arguments of {function}() must be finite numbers.")
    return arguments


def _linspace(text: str, arguments: list[float | int]) -> list[float]:
    if len(arguments) != 3:
        raise _syntax_error(text, f"linspace(a, b, n) takes 3 arguments, not {len(arguments)}.")
    start, stop, count = arguments
    if not isinstance(count, int) or count < 1:
        raise _syntax_error(text, f"the n of linspace(a, b, n) must be a whole number of at least 1, not {count}.")
    return [float(value) for value in np.linspace(start, stop, count)]


def _range(text: str, arguments: list[float | int]) -> list[float | int]:
    if not 2 <= len(arguments) <= 3:
        raise _syntax_error(text, f"range(start, stop[, step]) takes 2 or 3 arguments, not {len(arguments)}.")
    start, stop = arguments[0], arguments[1]
    step = arguments[2] if len(arguments) == 3 else 1
    if step == 0:
        raise _syntax_error(text, "the step of range() must not be 0.")
    if all(isinstance(argument, int) for argument in (start, stop, step)):
        values: list[float | int] = list(range(start, stop, step))
    else:
        count = math.ceil((stop - start) / step - _RANGE_STOP_TOLERANCE)
        # start + k step rather than a running sum: no rounding drift along the axis.
        values = [float(start + index * step) for index in range(max(count, 0))]
    if not values:
        raise _syntax_error(text, f"range({', '.join(map(str, arguments))}) holds no values (stop is excluded).")
    return values


def parse_values(text: str, values_text: str) -> list[Any]:
    """The values of one item's ``VALUES`` part; ``text`` (the whole item) labels errors."""
    generator = _GENERATOR_PATTERN.match(values_text)
    if generator:
        function, arguments_text = generator.groups()
        if function not in _GENERATORS:
            raise _syntax_error(text, f"'{function}()' is not a value generator; use linspace() or range().")
        arguments = _number_arguments(text, function, arguments_text)
        return _linspace(text, arguments) if function == "linspace" else _range(text, arguments)
    stripped = values_text.strip()
    flow_list = stripped if stripped.startswith("[") and stripped.endswith("]") else f"[{values_text}]"
    try:
        values = _load_yaml(flow_list)
    except YAMLError as error:
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise _syntax_error(text, f"the values are not valid YAML ({problem}; two commas in a row?).") from None
    if not values or stripped.rstrip("]").rstrip().endswith(","):
        raise _syntax_error(text, "a value is missing (an empty list, or a comma at the end).")
    return list(values)


def parse_axis_item(text: str) -> AxisItem:
    """Parse one ``FIELD=VALUES`` command line item (see the module docstring for the forms of VALUES).

    Only the syntax is checked here; whether the field exists and takes these values is checked when the
    runs are built from the study (:func:`vppsim.sweep.plan.plan_sweep`). Raises :class:`AxisSyntaxError`.
    """
    field, separator, values_text = text.partition("=")
    field = field.strip()
    if not separator or not field:
        raise _syntax_error(text, "there is no '=' between the field and its values.")
    if not values_text.strip():
        raise _syntax_error(text, "there are no values after the '='.")
    return AxisItem(field, tuple(parse_values(text, values_text)), text)

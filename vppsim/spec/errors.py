"""Errors and warnings of the study spec.

A :class:`SpecProblem` is one broken rule at one field; a :class:`SpecError` carries one or more of them and a
message with one paragraph per problem. Problems found while validating a file name ``file:line:column``
(or the command line override that set the value); problems found on a model built in code name only the
dotted field path.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from vppsim.errors import UserError, UserWarningMessage

PathSegment = str | int
FieldPath = tuple[PathSegment, ...]


class _Absent:
    """Marker for 'no value' (a missing field), distinct from a YAML null."""

    def __repr__(self) -> str:
        return "<absent>"


ABSENT: Any = _Absent()


@dataclasses.dataclass(frozen=True)
class SpecProblem:
    """One broken rule.

    ``path``: where in the spec (section, field, list index ...); ``value``: the offending value (``ABSENT``
    for a missing field); ``rule``: the rule broken, as a sentence; ``hint``: what to do about it;
    ``related``: other fields the rule involves, shown with their own locations; ``at_key``: point at the
    key rather than the value (unknown and missing keys).
    """

    path: FieldPath
    value: Any
    rule: str
    hint: str
    related: tuple[FieldPath, ...] = ()
    at_key: bool = False


def dotted(path: FieldPath) -> str:
    """``('sweep', 'axes', 0, 'field')`` → ``'sweep.axes.0.field'``; the empty path is ``'<top level>'``."""
    return ".".join(str(segment) for segment in path) if path else "<top level>"


class SpecError(UserError):
    """A study spec that cannot be used; ``problems`` lists what is wrong (empty for file-level errors)."""

    def __init__(self, message: str, problems: tuple[SpecProblem, ...] = ()) -> None:
        super().__init__(message)
        self.problems = tuple(problems)


class SpecWarning(UserWarningMessage):
    """A spec that is usable but questionable (e.g. Eq 1 violated with the Eq 6 treatment on)."""

    def __init__(self, message: str, problem: SpecProblem | None = None) -> None:
        super().__init__(message)
        self.problem = problem

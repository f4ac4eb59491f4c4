"""Turn validation failures into :class:`SpecProblem` s and problems into one-paragraph messages.

A message paragraph reads ``<where>: <field path> = <value>: <rule broken>. <what to do>.``, where ``<where>``
is ``file:line:column`` or ``command line override #i 'text'`` when a source is known.
"""

from __future__ import annotations

import json
import types
import typing
from typing import Any, Protocol

from pydantic import BaseModel, ValidationError
from pydantic_core import PydanticUndefined

from vppsim.spec.errors import ABSENT, FieldPath, SpecProblem, dotted
from vppsim.spec.paths import PathError, ResolvedPath, resolve, section_model, unknown_key_hint

_VALUE_TEXT_LIMIT = 80


class Location(Protocol):
    """Where a value came from: ``where`` is printable, ``written`` is False for defaults (not in the source)."""

    where: str
    written: bool


class ProblemSource(Protocol):
    """Anything that can say where a field path is (a loaded file with its overrides)."""

    def locate(self, path: FieldPath, at_key: bool = False) -> Location: ...


def render_value(value: Any) -> str:
    """A short YAML-like rendering of a value for messages (strings quoted, None as null)."""
    if value is None:
        text = "null"
    elif isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = repr(value)
    elif isinstance(value, int | float):
        text = repr(value)
    else:
        text = json.dumps(value, default=str, separators=(", ", ": "))
    if len(text) > _VALUE_TEXT_LIMIT:
        text = text[: _VALUE_TEXT_LIMIT - 3] + "..."
    return text


def _sentence(text: str) -> str:
    text = text.strip()
    return text if text.endswith((".", "?", "!")) else text + "."


def format_problem(problem: SpecProblem, source: ProblemSource | None = None) -> str:
    """One paragraph for one problem; with ``source`` it starts with the location of the field."""
    location = source.locate(problem.path, problem.at_key) if source is not None else None
    head = f"{location.where}: " if location is not None else ""
    if problem.value is ABSENT:
        subject = f"{dotted(problem.path)} is missing"
    else:
        subject = f"{dotted(problem.path)} = {render_value(problem.value)}"
        if location is not None and not location.written:
            subject += " (the default; not written there)"
    text = f"{head}{subject}: {_sentence(problem.rule)} {_sentence(problem.hint)}"
    if problem.related and source is not None:
        related = []
        for path in problem.related:
            related_location = source.locate(path)
            place = f"at {related_location.where}" if related_location.written else "default, not written"
            related.append(f"{dotted(path)} ({place})")
        text += " Related fields: " + "; ".join(related) + "."
    elif problem.related:
        text += " Related fields: " + ", ".join(dotted(path) for path in problem.related) + "."
    return text


def format_problems(problems: typing.Iterable[SpecProblem], source: ProblemSource | None = None) -> str:
    """One paragraph per problem, separated by blank lines."""
    return "\n\n".join(format_problem(problem, source) for problem in problems)


def _data_path(location: tuple, data: Any, error_type: str) -> FieldPath:
    """The part of a pydantic error location that exists in the data (drops union member tags)."""
    if error_type in ("missing", "extra_forbidden"):
        return tuple(location)
    node, path = data, []
    for segment in location:
        if isinstance(node, dict) and segment in node:
            node = node[segment]
        elif isinstance(node, list) and isinstance(segment, int) and 0 <= segment < len(node):
            node = node[segment]
        else:
            break
        path.append(segment)
    return tuple(path)


def _expected_kind(annotation: Any) -> str:
    """'a number', 'a whole number' ... for the type at a field, used in 'Write ...' hints."""
    members = typing.get_args(annotation) if typing.get_origin(annotation) in (typing.Union, types.UnionType) else ()
    members = members or (annotation,)
    kinds = []
    for member in members:
        if member is type(None):
            kinds.append("null")
        elif member is bool:
            kinds.append("true or false")
        elif member is int:
            kinds.append("a whole number")
        elif member is float:
            kinds.append("a number in SI units")
        elif member is str:
            kinds.append("a text string")
        elif typing.get_origin(member) is list:
            kinds.append("a YAML list such as [1, 2]")
        elif typing.get_origin(member) is typing.Literal:
            kinds.append("one of " + ", ".join(repr(choice) for choice in typing.get_args(member)))
    return " or ".join(kinds) if kinds else "a valid value"


def _resolved(root: type[BaseModel], path: FieldPath) -> ResolvedPath | None:
    try:
        return resolve(root, path)
    except PathError:
        return None


def _field_note(resolved: ResolvedPath | None, path: FieldPath) -> str:
    """' geometry.envelope_radius: <description> Default: 0.01.' or '' when the field has neither."""
    if resolved is None or resolved.field is None:
        return ""
    parts = []
    if resolved.field.description:
        parts.append(_sentence(resolved.field.description))
    default = resolved.field.default
    if default is not PydanticUndefined and default is not None and not isinstance(default, BaseModel):
        parts.append(f"Default: {render_value(default)}.")
    return f" {dotted(path)}: {' '.join(parts)}" if parts else ""


_BOUND_WORDS = {
    "greater_than": ("gt", "greater than"),
    "greater_than_equal": ("ge", "at least"),
    "less_than": ("lt", "less than"),
    "less_than_equal": ("le", "at most"),
}

_TYPE_ERRORS = {
    "float_type", "float_parsing", "int_type", "int_parsing", "int_from_float", "bool_type", "bool_parsing",
    "string_type", "list_type", "none_required",
}


def _value_hint(details: list[dict], resolved: ResolvedPath | None, path: FieldPath) -> str:
    types = {detail["type"] for detail in details}
    first = details[0]
    if first["type"] in _BOUND_WORDS and len(details) == 1:
        key, words = _BOUND_WORDS[first["type"]]
        hint = f"Write a value {words} {first['ctx'][key]:g}."
    elif types & _TYPE_ERRORS:
        hint = f"Write {_expected_kind(resolved.annotation) if resolved else 'a valid value'}."
    elif "finite_number" in types:
        hint = "Write a finite number (not .inf or .nan)."
    elif "string_pattern_mismatch" in types:
        hint = "Use only letters, digits, '_', '.' and '-'."
    elif "too_short" in types:
        hint = "Give at least one value."
    elif "literal_error" in types:
        hint = "Write one of the listed values."
    else:
        hint = "Change the value."
    return hint + _field_note(resolved, path)


def _rule_from_messages(details: list[dict]) -> str:
    messages = []
    for detail in details:
        message = detail["msg"].removeprefix("Value error, ")
        message = message.replace("Input should be", "it should be", 1)
        if message not in messages:
            messages.append(message)
    return ", or ".join(messages)


def problems_from_validation_error(error: ValidationError, data: Any, root: type[BaseModel]) -> list[SpecProblem]:
    """One problem per offending field of a pydantic error on ``data`` validated against the model ``root``.

    Several errors at one field (the members of a union) merge into one problem.
    """
    grouped: dict[FieldPath, list[dict]] = {}
    for detail in error.errors(include_url=False):
        path = _data_path(tuple(detail["loc"]), data, detail["type"])
        grouped.setdefault(path, []).append(detail)
    problems = []
    for path, details in grouped.items():
        first = details[0]
        if first["type"] == "extra_forbidden":
            parent = _resolved(root, path[:-1])
            model = section_model(parent.annotation) if parent else None
            section = f"section '{dotted(path[:-1])}'" if path[:-1] else "the study's top level"
            hint = unknown_key_hint(str(path[-1]), model) if model else "Remove it."
            rule = f"'{path[-1]}' is not a field of {section}"
            problems.append(SpecProblem(path, first["input"], rule, hint, at_key=True))
        elif first["type"] == "missing":
            resolved = _resolved(root, path)
            rule = "this required field is missing"
            problems.append(SpecProblem(path, ABSENT, rule, "Add it." + _field_note(resolved, path), at_key=True))
        elif first["type"] in ("model_type", "dict_type", "model_attributes_type"):
            resolved = _resolved(root, path)
            model = section_model(resolved.annotation) if resolved else None
            keys = f" (valid keys: {', '.join(model.model_fields)})" if model else ""
            rule = f"{dotted(path)} is a section, so it must be a mapping of keys to values"
            hint = f"Write it as indented 'key: value' lines below '{path[-1]}:'{keys}"
            problems.append(SpecProblem(path, first["input"], rule, hint))
        else:
            resolved = _resolved(root, path)
            rule, hint = _rule_from_messages(details), _value_hint(details, resolved, path)
            problems.append(SpecProblem(path, first["input"], rule, hint))
    return problems

"""Dotted field paths over the spec models: resolve them, list valid keys, suggest the closest one.

A path is a tuple of segments: field names for model sections, integer indices for lists, free keys below a
``dict`` field (``backend.options.*``). Everything here works on the model classes, never on values.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from vppsim.spec.errors import FieldPath, dotted


class PathError(ValueError):
    """A path that names no field; ``reason`` is a sentence, ``hint`` says what to write instead."""

    def __init__(self, path: FieldPath, reason: str, hint: str) -> None:
        super().__init__(f"{dotted(path)}: {reason} {hint}")
        self.path = path
        self.reason = reason
        self.hint = hint


@dataclasses.dataclass(frozen=True)
class ResolvedPath:
    """A path that names something: its typed segments, the annotation there and the field (None for list items)."""

    path: FieldPath
    annotation: Any
    field: FieldInfo | None

    @property
    def is_section(self) -> bool:
        """True when the path names a whole section (a model), not a single value."""
        return section_model(self.annotation) is not None


def _union_members(annotation: Any) -> tuple[Any, ...]:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def section_model(annotation: Any) -> type[BaseModel] | None:
    """The model class an annotation holds (``SweepSpec | None`` → ``SweepSpec``), or None for plain values."""
    for member in _union_members(annotation):
        if isinstance(member, type) and issubclass(member, BaseModel):
            return member
    return None


def _list_item(annotation: Any) -> Any | None:
    for member in _union_members(annotation):
        if typing.get_origin(member) is list:
            arguments = typing.get_args(member)
            return arguments[0] if arguments else Any
    return None


def _is_free_mapping(annotation: Any) -> bool:
    return any(typing.get_origin(member) is dict or member is dict for member in _union_members(annotation))


def closest_key(key: str, valid_keys: typing.Iterable[str]) -> str | None:
    """The valid key most like ``key`` (difflib), or None when nothing is close."""
    matches = difflib.get_close_matches(str(key), list(valid_keys), n=1, cutoff=0.6)
    return matches[0] if matches else None


def unknown_key_hint(key: str, model: type[BaseModel]) -> str:
    """What to tell someone who wrote ``key`` in a section of type ``model``."""
    valid = list(model.model_fields)
    suggestion = closest_key(key, valid)
    listing = ", ".join(valid)
    if suggestion:
        return f"Did you mean '{suggestion}'? Rename or remove it (valid keys here: {listing})."
    return f"Remove it, or use one of the valid keys here: {listing}."


def resolve(root: type[BaseModel], segments: typing.Sequence[str | int]) -> ResolvedPath:
    """Follow ``segments`` from the model ``root``; integer-like segments index lists.

    Raises :class:`PathError` at the first segment that names nothing, suggesting the closest valid key.
    """
    annotation: Any = root
    field: FieldInfo | None = None
    typed: list[str | int] = []
    for segment in segments:
        model = section_model(annotation)
        item = _list_item(annotation)
        if model is not None:
            name = str(segment)
            if name not in model.model_fields:
                raise PathError(
                    (*typed, name),
                    f"'{name}' is not a field of {dotted(tuple(typed)) if typed else 'the study'}.",
                    unknown_key_hint(name, model),
                )
            field = model.model_fields[name]
            annotation = field.annotation
            typed.append(name)
        elif item is not None:
            try:
                index = int(segment)
            except ValueError:
                raise PathError(
                    (*typed, segment),
                    f"{dotted(tuple(typed))} is a list, so the next segment must be an index.",
                    f"Write a number, e.g. {dotted((*typed, 0))}.",
                ) from None
            if index < 0:
                raise PathError((*typed, index), "list indices start at 0.", "Use a non-negative index.")
            annotation = item
            field = None
            typed.append(index)
        elif _is_free_mapping(annotation) or annotation is Any:
            annotation = Any
            field = None
            typed.append(str(segment))
        else:
            raise PathError(
                (*typed, segment),
                f"{dotted(tuple(typed))} is a single value and has no field '{segment}'.",
                f"Stop the path at {dotted(tuple(typed))}.",
            )
    return ResolvedPath(tuple(typed), annotation, field)


def describe_field(root: type[BaseModel], path: FieldPath) -> str:
    """The description of the field at ``path`` ('' when it has none or the path names nothing)."""
    try:
        resolved = resolve(root, path)
    except PathError:
        return ""
    if resolved.field is None or not resolved.field.description:
        return ""
    return resolved.field.description

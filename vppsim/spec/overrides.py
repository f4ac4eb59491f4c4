"""Command line overrides: ``key.path=value`` items applied on top of a study file.

Values are parsed as YAML, so ``1e5``, ``true``, ``null``, ``[1, 2]`` and ``fill`` mean what they mean in a
study file. Paths are checked against the models before anything is set, so a typo is reported with the
closest valid key.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap
from ruamel.yaml.error import YAMLError

from vppsim.spec.errors import SpecError, dotted
from vppsim.spec.paths import PathError, resolve
from vppsim.spec.source import Override, RawStudy
from vppsim.spec.study import StudySpec


def _override_error(label: str, message: str) -> SpecError:
    return SpecError(f"{label}: {message}")


def parse_override(number: int, text: str) -> tuple[Override, Any]:
    """Split override ``text`` (the ``number``-th, from 1) into its checked path and its YAML-parsed value."""
    label = f"command line override #{number} '{text}'"
    key, separator, value_text = text.partition("=")
    key = key.strip()
    if not separator or not key:
        raise _override_error(
            label,
            "an override must look like key.path=value (e.g. loading.underpressure=0.03e6). Add the '=' and "
            "the dotted field path.",
        )
    segments = key.split(".")
    if any(not segment for segment in segments):
        raise _override_error(
            label, f"'{key}' has an empty segment. Write the path as section.field, e.g. granules.radius."
        )
    try:
        resolved = resolve(StudySpec, segments)
    except PathError as error:
        raise _override_error(label, f"{dotted(error.path)}: {error.reason} {error.hint}") from None
    try:
        value = YAML(typ="safe", pure=True).load(value_text)
    except YAMLError as error:
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise _override_error(
            label,
            f"{key}: the value '{value_text}' is not valid YAML ({problem}). Quote it or fix the brackets, "
            "e.g. key=[1, 2] or key='text'.",
        ) from None
    return Override(number, text, resolved.path), value


def _set_value(data: CommentedMap, override: Override, value: Any) -> None:
    """Set ``value`` at the override's path, creating missing sections; list items must already exist."""
    node: Any = data
    path = override.path
    for depth, segment in enumerate(path):
        last = depth == len(path) - 1
        if isinstance(segment, int):
            if not isinstance(node, list) or segment >= len(node):
                length = len(node) if isinstance(node, list) else 0
                raise _override_error(
                    override.label,
                    f"{dotted(path[:depth])} has {length} item(s) in the study, so item {segment} does not exist. "
                    f"Use an existing index, or set the whole list ({dotted(path[:depth])}=[...]).",
                )
        elif not isinstance(node, Mapping):
            raise _override_error(
                override.label,
                f"{dotted(path[:depth])} is not a mapping in the study, so it has no '{segment}'. Fix the file, or "
                f"set {dotted(path[:depth])} as a whole.",
            )
        if last:
            node[segment] = value
        elif isinstance(segment, str) and node.get(segment) is None and not isinstance(path[depth + 1], int):
            node[segment] = CommentedMap()
            node = node[segment]
        else:
            node = node[segment] if isinstance(segment, int) else node.get(segment)


def apply_overrides(raw_mapping: RawStudy | Mapping, overrides: Sequence[str]) -> RawStudy:
    """The study with ``overrides`` (``"key.path=value"`` items, applied in order) set on a copy of it.

    ``raw_mapping`` is a :class:`RawStudy` (from :func:`vppsim.spec.load.load_raw`) or a plain mapping. The
    result remembers each override so that a problem with an overridden value names the override. Raises
    :class:`SpecError` for a malformed item, an unknown path (with the closest valid key) or a bad value.
    """
    if isinstance(raw_mapping, RawStudy):
        raw = RawStudy(copy.deepcopy(raw_mapping.data), raw_mapping.file, raw_mapping.overrides)
    else:
        data = copy.deepcopy(raw_mapping)
        raw = RawStudy(data if isinstance(data, CommentedMap) else CommentedMap(data), "<mapping>")
    applied = list(raw.overrides)
    for number, text in enumerate(overrides, start=len(applied) + 1):
        override, value = parse_override(number, text)
        _set_value(raw.data, override, value)
        applied.append(override)
    raw.overrides = tuple(applied)
    return raw

"""A study as read from YAML, before validation: the round-trip mapping plus where each value came from.

ruamel.yaml's round-trip loader keeps the line and column of every key and value (0-based; shown 1-based).
Command line overrides are recorded with the path they set, so a problem at or below that path names the
override instead of a file position.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq
from ruamel.yaml.error import MarkedYAMLError, YAMLError

from vppsim.spec.errors import FieldPath, SpecError

_SYNTAX_HINT = (
    "Fix the YAML at that position: check the indentation (spaces, not tabs), the ': ' after each key, "
    "and that quotes and brackets are closed."
)


@dataclasses.dataclass(frozen=True)
class Override:
    """One ``key.path=value`` item from the command line; ``number`` counts from 1."""

    number: int
    text: str
    path: FieldPath

    @property
    def label(self) -> str:
        return f"command line override #{self.number} '{self.text}'"


@dataclasses.dataclass(frozen=True)
class SourceLocation:
    """A printable location; ``written`` is False when the field is not in the source (a default)."""

    where: str
    written: bool


@dataclasses.dataclass
class RawStudy:
    """A parsed but unvalidated study: ``data`` (the YAML top-level mapping), its ``file`` label, the overrides."""

    data: CommentedMap
    file: str
    overrides: tuple[Override, ...] = ()

    def _file_position(self, line: int, column: int) -> str:
        return f"{self.file}:{line + 1}:{column + 1}"

    def locate(self, path: FieldPath, at_key: bool = False) -> SourceLocation:
        """Where the value at ``path`` came from; ``at_key`` points at its key rather than its value.

        The latest override at or above ``path`` wins; otherwise the deepest part of ``path`` present in the
        file is used (``written`` False when the full path is not there).
        """
        for override in reversed(self.overrides):
            if path[: len(override.path)] == override.path:
                return SourceLocation(override.label, True)
        node: Any = self.data
        position = (0, 0)
        for depth, segment in enumerate(path):
            last = depth == len(path) - 1
            try:
                if isinstance(node, CommentedMap) and segment in node:
                    child = node[segment]
                    point_at_key = at_key or not last or isinstance(child, CommentedMap | CommentedSeq)
                    position = node.lc.key(segment) if point_at_key else node.lc.value(segment)
                elif isinstance(node, CommentedSeq) and isinstance(segment, int) and 0 <= segment < len(node):
                    child = node[segment]
                    position = node.lc.item(segment)
                else:
                    return SourceLocation(self._file_position(*position), False)
            except (KeyError, TypeError, AttributeError):
                # Nodes inserted by overrides carry no positions; the enclosing one is the best we know.
                return SourceLocation(self._file_position(*position), False)
            node = child
        return SourceLocation(self._file_position(*position), True)


def to_plain(node: Any) -> Any:
    """A deep copy of YAML-loaded data as plain dict / list / float / int / str / bool / None."""
    if isinstance(node, dict):
        return {key: to_plain(value) for key, value in node.items()}
    if isinstance(node, list):
        return [to_plain(item) for item in node]
    if isinstance(node, bool) or node is None:
        return node
    if isinstance(node, float):
        return float(node)
    if isinstance(node, int):
        return int(node)
    if isinstance(node, str):
        return str(node)
    return node


def parse_study_text(text: str, file: str = "<string>") -> RawStudy:
    """Parse YAML text into a :class:`RawStudy`; raises :class:`SpecError` for broken YAML or a non-mapping."""
    yaml = YAML(typ="rt")
    try:
        data = yaml.load(text)
    except MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        where = f"{file}:{mark.line + 1}:{mark.column + 1}" if mark else file
        context = f" ({error.context})" if error.context else ""
        problem = error.problem or "malformed YAML"
        raise SpecError(f"{where}: {file} is not valid YAML: {problem}{context}. {_SYNTAX_HINT}") from None
    except YAMLError as error:
        raise SpecError(f"{file}:1:1: {file} is not valid YAML: {error}. {_SYNTAX_HINT}") from None
    if not isinstance(data, CommentedMap):
        found = "empty" if data is None else "a list" if isinstance(data, list) else f"the single value {data!r}"
        raise SpecError(
            f"{file}:1:1: <top level> is {found}: a study file must be a mapping of sections "
            "(name, geometry, foil, granules, loading, excitation, stages, numerics, output, backend, sweep). "
            "Start from studies/quick.yaml, or write at least 'name: my_study'."
        )
    return RawStudy(data, file)


def load_raw(path: str | Path) -> RawStudy:
    """Read and parse a study file; raises :class:`SpecError` when it is missing, unreadable or not YAML."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(
            f"{file}: study file not found (looked for {file.resolve()}). Check the path; the shipped "
            "studies are in studies/, e.g. studies/quick.yaml."
        ) from None
    except IsADirectoryError:
        raise SpecError(f"{file}: is a directory, not a study file. Name a .yaml file inside it.") from None
    except UnicodeDecodeError as error:
        raise SpecError(
            f"{file}: byte {error.start} is not UTF-8 text: a study file must be UTF-8 YAML. Re-save it as UTF-8."
        ) from None
    except OSError as error:
        raise SpecError(f"{file}: cannot read the study file ({error.strerror}). Check its permissions.") from None
    return parse_study_text(text, str(file))

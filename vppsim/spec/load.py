"""Load, validate, dump and hash study specs: the public entry points of ``vppsim.spec``.

``load_spec(path, overrides)`` is what the rest of vppsim calls. Every problem raises :class:`SpecError`
with one paragraph per problem naming ``file:line:column`` (or the override), the dotted field path, the
offending value, the rule broken and what to do.
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from ruamel.yaml import YAML
from ruamel.yaml.representer import RoundTripRepresenter

from vppsim.spec.errors import SpecError, SpecWarning
from vppsim.spec.messages import format_problems, problems_from_validation_error
from vppsim.spec.overrides import apply_overrides
from vppsim.spec.source import RawStudy, load_raw, parse_study_text, to_plain
from vppsim.spec.study import StudySpec

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

SPEC_HASH_LENGTH = 16
"""Hex characters kept of the sha256 in :func:`spec_hash`."""


def validate_raw(raw: RawStudy) -> StudySpec:
    """Validate a parsed study (with its overrides) into a :class:`StudySpec`.

    Validation is strict (a quoted "0.01" is not a number, true is not 1). Spec warnings are re-issued with
    the location of their field. Raises :class:`SpecError` listing every field problem, or, when the fields
    are fine, every broken cross-field rule.
    """
    data = to_plain(raw.data)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SpecWarning)
        try:
            spec = StudySpec.model_validate(data, strict=True)
        except ValidationError as error:
            problems = problems_from_validation_error(error, data, StudySpec)
            raise SpecError(format_problems(problems, raw), tuple(problems)) from None
        except SpecError as error:
            raise SpecError(format_problems(error.problems, raw), error.problems) from None
    for caught_warning in caught:
        message = caught_warning.message
        if isinstance(message, SpecWarning) and message.problem is not None:
            located = SpecWarning(format_problems([message.problem], raw), message.problem)
            warnings.warn(located, stacklevel=3)
        else:
            warnings.warn_explicit(message, caught_warning.category, caught_warning.filename, caught_warning.lineno)
    return spec


def load_spec(path: str | Path, overrides: Sequence[str] = ()) -> StudySpec:
    """The validated effective study: the YAML file at ``path`` with ``overrides`` ("key.path=value") applied."""
    return validate_raw(apply_overrides(load_raw(path), overrides))


def load_spec_text(text: str, overrides: Sequence[str] = (), file: str = "<string>") -> StudySpec:
    """Like :func:`load_spec` for YAML ``text``; ``file`` labels it in messages."""
    return validate_raw(apply_overrides(parse_study_text(text, file), overrides))


class _SpecRepresenter(RoundTripRepresenter):
    """ruamel's round-trip representer, but strings holding Unicode line breaks are written double-quoted.

    ruamel would single-quote NEL (U+0085), which a YAML reader then folds like a newline; double quotes
    escape it, so such strings survive the round trip.
    """

    def represent_str(self, data: str):
        if any(character in data for character in "\x85\u2028\u2029"):
            return self.represent_scalar("tag:yaml.org,2002:str", data, style='"')
        return super().represent_str(data)


_SpecRepresenter.add_representer(str, _SpecRepresenter.represent_str)


def dump_spec(spec: StudySpec) -> str:
    """The full effective spec as YAML text (every field, defaults included); loads back to an equal spec."""
    yaml = YAML(typ="rt")
    yaml.Representer = _SpecRepresenter
    yaml.default_flow_style = False
    yaml.width = 4096
    stream = io.StringIO()
    yaml.dump(spec.model_dump(mode="json"), stream)
    return stream.getvalue()


def canonical_json(spec: StudySpec) -> str:
    """The spec as canonical JSON: sorted keys, no whitespace, ASCII only, floats in shortest repr."""
    return json.dumps(spec.model_dump(mode="json"), sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def spec_hash(spec: StudySpec) -> str:
    """First 16 hex characters of the sha256 of :func:`canonical_json`; equal specs hash equal."""
    return hashlib.sha256(canonical_json(spec).encode("ascii")).hexdigest()[:SPEC_HASH_LENGTH]


def json_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of a study file, for editors and yaml-language-server."""
    schema = StudySpec.model_json_schema(mode="validation")
    body = {key: value for key, value in schema.items() if key != "title"}
    return {"$schema": JSON_SCHEMA_DIALECT, "title": "vppsim study", **body}


def json_schema_text() -> str:
    """:func:`json_schema` as the text of ``studies/vppsim.schema.json`` (indented, trailing newline)."""
    return json.dumps(json_schema(), indent=2, sort_keys=False) + "\n"


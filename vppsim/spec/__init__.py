"""vppsim.spec — the study spec: pydantic models, YAML loading with located errors, overrides, hashing.

Imports nothing of ours outside ``vppsim.spec`` except the leaf ``vppsim.errors``, and no numpy.
"""

from vppsim.spec.errors import SpecError, SpecProblem, SpecWarning
from vppsim.spec.load import dump_spec, json_schema, load_spec, load_spec_text, spec_hash, validate_raw
from vppsim.spec.overrides import apply_overrides
from vppsim.spec.source import RawStudy, load_raw
from vppsim.spec.study import StudySpec
from vppsim.spec.summary import summarize_spec

__all__ = [
    "RawStudy",
    "SpecError",
    "SpecProblem",
    "SpecWarning",
    "StudySpec",
    "apply_overrides",
    "dump_spec",
    "json_schema",
    "load_raw",
    "load_spec",
    "load_spec_text",
    "spec_hash",
    "summarize_spec",
    "validate_raw",
]

"""Typed backend options, the backend name, and the physical-range rules of a study.

The option models live in vppsim.engine.options; the study checks backend.options against the model of
backend.name when it is loaded, and get_backend checks them again for options built in code.
"""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
import warnings

import pytest

from vppsim.engine.options import BACKEND_OPTIONS, NumbaOptions, YadeOptions
from vppsim.engine.registry import BACKENDS, BackendOptionsError, get_backend
from vppsim.spec.errors import SpecError, SpecWarning
from vppsim.spec.load import load_spec_text

QUICK_GEOMETRY = (
    "geometry:\n"
    "  envelope_radius: 0.006\n"
    "  envelope_height: 0.02\n"
    "  foil_sphere_radius: 0.0004\n"
    "  foil_thickness: 0.0008\n"
)


def _refusal(text: str, overrides: list[str] = ()) -> SpecError | None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SpecWarning)
            load_spec_text(text, overrides, file="study.yaml")
    except SpecError as error:
        return error
    return None


def _paths(text: str, overrides: list[str] = ()) -> list[tuple]:
    error = _refusal(text, overrides)
    return [] if error is None else [problem.path for problem in error.problems]


# --- the option models and the registry ---------------------------------------------------------------------


def test_every_backend_has_an_options_model():
    assert list(BACKEND_OPTIONS) == list(BACKENDS)


def test_documented_defaults_are_the_backends_own():
    from vppsim.engine.numba.backend import NumbaBackend
    from vppsim.engine.numba.simulation import PARALLEL_THRESHOLD
    from vppsim.engine.yade.backend import YadeBackend

    assert NumbaOptions().parallel_threshold == PARALLEL_THRESHOLD
    numba_constructor = inspect.signature(NumbaBackend.__init__).parameters
    assert set(NumbaOptions.model_fields) == set(numba_constructor) - {"self"}
    assert numba_constructor["parallel_threshold"].default == PARALLEL_THRESHOLD
    constructor = inspect.signature(YadeBackend.__init__).parameters
    assert set(YadeOptions.model_fields) == set(constructor) - {"self"}
    for name, field in YadeOptions.model_fields.items():
        assert field.default == constructor[name].default, name
        assert field.description, name


def test_get_backend_passes_only_the_options_written():
    yade = get_backend("yade", {"threads": 2, "timeout": 30}, require_available=False)
    numba = get_backend("numba", {})
    tuned = get_backend("numba", {"parallel_threshold": 10})

    assert (yade.threads, yade.timeout, yade.executable, yade.keep_workdir) == (2, 30.0, "yade", None)
    assert numba.parallel_threshold == NumbaOptions().parallel_threshold
    assert tuned.parallel_threshold == 10


@pytest.mark.parametrize(
    ("name", "options", "mentions"),
    [
        ("yade", {"thread": 2}, ["backend.options.thread = 2", "not an option of backend 'yade'", "'threads'"]),
        ("yade", {"timeout": 0}, ["backend.options.timeout = 0", "greater than 0"]),
        ("yade", {"executable": None}, ["backend.options.executable = null", "valid string"]),
        ("numba", {"parallel_threshold": "8"}, ["backend.options.parallel_threshold = '8'", "valid integer"]),
        ("numba", {"parallel_threshold": 2.0}, ["backend.options.parallel_threshold = 2.0", "valid integer"]),
    ],
)
def test_get_backend_refuses_bad_options_as_a_user_error_not_a_type_error(name, options, mentions):
    with pytest.raises(BackendOptionsError) as caught:
        get_backend(name, options, require_available=False)

    for text in mentions:
        assert text in str(caught.value), str(caught.value)


def test_option_models_import_nothing_heavy():
    code = (
        "import sys, vppsim.engine.options;"
        "print(sorted(m for m in sys.modules if m in ('numpy', 'numba') or m.startswith('vppsim')))"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)

    assert json.loads(completed.stdout.replace("'", '"')) == ["vppsim", "vppsim.engine", "vppsim.engine.options"]


def test_loading_a_study_with_backend_options_imports_no_engine():
    code = (
        "import sys; from vppsim.spec.load import load_spec_text;"
        "load_spec_text('backend: {name: yade, options: {threads: 2}}');"
        "print(sorted(m for m in sys.modules if m in ('numpy', 'numba') or m.startswith('vppsim.engine')))"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)

    assert json.loads(completed.stdout.replace("'", '"')) == ["vppsim.engine", "vppsim.engine.options"]


# --- backend.name and backend.options in a study file ---------------------------------------------------------


def test_unknown_backend_is_refused_at_its_line():
    error = _refusal("name: s\nbackend:\n  name: Numba\n")

    assert error is not None and [problem.path for problem in error.problems] == [("backend", "name")]
    assert str(error).startswith("study.yaml:3:9: backend.name = 'Numba': there is no backend 'Numba'")
    assert "Did you mean 'numba'?" in str(error)


def test_options_are_checked_against_the_named_backend():
    assert _paths("backend:\n  name: yade\n  options: {threads: 0, timeout: 1.5, executable: /opt/yade}\n") == []
    assert _paths("backend:\n  name: numba\n  options: {threads: 0}\n") == [("backend", "options", "threads")]
    assert _paths("backend:\n  name: yade\n  options: {parallel_threshold: 5}\n") == [
        ("backend", "options", "parallel_threshold")
    ]


def test_every_bad_option_is_reported_with_its_line():
    error = _refusal("backend:\n  name: yade\n  options:\n    threads: -1\n    keep_workdir: 3\n    colour: red\n")

    assert error is not None
    assert sorted(problem.path[-1] for problem in error.problems) == ["colour", "keep_workdir", "threads"]
    message = str(error)
    assert "study.yaml:4:14: backend.options.threads = -1" in message
    assert "study.yaml:5:19: backend.options.keep_workdir = 3" in message
    assert "study.yaml:6:5: backend.options.colour = 'red'" in message


def test_an_unknown_backend_is_not_also_blamed_for_its_options():
    assert _paths("backend:\n  name: gpu\n  options: {block: 64}\n") == [("backend", "name")]


def test_a_sweep_over_a_backend_option_checks_each_value():
    text = "sweep:\n  axes:\n    - {field: backend.options.parallel_threshold, values: [100, 0]}\n"

    assert _paths(text) == [("sweep", "axes", 0, "values", 1)]


# --- physically impossible requests -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("envelope", "accepted", "refused"),
    [
        # Foil: rings 2..24 at 2 j r_kf, 1 fixed, 3 driven: free height 2 r_kf (25 - 3 - 1 - 1) = 16 mm.
        ("foil", 0.0079, 0.0081),
        # Rigid: plates at 3 r_kf and 2 (n_kfh - 1) r_kf + r_kf, 2 r_kf (25 - 2) = 18.4 mm apart.
        ("rigid", 0.0091, 0.0093),
    ],
)
def test_amplitude_must_be_below_half_the_free_height(envelope, accepted, refused):
    text = QUICK_GEOMETRY + f"  envelope: {envelope}\nexcitation:\n  amplitude: {{amplitude}}\n"

    assert _paths(text.format(amplitude=accepted)) == []
    assert _paths(text.format(amplitude=refused)) == [("excitation", "amplitude")]


def test_more_held_rows_leave_less_height_to_drive():
    # 12 driven + 8 fixed rows: free height 2 r_kf (25 - 20 - 1) = 3.2 mm, so 2 mm is too much.
    text = QUICK_GEOMETRY + "excitation:\n  amplitude: 0.002\n  driven_rows: 12\n  fixed_rows: 8\n"

    error = _refusal(text)

    assert error is not None and [problem.path for problem in error.problems] == [("excitation", "amplitude")]
    assert "0.0032 m" in str(error) and "below 0.0016 m" in str(error)
    assert _paths(text, ["excitation.driven_rows=3", "excitation.fixed_rows=1"]) == []


def test_table_1_amplitude_and_heights_are_accepted():
    assert _paths("name: table1\n") == []
    assert _paths("excitation:\n  amplitude: 0.02\n") == []  # free height 47.5 mm
    assert _paths("excitation:\n  amplitude: 0.024\n") == [("excitation", "amplitude")]


@pytest.mark.parametrize("section", ["granules", "foil"])
def test_hertz_mindlin_needs_a_true_poisson_ratio(section):
    hertz = "granules:\n  contact_law: hertz-mindlin\n"

    assert _paths(hertz, [f"{section}.poisson_ratio=0.5"]) == []
    assert _paths(hertz, [f"{section}.poisson_ratio=0.51"]) == [(section, "poisson_ratio")]
    # The linear law reads the same field as Yade's k_s/k_n ratio, which may reach 1.
    assert _paths("name: linear\n", [f"{section}.poisson_ratio=1.0"]) == []


def test_a_rigid_envelope_has_no_foil_spheres_for_hertz_mindlin():
    text = "geometry:\n  envelope: rigid\ngranules:\n  contact_law: hertz-mindlin\nfoil:\n  poisson_ratio: 0.9\n"

    assert _paths(text) == []
    assert _paths(text, ["geometry.envelope=foil"]) == [("foil", "poisson_ratio")]


@pytest.mark.parametrize(
    ("override", "path"),
    [
        ("granules.poisson_ratio=0", ("granules", "poisson_ratio")),
        ("foil.poisson_ratio=1.01", ("foil", "poisson_ratio")),
        ("granules.friction_angle=-0.1", ("granules", "friction_angle")),
        ("foil.friction_angle=1.5708", ("foil", "friction_angle")),
        ("granules.young_modulus=0", ("granules", "young_modulus")),
        ("foil.young_modulus=-1e6", ("foil", "young_modulus")),
        ("granules.density=0", ("granules", "density")),
        ("foil.density=-920", ("foil", "density")),
    ],
)
def test_material_parameters_outside_every_law_are_refused_by_their_fields(override, path):
    error = _refusal("name: s\n", [override])

    assert error is not None and [problem.path for problem in error.problems] == [path]
    assert str(error).startswith(f"command line override #1 '{override}'")

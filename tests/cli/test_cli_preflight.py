"""`vppsim validate` refuses what `vppsim run` refuses before starting, with the same message and exit code 2.

Every study here is refused before anything runs; the run command still gets numerics.threads=1 and a fresh
results root, which must stay absent.
"""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from vppsim.cli import USER_ERROR_EXIT_CODE, app
from vppsim.engine.yade.backend import YadeBackend

QUICK_GEOMETRY = (
    "geometry:\n"
    "  envelope_radius: 0.006\n"
    "  envelope_height: 0.02\n"
    "  foil_sphere_radius: 0.0004\n"
    "  foil_thickness: 0.0008\n"
    "granules:\n"
    "  count: 20\n"
)

#: (id, study text, overrides, texts the message must hold: the located field and the reason)
REFUSED_AT_LOAD = [
    (
        "unknown_option",
        QUICK_GEOMETRY + "backend:\n  name: numba\n  options:\n    parallel_treshold: 100\n",
        [],
        ["study.yaml:11:5: backend.options.parallel_treshold = 100", "not an option of backend 'numba'",
         "Did you mean 'parallel_threshold'?"],
    ),
    (
        "wrongly_typed_option",
        QUICK_GEOMETRY + "backend:\n  name: yade\n  options:\n    threads: two\n",
        [],
        ["study.yaml:11:14: backend.options.threads = 'two'", "valid integer", "Write a whole number or null"],
    ),
    (
        "wrongly_typed_option_override",
        QUICK_GEOMETRY,
        ["backend.options.parallel_threshold=0"],
        ["command line override #2 'backend.options.parallel_threshold=0': backend.options.parallel_threshold = 0",
         "at least 1"],
    ),
    (
        "unknown_backend",
        QUICK_GEOMETRY + "backend:\n  name: lammps\n",
        [],
        ["study.yaml:9:9: backend.name = 'lammps'", "no backend 'lammps'", "'numba', 'yade'"],
    ),
    (
        "impossible_amplitude",
        QUICK_GEOMETRY + "excitation:\n  amplitude: 0.009\n",
        [],
        ["study.yaml:9:14: excitation.amplitude = 0.009", "free height", "below 0.008 m"],
    ),
]


def _invoke_both(tmp_path, monkeypatch, study: str, overrides: list[str]):
    """(validate result, run result) of ``study`` with ``overrides``; run writes under tmp_path/results."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "study.yaml").write_text(study, encoding="utf-8")
    runner = CliRunner()
    validated = runner.invoke(app, ["validate", "study.yaml", "numerics.threads=1", *overrides])
    ran = runner.invoke(
        app, ["run", "study.yaml", "--out", "results", "--no-progress", "numerics.threads=1", *overrides]
    )
    return validated, ran


def _assert_same_refusal(validated, ran, tmp_path) -> str:
    assert validated.exit_code == USER_ERROR_EXIT_CODE, validated.output
    assert ran.exit_code == USER_ERROR_EXIT_CODE, ran.output
    assert validated.stderr.startswith("error: "), validated.stderr
    assert "Traceback" not in validated.stderr + ran.stderr
    assert validated.stderr == ran.stderr
    assert validated.stdout == ran.stdout == ""
    assert not (tmp_path / "results").exists()
    return validated.stderr


@pytest.mark.parametrize(
    ("study", "overrides", "mentions"),
    [case[1:] for case in REFUSED_AT_LOAD],
    ids=[case[0] for case in REFUSED_AT_LOAD],
)
def test_validate_and_run_refuse_at_load_with_field_and_line(study, overrides, mentions, tmp_path, monkeypatch):
    validated, ran = _invoke_both(tmp_path, monkeypatch, study, overrides)

    message = _assert_same_refusal(validated, ran, tmp_path)
    for text in mentions:
        assert text in message, message


def test_valid_yade_options_pass_validate(tmp_path, monkeypatch):
    """A good option passes: the yade backend with its options given, when Yade is usable."""
    monkeypatch.setattr(YadeBackend, "availability", lambda self: None)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "study.yaml").write_text(
        QUICK_GEOMETRY + "backend:\n  name: yade\n  options: {threads: 1, timeout: 60, keep_workdir: null}\n"
    )

    result = CliRunner().invoke(app, ["validate", "study.yaml", "numerics.threads=1"])

    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("OK study.yaml:") and "backend yade" in result.stdout


def test_a_scene_yade_cannot_reproduce_is_refused_by_validate_as_by_run(tmp_path, monkeypatch):
    # Yade taken as installed, so the refusal is the capability check itself, wherever the test runs.
    monkeypatch.setattr(YadeBackend, "availability", lambda self: None)
    study = QUICK_GEOMETRY + "  contact_law: hertz-mindlin\nbackend:\n  name: yade\n"

    validated, ran = _invoke_both(tmp_path, monkeypatch, study, [])

    message = _assert_same_refusal(validated, ran, tmp_path)
    assert "backend 'yade' cannot reproduce the effect(s) hertz_mindlin" in message
    assert "Use the 'numba' backend" in message


def test_the_same_scene_validates_on_numba(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "study.yaml").write_text(QUICK_GEOMETRY + "  contact_law: hertz-mindlin\n")

    result = CliRunner().invoke(app, ["validate", "study.yaml", "numerics.threads=1"])

    assert result.exit_code == 0, result.output


def test_a_backend_not_installed_is_refused_by_validate_as_by_run(tmp_path, monkeypatch):
    study = QUICK_GEOMETRY + "backend:\n  name: yade\n  options:\n    executable: no-such-yade-program\n"

    validated, ran = _invoke_both(tmp_path, monkeypatch, study, [])

    message = _assert_same_refusal(validated, ran, tmp_path)
    assert "backend 'yade' is not usable on this machine" in message
    assert "'no-such-yade-program' program (Yade DEM) is not on PATH" in message
    assert re.search(r"Install it with: \S", message)


def test_validate_refuses_a_time_step_above_the_stability_limit(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "study.yaml").write_text(QUICK_GEOMETRY)

    refused = CliRunner().invoke(app, ["validate", "study.yaml", "numerics.threads=1", "numerics.time_step=1e-4"])
    forced = CliRunner().invoke(
        app, ["validate", "study.yaml", "numerics.time_step=1e-4", "numerics.force_time_step=true"]
    )

    assert refused.exit_code == USER_ERROR_EXIT_CODE, refused.output
    assert "the time step 0.0001 s of the fill stage exceeds the stability limit" in refused.stderr
    assert "numerics.force_time_step=true" in refused.stderr
    assert forced.exit_code == 0, forced.output

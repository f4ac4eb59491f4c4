"""Every malformed study of malformed_specs.yaml, through the real CLI: exit code 2, a located one-paragraph
message naming the field, and nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest
from ruamel.yaml import YAML
from typer.testing import CliRunner

from vppsim.cli import USER_ERROR_EXIT_CODE, app

CASES = YAML(typ="safe").load((Path(__file__).parent / "malformed_specs.yaml").read_text(encoding="utf-8"))


def test_table_has_enough_distinct_cases():
    ids = [case["id"] for case in CASES]
    assert len(ids) >= 20
    assert len(set(ids)) == len(ids)


@pytest.mark.parametrize("case", CASES, ids=[case["id"] for case in CASES])
def test_malformed_study_is_refused_with_a_located_message(case, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if "study" in case:
        (tmp_path / "study.yaml").write_text(case["study"], encoding="utf-8")
    files_before = sorted(path.name for path in tmp_path.iterdir())

    result = CliRunner().invoke(app, ["validate", "study.yaml", *case.get("overrides", [])])

    assert result.exit_code == USER_ERROR_EXIT_CODE, result.output
    message = result.stderr.strip()
    assert message.startswith("error: "), message
    assert case["where"] in message
    assert case["path"] in message
    for text in case.get("mentions", []):
        assert text in message
    assert "\n\n" not in message, "expected one paragraph"
    assert "Traceback" not in message
    assert not result.stdout.startswith("OK")
    assert sorted(path.name for path in tmp_path.iterdir()) == files_before


@pytest.mark.parametrize("case_id", ["negative_granule_radius", "eq1_violated_without_eq6", "override_wrong_type"])
def test_show_refuses_the_same_studies(case_id, tmp_path, monkeypatch):
    case = next(case for case in CASES if case["id"] == case_id)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "study.yaml").write_text(case["study"], encoding="utf-8")

    result = CliRunner().invoke(app, ["show", "study.yaml", "--json", *case.get("overrides", [])])

    assert result.exit_code == USER_ERROR_EXIT_CODE
    assert case["where"] in result.stderr and case["path"] in result.stderr
    assert result.stdout == ""
    assert [path.name for path in tmp_path.iterdir()] == ["study.yaml"]


def test_several_problems_give_one_paragraph_each(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "study.yaml").write_text("geometry:\n  envelope_radius: -1\n  envelope_height: tall\n")

    result = CliRunner().invoke(app, ["validate", "study.yaml"])

    assert result.exit_code == USER_ERROR_EXIT_CODE
    paragraphs = result.stderr.strip().split("\n\n")
    assert len(paragraphs) == 2
    assert paragraphs[0].startswith("error: study.yaml:2:20: geometry.envelope_radius = -1")
    assert paragraphs[1].startswith("study.yaml:3:20: geometry.envelope_height = 'tall'")

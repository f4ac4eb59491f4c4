"""`vppsim bench --json`: the document the issue fixes (results entries, speed-up), and rates that are what they
claim to be (particle-steps over wall time of the entry). Timings themselves are never asserted."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from vppsim.cli import app

ENTRY_KEYS = {"scene", "backend", "threads", "particles", "steps", "wall_time", "particle_steps_per_second"}


@pytest.fixture(scope="module")
def bench_document() -> dict:
    result = CliRunner().invoke(
        app, ["bench", "--scenes", "column", "--threads", "1,2", "--steps", "20", "--repeats", "2", "--json"]
    )
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_every_entry_has_the_documented_keys_and_a_consistent_rate(bench_document):
    entries = bench_document["results"]
    # two thread counts plus the five effect variants on one thread
    assert len(entries) == 7
    for entry in entries:
        assert ENTRY_KEYS <= set(entry)
        assert entry["scene"] == "column" and entry["backend"] == "numba"
        assert entry["particles"] == 10_000 and entry["steps"] == 20
        assert entry["wall_time"] > 0.0
        assert entry["particle_steps_per_second"] == pytest.approx(20 * 10_000 / entry["wall_time"], rel=1e-12)
    assert [entry["threads"] for entry in entries[:2]] == [1, 2]
    assert {entry["note"] for entry in entries[2:]} == {
        "all effects", "without friction", "without local damping", "without gravity", "without the cylinder wall",
    }


def test_speedup_is_the_ratio_of_the_two_thread_and_one_thread_rates(bench_document):
    one, two = bench_document["results"][:2]
    assert bench_document["speedup"] == pytest.approx(
        two["particle_steps_per_second"] / one["particle_steps_per_second"], rel=1e-12
    )

"""`vppsim bench --json`: the document the issue fixes (results entries, speed-up), and rates that the run
could really have reached: the windows the rates claim fit inside the wall time measured here, around the
command, by the test itself. Timings themselves are never bounded."""

from __future__ import annotations

import json
import time

import pytest
from typer.testing import CliRunner

from vppsim.cli import app

REPEATS = 2
STEPS = 20

ENTRY_KEYS = {"scene", "backend", "threads", "particles", "steps", "wall_time", "particle_steps_per_second"}


@pytest.fixture(scope="module")
def bench_run() -> tuple[dict, float]:
    """(the --json document, the wall time [s] of the whole command as measured around it)."""
    start = time.perf_counter()
    result = CliRunner().invoke(
        app, ["bench", "--scenes", "column", "--threads", "1,2", "--steps", str(STEPS), "--repeats", str(REPEATS),
              "--json"]
    )
    elapsed = time.perf_counter() - start
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout), elapsed


def test_every_entry_has_the_documented_keys_and_a_rate_the_run_could_reach(bench_run):
    bench_document, elapsed = bench_run
    entries = bench_document["results"]
    # two thread counts plus the five effect variants on one thread
    assert len(entries) == 7
    for entry in entries:
        assert ENTRY_KEYS <= set(entry)
        assert entry["scene"] == "column" and entry["backend"] == "numba"
        assert entry["particles"] == 10_000 and entry["steps"] == STEPS
    # Each entry is the best of REPEATS timed windows of STEPS steps, run one after the other: all of them,
    # at no less than the claimed best window each, fit into the command's own wall time.
    claimed = sum(STEPS * entry["particles"] / entry["particle_steps_per_second"] for entry in entries)
    assert 0.0 < REPEATS * claimed < elapsed, (claimed, elapsed)
    assert [entry["threads"] for entry in entries[:2]] == [1, 2]
    assert [entry["note"].split(";")[0] for entry in entries[2:]] == [
        "all effects", "without friction", "without local damping", "without gravity", "without the cylinder wall",
    ]


def packing(note: str) -> tuple[float, float]:
    """The touching pairs per granule at the start and the end of a column entry's window, from its note."""
    held = note.split(";")[-1].strip()
    start, rest = held.split(" -> ")
    end, unit = rest.split(" ", 1)
    assert unit.startswith("touching pairs per granule over the window"), note
    return float(start), float(end)


def test_a_packing_that_came_apart_is_named_in_the_note():
    """A window that ends with fewer than four fifths of its touching pairs says how many it lost and that it timed
    a looser packing; one that holds them does not."""
    from vppsim.bench import HELD_FRACTION, packing_note

    assert "lost 98 % of them: a looser packing" in packing_note(1.19, 0.02)
    assert "looser packing" in packing_note(1.0, 0.99 * HELD_FRACTION)
    assert "looser packing" not in packing_note(1.19, 1.22)
    assert "looser packing" not in packing_note(1.0, HELD_FRACTION)
    assert packing(packing_note(1.19, 0.02)) == (1.19, 0.02)


def test_every_column_entry_says_how_its_packing_held(bench_run):
    """Each column entry's note gives the touching pairs per granule at the start (a packing, not a gas) and the end
    of its window (an effect switched off may let the packing come apart, and then the rate is not that effect's
    cost). The one-thread entry and the "all effects" variant run the same simulation: the same figures."""
    bench_document, _ = bench_run
    entries = bench_document["results"]
    for entry in entries:
        start, _ = packing(entry["note"])
        assert start > 0.5, entry["note"]
    one_thread, all_effects = entries[0], entries[2]
    assert packing(one_thread["note"]) == packing(all_effects["note"])


def test_the_effect_variants_start_from_the_settled_history():
    """Each effect variant of the column is the settled column with that one effect switched and its contacts'
    shear history carried over, as for the column's own entries (without it the packing starts out of balance)."""
    import dataclasses

    import numpy as np

    from vppsim.bench import EFFECT_VARIANTS, column_simulation, settled_column

    settled = settled_column()
    history = settled.pairs.shear_force
    assert np.count_nonzero(history) > 0
    for changes in EFFECT_VARIANTS.values():
        sim = column_simulation(settled, 1, **changes)
        assert sim.effects == dataclasses.replace(settled.effects, **changes)
        assert np.array_equal(sim.bodies.position, settled.bodies.position)
        assert np.array_equal(sim.pairs.shear_force, history) and np.array_equal(sim.pairs.other, settled.pairs.other)


def test_speedup_is_the_ratio_of_the_two_thread_and_one_thread_rates(bench_run):
    bench_document, _ = bench_run
    one, two = bench_document["results"][:2]
    assert bench_document["speedup"] == pytest.approx(
        two["particle_steps_per_second"] / one["particle_steps_per_second"], rel=1e-12
    )


def test_the_table1_drive_scene_is_the_saved_packing_in_the_drive_stage():
    """The table1-drive scene holds the saved pressurised packing (foil first, then the granules inside), with
    the drive's switches and loads as the driver sets them after the fill: the dominant stage, not a stand-in."""
    import numpy as np

    from vppsim.bench import TABLE1_DRIVE, table1_drive

    sim = table1_drive(threads=1)
    with np.load(TABLE1_DRIVE) as saved:
        n_particles = saved["positions"].shape[0]
        n_foil = int(saved["n_foil"])
        underpressure = float(saved["underpressure"])
    assert sim.bodies.radius.shape[0] == n_particles and n_particles > n_foil == sim.scene.n_foil
    effects = sim.effects
    assert effects.drive and effects.pressure and effects.foil_links and effects.granular_contact
    assert not (effects.fill_membrane or effects.fill_tube or effects.local_damping)
    assert sim.controls.pressure == sim.controls.pressure_target == underpressure > 0.0
    assert sim.controls.drive_amplitude > 0.0 and sim.steps > 0
    # the restored packing is loaded, not loose: more contacts than granules after the warm-up
    assert sim.contact_count() > n_particles - n_foil


def test_the_column_keeps_its_contacts_through_a_timed_window():
    """The column's windows time a packing in contact, the work the scene stands for: its touching pairs per
    granule stay above four fifths of the settled column's over a window of 1000 steps (at the λ = 0.2 of
    session 13 they fell from 1.19 to 0.11 within 750 steps)."""
    from vppsim.bench import HELD_FRACTION, column_simulation, settled_column, touching_pairs_per_particle

    settled = settled_column()
    settled_pairs = touching_pairs_per_particle(settled)
    sim = column_simulation(settled, threads=1)
    touching = []
    for _ in range(4):
        sim.advance(250)
        touching.append(touching_pairs_per_particle(sim))
    assert settled_pairs > 0.5, settled_pairs  # a packing (1.07-1.32 seen over 20 000 steps), not a gas (0.1)
    assert min(touching) > HELD_FRACTION * settled_pairs, (settled_pairs, touching)

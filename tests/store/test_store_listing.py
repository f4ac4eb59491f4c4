"""`vppsim ls`: list_runs over a results tree and its text table (format_run_table)."""

from __future__ import annotations

import os
import time

from vppsim.analysis import format_run_table, list_runs
from vppsim.store.runs import HEARTBEAT_FILE, RunState, RunWriter


def write_run(root, synthetic, underpressure, *, state="done", extra_yaml="", study="demo"):
    spec_yaml = (
        f"name: {study}\ndescription: run at {underpressure} Pa\nloading:\n  underpressure: {underpressure}\n"
        f"{extra_yaml}"
    )
    writer = RunWriter.create(root, study, spec_yaml=spec_yaml, spec_hash=f"h{underpressure}{extra_yaml}{study}",
                              seed=1, backend="synthetic", engine_version="0.0-test")
    result = synthetic.synthetic_run_result(underpressure)
    if state == "done":
        writer.finish(result)
    elif state == "failed":
        writer.finish(synthetic.synthetic_run_result(underpressure, completed=False))
    elif state == "stale":
        writer.checkpoint(synthetic.truncated(result, 40))  # killed during the fill
        old = time.time() - 7200
        os.utime(writer.directory / HEARTBEAT_FILE, (old, old))
    return writer


def table_rows(text):
    """Header cells and the cells of each run line (split on runs of two or more spaces)."""
    lines = text.splitlines()
    header = lines[0].split()
    return header, [line for line in lines[2:] if line.startswith(("done", "stale", "failed", "running"))]


def test_table_shows_state_parameters_and_metrics_in_display_units(synthetic, tmp_path):
    done_high = write_run(tmp_path, synthetic, 60e3)
    write_run(tmp_path, synthetic, 20e3)
    write_run(tmp_path, synthetic, 40e3, state="stale")
    write_run(tmp_path, synthetic, 90e3, state="failed")
    listings = list_runs(tmp_path)
    # Sorted by the requested underpressure, whatever the run ids.
    assert [listing.requested_underpressure for listing in listings] == [20e3, 40e3, 60e3, 90e3]
    assert [listing.state for listing in listings] == [RunState.DONE, RunState.STALE, RunState.DONE, RunState.FAILED]
    # name and description are not parameters; the underpressure is the one that differs.
    assert all(set(listing.parameters) == {"loading.underpressure"} for listing in listings)

    text = format_run_table(listings)
    header, rows = table_rows(text)
    assert header[:4] == ["state", "study", "run", "p"] and "E_d" in header and header[-1] == "note"
    assert len(rows) == 4
    assert rows[0].split()[:4] == ["done", "demo", listings[0].identifier[:8], "20"]
    high = rows[2].split()
    assert high[2] == done_high.identifier[:8]
    energy_mj = listings[2].metrics["dissipated_energy"] * 1e3
    assert float(high[5]) == float(f"{energy_mj:.4g}")  # E_d column in mJ
    assert float(high[7]) == float(f"{listings[2].metrics['secant_stiffness'] * 1e-3:.4g}")  # k_sec in kN/m
    assert "killed or hung at t =" in rows[1] and "run it again" in rows[1]
    assert rows[1].split()[4] == "-"  # no cycle yet: metrics are '-'
    assert "stopped by the test" in rows[3]
    assert text.endswith("4 run(s): 2 done, 1 failed, 1 stale\n")
    # Columns line up: every run line puts the cycles column under its heading.
    first_line = text.splitlines()[0]
    cycles_end = first_line.index("cycles") + len("cycles")
    for row in rows:
        if row.startswith("done"):
            assert row[cycles_end - 1] == "8" and row[cycles_end] == " "


def test_many_differing_fields_are_counted_not_all_shown(synthetic, tmp_path):
    write_run(tmp_path, synthetic, 20e3, extra_yaml="a: 1\nb: 1\nc: 1\nd: 1\ne: short\nf: 1\ng: 1\n")
    write_run(tmp_path, synthetic, 60e3, extra_yaml="a: 2\nb: 2\nc: 2\nd: 2\ne: " + "x" * 40 + "\nf: 2\ng: 2\n")
    text = format_run_table(list_runs(tmp_path))
    header, rows = table_rows(text)
    assert header[5:10] == ["a", "b", "c", "d", "e"]  # after "p [kPa]"
    assert "2 more differing field(s) not shown: f, g (see vppsim ls --json)" in text
    assert len(rows) == 2
    assert rows[1].split()[8] == "x" * 21 + "..."  # long values are cut to 24 characters


def test_runs_of_different_studies_and_an_empty_tree(synthetic, tmp_path):
    write_run(tmp_path, synthetic, 60e3, study="beta")
    write_run(tmp_path, synthetic, 60e3, study="alpha")
    text = format_run_table(list_runs(tmp_path))
    _, rows = table_rows(text)
    assert [row.split()[1] for row in rows] == ["alpha", "beta"]
    assert "description" not in text and "name" not in text.splitlines()[0]
    assert format_run_table(list_runs(tmp_path / "nothing")) == "no runs found\n"

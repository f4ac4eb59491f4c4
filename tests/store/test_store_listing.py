"""`vppsim ls`: list_runs over a results tree and its rich table (run_table, run_totals), through the command too."""

from __future__ import annotations

import io
import math
import os
import time
from pathlib import Path

from rich.console import Console
from typer.testing import CliRunner

import vppsim.cli
from vppsim.analysis import RunListing, list_runs
from vppsim.store.runs import HEARTBEAT_FILE, RunState, RunWriter
from vppsim.sweep.tables import run_table, run_totals


def write_run(root, synthetic, underpressure, *, state="done", extra_yaml="", study="demo"):
    spec_yaml = (
        f"name: {study}\ndescription: run at {underpressure} Pa\nloading:\n  underpressure: {underpressure}\n"
        f"{extra_yaml}"
    )
    writer = RunWriter.create(root, study, spec_yaml=spec_yaml, spec_hash=f"h{underpressure}{extra_yaml}{study}",
                              seed=1, backend="synthetic", engine_version="0.0-test")
    result = synthetic.synthetic_run_result(underpressure)
    if state == "done":
        writer.finish(result, enrich=synthetic.store_metrics)
    elif state == "failed":
        writer.finish(synthetic.synthetic_run_result(underpressure, completed=False))
    elif state == "stale":
        writer.checkpoint(synthetic.truncated(result, 40))  # killed during the fill
        old = time.time() - 7200
        os.utime(writer.directory / HEARTBEAT_FILE, (old, old))
    return writer


def rendered(listings: list[RunListing]) -> str:
    """The table and the lines below it as plain text, wide enough that nothing wraps."""
    console = Console(file=io.StringIO(), width=400, color_system=None)
    console.print(run_table(listings))
    console.print(run_totals(listings))
    return console.file.getvalue()


def table_rows(text):
    """The cells of the second heading line (names and units) and the lines of the runs."""
    lines = text.splitlines()
    return lines[1].split(), [line for line in lines[3:] if line.startswith(("done", "stale", "failed", "running"))]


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

    text = rendered(listings)
    units, rows = table_rows(text)
    assert text.splitlines()[0].split() == ["p", "E_d", "F_peak", "k_sec", "eta", "wall"]
    assert units == ["state", "study", "run", "[kPa]", "cycles", "[mJ]", "[N]", "[kN/m]", "[-]", "[s]", "note"]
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
    # Numbers are right-aligned: every run line ends its cycles under the end of the heading.
    cycles_end = text.splitlines()[1].index("cycles") + len("cycles")
    for row in rows:
        if row.startswith("done"):
            assert row[cycles_end - 1] == "8" and row[cycles_end] == " "


def test_many_differing_fields_are_counted_not_all_shown(synthetic, tmp_path):
    write_run(tmp_path, synthetic, 20e3, extra_yaml="a: 1\nb: 1\nc: 1\nd: 1\ne: short\nf: 1\ng: 1\n")
    write_run(tmp_path, synthetic, 60e3, extra_yaml="a: 2\nb: 2\nc: 2\nd: 2\ne: " + "x" * 40 + "\nf: 2\ng: 2\n")
    text = rendered(list_runs(tmp_path))
    units, rows = table_rows(text)
    assert units[4:9] == ["a", "b", "c", "d", "e"]  # after "p [kPa]"
    assert "2 more differing field(s) not shown: f, g (see vppsim ls --json)" in text
    assert len(rows) == 2
    assert rows[1].split()[8] == "x" * 21 + "..."  # long values are cut to 24 characters


def test_runs_of_different_studies(synthetic, tmp_path):
    write_run(tmp_path, synthetic, 60e3, study="beta")
    write_run(tmp_path, synthetic, 60e3, study="alpha")
    text = rendered(list_runs(tmp_path))
    _, rows = table_rows(text)
    assert [row.split()[1] for row in rows] == ["alpha", "beta"]
    assert "description" not in text and "name" not in text.splitlines()[1]


def test_text_is_shown_as_it_is_not_as_rich_markup():
    """A note or a study name with brackets ("[/]", "[bold]") is text: rich would drop or refuse it as markup."""
    listing = RunListing(
        directory=Path("results/odd/0123456789abcdef"), study_name="odd[bold]", identifier="0123456789abcdef",
        state=RunState.FAILED, completed=False, parameters={}, metrics={}, wall_time=math.nan,
        note="ValueError: [/] closes nothing, [red]this[/red] stays",
    )
    text = rendered([listing])
    assert "odd[bold]" in text and "ValueError: [/] closes nothing, [red]this[/red] stays" in text


def test_the_command_prints_whole_lines_into_a_pipe_and_says_when_there_is_nothing(synthetic, tmp_path):
    """Not a terminal (CliRunner, like a pipe): one line per run however long its note, nothing cut to 80 columns;
    an empty tree: 'no runs found'."""
    write_run(tmp_path, synthetic, 20e3)
    write_run(tmp_path, synthetic, 40e3, state="stale")
    result = CliRunner().invoke(vppsim.cli.app, ["ls", str(tmp_path)])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    (stale,) = [line for line in lines if line.startswith("stale")]
    assert stale.rstrip().endswith("run it again to replace the partial run.nc") and len(stale.rstrip()) > 80
    assert "…" not in result.output
    summary = lines.index("2 run(s): 1 done, 1 stale")
    # below the summary only the runs that warn, one whole line each (the synthetic run books local damping)
    assert all(line.startswith("run ") and "warning" in line for line in lines[summary + 1:])
    empty = CliRunner().invoke(vppsim.cli.app, ["ls", str(tmp_path / "nothing")])
    assert empty.exit_code == 0 and empty.output == "no runs found\n"

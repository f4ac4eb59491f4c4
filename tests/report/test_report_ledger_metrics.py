"""The report's ledger metrics and warnings (issue 15) on the analytic damper of tests/analysis/ledger_loop.py:
a warnings box with the run's warnings, per cycle the damping beside the friction, the damping share, the foil's
elastic share at peak and the quasi-static indicator, the ramp's cycles marked."""

from __future__ import annotations

import csv
import html.parser
import importlib.util
import sys
from pathlib import Path

import pytest

from vppsim.analysis.loops import add_cycle_metrics
from vppsim.report import make_report


def _load_ledger_loop():
    name = "vppsim_tests_ledger_loop"
    if name not in sys.modules:
        path = Path(__file__).resolve().parents[1] / "analysis" / "ledger_loop.py"
        spec = importlib.util.spec_from_file_location(name, path)
        sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


ledger_loop = _load_ledger_loop()
LOOP = ledger_loop.LedgerLoop(ramp_cycles=1.0, viscous_damping=15.0)
WARNINGS = (
    "the fill tube was 3 mm too short <and this line has markup>",
    "local damping dissipates 5.6 % of the loop's dissipation",
)


class Page(html.parser.HTMLParser):
    """Cells of the tables by class (each table of a class appended), the text of each row's state cell, and
    the list items inside the warnings box."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self.row_classes: list[str] = []
        self.warning_items: list[str] = []
        self.box_classes: list[str] = []
        self._table: str | None = None
        self._cell: list[str] | None = None
        self._in_box = 0
        self._item: list[str] | None = None
        self.feed(text)

    def handle_starttag(self, tag, attributes):
        attributes = dict(attributes)
        if tag == "div" and "warnings" in attributes.get("class", "").split():
            self._in_box += 1
            self.box_classes.append(attributes["class"])
        elif tag == "div" and self._in_box:
            self._in_box += 1
        elif tag == "li" and self._in_box:
            self._item = []
        elif tag == "table":
            self._table = attributes.get("class", "")
            self.tables.setdefault(self._table, [])
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
            if self._table == "cycles":
                self.row_classes.append(attributes.get("class", ""))
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "div" and self._in_box:
            self._in_box -= 1
        elif tag == "li" and self._item is not None:
            self.warning_items.append("".join(self._item).strip())
            self._item = None
        elif tag in ("td", "th") and self._cell is not None:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._item is not None:
            self._item.append(data)


def write_run(directory: Path, **attributes) -> Path:
    """run.nc of the analytic damper with its cycle metrics, as `vppsim run` stores it."""
    directory.mkdir(parents=True)
    path = directory / "run.nc"
    add_cycle_metrics(ledger_loop.ledger_loop_dataset(LOOP, **attributes)).to_netcdf(path)
    return path


@pytest.fixture(scope="module")
def warned_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("ledger")
    run = write_run(root / "results" / "ledger" / "abcdef0123456789", warnings="\n".join(WARNINGS))
    report = make_report([run], root / "report")
    return Page(report.read_text(encoding="utf-8")), report


def test_the_warnings_box_lists_every_warning_of_the_run(warned_report):
    page, _ = warned_report
    assert page.box_classes == ["warnings"]
    assert page.warning_items == list(WARNINGS)  # escaped in the page, the same text once parsed


def test_a_run_without_warnings_gets_a_box_saying_so(tmp_path):
    run = write_run(tmp_path / "results" / "ledger" / "0123456789abcdef")
    page = Page(make_report([run], tmp_path / "report").read_text(encoding="utf-8"))
    assert page.box_classes == ["warnings none"] and page.warning_items == []


def test_the_cycle_table_shows_damping_beside_friction_and_the_shares(warned_report):
    page, _ = warned_report
    heading, *rows = page.tables["cycles"]
    assert heading[:2] == ["cycle", "state"]
    column = {name: heading.index(name) for name in heading}
    assert column["local damping [mJ]"] == column["friction [mJ]"] + 1
    assert len(rows) == LOOP.cycles
    assert [row[1] for row in rows] == ["ramp"] + ["steady"] * (LOOP.cycles - 1)
    assert page.row_classes[1:] == [row[1] for row in rows]  # the state styles the row
    friction, damping = LOOP.friction_per_cycle(), LOOP.damping_per_cycle()
    last = rows[-1]
    assert float(last[column["friction [mJ]"]]) == pytest.approx(1e3 * friction, rel=1e-3)
    assert float(last[column["local damping [mJ]"]]) == pytest.approx(1e3 * damping, rel=1e-3)
    assert float(last[column["damping share [%]"]]) == pytest.approx(100 * damping / (friction + damping), rel=1e-3)
    assert float(last[column["foil elastic share at peak [%]"]]) == pytest.approx(
        100 * LOOP.foil_share_at_peak(), rel=1e-3
    )
    indicator = LOOP.inertial_force() / float(last[column["peak force [N]"]])
    assert float(last[column["quasi-static indicator [-]"]]) == pytest.approx(indicator, rel=1e-3)


def test_the_steady_metrics_table_has_the_ledger_split(warned_report):
    page, _ = warned_report
    (row,) = page.tables["metrics"][1:]
    heading = page.tables["metrics"][0]
    share = row[heading.index("damping share [%]")]
    expected = 100 * LOOP.damping_per_cycle() / (LOOP.friction_per_cycle() + LOOP.damping_per_cycle())
    assert float(share.split("±")[0]) == pytest.approx(expected, rel=1e-3)
    assert row[heading.index("steady cycles")] == "5/6"  # the ramp's cycle left out


def test_the_per_cycle_csv_marks_the_ramp_and_carries_the_new_metrics(warned_report):
    _, report = warned_report
    with open(report.parent / "cycle_metrics.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(row["in_drive_ramp"]) for row in rows] == [1, 0, 0, 0, 0, 0]
    assert [int(row["steady"]) for row in rows] == [0, 1, 1, 1, 1, 1]
    assert float(rows[-1]["cycle_damping_dissipation [J]"]) == pytest.approx(LOOP.damping_per_cycle(), rel=1e-5)
    assert float(rows[-1]["foil_elastic_share [1]"]) == pytest.approx(LOOP.foil_share_at_peak(), rel=1e-6)


def test_the_dissipation_figure_is_drawn(warned_report):
    _, report = warned_report
    (png,) = report.parent.glob("dissipated_energy_per_cycle.png")
    assert png.stat().st_size > 20_000

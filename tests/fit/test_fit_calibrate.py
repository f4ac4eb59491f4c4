"""``vppsim calibrate`` on the tiny scene: a loop simulated at known values is recovered; bad input is refused."""

from __future__ import annotations

import csv
import json

import pytest
from conftest import FIT_OVERRIDES, QUICK_STUDY, TRUE_VALUES, vppsim

from vppsim.fit.calibrate import MINIMUM_SPREAD_TRIALS, excitation_overrides
from vppsim.spec.load import load_spec
from vppsim_tests_seeds import seed_override

pytestmark = pytest.mark.xdist_group("fit")

#: Search ranges of the identifiability test, around the true values (foil 1.2 mm thick, 60 kPa). The two fields
#: the quick damper's Morris sensitivity names as what sets its loop (README, "Calibration and sensitivity"): the
#: foil's thickness its stiffness, the underpressure its dissipation. The granules' friction angle, tried first, is
#: only weakly identifiable there (its effect on E_d is of the order of the packing scatter, and it trades off
#: against the underpressure along a valley of the objective): whether 16 trials happened to sample the truth's
#: end of that valley decided the test, which then failed on another engine's summation order.
SEARCH_RANGES = {"geometry.foil_thickness": (0.0008, 0.0016), "loading.underpressure": (30e3, 90e3)}
RECOVERY_TOLERANCE = 0.10  # the 10 %


def parameter_options():
    return [option for field, (low, high) in SEARCH_RANGES.items() for option in ("--param", f"{field}={low}:{high}")]


def test_known_values_are_recovered_within_10_percent_or_the_stated_noise_spread(measured_loop, fit_results_root,
                                                                                 tmp_path):
    out = tmp_path / "calibration"
    vppsim(
        "calibrate", str(QUICK_STUDY), str(measured_loop), *FIT_OVERRIDES, seed_override(1), *parameter_options(),
        "--budget", "16", "--noise-seeds", "3", "--max-seeds", "2", "--workers", "1",
        "--results", str(fit_results_root), "--out", str(out),
    )
    summary = json.loads((out / "calibration.json").read_text())
    # The noise floor is measured (three other packings than the measured loop's), not assumed, at the study's
    # values and at the best trial's.
    assert len(summary["noise_distances"]) == 3 and summary["noise_floor"] > 0
    assert len(summary["best_seed_distances"]) == 3 and summary["packing_distance"] > 0
    assert summary["spread_threshold"] >= summary["best_objective"] + summary["packing_distance"]
    with open(out / "trials.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    # A spread is resolved (a claim of precision) exactly when enough trials lie within the noise of the best.
    within_noise = sum(row["within_noise_of_best"] == "True" for row in rows)
    identified = []
    for fit in summary["fits"]:
        true, (low, high) = TRUE_VALUES[fit["field"]], SEARCH_RANGES[fit["field"]]
        assert fit["resolved"] == (within_noise >= MINIMUM_SPREAD_TRIALS), (fit, within_noise)
        within_tolerance = abs(fit["best"] - true) <= RECOVERY_TOLERANCE * true
        if not fit["resolved"]:
            # The calibration states no spread (the budget did not sample the best's neighbourhood), so only a best
            # within 10 % of the truth identifies the field; a point "spread" is no claim to check the truth against.
            identified.append(within_tolerance)
            continue
        # Within 10 % of the truth, or — where the noise allows no more — the truth inside the spread of the trials
        # the noise cannot tell from the best.
        assert within_tolerance or fit["spread_low"] <= true <= fit["spread_high"], fit
        accepted_low = min(fit["spread_low"], true * (1 - RECOVERY_TOLERANCE))
        accepted_high = max(fit["spread_high"], true * (1 + RECOVERY_TOLERANCE))
        identified.append(accepted_high - accepted_low < 0.75 * (high - low))
    # ... and the loop identifies something: not every accepted interval spans (nearly) its whole search range.
    assert any(identified), summary["fits"]
    # The best study is a study file `vppsim run` loads, with the fitted values.
    best = load_spec(out / "best.yaml")
    for fit in summary["fits"]:
        section, name = fit["field"].split(".")
        assert getattr(getattr(best, section), name) == pytest.approx(fit["best"], rel=1e-12)
    assert [int(row["trial"]) for row in rows] == list(range(16))
    best_row = min((row for row in rows if row["state"] == "COMPLETE"), key=lambda row: float(row["objective"]))
    assert int(best_row["trial"]) == summary["best_trial"]
    assert float(best_row["objective"]) == pytest.approx(summary["best_objective"], rel=1e-12)
    report = (out / "report" / "report.html").read_text()
    assert "Noise floor" in report and f"{summary['noise_floor']:.3g}" in report
    assert (out / "report" / "loop_overlay.png").stat().st_size > 0


def test_the_measured_loop_sets_the_drive_the_study_leaves_open(measured_loop):
    # studies/quick.yaml gives the amplitude (0.4 mm, as measured) but no frequency: the measured 100 Hz is taken.
    overrides = [item for item in FIT_OVERRIDES if not item.startswith("excitation.frequency=")]
    assert excitation_overrides(QUICK_STUDY, overrides, measured_loop) == ["excitation.frequency=100.0"]


def test_a_study_driven_otherwise_than_the_measured_loop_is_refused(measured_loop, tmp_path):
    completed = vppsim(
        "calibrate", str(QUICK_STUDY), str(measured_loop), *FIT_OVERRIDES, "excitation.frequency=50",
        "--param", "granules.friction_angle=0.3:0.7", "--out", str(tmp_path / "refused"), check=False,
    )
    assert completed.returncode == 2, completed.stderr
    message = " ".join(completed.stderr.split())
    assert "excitation.frequency = 50" in message and "100" in message and "'excitation.frequency=50'" in message
    assert "remove excitation.frequency" in message
    assert not (tmp_path / "refused").exists()


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        (("--param", "excitation.amplitude=1e-4:1e-3"), "the measured loop sets the drive"),
        (("--param", "granules.friction_angle=0.3:2.0"), "not valid at granules.friction_angle = 2.0"),
        (("--param", "granules.friction_angle"), "has no '='"),
    ],
)
def test_bad_parameters_are_refused_before_any_run(measured_loop, tmp_path, options, expected):
    completed = vppsim("calibrate", str(QUICK_STUDY), str(measured_loop), *FIT_OVERRIDES, *options,
                       "--out", str(tmp_path / "refused"), "--results", str(tmp_path / "results"), check=False)
    assert completed.returncode == 2, completed.stderr
    assert expected in " ".join(completed.stderr.split())
    assert not (tmp_path / "results").exists()


def test_a_file_that_is_no_loop_is_refused(tmp_path):
    bad = tmp_path / "loop.csv"
    bad.write_text("time,position,force\n0,0,0\n")
    completed = vppsim("calibrate", str(QUICK_STUDY), str(bad), "--param", "granules.friction_angle=0.3:0.7",
                       "--out", str(tmp_path / "refused"), check=False)
    assert completed.returncode == 2, completed.stderr
    assert "lacks the column(s) 'displacement'" in " ".join(completed.stderr.split())

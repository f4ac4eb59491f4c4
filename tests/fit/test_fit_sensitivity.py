"""``vppsim sensitivity`` on the tiny scene: SALib's μ* is the mean absolute elementary effect of the points it
ran (recomputed here from sensitivity_points.csv), and the underpressure's effect on the peak force stands above
the seed noise."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from conftest import FIT_OVERRIDES, QUICK_STUDY, vppsim

from vppsim_tests_seeds import seed_override

pytestmark = pytest.mark.xdist_group("fit")

PARAMETERS = {"granules.friction_angle": (0.3, 0.7), "loading.underpressure": (30e3, 90e3)}
OUTPUTS = ("dissipated_energy", "peak_force", "secant_stiffness", "loss_factor")
TRAJECTORIES = 2


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def test_morris_effects_are_those_of_the_runs_and_underpressure_moves_the_peak_force(fit_results_root, tmp_path):
    out = tmp_path / "sensitivity"
    options = [option for field, (low, high) in PARAMETERS.items() for option in ("--param", f"{field}={low}:{high}")]
    completed = vppsim("sensitivity", str(QUICK_STUDY), *FIT_OVERRIDES, seed_override(1), *options,
                       "--trajectories", str(TRAJECTORIES), "--noise-seeds", "2", "--workers", "1",
                       "--results", str(fit_results_root), "--out", str(out))
    assert "Morris elementary effects" in completed.stdout
    effects = {(row["field"], row["output"]): row for row in read_csv(out / "sensitivity.csv")}
    assert set(effects) == {(field, output) for field in PARAMETERS for output in OUTPUTS}
    points = read_csv(out / "sensitivity_points.csv")
    assert len(points) == TRAJECTORIES * (len(PARAMETERS) + 1)
    fields = list(PARAMETERS)
    for output in OUTPUTS:
        elementary = {field: [] for field in fields}
        for start in range(0, len(points), len(fields) + 1):
            trajectory = points[start:start + len(fields) + 1]
            for first, second in zip(trajectory, trajectory[1:]):
                steps = [float(second[f"unit:{f}"]) - float(first[f"unit:{f}"]) for f in fields]
                moved = int(np.argmax(np.abs(steps)))  # a Morris step moves one coordinate only
                assert sum(step != 0 for step in steps) == 1
                elementary[fields[moved]].append((float(second[output]) - float(first[output])) / steps[moved])
        for field in fields:
            assert float(effects[(field, output)]["mu_star"]) == pytest.approx(
                np.mean(np.abs(elementary[field])), rel=1e-9, abs=1e-300)
    pressure_on_force = effects[("loading.underpressure", "peak_force")]
    assert float(pressure_on_force["mu_star"]) > float(pressure_on_force["noise_effect"])
    assert pressure_on_force["resolved"] == "True"
    report = (out / "report.html").read_text()
    assert "Sensitivity (Morris elementary effects)" in report and (out / "sensitivity_morris.png").stat().st_size > 0

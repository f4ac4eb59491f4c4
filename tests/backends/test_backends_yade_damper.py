"""The 'yade' and 'numba' backends on the quick damper study (issue 6): steady-cycle dissipated energy and peak
force at p = 0 and p = 0.06 MPa, through the whole pipeline (fill through the fill tube, pressurise, drive).

Why 10 %, and not the 1 % of the single-contact, fill-tube and foil-inflation tests: the granules are poured
in, and a granular pour is chaotic. The two backends sum the same forces in a different order, so their rounding
differs in the last bit from the first collision on; the difference grows exponentially through the fill, and
afterwards the backends hold two different packings of the same granules, as two placement seeds of one backend
do. Their loops can agree only as well as two seeds agree. Measured on the reduced scene (Numba, seeds 1-5,
steady cycles 2-4 of 4), relative standard deviation between seeds [range]:

=====================  ==================  ==================
                       p = 0.06 MPa        p = 0
=====================  ==================  ==================
dissipated energy      6.3 % [15.8 %]      5.4 % [13.1 %]
peak force             0.22 % [0.57 %]     0.26 % [0.71 %]
friction dissipation   17 % [43 %]         5.8 % [13 %]
=====================  ==================  ==================

Two packings then differ by sqrt(2) x that: about 9 % (1 sigma) in the dissipated energy. So 10 % is the
tightest tolerance the chaos allows for the loop's energy, and no more than 1-1.6 sigma of it: the comparison
runs on seed 1, where both backends are deterministic, so the test is reproducible, but a change that reorders
a sum may move the Yade/Numba difference by that much (seeds 1 and 2 measured -8.0 % and +4.1 % at 0.06 MPa,
-6.2 % and +0.7 % at p = 0). The peak force, 40 times less chaotic, agrees to 1.2 % (0.06 MPa) and 0.6 % (p = 0);
the granules' friction per cycle only to the factor FRICTION_TOLERANCE guards. The deterministic parts of the
model (contact law, walls, fill tube, foil) agree to 1 % or better in test_backends_yade.py.

What the quick study measures: its foil carries most of the drive force (the foil-only envelope of the reduced
scene gives 43.7 N of the 46.5 N peak force at p = 0.06 MPa, and 1.7 mJ per steady cycle against 1.6 mJ with
the granules, mostly the local damping of the oscillating foil spheres), so the peak force is a foil quantity
first, and the granules' share of the loss is their friction dissipation, 0.3-0.5 mJ a cycle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from vppsim.analysis.loops import cycle_metrics, steady_cycle_mask
from vppsim.pipeline import run_study
from vppsim.spec.load import load_spec
from vppsim.store.runs import RUN_FILE

QUICK_STUDY = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"

#: Relative tolerance of the backend comparison (module docstring: about 1 sigma of two packings' difference).
TOLERANCE = 0.10

#: Relative tolerance of the granules' friction dissipation per cycle: 3 sigma of two packings' difference at
#: p = 0.06 MPa would be 70 %; 50 % still catches a friction law off by a factor (missing at a wall, doubled).
FRICTION_TOLERANCE = 0.5

#: Underpressures compared [Pa]: none, and the paper's 0.06 MPa.
UNDERPRESSURES = (0.0, 0.06e6)

#: One engine thread for both backends (the test machine has two cores and may run two workers).
ONE_THREAD = ("numerics.threads=1",)

#: The quick study shrunk to about 1e7 particle-steps (Yade: about a minute a run): a shorter, narrower
#: envelope (290 foil spheres), 50 granules, 1000 x mass scaling (a 3 x longer step), a 40 Hz drive of 2 % of
#: the height for 4 cycles, a fill cut at 40 ms, a 5 ms ramp and hold. The drive's inertial force stays below
#: 0.2 N (50 granules of 4.4 g at A (2 pi f)^2 = 13 m/s^2), small against the 45 N of the loop.
REDUCED_SCENE = (
    "geometry.envelope_radius=0.005",
    "geometry.envelope_height=0.01",
    "granules.count=50",
    "numerics.mass_scaling=1000",
    "excitation.amplitude=0.0002",
    "excitation.frequency=40",
    "excitation.cycles=4",
    "stages.fill.max_time=0.04",
    "loading.ramp_time=0.005",
    "loading.hold_time=0.005",
    "loading.hold_max_time=0.01",
)


def steady_cycle_values(run_directory: Path) -> dict[str, float]:
    """Means over the steady cycles (``steady_cycle_mask``) of one finished run.

    Keys: ``dissipated_energy`` (loop area, J), ``peak_force`` (max |F|, N) and ``friction_dissipation`` (the
    ledger's friction dissipation per cycle, J: the granular contacts' share of the loss).
    """
    with xr.open_dataset(run_directory / RUN_FILE) as stored:
        dataset = stored.load()
    metrics = cycle_metrics(dataset)
    steady = steady_cycle_mask(metrics)
    time = dataset["time"].values
    friction = dataset["friction_dissipation"].values
    start = metrics["cycle_start_time"].values[steady]
    end = metrics["cycle_end_time"].values[steady]
    return {
        "dissipated_energy": float(metrics["dissipated_energy"].values[steady].mean()),
        "peak_force": float(metrics["peak_force"].values[steady].mean()),
        "friction_dissipation": float(np.mean(np.interp(end, time, friction) - np.interp(start, time, friction))),
    }


def run_backend(overrides, backend_name: str, results_root: Path) -> dict[str, float]:
    """Run the quick study with ``overrides`` on one backend; its steady-cycle values."""
    spec = load_spec(QUICK_STUDY, [*ONE_THREAD, *overrides])
    outcome = run_study(spec, results_root=results_root, backend_name=backend_name)
    assert outcome.completed, outcome.failure
    return steady_cycle_values(outcome.directory)


def relative_difference(reference: float, other: float) -> float:
    return abs(other - reference) / abs(reference)


def compare_backends(overrides, results_root: Path) -> tuple[dict[str, float], dict[str, float]]:
    """(numba, yade) steady-cycle values of the quick study with ``overrides``, printed for the record."""
    numba = run_backend(overrides, "numba", results_root / "numba")
    yade = run_backend(overrides, "yade", results_root / "yade")
    print(f"\n{' '.join(overrides)}")
    for name in numba:
        print(f"  {name}: numba {numba[name]:.6g}, yade {yade[name]:.6g}, "
              f"difference {100 * relative_difference(numba[name], yade[name]):.2f} %")
    return numba, yade


@pytest.mark.yade
@pytest.mark.parametrize("underpressure", UNDERPRESSURES)
def test_reduced_quick_study_loops_agree_between_backends(yade_backend, tmp_path, underpressure):
    numba, yade = compare_backends([*REDUCED_SCENE, f"loading.underpressure={underpressure}"], tmp_path)

    # a loop of the size the scene gives (foil-dominated, module docstring), with slip in the granules
    assert 40.0 < numba["peak_force"] < 50.0
    assert numba["friction_dissipation"] > 0.0
    assert relative_difference(numba["dissipated_energy"], yade["dissipated_energy"]) < TOLERANCE
    assert relative_difference(numba["peak_force"], yade["peak_force"]) < TOLERANCE
    assert relative_difference(numba["friction_dissipation"], yade["friction_dissipation"]) < FRICTION_TOLERANCE


@pytest.mark.slow
@pytest.mark.yade
@pytest.mark.parametrize("underpressure", UNDERPRESSURES)
def test_quick_study_loops_agree_between_backends(yade_backend, tmp_path, underpressure):
    """The full quick study (1141 particles, 5 cycles, 2.3e8 particle-steps; Yade about 20 min a pressure on
    one thread), Yade's seed 1 against the mean of Numba's seeds 1-3.

    The reference is a seed mean because the full study is more chaotic still than the reduced scene: at
    0.06 MPa Numba's seeds 1-3 give 6.47, 5.71 and 6.58 mJ per steady cycle (7.5 % standard deviation), so
    seed 1 against seed 1 (Yade 5.81 mJ, -10.3 %) measures the chaos as much as the backends. Yade's value lies
    inside Numba's seed range; against the seed mean 6.26 mJ it is -7.2 %. Peak force: Numba 46.15, 44.61,
    44.76 N, Yade 46.26 N (+2.4 % on the mean). At p = 0 seed 1 against seed 1: 1.27 vs 1.29 mJ (+1.7 %),
    37.40 vs 37.33 N (-0.2 %).
    """
    overrides = [f"loading.underpressure={underpressure}"]
    seeds = [
        run_backend([*overrides, f"numerics.seed={seed}"], "numba", tmp_path / f"numba-{seed}") for seed in (1, 2, 3)
    ]
    numba = {name: float(np.mean([values[name] for values in seeds])) for name in seeds[0]}
    yade = run_backend(overrides, "yade", tmp_path / "yade")
    for name in numba:
        print(f"  {name}: numba seeds {[values[name] for values in seeds]}, mean {numba[name]:.6g}; yade "
              f"{yade[name]:.6g}, difference {100 * relative_difference(numba[name], yade[name]):.2f} %")

    assert relative_difference(numba["dissipated_energy"], yade["dissipated_energy"]) < TOLERANCE
    assert relative_difference(numba["peak_force"], yade["peak_force"]) < TOLERANCE


def test_seed_to_seed_spread_of_one_backend_is_what_the_tolerance_allows_for(tmp_path):
    """Numba, reduced scene, p = 0.06 MPa, seeds 1-3 (module docstring): the dissipated energy really spreads
    between packings (more than 1 %), by less than TOLERANCE / sqrt(2), so that two packings differ by less than
    the tolerance at one sigma; the peak force spreads by less than 1 %. Measured: 4.0 % and 0.16 %."""
    values = [
        run_backend([*REDUCED_SCENE, "loading.underpressure=60000", f"numerics.seed={seed}"], "numba",
                    tmp_path / f"seed-{seed}")
        for seed in (1, 2, 3)
    ]
    spread = {}
    for name in ("dissipated_energy", "peak_force"):
        samples = np.array([value[name] for value in values])
        spread[name] = float(np.std(samples, ddof=1) / np.mean(samples))
        print(f"{name}: {samples.tolist()}, relative standard deviation {100 * spread[name]:.2f} %")
    assert 0.01 < spread["dissipated_energy"] < TOLERANCE / np.sqrt(2.0)
    assert spread["peak_force"] < 0.01

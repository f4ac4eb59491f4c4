"""The 'yade' and 'numba' backends on the quick damper study (issue 6): steady-cycle dissipated energy and peak
force at p = 0 and p = 0.06 MPa, through the whole pipeline (fill through the fill tube, pressurise, drive).

Why an ensemble, and not the 1 % of the single-contact, fill-tube and foil-inflation tests: the granules are poured
in, and a granular pour is chaotic. The two backends sum the same forces in a different order, so their rounding
differs in the last bit from the first collision on; the difference grows exponentially through the fill, and
afterwards the backends hold two different packings of the same granules, as two placement seeds of one backend
do. Their loops can agree only as well as two seeds agree. Measured on the reduced scene at the old defaults
(mass scaling 100, local damping in the drive; Numba, seeds 1-5, steady cycles 2-4 of 4), relative standard
deviation between seeds [range]:

=====================  ==================  ==================
                       p = 0.06 MPa        p = 0
=====================  ==================  ==================
dissipated energy      6.3 % [15.8 %]      5.4 % [13.1 %]
peak force             0.22 % [0.57 %]     0.26 % [0.71 %]
friction dissipation   17 % [43 %]         5.8 % [13 %]
=====================  ==================  ==================

Two packings then differ by sqrt(2) x that: about 9 % (1 sigma) in the dissipated energy, so one Numba run
against one Yade run decides by chance (a fixed 10 % is 1-1.6 sigma of it, and the spread itself moves with
the machine). The reduced comparison therefore treats Yade's packing as one more member of Numba's ensemble:
Numba runs the scene with seeds 1-8 (the suite's seeds), Yade with seed 1, and each of Yade's steady values
must fall inside the prediction interval of one more draw from Numba's ensemble at a false-alarm probability
of 1e-3 (t quantile x standard deviation x sqrt(1 + 1/n), measured in the same run). The peak force, far
less chaotic, is held to a far narrower interval than the energy (a few per cent), so a backend whose foil or
contact stiffness differs by several per cent is caught; the interval's width is bounded too, so that a degenerate
ensemble cannot pass anything. The deterministic parts of the model (contact law, walls, fill tube, foil)
agree to 1 % or better in test_backends_yade.py.

What the quick study measures: its foil carries most of the drive force (the foil links store 99 % of the energy
a stroke stores, analysis.loops foil_elastic_share), so the peak force is a foil quantity first. With the drive
undamped (issue 15) the loss is the granules' friction: at the issue-15 defaults friction makes 75-90 % of the
reduced scene's drive work per cycle (the rest is stored while the packing still compacts), where the old
defaults' local damping of the oscillating foil spheres dissipated about as much as the friction did.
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
from vppsim_tests_ensembles import prediction_half_width
from vppsim_tests_seeds import seed_override

QUICK_STUDY = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"

#: Relative tolerance of the full-size comparison (slow; Yade's seed 1 against the mean of Numba's seeds 1-3).
TOLERANCE = 0.10

#: Probability that the reduced comparison fails two backends that integrate the same model (two-sided).
FALSE_ALARM = 1e-3

#: Numba's ensemble in the reduced comparison: the suite's seeds 1-8.
ENSEMBLE_SEEDS = tuple(range(1, 9))

#: Largest prediction half-width (relative to the ensemble mean) the reduced comparison accepts as a test, so
#: that a degenerate ensemble cannot pass anything: the energy's and the friction's spread between packings is
#: wide (module docstring: standard deviations of 6 % and 17 % between packings, so half-widths near 35 % and 100 %
#: at 8 members), the peak force's narrow (below 3 % at seeds 1-8, 4.8 % at seeds 101-108).
WIDEST_INTERVAL = {"dissipated_energy": 1.0, "peak_force": 0.15, "friction_dissipation": 2.0}

#: Underpressures compared [Pa]: none, and the paper's 0.06 MPa.
UNDERPRESSURES = (0.0, 0.06e6)

#: One engine thread for both backends (the test machine has two cores and may run two workers).
ONE_THREAD = ("numerics.threads=1",)

#: The quick study shrunk to about 5e7 particle-steps: a shorter, narrower envelope (290 foil spheres), 50
#: granules, 1000 x mass scaling in pressurise and drive (a 3 x longer step), a 40 Hz drive of 2 % of the height
#: for 4 cycles, a fill cut at 40 ms, a 5 ms ramp and hold. The fill pours at physical granule masses (foil
#: auto): the weight is the physical one in every stage, so at S_g = 1000 the granules would fall at g / 1000
#: and not pour at all in 40 ms (measured: 38 of 50 granules kept where they were seeded, the p = 0 loop's peak
#: force 55-58 N from a packing never settled); the steps a pour takes do not depend on S_g anyway (the fall
#: time and the step both scale with sqrt(S_g)), about 1.3e5 here. The drive's inertial force stays below 0.2 N
#: (50 granules of 4.4 g at A (2 pi f)^2 = 13 m/s^2), small against the 45 N of the loop.
REDUCED_SCENE = (
    "geometry.envelope_radius=0.005",
    "geometry.envelope_height=0.01",
    "granules.count=50",
    "numerics.mass_scaling=1000",
    "numerics.fill_mass_scaling={granules: 1, foil: auto}",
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


@pytest.mark.yade
@pytest.mark.parametrize(
    "underpressure",
    # `make test` compares at the paper's 0.06 MPa; p = 0 (the foil alone holding the packing) is in the slow set,
    # 9 runs costing 107 s on the CI machine
    [pytest.param(pressure, marks=pytest.mark.slow) if pressure == 0.0 else pressure for pressure in UNDERPRESSURES],
)
def test_reduced_quick_study_loops_agree_between_backends(yade_backend, tmp_path, underpressure):
    """Yade's steady E_d, peak force and friction per cycle inside the prediction interval of Numba's ensemble."""
    overrides = [*REDUCED_SCENE, f"loading.underpressure={underpressure}"]
    ensemble = [
        run_backend([*overrides, seed_override(seed)], "numba", tmp_path / f"numba-{seed}") for seed in ENSEMBLE_SEEDS
    ]
    yade = run_backend([*overrides, seed_override(1)], "yade", tmp_path / "yade")

    # a loop of the size the scene gives (foil-dominated, module docstring), with slip in the granules
    assert all(40.0 < member["peak_force"] < 50.0 for member in ensemble)
    assert all(member["friction_dissipation"] > 0.0 for member in ensemble)
    for name, widest in WIDEST_INTERVAL.items():
        samples = np.array([member[name] for member in ensemble])
        mean = float(samples.mean())
        half_width = prediction_half_width(samples, FALSE_ALARM)
        print(f"  {name}: numba {samples.tolist()} (mean {mean:.6g}, interval ±{half_width:.3g}), yade {yade[name]:.6g}")
        assert half_width < widest * abs(mean), (name, samples)
        assert abs(yade[name] - mean) <= half_width, (name, yade[name], samples)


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
        run_backend([*overrides, seed_override(seed)], "numba", tmp_path / f"numba-{seed}") for seed in (1, 2, 3)
    ]
    numba = {name: float(np.mean([values[name] for values in seeds])) for name in seeds[0]}
    yade = run_backend([*overrides, seed_override(1)], "yade", tmp_path / "yade")
    for name in numba:
        print(f"  {name}: numba seeds {[values[name] for values in seeds]}, mean {numba[name]:.6g}; yade "
              f"{yade[name]:.6g}, difference {100 * relative_difference(numba[name], yade[name]):.2f} %")

    assert relative_difference(numba["dissipated_energy"], yade["dissipated_energy"]) < TOLERANCE
    assert relative_difference(numba["peak_force"], yade["peak_force"]) < TOLERANCE

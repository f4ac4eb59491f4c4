"""The quick damper end to end through ``run_study``: no granule escapes, closed loops, E_d(p).

The default tests run a *reduced* quick study (REDUCED_OVERRIDES: 2 drive cycles, a shorter fill quiet time and
pressure hold) at two underpressures, 0 and 0.09 MPa, shared by all tests of the module through one fixture.
The slow test runs the full quick study (5 cycles) over 0, 0.03, 0.06, 0.09 MPa and three seeds at 0.06 MPa.

What each number means (run.nc, vppsim.analysis.loops):
* ``escaped_granules``: granules whose centre is outside the envelope's radial extent or beyond the plates;
* ``dissipated_energy``: the drive's work over a cycle from the energy ledger [J]; ``loop_area``: the sampled
  ∮ F dx of the same cycle. On a closed loop the two agree (the force history returns to its start), so the
  comparison is made on the cycles after the drive's amplitude ramp.

The energy residual of this protocol is asserted by the hard cases (tests/stability: the reference case is this
reduced quick study), which run each member with its half-step twin: in the undamped drive the residual is first
order in the step (1.2–1.5 % of the drive work at the default step, halving with it), so one run alone cannot
tell the integration error from a missing term.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from vppsim.analysis.loops import loop_area, oscillation_samples
from vppsim.engine.result import STAGE_CODES
from vppsim.pipeline import run_study
from vppsim.spec.load import load_spec
from vppsim_tests_seeds import seed_override

QUICK = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"

#: Shrinks the quick study to about a third of its cost: 2 cycles instead of 5, the fill's quiet time halved,
#: the pressure held at most 0.02 s after the ramp (the equilibrium criterion is rarely met before anyway).
REDUCED_OVERRIDES = (
    "excitation.cycles=2",
    "stages.fill.quiet_time=0.005",
    "loading.hold_max_time=0.02",
    "numerics.threads=1",
)
REDUCED_PRESSURES = (0.0, 0.09e6)

#: One worker runs the whole module under `pytest -n 2 --dist loadgroup`, so the shared runs happen once.
pytestmark = pytest.mark.xdist_group("physics-damper")


def run_quick(results_root: Path, underpressure: float, overrides=(), seed: int = 1) -> xr.Dataset:
    """Run (or reuse) the quick study at ``underpressure`` [Pa], granules placed with the suite's seed ``seed``,
    and return its run.nc, loaded."""
    spec = load_spec(QUICK, [*overrides, f"loading.underpressure={underpressure!r}", seed_override(seed)])
    outcome = run_study(spec, results_root=results_root)
    assert outcome.completed, outcome.failure
    with xr.open_dataset(outcome.directory / "run.nc") as dataset:
        return dataset.load()


@pytest.fixture(scope="module")
def reduced_runs(tmp_path_factory) -> dict[float, xr.Dataset]:
    """The reduced quick study at 0 and 0.09 MPa (seed 1), keyed by underpressure [Pa]."""
    root = tmp_path_factory.mktemp("reduced-quick")
    return {pressure: run_quick(root, pressure, REDUCED_OVERRIDES) for pressure in REDUCED_PRESSURES}


def stage_mask(dataset: xr.Dataset, name: str) -> np.ndarray:
    return dataset["stage"].values == STAGE_CODES[name]


def test_no_granule_escapes_at_009_mpa(reduced_runs):
    """At 0.09 MPa escaped_granules is 0 in every sample of the fill, pressurise and oscillate stages."""
    dataset = reduced_runs[0.09e6]
    for stage in ("fill", "pressurise", "oscillate"):
        in_stage = stage_mask(dataset, stage)
        assert in_stage.sum() > 5, stage
        assert int(dataset["escaped_granules"].values[in_stage].max()) == 0, stage
    assert float(dataset["underpressure"].values[stage_mask(dataset, "oscillate")].min()) == 0.09e6
    # and the pressure did squeeze the pack: the envelope lost volume while pressurising
    volume = dataset["envelope_volume"].values
    assert volume[stage_mask(dataset, "oscillate")][0] < volume[stage_mask(dataset, "fill")][-1]


def sampling_yardstick(dataset: xr.Dataset) -> np.ndarray:
    """Per cycle, how much the sampled loop area moves when every other sample is dropped [J]: the scale of the
    trapezoidal rule's error on this run's own force history (a loose packing rattles between samples)."""
    samples = oscillation_samples(dataset)
    time = samples["time"].values
    displacement, force = samples["displacement"].values, samples["force"].values
    moves = []
    for start, end in zip(dataset["cycle_start_time"].values, dataset["cycle_end_time"].values):
        inside = (time >= start) & (time <= end)
        x, f = displacement[inside], force[inside]
        moves.append(abs(loop_area(x, f) - loop_area(x[::2], f[::2])))
    return np.asarray(moves)


@pytest.mark.parametrize("underpressure", REDUCED_PRESSURES, ids=["0 MPa", "0.09 MPa"])
def test_loops_are_closed_with_positive_area(reduced_runs, underpressure):
    """Every cycle: ∮ F dx > 0; and after the drive's ramp the sampled loop area equals E_d, the ledger's exact
    drive work over the cycle, within 3 % or within what halving the sampling moves the area by, whichever is
    larger (inside the ramp the loop does not close: its amplitude grows over the cycle)."""
    dataset = reduced_runs[underpressure]
    area = dataset["loop_area"].values
    drive_work = dataset["dissipated_energy"].values
    assert area.size == 2
    assert np.all(area > 0.0)
    closed = dataset["in_drive_ramp"].values == 0
    assert closed.any()
    bound = np.maximum(0.03 * np.abs(drive_work), sampling_yardstick(dataset))[closed]
    assert np.all(np.abs(area - drive_work)[closed] <= bound), (area, drive_work, bound)


def test_dissipation_rises_with_underpressure(reduced_runs):
    """E_d of the last cycle at 0.09 MPa is more than 3x that at 0 (the granules lock under the foil's pressure)."""
    at_zero = float(reduced_runs[0.0]["dissipated_energy"].values[-1])
    at_009 = float(reduced_runs[0.09e6]["dissipated_energy"].values[-1])
    assert at_009 > 3.0 * at_zero


@pytest.mark.slow
def test_dissipation_per_cycle_rises_over_four_underpressures(tmp_path):
    """Full quick study (5 cycles, seed 1): mean E_d of the steady cycles strictly rises over 0, 0.03, 0.06, 0.09 MPa,
    and each step is larger than the seed-to-seed spread measured at 0.06 MPa (seeds 1, 2, 3)."""
    pressures = (0.0, 0.03e6, 0.06e6, 0.09e6)
    energies = []
    for pressure in pressures:
        dataset = run_quick(tmp_path, pressure)
        assert int(dataset["escaped_granules"].values.max()) == 0
        energies.append(float(dataset["dissipated_energy"].values[2:].mean()))
    seeds = [energies[2]] + [
        float(run_quick(tmp_path, 0.06e6, seed=seed)["dissipated_energy"].values[2:].mean()) for seed in (2, 3)
    ]
    spread = max(seeds) - min(seeds)
    steps = np.diff(energies)
    assert np.all(steps > 0.0), energies
    assert np.all(steps > spread), (energies, seeds)

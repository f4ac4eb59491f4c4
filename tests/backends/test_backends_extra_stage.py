"""A stage registered from outside the driver (tests/backends/settle_stage.py) and named in the spec runs on both
backends: registering it touched only the driver's stage list and the spec, no backend code. Both backends run
the same driver, so they take the same steps and sample at the same instants."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from vppsim.engine import driver
from vppsim.engine.registry import get_backend
from vppsim.errors import UserError
from vppsim.scene.build import build_protocol, build_scene
from vppsim.spec.load import load_spec
from vppsim.store.dataset import result_to_dataset

QUICK_STUDY = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"
SETTLE_TIME = 0.004  # s
#: The settle stage between pressurise and drive (on the backends' foil-only run, conftest.FOIL_ONLY_OVERRIDES),
#: the drive's one cycle without the amplitude ramp: a single ramped cycle holds no full cycle of the sine, so
#: the quasi-static indicators below could not be measured. The envelope is inflated (10 kPa of overpressure):
#: an empty net under an underpressure collapses, and with the drive undamped which way it buckles is set by
#: rounding (moving the free positions by 1e-15 relative changed force_fixed by 1.7 %), so the two backends
#: could only be compared on a path that does not amplify their different sums.
SETTLE_OVERRIDES = (
    "stages.order=[build, fill, pressurise, settle, oscillate]",
    f"stages.options={{settle: {{duration: {SETTLE_TIME}}}}}",
    "excitation.ramp_cycles=0",
    "loading.underpressure=-0.01e6",
)


@pytest.fixture(scope="module")
def settle_stage():
    """The settle stage's module, imported from its file (as a user's own module would be) and registered;
    unregistered afterwards so other tests see the built-in stages only."""
    path = Path(__file__).with_name("settle_stage.py")
    specification = importlib.util.spec_from_file_location("vppsim_tests_settle_stage", path)
    module = importlib.util.module_from_spec(specification)
    sys.modules[specification.name] = module
    specification.loader.exec_module(module)
    yield module.SettleStage
    driver.STAGES.pop("settle")
    sys.modules.pop(specification.name)


@pytest.fixture(scope="module")
def extra_stage_runs(settle_stage, yade_backend, foil_only_overrides):
    """(numba result, yade result, time step) of the spec with the settle stage."""
    spec = load_spec(QUICK_STUDY, (*foil_only_overrides, *SETTLE_OVERRIDES))
    scene, protocol = build_scene(spec), build_protocol(spec)
    numba = get_backend("numba").run(scene, protocol)
    yade = yade_backend.run(scene, protocol)
    return numba, yade, numba.attrs["time_step"]


def test_an_unregistered_stage_or_a_wrong_order_is_refused():
    with pytest.raises(UserError, match="unknown stage 'settle'"):
        build_protocol(load_spec(QUICK_STUDY, SETTLE_OVERRIDES))
    with pytest.raises(UserError, match="must start with build"):
        build_protocol(load_spec(QUICK_STUDY, ("stages.order=[build, oscillate, pressurise]",)))


@pytest.mark.yade
def test_a_registered_stage_runs_between_pressurise_and_drive_on_both_backends(settle_stage, extra_stage_runs):
    numba, yade, time_step = extra_stage_runs
    settle_code = driver.stage_names().index("settle")
    for result in (numba, yade):
        assert result.completed, result.failure
        assert [stage.name for stage in result.stages] == ["build", "pressurise", "settle", "oscillate"]
        settle = result.stages[2]
        assert settle.steps == math.ceil(SETTLE_TIME / time_step - 1e-9)
        assert settle.note == f"settled {SETTLE_TIME:.4g} s"
        codes = [int(code) for code in result.stage]
        first_seen = list(dict.fromkeys(codes))
        assert first_seen == [0, 2, settle_code, 3]
        assert codes == sorted(codes, key=first_seen.index)  # each stage's samples in one block, in order
        dataset = result_to_dataset(result, spec_yaml="", spec_hash="", study_name="extra", seed=1)
        assert dataset["stage"].attrs["flag_meanings"].split()[settle_code] == "settle"
    # one driver: the same samples at the same instants (the Numba engine sums its steps' time, Yade multiplies
    # its step count: they differ by rounding), the same stage lengths
    np.testing.assert_allclose(numba.time, yade.time, rtol=1e-12, atol=0.0)
    np.testing.assert_array_equal(numba.stage, yade.stage)
    assert [s.steps for s in numba.stages] == [s.steps for s in yade.stages]
    # the pressure the settle stage holds is the pressurise stage's target, on both
    for result in (numba, yade):
        held = result.series["underpressure"][result.stage == settle_code]
        assert np.all(held == result.series["underpressure"][result.stage == 2][-1]) and held[0] != 0.0


@pytest.mark.yade
def test_the_fixed_side_force_agrees_between_backends(extra_stage_runs):
    """force_fixed (the damper's force on its fixed rings) of the foil-only run, Numba against Yade: both
    backends integrate the same laws on this deterministic (granule-free) path, so the histories agree to the
    1 % that bounds the backends' other comparisons, and so do their quasi-static indicators (the light foil net
    at 100 Hz is far from quasi-static: the fixed side sees about 0.2 of the peak force less than the drive)."""
    from vppsim.analysis.loops import cycle_metrics_from_arrays

    numba, yade, _ = extra_stage_runs
    reference = numba.series["force_fixed"]
    assert np.max(np.abs(reference)) > 0.0
    assert np.max(np.abs(yade.series["force_fixed"] - reference)) <= 0.01 * np.max(np.abs(reference))
    indicators = []
    for result in (numba, yade):
        drive = result.stage == 3
        metrics = cycle_metrics_from_arrays(
            result.time[drive], result.series["displacement"][drive], result.series["force"][drive],
            frequency=100.0, fixed_force=result.series["force_fixed"][drive],
        )
        indicators.append(metrics["quasi_static_indicator"].values)
    assert np.all(np.isfinite(indicators[0])) and np.all(indicators[0] > 0.0)
    np.testing.assert_allclose(indicators[1], indicators[0], rtol=0.1)

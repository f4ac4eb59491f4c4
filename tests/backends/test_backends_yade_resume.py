"""The Yade backend resumes too: a run killed (with its Yade process) in its drive and run again with the same
restart directory goes on from the driver's last checkpoint (Yade's O.save + the script's own state), and ends
with the histories of an uninterrupted run: the samples before the checkpoint bit for bit, those after to a
rounding-level tolerance (:data:`ROUNDING`). O.load rebuilds Yade's interaction container, whose order its
sums (the bond law's energies, the forces on a body) may take in another order than the uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vppsim.engine.driver import HISTORY_NAMES, latest_checkpoint
from vppsim.scene.build import build_protocol, build_scene
from vppsim.spec.load import load_spec

QUICK_STUDY = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"
#: A restart checkpoint every 0.5 s of wall time, on the backends' foil-only run (conftest.FOIL_ONLY_OVERRIDES).
RESTART_OVERRIDES = ("output.restart_interval=0.5",)
KILLED_RUN = """
import sys
from vppsim.engine.yade.backend import YadeBackend
from vppsim.scene.build import build_protocol, build_scene
from vppsim.spec.load import load_spec
spec = load_spec(sys.argv[1], sys.argv[3:])
YadeBackend(threads=1).run(build_scene(spec), build_protocol(spec), restart=sys.argv[2])
"""
CHECKPOINT_WAIT = 300.0  # s
#: Largest difference after the resume, relative to the history's largest magnitude. Measured on this (foil
#: only, not chaotic) scene: 1 sample of 261 off by one rounding in the elastic energy (2e-16), every other
#: history bit for bit; with the drive undamped (a variant tried) the force differed by up to 2e-13 from the
#: 39th sample after the resume on.
ROUNDING = 1e-9


def oscillate_checkpoint(restart: Path) -> dict | None:
    checkpoint = latest_checkpoint(str(restart))
    if checkpoint is None:
        return None
    try:
        position = json.loads((Path(checkpoint) / "driver.json").read_text())
    except (OSError, ValueError):
        return None
    inside = position["stage_name"] == "oscillate" and position["in_stage"] and position["segment_done"] > 0
    return position if inside else None


@pytest.mark.yade
def test_a_killed_yade_run_resumes_from_its_checkpoint(yade_backend, foil_only_overrides, tmp_path):
    overrides = (*foil_only_overrides, *RESTART_OVERRIDES)
    spec = load_spec(QUICK_STUDY, overrides)
    scene, protocol = build_scene(spec), build_protocol(spec)
    uninterrupted = yade_backend.run(scene, protocol)

    restart = tmp_path / "restart"
    process = subprocess.Popen([sys.executable, "-c", KILLED_RUN, str(QUICK_STUDY), str(restart), *overrides],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + CHECKPOINT_WAIT
        position = None
        while position is None and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
            position = oscillate_checkpoint(restart)
        assert position is not None, "no restart checkpoint inside the drive appeared before the run ended"
    finally:
        os.killpg(process.pid, signal.SIGKILL)  # the backend and its Yade process
        process.wait()

    resumed = yade_backend.run(scene, protocol, restart=restart)
    assert resumed.completed, resumed.failure
    assert "resumed_from" in resumed.attrs and "oscillate" in resumed.attrs["resumed_from"]
    assert [s.steps for s in resumed.stages] == [s.steps for s in uninterrupted.stages]
    np.testing.assert_array_equal(resumed.time, uninterrupted.time)
    before = resumed.time <= position["time"]
    for name in HISTORY_NAMES:
        # the samples before the checkpoint come back from the recorder as they were
        np.testing.assert_array_equal(resumed.series[name][before], uninterrupted.series[name][before], name)
        scale = float(np.max(np.abs(uninterrupted.series[name]))) or 1.0
        np.testing.assert_allclose(resumed.series[name], uninterrupted.series[name], rtol=0.0,
                                   atol=ROUNDING * scale, err_msg=name)

"""Runtime guard: a time step far above the stability limit stops the run with the cause and the fix named."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.engine.numba.simulation import SimulationUnstable
from vppsim.scene.primitives import column_scene


def packed_column(scenes):
    scene = column_scene(200)
    critical = math.sqrt(scenes.sphere_mass() / (scene.materials.young_modulus[0] * scenes.RADIUS))
    return scene, critical


@pytest.mark.parametrize("factor", [3.0, 30.0])
def test_time_step_far_above_the_limit_trips_the_overlap_guard(scenes, factor):
    """dt = 3 and 30 √(m/k_n): the packed column explodes; the overlap guard stops it within 1000 steps."""
    scene, critical = packed_column(scenes)
    sim = scenes.simulation(scene, factor * critical, local_damping=0.3)
    with pytest.raises(SimulationUnstable) as failure:
        sim.advance(1000)
    message = str(failure.value)
    assert "overlap" in message and "exceeded the guard 0.05" in message  # what happened
    assert "time step" in message  # the likely cause
    assert "time_step_safety" in message  # the fix, by the spec field to change
    assert sim.steps < 1000
    assert np.isfinite(sim.bodies.position).all()  # stopped before the numbers ran away


def test_time_step_far_above_the_limit_without_overlap_guard_is_caught_as_non_finite(scenes):
    """With the overlap guard disabled the run diverges to inf/NaN: the finite check names cause and fix."""
    scene, critical = packed_column(scenes)
    sim = scenes.simulation(scene, 30.0 * critical, local_damping=0.0, max_overlap_ratio=math.inf)
    with pytest.raises(SimulationUnstable) as failure:
        sim.advance(3000)
    message = str(failure.value)
    assert "non-finite" in message and "diverged" in message
    assert "time step above the stability limit" in message
    assert "time_step_safety" in message


def test_stable_time_step_passes_the_guard(scenes):
    """The same column at 0.2 √(m/k_n) runs 3000 steps with overlaps far below the guard."""
    scene, critical = packed_column(scenes)
    sim = scenes.simulation(scene, 0.2 * critical, local_damping=0.3)
    sim.advance(3000)
    assert sim.max_overlap_ratio_now() < 1e-3

"""The loop distance on analytic loops: zero for the same loop, each term the relative error it names, the
branches cut where the drive turns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.analysis.loops import cycle_metrics_from_arrays
from vppsim.fit.distance import GRID_POINTS, loop_distance, loop_shape, mean_shape

FREQUENCY = 20.0  # Hz
AMPLITUDE = 4e-4  # m
STIFFNESS = 6e4  # N/m
DAMPING = 30.0  # N s/m


def ellipse(stiffness=STIFFNESS, damping=DAMPING, cycles=4, samples_per_cycle=200):
    """(time, displacement, force, metrics) of the viscous loop F = k x + c dx/dt under x = A sin(2 pi f t)."""
    omega = 2 * math.pi * FREQUENCY
    time = np.arange(cycles * samples_per_cycle + 1) / (samples_per_cycle * FREQUENCY)
    displacement = AMPLITUDE * np.sin(omega * time)
    force = stiffness * displacement + damping * AMPLITUDE * omega * np.cos(omega * time)
    return time, displacement, force, cycle_metrics_from_arrays(time, displacement, force, frequency=FREQUENCY)


def test_the_branches_are_the_two_halves_of_the_ellipse():
    time, displacement, force, metrics = ellipse()
    shape = loop_shape(time, displacement, force, metrics)
    assert shape.grid.shape == shape.rising.shape == shape.falling.shape == (GRID_POINTS,)
    omega = 2 * math.pi * FREQUENCY
    viscous = DAMPING * omega * np.sqrt(AMPLITUDE**2 - shape.grid**2)
    # Rising (dx/dt > 0) carries +c|dx/dt|, falling -c|dx/dt|, both around the elastic line k x.
    np.testing.assert_allclose(shape.rising, STIFFNESS * shape.grid + viscous, rtol=0, atol=2e-3 * viscous.max())
    np.testing.assert_allclose(shape.falling, STIFFNESS * shape.grid - viscous, rtol=0, atol=2e-3 * viscous.max())
    # E_d is the loop area, pi c omega A^2 for the ellipse.
    assert shape.loop_area == pytest.approx(math.pi * DAMPING * omega * AMPLITUDE**2, rel=1e-3)
    assert shape.amplitude == pytest.approx(AMPLITUDE, rel=1e-6)


def test_same_loop_is_at_distance_zero_and_a_scaled_loop_at_its_relative_errors():
    time, displacement, force, metrics = ellipse()
    measured = loop_shape(time, displacement, force, metrics)
    assert loop_distance(measured, measured).total == 0.0
    scaled = loop_shape(time, displacement, 1.1 * force,
                        cycle_metrics_from_arrays(time, displacement, 1.1 * force, frequency=FREQUENCY), measured.grid)
    distance = loop_distance(scaled, measured)
    # Every force 10 % larger: the RMS force error, E_d and k_sec are each 10 % off.
    assert distance.force == pytest.approx(0.1, rel=1e-9)
    assert distance.loop_area == pytest.approx(0.1, rel=1e-6)
    assert distance.secant_stiffness == pytest.approx(0.1, rel=1e-6)
    assert distance.total == pytest.approx(0.3, rel=1e-6)


def test_a_stiffer_loop_moves_the_force_and_stiffness_terms_not_the_energy():
    time, displacement, force, metrics = ellipse()
    measured = loop_shape(time, displacement, force, metrics)
    stiffer = loop_shape(*ellipse(stiffness=1.2 * STIFFNESS), grid=measured.grid)
    distance = loop_distance(stiffer, measured)
    assert distance.loop_area == pytest.approx(0.0, abs=1e-3)
    assert distance.secant_stiffness > 0.05
    assert distance.force > 0.05


def test_the_mean_of_seeds_averages_branches_and_metrics():
    time, displacement, force, metrics = ellipse()
    low = loop_shape(time, displacement, 0.9 * force, cycle_metrics_from_arrays(time, displacement, 0.9 * force,
                                                                              frequency=FREQUENCY))
    high = loop_shape(time, displacement, 1.1 * force, cycle_metrics_from_arrays(time, displacement, 1.1 * force,
                                                                               frequency=FREQUENCY), low.grid)
    middle = loop_shape(time, displacement, force, metrics, low.grid)
    averaged = mean_shape([low, high])
    np.testing.assert_allclose(averaged.rising, middle.rising, rtol=1e-12)
    assert averaged.loop_area == pytest.approx(middle.loop_area, rel=1e-12)
    assert loop_distance(averaged, middle).total == pytest.approx(0.0, abs=1e-9)

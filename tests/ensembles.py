"""Statistics of ensembles of chaotic runs, shared by the tests that compare them (stability, backends).

A DEM loop's numbers move with every perturbation of its trajectory, so the suite compares ensembles and judges
a difference against a spread measured in the same run, with a stated false-alarm probability.
"""

from __future__ import annotations

import math

import numpy as np


def student_t_quantile(probability: float, degrees_of_freedom: int) -> float:
    """The ``probability`` quantile (> 0.5) of Student's t distribution: bisection on its CDF, integrated with
    Simpson's rule from the density (enough for 4 significant digits)."""
    nu = float(degrees_of_freedom)
    scale = math.exp(math.lgamma((nu + 1) / 2) - math.lgamma(nu / 2)) / math.sqrt(nu * math.pi)

    def cdf(x: float) -> float:
        t = np.linspace(0.0, x, 4001)
        density = scale * (1.0 + t * t / nu) ** (-(nu + 1) / 2)
        h = t[1] - t[0]
        return 0.5 + h / 3 * (density[0] + density[-1] + 4 * density[1:-1:2].sum() + 2 * density[2:-1:2].sum())

    low, high = 0.0, 1000.0
    for _ in range(60):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if cdf(middle) < probability else (low, middle)
    return 0.5 * (low + high)


def prediction_half_width(samples, false_alarm: float) -> float:
    """Half-width of the two-sided prediction interval of one more draw from the distribution of ``samples``
    (normal, mean and spread estimated from them): t quantile × s × √(1 + 1/n). A new draw falls outside it with
    probability ``false_alarm``."""
    values = np.asarray(samples, dtype=np.float64)
    n = values.size
    if n < 3:
        raise ValueError(f"a prediction interval needs at least 3 samples, got {n}")
    quantile = student_t_quantile(1.0 - false_alarm / 2, n - 1)
    return float(quantile * values.std(ddof=1) * math.sqrt(1.0 + 1.0 / n))

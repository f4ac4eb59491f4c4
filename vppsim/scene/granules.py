"""Loose granules seeded inside and above the envelope (paper §3, stage 2), deterministic per numerics.seed.

Placement: a hexagonal close-packed lattice (ABAB layers) of spacing ``2 r_max (1 + RELATIVE_GAP)``, clipped
to a vertical column around the axis, filled layer by layer from just above the bottom plate upward, through
the envelope and above it, until the requested number of granules is placed. Each site is then jittered by a
random vector of norm at most ``JITTER_FRACTION_OF_GAP × RELATIVE_GAP × r_max``, which keeps every gap
positive: two granules stay at least ``2 r_max + 2 (1 − JITTER_FRACTION_OF_GAP) RELATIVE_GAP r_max`` apart.

The column radius leaves the same clearance to the envelope: ``R_inner − r_max (1 + RELATIVE_GAP)`` with
R_inner = s_rm − r_kf for the foil (a granule centre at axial distance ρ is at least s_rm − ρ from every foil
sphere centre) and s_r for the rigid cylinder. Lattice layers closer than ``r_max (1 + RELATIVE_GAP)`` to the
fill membrane are skipped, so no granule starts astride it.

Random draws from ``numpy.random.default_rng(seed)``: first the radii (uniform in r (1 ± spread)), then the
jitter, so the same spec always gives the same arrays.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from vppsim.scene.envelope import LatticeDimensions
from vppsim.scene.walls import bottom_plate_height, top_plate_height
from vppsim.spec.study import StudySpec

RANDOM_PACKING_FRACTION = 0.62  # solid fraction of granules poured into a container (random loose-to-close packing)
FILL_MARGIN = 1.3  # 'fill' seeds this many times the granules that fit, so the fill stage ends with a surplus
RELATIVE_GAP = 0.1  # lattice spacing is 2 r_max (1 + gap)
JITTER_FRACTION_OF_GAP = 0.4  # jitter norm bound as a fraction of the gap r_max * RELATIVE_GAP


@dataclasses.dataclass
class GranuleSeeding:
    """Seeded granules. positions (n, 3) m; radii (n,) m; granules_estimate: how many fit in the envelope
    (fill volume × RANDOM_PACKING_FRACTION / mean granule volume); fill_volume: that volume [m³];
    column_radius: the largest axial distance of a seeded centre before jitter [m]."""

    positions: np.ndarray
    radii: np.ndarray
    granules_estimate: int
    fill_volume: float
    column_radius: float

    @property
    def n_granules(self) -> int:
        return int(self.radii.shape[0])


def envelope_inner_radius(spec: StudySpec, dimensions: LatticeDimensions) -> float:
    """Radius of the free space inside the envelope [m]: s_rm − r_kf (foil) or s_r (rigid)."""
    if spec.geometry.envelope == "rigid":
        return spec.geometry.envelope_radius
    return dimensions.s_rm - dimensions.sphere_radius


def fill_volume(spec: StudySpec, dimensions: LatticeDimensions) -> float:
    """Volume the granules can fill [m³]: π R_inner² × (top plate z − bottom plate z)."""
    height = top_plate_height(dimensions) - bottom_plate_height(dimensions)
    return math.pi * envelope_inner_radius(spec, dimensions) ** 2 * height


def mean_granule_volume(radius: float, spread: float) -> float:
    """Mean volume [m³] of spheres with radii uniform in r (1 ± spread): (4/3) π r³ (1 + spread²)."""
    return 4.0 / 3.0 * math.pi * radius**3 * (1.0 + spread**2)


def granules_that_fit(spec: StudySpec, dimensions: LatticeDimensions) -> int:
    """Estimated number of granules a full envelope holds: fill volume × 0.62 / mean granule volume."""
    volume = fill_volume(spec, dimensions) * RANDOM_PACKING_FRACTION
    return int(volume / mean_granule_volume(spec.granules.radius, spec.granules.radius_spread))


def granule_count(spec: StudySpec, dimensions: LatticeDimensions) -> int:
    """How many granules to seed: the spec's integer, 0 for 'none', or for 'fill' FILL_MARGIN × those that fit."""
    count = spec.granules.count
    if count == "none":
        return 0
    if count == "fill":
        return math.ceil(FILL_MARGIN * granules_that_fit(spec, dimensions))
    return int(count)


def _hexagonal_layer(spacing: float, column_radius: float, layer: int) -> np.ndarray:
    """(m, 2) x, y of one HCP layer (A for even ``layer``, B for odd) inside a disc of ``column_radius``."""
    half = spacing / 2.0
    n_across = int(column_radius / half) + 2
    i, j = np.meshgrid(np.arange(-n_across, n_across + 1), np.arange(-n_across, n_across + 1), indexing="ij")
    x = (2 * i + (j + layer) % 2) * half
    y = math.sqrt(3.0) * (j + (layer % 2) / 3.0) * half
    inside = x**2 + y**2 <= column_radius**2
    return np.stack([x[inside], y[inside]], axis=1)


def seed_granules(spec: StudySpec, dimensions: LatticeDimensions) -> GranuleSeeding:
    """Loose, non-overlapping granules inside and above the envelope (see module docstring).

    Raises ValueError when the granules are too large for the envelope.
    """
    granules = spec.granules
    count = granule_count(spec, dimensions)
    largest_radius = granules.radius * (1.0 + granules.radius_spread)
    clearance = largest_radius * (1.0 + RELATIVE_GAP)
    column_radius = envelope_inner_radius(spec, dimensions) - clearance
    if column_radius < 0.0:
        raise ValueError(
            f"granules of radius up to {largest_radius:g} m do not fit in an envelope of inner radius "
            f"{envelope_inner_radius(spec, dimensions):g} m"
        )
    spacing = 2.0 * clearance
    layer_spacing = spacing * math.sqrt(2.0 / 3.0)  # HCP: (2 √6 / 3) × half-spacing
    membrane = top_plate_height(dimensions)
    lowest = bottom_plate_height(dimensions) + clearance

    layers = []
    placed = 0
    layer = 0
    while placed < count:
        height = lowest + layer * layer_spacing
        if abs(height - membrane) >= clearance:
            xy = _hexagonal_layer(spacing, column_radius, layer)
            layers.append(np.column_stack([xy, np.full(xy.shape[0], height)]))
            placed += xy.shape[0]
        layer += 1
    sites = np.concatenate(layers)[:count] if layers else np.empty((0, 3))

    generator = np.random.default_rng(spec.numerics.seed)
    radii = generator.uniform(
        granules.radius * (1.0 - granules.radius_spread), largest_radius, size=count
    )
    jitter_bound = JITTER_FRACTION_OF_GAP * RELATIVE_GAP * largest_radius
    jitter = generator.uniform(-1.0, 1.0, size=(count, 3)) * (jitter_bound / math.sqrt(3.0))  # |jitter| <= bound
    return GranuleSeeding(
        positions=sites + jitter,
        radii=radii,
        granules_estimate=granules_that_fit(spec, dimensions),
        fill_volume=fill_volume(spec, dimensions),
        column_radius=column_radius,
    )

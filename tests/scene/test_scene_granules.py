"""Granule seeding: deterministic, loose, inside the envelope, clear of the foil and the walls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.scene.build import build_scene
from vppsim.scene.envelope import lattice_dimensions
from vppsim.scene.granules import (
    FILL_MARGIN,
    RANDOM_PACKING_FRACTION,
    fill_volume,
    granules_that_fit,
    seed_granules,
)
from vppsim.scene.scene import ParticleKind, WallKind


def pairwise_gaps(positions_a, radii_a, positions_b, radii_b):
    """(n_a, n_b) surface-to-surface distances, the obvious dense way."""
    distance = np.linalg.norm(positions_a[:, None, :] - positions_b[None, :, :], axis=2)
    return distance - radii_a[:, None] - radii_b[None, :]


def test_same_seed_same_granules_other_seed_other(make_quick_spec):
    spec = make_quick_spec(granules={"radius_spread": 0.2})
    dimensions = lattice_dimensions(spec.geometry)
    first, again = seed_granules(spec, dimensions), seed_granules(spec, dimensions)
    np.testing.assert_array_equal(first.positions, again.positions)
    np.testing.assert_array_equal(first.radii, again.radii)
    other = seed_granules(make_quick_spec(granules={"radius_spread": 0.2}, numerics={"seed": 2}), dimensions)
    assert other.positions.shape == first.positions.shape
    assert not np.array_equal(other.positions, first.positions)
    assert not np.array_equal(other.radii, first.radii)


@pytest.mark.parametrize("spread", [0.0, 0.3])
def test_no_initial_overlaps_in_foil_scene(make_quick_spec, spread):
    scene = build_scene(make_quick_spec(granules={"radius_spread": spread}))
    granule = scene.kind == ParticleKind.GRANULE
    positions, radii = scene.positions[granule], scene.radii[granule]
    assert positions.shape[0] > 100

    between = pairwise_gaps(positions, radii, positions, radii)
    np.fill_diagonal(between, np.inf)
    assert between.min() > 0.0
    with_foil = pairwise_gaps(positions, radii, scene.positions[~granule], scene.radii[~granule])
    assert with_foil.min() > 0.0

    planes = {plane.kind: plane for plane in scene.planes}
    bottom = planes[WallKind.BOTTOM_PLATE]
    assert np.all((positions - bottom.point) @ bottom.normal > radii)
    membrane_height = planes[WallKind.FILL_MEMBRANE].point[2]
    assert np.all(np.abs(positions[:, 2] - membrane_height) > radii)  # none starts astride the membrane
    # granules start both inside the envelope and above it
    assert np.any(positions[:, 2] < membrane_height) and np.any(positions[:, 2] > membrane_height)

    axial = np.hypot(positions[:, 0], positions[:, 1])
    inner = scene.lattice.s_rm - scene.radii[0]
    assert np.all(axial + radii < inner)


def test_radii_follow_the_spread(make_quick_spec):
    scene = build_scene(make_quick_spec(granules={"radius_spread": 0.2}))
    radii = scene.radii[scene.kind == ParticleKind.GRANULE]
    assert radii.min() >= 0.0005 * 0.8 and radii.max() <= 0.0005 * 1.2
    assert radii.std() > 0.0005 * 0.05
    mono = build_scene(make_quick_spec())
    np.testing.assert_array_equal(mono.radii[mono.kind == ParticleKind.GRANULE], 0.0005)


def test_rigid_scene_granules_inside_cylinder_and_no_overlap(make_quick_spec):
    scene = build_scene(make_quick_spec(geometry={"envelope": "rigid"}, granules={"radius_spread": 0.1}))
    assert scene.n_foil == 0 and scene.cylinder is not None
    axial = np.hypot(scene.positions[:, 0], scene.positions[:, 1])
    assert np.all(axial + scene.radii < scene.cylinder.radius)
    between = pairwise_gaps(scene.positions, scene.radii, scene.positions, scene.radii)
    np.fill_diagonal(between, np.inf)
    assert between.min() > 0.0


def test_counts(make_quick_spec, table1_spec):
    dimensions = lattice_dimensions(table1_spec.geometry)
    estimate = granules_that_fit(table1_spec, dimensions)
    volume = fill_volume(table1_spec, dimensions)
    inner = dimensions.s_rm - dimensions.sphere_radius
    assert volume == pytest.approx(math.pi * inner**2 * (199 - 3) * dimensions.sphere_radius)
    assert estimate == int(volume * RANDOM_PACKING_FRACTION / (4 / 3 * math.pi * 0.001**3))
    seeded = seed_granules(table1_spec, dimensions)
    assert seeded.n_granules == math.ceil(FILL_MARGIN * estimate)
    assert seeded.granules_estimate == estimate

    quick = make_quick_spec(granules={"count": 57})
    assert build_scene(quick).n_granules == 57
    none = build_scene(make_quick_spec(granules={"count": "none"}))
    assert none.n_granules == 0 and none.n_foil > 0


def test_granules_too_large_for_the_seeding_column_are_refused(make_quick_spec):
    # the spec admits a granule as wide as the clear diameter; seeding also needs the lattice gap around it
    with pytest.raises(ValueError, match="do not fit"):
        build_scene(make_quick_spec(granules={"radius": 0.0036}))

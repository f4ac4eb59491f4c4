"""The envelope lattice of Eqs 7–10, its links and pressure centres (Eqs 3–4), foil stiffness and mass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.scene.envelope import (
    build_envelope,
    floor_with_tolerance,
    foil_link_law,
    foil_sphere_mass,
    foil_sphere_modulus,
    lattice_dimensions,
    membrane_equivalent_modulus,
    site_index_grid,
    tributary_area_vectors,
)
from vppsim.scene.scene import ParticleKind
from vppsim.spec.study import FoilSpec, GeometrySpec


def naive_links(n_kfc: int, n_kfh: int) -> set[tuple[int, int]]:
    """The slow obvious twin: walk every site, link it to its existing right and upper neighbours."""
    index = {}
    for k in range(n_kfc):
        for j in range(2, n_kfh):
            if not (k % 2 == 0 and j % 2 == 0):
                index[(k, j)] = len(index)
    links = set()
    for (k, j), i in index.items():
        for neighbour in (((k + 1) % n_kfc, j), (k, j + 1)):
            if neighbour in index:
                links.add(tuple(sorted((i, index[neighbour]))))
    return links


@pytest.fixture(scope="module")
def table1_envelope():
    return build_envelope(GeometrySpec(), fixed_rows=1, driven_rows=3)


def test_table1_counts(table1_envelope):
    lattice = table1_envelope.lattice
    assert (lattice.n_kfc, lattice.n_kfh) == (125, 100)
    assert table1_envelope.n_particles == 9163
    assert np.count_nonzero(table1_envelope.kind == ParticleKind.FOIL_CENTRE) == 3038
    # the 62 centres of the top row j = 99 lack their upper neighbour: 62 x 48 pressure centres
    assert lattice.centres.shape == (62 * 48,)
    # circumferential links: 49 odd rows x 125 (seam included); height links: 62 odd columns x 97
    assert lattice.links.shape == (49 * 125 + 62 * 97, 2) == (12139, 2)
    positions = table1_envelope.positions
    np.testing.assert_allclose(np.hypot(positions[:, 0], positions[:, 1]), lattice.s_rm, rtol=1e-14)
    np.testing.assert_allclose(positions[:, 2], 2 * lattice.site_j * 0.00025, rtol=1e-14)
    angle = np.arctan2(positions[:, 1], positions[:, 0]) % (2 * np.pi)
    np.testing.assert_allclose(angle, lattice.site_k * lattice.phi, atol=1e-12)
    # the paper's loop order: k outer, j inner
    assert (lattice.site_k[0], lattice.site_j[0], lattice.site_j[1]) == (0, 3, 5)
    assert np.all(np.diff(lattice.site_k) >= 0)


def test_floor_tolerance_keeps_exact_quotients():
    assert floor_with_tolerance(99.99999999999999) == 100
    assert floor_with_tolerance(99.5) == 99
    assert math.floor(0.3 / (2 * 0.0001)) == 1499  # the naive floor drops one
    assert lattice_dimensions(GeometrySpec(envelope_height=0.3, foil_sphere_radius=0.0001)).n_kfh == 1500


def test_eq7_chord_is_one_diameter(table1_envelope):
    lattice = table1_envelope.lattice
    assert 2 * lattice.s_rm * math.sin(lattice.phi / 2) == pytest.approx(2 * 0.00025, rel=1e-14)


@pytest.mark.parametrize("radius", [0.0041, 0.004])  # n_kfc = 51 (odd, with a seam) and 50 (even)
def test_links_match_naive_twin_and_have_rest_length(radius):
    geometry = GeometrySpec(envelope_radius=radius, envelope_height=0.012)
    envelope = build_envelope(geometry, fixed_rows=1, driven_rows=3)
    lattice = envelope.lattice
    links = {tuple(sorted(pair)) for pair in lattice.links.tolist()}
    assert len(links) == lattice.links.shape[0]
    assert links == naive_links(lattice.n_kfc, lattice.n_kfh)

    first, second = lattice.links.T
    length = np.linalg.norm(envelope.positions[first] - envelope.positions[second], axis=1)
    around = lattice.site_j[first] == lattice.site_j[second]
    along = lattice.site_k[first] == lattice.site_k[second]
    assert np.all(around ^ along)
    np.testing.assert_allclose(length[around], 2 * geometry.foil_sphere_radius, rtol=1e-12)
    np.testing.assert_allclose(length[along], 2 * geometry.foil_sphere_radius, rtol=1e-12)
    np.testing.assert_array_equal(lattice.link_rest_length, 2 * geometry.foil_sphere_radius)


def test_seam_links_join_last_and_first_column_at_odd_rows(table1_envelope):
    lattice = table1_envelope.lattice
    k_first, k_second = lattice.site_k[lattice.links].T
    seam = ((k_first == 124) & (k_second == 0)) | ((k_first == 0) & (k_second == 124))
    assert np.count_nonzero(seam) == 49
    assert np.all(lattice.site_j[lattice.links[seam, 0]] % 2 == 1)


@pytest.mark.parametrize("height", [0.012, 0.0125])  # top row 23 (odd) and 24 (even)
def test_every_centre_has_four_neighbours_but_the_odd_top_row(height):
    envelope = build_envelope(GeometrySpec(envelope_radius=0.0041, envelope_height=height), 1, 3)
    lattice = envelope.lattice
    k, j = lattice.site_k, lattice.site_j
    both_odd = np.flatnonzero((k % 2 == 1) & (j % 2 == 1))
    top_row = lattice.n_kfh - 1
    expected = both_odd[j[both_odd] != top_row] if top_row % 2 == 1 else both_odd
    np.testing.assert_array_equal(np.sort(lattice.centres), expected)

    grid = site_index_grid(lattice_dimensions(GeometrySpec(envelope_radius=0.0041, envelope_height=height)))
    ck, cj = k[lattice.centres], j[lattice.centres]
    expected_neighbours = np.stack(
        [grid[(ck + 1) % lattice.n_kfc, cj], grid[ck, cj + 1], grid[ck - 1, cj], grid[ck, cj - 1]], axis=1
    )
    np.testing.assert_array_equal(lattice.centre_neighbours, expected_neighbours)
    centre_positions = envelope.positions[lattice.centres][:, None]
    arm = np.linalg.norm(envelope.positions[lattice.centre_neighbours] - centre_positions, axis=2)
    np.testing.assert_allclose(arm, 2 * 0.00025, rtol=1e-12)


def test_tributary_areas_cover_the_lateral_area_less_the_seam(table1_envelope):
    lattice = table1_envelope.lattice
    areas = tributary_area_vectors(table1_envelope.positions, lattice.centres, lattice.centre_neighbours)
    magnitude = np.linalg.norm(areas, axis=1)
    r_kf = 0.00025
    np.testing.assert_allclose(magnitude, 16 * r_kf**2 * math.cos(lattice.phi / 2), rtol=1e-12)
    # pressure centres span rows 3..97: their cells reach from row 2 to row 98
    height_spanned = 2 * r_kf * (98 - 2)
    ratio = magnitude.sum() / (2 * math.pi * lattice.s_rm * height_spanned)
    assert ratio == pytest.approx(1.0, abs=0.02)
    seam_deficit = 1 / lattice.n_kfc  # one column width of 125 has no centre
    assert ratio == pytest.approx(1.0 - seam_deficit, abs=1e-3)  # measured 0.99158
    polygon = math.sin(math.pi / lattice.n_kfc) / (math.pi / lattice.n_kfc)
    assert ratio == pytest.approx((1.0 - seam_deficit) * polygon * math.cos(lattice.phi / 2), rel=1e-12)
    # the missing seam strip leaves a net force of about half a column's area
    net = np.linalg.norm(areas.sum(axis=0)) / magnitude.sum()
    assert net == pytest.approx(1 / (2 * math.cos(lattice.phi / 2) * 62), rel=1e-9)
    assert net < 1.5 / lattice.n_kfc


def test_even_circumference_has_no_seam_deficit():
    envelope = build_envelope(GeometrySpec(envelope_radius=0.004, envelope_height=0.012), 1, 3)
    lattice = envelope.lattice
    assert lattice.n_kfc == 50
    areas = tributary_area_vectors(envelope.positions, lattice.centres, lattice.centre_neighbours)
    magnitude = np.linalg.norm(areas, axis=1).sum()
    height_spanned = 2 * 0.00025 * (22 - 2)  # centres rows 3..21, cells rows 2..22
    ratio = magnitude / (2 * math.pi * lattice.s_rm * height_spanned)
    # no seam: only the polygon-vs-circle and rhombus-vs-square factors remain, both O(phi^2)
    polygon = math.sin(math.pi / 50) / (math.pi / 50)
    assert ratio == pytest.approx(polygon * math.cos(lattice.phi / 2), rel=1e-12)
    assert ratio == pytest.approx(1.0, abs=0.003)
    assert np.linalg.norm(areas.sum(axis=0)) / magnitude < 1e-12


def test_tributary_areas_point_outward(table1_envelope):
    lattice = table1_envelope.lattice
    areas = tributary_area_vectors(table1_envelope.positions, lattice.centres, lattice.centre_neighbours)
    radial = table1_envelope.positions[lattice.centres] * [1.0, 1.0, 0.0]
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    outward = np.einsum("ij,ij->i", areas, radial)
    np.testing.assert_allclose(outward, np.linalg.norm(areas, axis=1), rtol=1e-12)


def test_rows_and_their_validation(table1_envelope):
    assert table1_envelope.lattice.fixed_rows == (2,)
    assert table1_envelope.lattice.driven_rows == (97, 98, 99)
    with pytest.raises(ValueError, match="no free row"):
        build_envelope(GeometrySpec(envelope_height=0.003), fixed_rows=2, driven_rows=2)


def test_foil_modulus_mass_and_link_law():
    geometry = GeometrySpec()
    foil = FoilSpec()
    assert foil_sphere_modulus(foil, geometry) == pytest.approx(200e6)  # Eq 2 with t_f = 2 r_kf
    # the net carries hoop tension in rings 4 r_kf apart: twice Eq 2 restores the foil's E_f t_f (tests/physics)
    assert foil_sphere_modulus(FoilSpec(modulus_rule="membrane-equivalent"), geometry) == pytest.approx(400e6)
    assert membrane_equivalent_modulus(foil, geometry, factor=0.5) == pytest.approx(100e6)
    thick = GeometrySpec(foil_thickness=0.001)
    assert foil_sphere_modulus(foil, thick) == pytest.approx(400e6)

    r = geometry.foil_sphere_radius
    assert foil_sphere_mass(foil, geometry) == pytest.approx(4 / 3 * math.pi * r**3 * 920)
    areal = foil_sphere_mass(FoilSpec(mass_rule="areal"), geometry)
    # the spheres together carry the areal mass of the lateral surface (within the lattice's edge effects)
    dimensions = lattice_dimensions(geometry)
    lateral_mass = 920 * geometry.foil_thickness * 2 * math.pi * dimensions.s_rm * (100 - 2) * 2 * r
    assert 9163 * areal == pytest.approx(lateral_mass, rel=0.01)

    law = foil_link_law(FoilSpec(bending_factor=2.0, compression_factor=0.3), geometry)
    assert law.normal_stiffness == pytest.approx(foil.young_modulus * geometry.foil_thickness)  # E_kf r_kf = E_f t_f
    assert law.shear_stiffness == pytest.approx(0.25 * law.normal_stiffness)
    assert law.bending_stiffness == pytest.approx(r**2 * law.shear_stiffness * 2.0)
    assert law.compression_factor == 0.3
    assert foil_link_law(foil, geometry).bending_stiffness == 0.0

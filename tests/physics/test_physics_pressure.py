"""The pressure boundary condition (paper Eqs 3–5) on the undeformed Table-1 envelope: Σ|F_j| and Σ F_j.

Closed forms for the undeformed lattice (r = r_kf, n = n_kfc, φ = 2π/n, s_rm = r / sin(π/n) by Eq 7):

* The arms of a centre are the chords to (k±1, j), of length 2r, and ±2r ẑ. Summing Eq 3 over the four
  triangles gives A_j = 4r (P_{k+1} − P_{k−1}) × ẑ, and |P_{k+1} − P_{k−1}| = 2 s_rm sin φ = 4r cos(φ/2), so
  |A_j| = 16 r² cos(φ/2), exactly radial (cos(φ/2) = 0.99968 for Table 1: the chord cell is slightly smaller
  than the flat 16 r²).
* Centres sit at the odd columns k = 1, 3, …, n−2: ⌊n/2⌋ per odd row, and rows j = 3, 5, … up to the last odd
  row with a row above it. Each centre owns the cell from row j−1 to j+1, so the centres' cells span
  h = (j_max − j_min + 2) · 2r of height (Table 1: rows 3..97, h = 96 · 2r = 48 mm of the 50 mm envelope).
* The reference lateral area is 2π s_rm h. Against it, Σ|F_j| = p · 16 r² cos(φ/2) · ⌊n/2⌋ · rows, i.e.
  Σ|F_j| / (p 2π s_rm h) = (2⌊n/2⌋/n) · cos(π/n) · sin(π/n)/(π/n) — the seam deficit 1 − 1/n (0.8 % for n = 125:
  the seam strip between the even columns n−1 and 0 carries no centre), times the chord/arc factors
  (together 4e-4). Table 1: 0.99158.
* The vector sum: Σ_{k odd} e^{ikφ} = −1/(1 + e^{iφ}), of modulus 1/(2 cos(φ/2)), so per row the forces leave
  a resultant of p |A_j| / (2 cos(φ/2)) = 8 p r²: half a cell's force, along the seam direction (angle −φ/2;
  an underpressure pushes every cell inward, and the seam is the side where no inward push is missing its
  partner). Relative to Σ|F_j|: |Σ F_j| / Σ|F_j| = 1 / (2 cos(φ/2) ⌊n/2⌋) = 0.8067 % for Table 1. The z parts
  cancel exactly (every A_j is horizontal).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.engine.numba import state as engine_state
from vppsim.engine.numba.kernels.pressure import pressure_chunk
from vppsim.engine.numba.simulation import Simulation
from vppsim.scene.build import build_scene
from vppsim.spec.study import StudySpec

UNDERPRESSURE = 6.0e4  # Pa, the default loading.underpressure


@pytest.fixture(scope="module")
def table1_scene():
    """The default StudySpec (Table 1, granules seeded), at the default underpressure 0.06 MPa."""
    spec = StudySpec()
    assert spec.loading.underpressure == UNDERPRESSURE
    return build_scene(spec)


def centre_cell_height(scene) -> float:
    """Height [m] spanned by the pressure centres' cells: rows j_min − 1 .. j_max + 1, 2 r_kf per row."""
    lattice = scene.lattice
    rows = lattice.site_j[lattice.centres]
    return float(rows.max() - rows.min() + 2) * 2.0 * float(scene.radii[0])


def lateral_area(scene) -> float:
    """2π s_rm × the centres' cell height [m²]."""
    return 2.0 * math.pi * scene.lattice.s_rm * centre_cell_height(scene)


def expected_magnitude_ratio(n_kfc: int) -> float:
    """Σ|F_j| / (p · 2π s_rm h) for the undeformed lattice (module docstring)."""
    half_angle = math.pi / n_kfc
    return (2 * (n_kfc // 2) / n_kfc) * math.cos(half_angle) * math.sin(half_angle) / half_angle


def expected_resultant_ratio(n_kfc: int) -> float:
    """|Σ F_j| / Σ|F_j| for the undeformed lattice: 1 / (2 cos(φ/2) ⌊n/2⌋)."""
    return 1.0 / (2.0 * math.cos(math.pi / n_kfc) * (n_kfc // 2))


def kernel_forces(scene, n_chunks: int) -> np.ndarray:
    """F_j (C, 3) [N] from the engine's pressure chunks on the scene's initial positions at UNDERPRESSURE, the
    centres cut into ``n_chunks`` runs as the interaction pass cuts them between threads."""
    bodies = engine_state.make_bodies(scene)
    centres = engine_state.make_pressure_centres(scene)
    n_centres = centres.centre.shape[0]
    for chunk in range(n_chunks):
        lo, hi = chunk * n_centres // n_chunks, (chunk + 1) * n_centres // n_chunks
        pressure_chunk(bodies, centres, lo, hi, UNDERPRESSURE)
    return centres.force.copy()


def test_table1_lattice_counts(table1_scene):
    """The numbers the closed forms use: n_kfc = 125, 2976 pressure centres on 48 rows (j = 3..97), h = 48 mm."""
    lattice = table1_scene.lattice
    assert lattice.n_kfc == 125
    assert lattice.centres.shape[0] == 2976 == 62 * 48
    assert centre_cell_height(table1_scene) == pytest.approx(0.048, rel=1e-12)


@pytest.mark.parametrize("n_chunks", [1, 3])
def test_pressure_magnitudes_sum_to_p_times_lateral_area(table1_scene, n_chunks):
    """Σ|F_j| = p 2π s_rm h within 2 % (measured 0.99158, the seam's 1/n_kfc), and equal to the closed form (1e-9)."""
    forces = kernel_forces(table1_scene, n_chunks)
    magnitude_sum = float(np.linalg.norm(forces, axis=1).sum())
    ratio = magnitude_sum / (UNDERPRESSURE * lateral_area(table1_scene))
    assert abs(ratio - 1.0) < 0.02
    assert ratio == pytest.approx(expected_magnitude_ratio(125), rel=1e-9)
    assert ratio == pytest.approx(0.99158, abs=5e-6)
    # every cell: |A_j| = 16 r² cos(φ/2), pointing inward (underpressure p > 0 pushes the foil onto the granules)
    radius = float(table1_scene.radii[0])
    cell_force = UNDERPRESSURE * 16.0 * radius**2 * math.cos(math.pi / 125)
    np.testing.assert_allclose(np.linalg.norm(forces, axis=1), cell_force, rtol=1e-9)
    centre_positions = table1_scene.positions[table1_scene.lattice.centres]
    outward = centre_positions[:, :2] / np.linalg.norm(centre_positions[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ij,ij->i", forces[:, :2], outward), -cell_force, rtol=1e-9)


def test_pressure_resultant_is_the_seam_half_cell(table1_scene):
    """|Σ F_j| / Σ|F_j| = 1/(2 cos(φ/2) ⌊n/2⌋) = 0.8067 % (bound 1 %): half a cell's force per row, towards the seam."""
    forces = kernel_forces(table1_scene, 1)
    resultant = forces.sum(axis=0)
    magnitude_sum = float(np.linalg.norm(forces, axis=1).sum())
    relative = float(np.linalg.norm(resultant)) / magnitude_sum
    assert relative < 0.01
    assert relative == pytest.approx(expected_resultant_ratio(125), rel=1e-9)
    assert relative == pytest.approx(0.008067, abs=1e-6)
    assert abs(resultant[2]) < 1e-12 * magnitude_sum
    # the seam lies between column n−1 (angle −φ) and column 0: the resultant points at angle −φ/2
    assert math.atan2(resultant[1], resultant[0]) == pytest.approx(-math.pi / 125, abs=1e-9)
    rows = 48
    radius = float(table1_scene.radii[0])
    assert float(np.linalg.norm(resultant)) == pytest.approx(rows * 8.0 * UNDERPRESSURE * radius**2, rel=1e-9)


def test_one_engine_step_applies_the_same_pressure_forces():
    """One Simulation.advance(1) with a tiny step (foil only, Table 1): centres.force equals the kernel's (1e-9)."""
    scene = build_scene(StudySpec(granules={"count": "none"}))
    simulation = Simulation(scene, time_step=1e-12, local_damping=0.0, skin=5e-5, threads=1)
    simulation.controls.pressure = UNDERPRESSURE
    simulation.controls.pressure_target = UNDERPRESSURE
    simulation.advance(1)
    forces = simulation.centres.force
    magnitude_sum = float(np.linalg.norm(forces, axis=1).sum())
    assert magnitude_sum / (UNDERPRESSURE * lateral_area(scene)) == pytest.approx(expected_magnitude_ratio(125), rel=1e-9)
    assert float(np.linalg.norm(forces.sum(axis=0))) / magnitude_sum == pytest.approx(
        expected_resultant_ratio(125), rel=1e-6
    )

"""The foil envelope of the paper (§2–3, Eqs 2, 7–10): sphere positions, lattice topology, foil stiffness.

Lattice
-------
Sites are ``(k, j)`` with ``k`` in ``[0, n_kfc)`` around the circumference and ``j`` in ``[2, n_kfh)`` up the
height; sites with ``k`` and ``j`` both even are left out (the paper's Python loop, reproduced here in the same
order: ``k`` outer, ``j`` inner, so particle ``i`` of this module is the paper's ``i``-th sphere). Site
``(k, j)`` sits at ``(s_rm cos kφ, s_rm sin kφ, 2 j r_kf)``.

The net that results is a square grid: the odd rows are complete rings, the odd columns complete vertical
lines, and the even-even sites are holes. Links join neighbouring *existing* sites, ``(k, j)``–``(k+1, j)``
along the circumference and ``(k, j)``–``(k, j+1)`` along the height, so in practice circumferential links
live on odd rows and height links on odd columns. Every link is 2 r_kf long on the undeformed lattice: the
chord ``2 s_rm sin(φ/2)`` equals ``2 r_kf`` by Eq 7.

Centres ("blue" spheres) are the sites with ``k`` and ``j`` both odd. A centre is a *pressure centre* (it
carries the load of Eqs 3–5) when all four of its neighbours ``(k±1, j)``, ``(k, j±1)`` exist. Only the top row
can lack one: when ``n_kfh − 1`` is odd, the centres of row ``n_kfh − 1`` have no row above them, so they are
blue spheres without a pressure load (they are driven kinematically anyway). Table 1: 3038 centres, of which
2976 are pressure centres.

The seam
--------
``n_kfc`` is usually odd (125 for Table 1), so columns ``n_kfc − 1`` and ``0`` are both even. CHOICE: they are
linked at the odd rows like any other circumferential neighbours (the chord between them is still 2 r_kf, so
the ring is closed and uniform), and the one-column strip between them carries no pressure centre, because
no odd column lies in it. The pressure force therefore acts on ``2 ⌊n_kfc/2⌋`` of the ``n_kfc`` column widths:
a deficit of ``1/n_kfc`` of the lateral area (0.8 % for Table 1), and a net lateral force of about one half
column's area times p, pointing away from the seam. No centre's neighbours wrap around the seam (odd ``k``
has ``k ± 1`` in ``[0, n_kfc − 1]``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from vppsim.engine.driver import tributary_area_vectors  # Eqs 3-4, the one definition (numpy only)
from vppsim.scene.scene import FoilLattice, FoilLinkLaw, ParticleKind
from vppsim.spec.study import FoilSpec, GeometrySpec

FIRST_ROW = 2  # the paper's loop starts the height index at j = 2
FLOOR_RELATIVE_TOLERANCE = 1e-9  # floor(x) counts x within this relative distance below an integer as that integer
#: E_kf / (Eq 2 value) for 'membrane-equivalent': the net has one link line per 4 r_kf but each link is 2 r_kf long,
#: so its membrane stiffness is k_n / 2; doubling k_n makes it E_f t_f (derivation and measurements: see
#: membrane_equivalent_modulus).
MEMBRANE_EQUIVALENT_FACTOR = 2.0


def floor_with_tolerance(value: float) -> int:
    """``floor(value)``, but a value a rounding error below an integer counts as that integer.

    Eqs 8 and 10 divide lengths that are often exact multiples of each other (0.05 / 0.0005); a quotient like
    99.99999999999999 must give 100, not 99.
    """
    return math.floor(value * (1.0 + FLOOR_RELATIVE_TOLERANCE))


@dataclasses.dataclass(frozen=True)
class LatticeDimensions:
    """The scalar geometry of Eqs 7–10 (SI units).

    n_kfc: spheres around the circumference (Eq 8); n_kfh: rows along the height (Eq 10), of which rows
    ``2..n_kfh-1`` exist; phi: angle between neighbouring columns [rad] (Eq 9); s_rm: radius of the sphere
    centres [m] (Eq 7); sphere_radius: r_kf [m].
    """

    n_kfc: int
    n_kfh: int
    phi: float
    s_rm: float
    sphere_radius: float

    def row_height(self, row: int | np.ndarray) -> float | np.ndarray:
        """z of lattice row ``j`` [m]: 2 j r_kf."""
        return 2.0 * row * self.sphere_radius

    @property
    def bottom_row(self) -> int:
        return FIRST_ROW

    @property
    def top_row(self) -> int:
        return self.n_kfh - 1


def lattice_dimensions(geometry: GeometrySpec) -> LatticeDimensions:
    """Eqs 7–10 for the spec's geometry. Raises ValueError for fewer than 3 columns or rows."""
    sphere_radius = geometry.foil_sphere_radius
    n_kfc = floor_with_tolerance(2.0 * math.pi * geometry.envelope_radius / (2.0 * sphere_radius))  # Eq 8
    n_kfh = floor_with_tolerance(geometry.envelope_height / (2.0 * sphere_radius))  # Eq 10
    if n_kfc < 3:
        raise ValueError(f"envelope lattice needs at least 3 columns, Eq 8 gives n_kfc = {n_kfc}")
    if n_kfh - FIRST_ROW < 3:
        raise ValueError(f"envelope lattice needs at least 3 rows (j = 2..n_kfh-1), Eq 10 gives n_kfh = {n_kfh}")
    phi = 2.0 * math.pi / n_kfc  # Eq 9
    s_rm = sphere_radius / math.sin(math.pi / n_kfc)  # Eq 7
    return LatticeDimensions(n_kfc=n_kfc, n_kfh=n_kfh, phi=phi, s_rm=s_rm, sphere_radius=sphere_radius)


@dataclasses.dataclass
class Envelope:
    """The foil spheres and their net, ready to be put in a Scene (foil particles ``0..n-1``).

    positions: (n, 3) m; kind: (n,) int8 ParticleKind (FOIL or FOIL_CENTRE); lattice: topology and rows.
    """

    positions: np.ndarray
    kind: np.ndarray
    lattice: FoilLattice

    @property
    def n_particles(self) -> int:
        return int(self.positions.shape[0])


def site_index_grid(dimensions: LatticeDimensions) -> np.ndarray:
    """(n_kfc, n_kfh) int32 map from site (k, j) to particle index; -1 where no sphere sits (rows 0, 1, even-even).

    Particles are numbered in the paper's loop order: k outer, j inner.
    """
    k = np.arange(dimensions.n_kfc)[:, None]
    j = np.arange(dimensions.n_kfh)[None, :]
    exists = (j >= FIRST_ROW) & ~((k % 2 == 0) & (j % 2 == 0))
    grid = np.full(exists.shape, -1, dtype=np.int32)
    grid[exists] = np.arange(np.count_nonzero(exists), dtype=np.int32)  # C order = k outer, j inner
    return grid


def _links(grid: np.ndarray) -> np.ndarray:
    """(L, 2) int32 particle pairs of neighbouring existing sites: circumference (k, k+1 mod n_kfc) then height."""
    around_a = grid
    around_b = np.roll(grid, -1, axis=0)  # column k+1, with the seam n_kfc-1 -> 0
    up_a = grid[:, :-1]
    up_b = grid[:, 1:]
    pairs = []
    for first, second in ((around_a, around_b), (up_a, up_b)):
        both = (first >= 0) & (second >= 0)
        pairs.append(np.stack([first[both], second[both]], axis=1))
    return np.concatenate(pairs).astype(np.int32)


def _pressure_centres(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres with all four neighbours and those neighbours, cyclic and outward (see module docstring).

    Order P_0..P_3 = (k+1, j), (k, j+1), (k−1, j), (k, j−1): with θ̂ the circumferential and ẑ the axial
    direction, s_0 ∝ θ̂ × ẑ = r̂, and each following s_i is r̂ too, so A of Eqs 3–4 points outward.
    Returns centres (C,) and centre_neighbours (C, 4), int32.
    """
    n_kfc, n_kfh = grid.shape
    k_odd = np.arange(1, n_kfc, 2)
    j_odd = np.arange(3, n_kfh, 2)
    k, j = np.meshgrid(k_odd, j_odd, indexing="ij")
    k, j = k.ravel(), j.ravel()
    padded = np.pad(grid, ((0, 0), (0, 1)), constant_values=-1)  # row n_kfh does not exist
    neighbours = np.stack(
        [padded[(k + 1) % n_kfc, j], padded[k, j + 1], padded[k - 1, j], padded[k, j - 1]], axis=1
    )
    complete = np.all(neighbours >= 0, axis=1)
    return grid[k[complete], j[complete]].astype(np.int32), neighbours[complete].astype(np.int32)


def build_envelope(geometry: GeometrySpec, fixed_rows: int, driven_rows: int) -> Envelope:
    """Sphere positions and topology of the envelope (Eqs 7–10).

    fixed_rows: how many bottom rows (j = 2, 3, ...) are held; driven_rows: how many top rows (..., n_kfh−1)
    move with the top plate. Raises ValueError when the fixed and driven rows would overlap or leave no free row.
    """
    dimensions = lattice_dimensions(geometry)
    n_rows = dimensions.n_kfh - FIRST_ROW
    if fixed_rows + driven_rows >= n_rows:
        raise ValueError(
            f"{fixed_rows} fixed + {driven_rows} driven rows leave no free row in a lattice of {n_rows} rows"
        )
    grid = site_index_grid(dimensions)
    site_k, site_j = (axis.astype(np.int32) for axis in np.nonzero(grid >= 0))  # C order = particle order
    angle = site_k * dimensions.phi
    positions = np.stack(
        [dimensions.s_rm * np.cos(angle), dimensions.s_rm * np.sin(angle), dimensions.row_height(site_j)], axis=1
    )
    is_centre = (site_k % 2 == 1) & (site_j % 2 == 1)
    kind = np.where(is_centre, ParticleKind.FOIL_CENTRE, ParticleKind.FOIL).astype(np.int8)
    links = _links(grid)
    centres, centre_neighbours = _pressure_centres(grid)
    lattice = FoilLattice(
        n_kfc=dimensions.n_kfc,
        n_kfh=dimensions.n_kfh,
        s_rm=dimensions.s_rm,
        phi=dimensions.phi,
        site_k=site_k,
        site_j=site_j,
        links=links,
        link_rest_length=np.full(links.shape[0], 2.0 * dimensions.sphere_radius),
        centres=centres,
        centre_neighbours=centre_neighbours,
        fixed_rows=tuple(range(FIRST_ROW, FIRST_ROW + fixed_rows)),
        driven_rows=tuple(range(dimensions.n_kfh - driven_rows, dimensions.n_kfh)),
    )
    return Envelope(positions=positions, kind=kind, lattice=lattice)


def paper_modulus(foil: FoilSpec, geometry: GeometrySpec) -> float:
    """E_kf of Eq 2 [Pa]: 2 E_f t_f / (2 r_kf)."""
    return 2.0 * foil.young_modulus * geometry.foil_thickness / (2.0 * geometry.foil_sphere_radius)


def membrane_equivalent_modulus(
    foil: FoilSpec, geometry: GeometrySpec, factor: float = MEMBRANE_EQUIVALENT_FACTOR
) -> float:
    """E_kf [Pa] that gives the sphere net the membrane stiffness E_f t_f of the real foil: 2 × Eq 2.

    Derivation. A link has k_n = E_kf r_kf (foil_link_law), so Eq 2 gives k_n = E_f t_f. Circumferential links
    exist only on the odd rows (the even rows hold spheres at odd columns only, never two neighbours), so the
    net carries hoop tension in complete rings spaced 4 r_kf apart, each made of links 2 r_kf long. A hoop
    strain ε stretches each link by 2 r_kf ε, so the ring tension is T = 2 r_kf k_n ε and the hoop force per
    unit height is N_θ = T / (4 r_kf) = (k_n / 2) ε. The same count holds along the height (height links on the
    odd columns only, one line per 4 r_kf of circumference, 2 r_kf long). The net's membrane stiffness is
    therefore k_n / 2 = E_f t_f / 2 with Eq 2: half the foil's. Eq 2 counts the factor 2 for the
    through-thickness size (t_f / 2 r_kf) but the net's vacancies cost another 2. This rule uses
    factor = MEMBRANE_EQUIVALENT_FACTOR = 2, so k_n = 2 E_f t_f and the membrane stiffness is E_f t_f in both
    directions. (The net has no in-plane shear stiffness from k_n: a square net without diagonals; see below.)

    Check (benchmarks/foil_inflation.py, tests/physics/test_physics_foil_inflation.py). A foil-only cylinder,
    ends held, internal overpressure 1 kPa: thin-shell theory u = p s_rm² / (E_f t_f). Lattice prediction for
    the mean radial displacement of a mid-height ring: u_net / u = (E_f t_f / k_n) · 2 cos(π/n_kfc) ·
    (2⌊n_kfc/2⌋/n_kfc) (the cell area 16 r_kf² cos(φ/2) and the 1/n_kfc seam deficit of the load). Measured
    (ring mean / u, three mid-height rings):

    ===========================================  =======  =========  =====================  =========
    envelope (r_kf = 0.4 mm unless stated)       rule     predicted  measured               bending
    ===========================================  =======  =========  =====================  =========
    s_r 6.12 mm, n_kfc 48 (even), s_h 24 mm      paper    1.9957     1.9960                 0
    same                                         membr.   0.9979     0.9979                 0
    s_r 6 mm, n_kfc 47 (odd), s_h 24 mm          paper    1.9531     1.9520                 1
    same                                         membr.   0.9765     0.9761                 1
    Table 1, n_kfc 125, r_kf 0.25 mm (slow)      paper    1.9834     1.9798                 1
    same                                         membr.   0.9917     0.9906                 1
    ===========================================  =======  =========  =====================  =========

    So Eq 2 on this lattice makes the foil half as stiff as E_f t_f (ratio 2); membrane-equivalent gives 1
    within the seam deficit (1/n_kfc). Caveat, odd n_kfc without bending springs (bending_factor 0): the seam
    leaves a lateral resultant p · 8 r_kf² per ring (tests/physics/test_physics_pressure.py), and a net whose
    spheres rotate freely has no in-plane shear stiffness (rotations relax the link shear springs), so that
    resultant shears the free cylinder sideways: at 1 kPa the mid-height ring of the n_kfc = 47 cylinder
    moved hundreds of u sideways and never settled (see the test). Granules or bending springs hold it.
    """
    return factor * paper_modulus(foil, geometry)


def foil_sphere_modulus(foil: FoilSpec, geometry: GeometrySpec) -> float:
    """E_kf [Pa] by the spec's ``foil.modulus_rule`` ('paper': Eq 2; 'membrane-equivalent': calibrated)."""
    if foil.modulus_rule == "paper":
        return paper_modulus(foil, geometry)
    return membrane_equivalent_modulus(foil, geometry)


def foil_sphere_mass(foil: FoilSpec, geometry: GeometrySpec) -> float:
    """Physical mass of one foil sphere [kg] (the engine applies the mass scaling).

    'material': (4/3) π r_kf³ ρ_f. 'areal': the spheres carry the foil's areal mass ρ_f t_f; a centre's
    4 r_kf × 4 r_kf cell holds three spheres (one centre, half of each of its four neighbours), so each sphere
    weighs ρ_f t_f 16 r_kf² / 3.
    """
    radius = geometry.foil_sphere_radius
    if foil.mass_rule == "material":
        mass = 4.0 / 3.0 * math.pi * radius**3 * foil.density
    else:
        mass = foil.density * geometry.foil_thickness * 16.0 * radius**2 / 3.0
    return mass


def foil_link_law(foil: FoilSpec, geometry: GeometrySpec) -> FoilLinkLaw:
    """Stiffness of the foil links, Yade CohFrictMat-like.

    k_n = 2 (E_kf r)(E_kf r) / (E_kf r + E_kf r) = E_kf r_kf (with Eq 2: E_f t_f) [N/m];
    k_s = ν_f k_n [N/m]; α of Eq 6; k_r = r_kf² k_s α_r [N·m/rad] (0 when bending is off).
    """
    radius = geometry.foil_sphere_radius
    normal_stiffness = foil_sphere_modulus(foil, geometry) * radius
    shear_stiffness = foil.poisson_ratio * normal_stiffness
    return FoilLinkLaw(
        normal_stiffness=normal_stiffness,
        shear_stiffness=shear_stiffness,
        compression_factor=foil.compression_factor,
        bending_stiffness=radius**2 * shear_stiffness * foil.bending_factor,
    )

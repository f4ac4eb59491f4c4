"""The Scene: everything a backend needs, as plain numpy arrays (SI units), plus the EffectSet.

A Scene is the hand-over point between the spec world (pydantic, YAML) and the engines. It holds no
behaviour beyond small derived views; backends read it and never modify it.

Index conventions
-----------------
* Particles are numbered ``0..N-1``; the foil spheres come first (``0..n_foil-1``), granules after.
* ``kind``: :class:`ParticleKind` (granule, foil sphere, foil centre sphere — the "blue" spheres of the paper).
* ``motion``: :class:`Motion` — free, fixed (held in place), driven (moves on the prescribed drive path).
"""

from __future__ import annotations

import dataclasses
from enum import IntEnum

import numpy as np


class ParticleKind(IntEnum):
    """What a particle is; stored as int8 in :attr:`Scene.kind`."""

    GRANULE = 0
    FOIL = 1
    FOIL_CENTRE = 2


class Motion(IntEnum):
    """How a particle (or wall) moves; stored as int8 in :attr:`Scene.motion`."""

    FREE = 0
    FIXED = 1
    DRIVEN = 2


class WallKind(IntEnum):
    """Role of a plane wall."""

    BOTTOM_PLATE = 0
    TOP_PLATE = 1
    FILL_MEMBRANE = 2


@dataclasses.dataclass(frozen=True)
class EffectSet:
    """Which physical contributions a scene calls for. Hashable: backends compile one step per EffectSet.

    Only flags live here, never parameter values, so scenes that differ only in values share a compiled step.
    """

    granular_contact: bool = True
    friction: bool = True
    hertz_mindlin: bool = False
    gravity: bool = True
    local_damping: bool = True
    foil_links: bool = False
    foil_bending: bool = False
    pressure: bool = False
    plane_walls: bool = True
    cylinder_wall: bool = False
    fill_tube: bool = False
    fill_membrane: bool = False
    drive: bool = False


@dataclasses.dataclass
class MaterialTable:
    """Per-material parameters, shape (M,). Yade's FrictMat: ``poisson`` is the ratio k_s/k_n."""

    names: tuple[str, ...]
    young_modulus: np.ndarray  # Pa
    poisson_ratio: np.ndarray  # k_s/k_n (Yade convention), -
    friction_angle: np.ndarray  # rad
    density: np.ndarray  # kg/m^3, physical (the engine applies the mass scaling per stage)


@dataclasses.dataclass
class PlaneWall:
    """An infinite plane: particles on the side the normal points to are in contact when closer than their radius."""

    kind: WallKind
    point: np.ndarray  # (3,) m
    normal: np.ndarray  # (3,) unit
    motion: Motion
    young_modulus: float  # Pa, used with the sphere radius on both sides (Yade's convention for walls)
    poisson_ratio: float
    friction_angle: float  # rad


@dataclasses.dataclass
class CylinderWall:
    """Rigid vertical cylinder (axis = z through the origin); particles inside are pushed inward."""

    radius: float  # m
    young_modulus: float
    poisson_ratio: float
    friction_angle: float


@dataclasses.dataclass
class FoilLattice:
    """The envelope net of Eqs 7–10 and its topology.

    * ``site_k``, ``site_j``: lattice indices of each foil particle, shape (n_foil,).
    * ``links``: (L, 2) int32 particle indices of bonded neighbours (along the circumference and the height).
    * ``link_rest_length``: (L,) m (2 r_kf on the undeformed lattice).
    * ``centres``: (C,) int32 particle index of each centre ("blue") sphere that carries a pressure load.
    * ``centre_neighbours``: (C, 4) int32 particle indices P_0..P_3 in cyclic order, oriented so that the
      tributary area vector A_j of Eqs 3–4 points *outward* (away from the axis) on the undeformed lattice.
    * ``fixed_rows``/``driven_rows``: lattice rows held fixed (bottom) or driven (top three).
    """

    n_kfc: int
    n_kfh: int
    s_rm: float
    phi: float
    site_k: np.ndarray
    site_j: np.ndarray
    links: np.ndarray
    link_rest_length: np.ndarray
    centres: np.ndarray
    centre_neighbours: np.ndarray
    fixed_rows: tuple[int, ...]
    driven_rows: tuple[int, ...]


@dataclasses.dataclass
class FoilLinkLaw:
    """Stiffness of the foil links (Yade CohFrictPhys-like bonds), all links alike.

    normal_stiffness: k_n (N/m) = E_kf r_kf for equal spheres (with Eq 2: E_f t_f);
    shear_stiffness: k_s (N/m) = ν_f k_n; compression_factor: α of Eq 6 (k_n·α when shorter than 2 r_kf);
    bending_stiffness: k_r (N·m/rad) = r_kf² k_s α_r, 0 when bending is off.
    """

    normal_stiffness: float
    shear_stiffness: float
    compression_factor: float
    bending_stiffness: float


@dataclasses.dataclass
class Scene:
    """All arrays of one simulation scene, SI units. N particles, foil first."""

    positions: np.ndarray  # (N, 3) m
    radii: np.ndarray  # (N,) m
    masses: np.ndarray  # (N,) kg, physical (see :meth:`Scene.scaled`)
    material: np.ndarray  # (N,) int32 index into ``materials``
    kind: np.ndarray  # (N,) int8 ParticleKind
    motion: np.ndarray  # (N,) int8 Motion
    materials: MaterialTable
    planes: list[PlaneWall]
    cylinder: CylinderWall | None
    gravity: np.ndarray  # (3,) m/s^2
    effects: EffectSet
    lattice: FoilLattice | None = None
    link_law: FoilLinkLaw | None = None
    velocities: np.ndarray | None = None  # (N, 3) m/s initial; zeros when None
    #: The fill stage's tube: a rigid cylinder continuing a foil envelope upward that touches granules only and
    #: supports them while they pour in (inside the envelope the foil is closer); removed after the fill.
    fill_tube: CylinderWall | None = None

    @property
    def n_particles(self) -> int:
        return int(self.radii.shape[0])

    @property
    def n_foil(self) -> int:
        return int(np.count_nonzero(self.kind != ParticleKind.GRANULE))

    @property
    def n_granules(self) -> int:
        return int(np.count_nonzero(self.kind == ParticleKind.GRANULE))

    @property
    def moments_of_inertia(self) -> np.ndarray:
        """(N,) kg m² of solid spheres, 2/5 m r²."""
        return 0.4 * self.masses * self.radii**2

    def mass_factors(self, granules: float, foil: float) -> np.ndarray:
        """(N,) the mass scaling factor of every particle: ``granules`` for granules, ``foil`` for foil spheres."""
        return np.where(self.kind == ParticleKind.GRANULE, float(granules), float(foil))

    def scaled(self, granules: float, foil: float) -> "Scene":
        """This scene with every granule's mass x ``granules`` and every foil sphere's x ``foil`` (inertia only:
        what the integrator sees; the weight stays the physical mass x g)."""
        if granules == 1.0 and foil == 1.0:
            return self
        return dataclasses.replace(self, masses=self.masses * self.mass_factors(granules, foil))

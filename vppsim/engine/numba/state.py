"""Structure-of-arrays state of the Numba engine.

Kernels take these named tuples and unpack the arrays into locals before any ``prange`` (Numba silently drops
writes made through a tuple attribute inside a parallel loop, so the unpacking is required, not style).
All arrays are float64/int32/int8, C-contiguous; shapes use N particles, P candidate pairs, L links,
C pressure centres, W plane walls.
"""

from __future__ import annotations

import math
from collections import namedtuple
from typing import NamedTuple

import numpy as np

from vppsim.engine.driver import LOAD_NAMES
from vppsim.scene.scene import Motion, ParticleKind, Scene, WallKind


class Bodies(NamedTuple):
    """Per-particle state and accumulators, shape (N,) or (N, 3)."""

    position: np.ndarray  # (N, 3) m
    velocity: np.ndarray  # (N, 3) m/s, at the half step (leapfrog)
    angular_velocity: np.ndarray  # (N, 3) rad/s
    force: np.ndarray  # (N, 3) N, all interaction forces of the last step (gravity excluded)
    torque: np.ndarray  # (N, 3) N m
    radius: np.ndarray  # (N,) m
    mass: np.ndarray  # (N,) kg, what the integrator sees (the physical mass x the stage's mass scaling)
    inertia: np.ndarray  # (N,) kg m^2, likewise
    physical_mass: np.ndarray  # (N,) kg
    weight_ratio: np.ndarray  # (N,) physical_mass / mass: gravity acts on the physical mass
    material: np.ndarray  # (N,) int32
    motion: np.ndarray  # (N,) int8, Motion
    kind: np.ndarray  # (N,) int8, ParticleKind
    centre_index: np.ndarray  # (N,) int32, row in the pressure-centre arrays or -1
    entered: np.ndarray  # (N,) int8, 1 once a granule has passed the one-way membrane
    reference_position: np.ndarray  # (N, 3) m, positions at the last neighbour-list build
    friction_dissipation: np.ndarray  # (N,) J, cumulative, half of each contact's share
    damping_dissipation: np.ndarray  # (N,) J, cumulative
    drive_work: np.ndarray  # (N,) J, cumulative work of the drive through this particle
    pressure_work: np.ndarray  # (N,) J, cumulative
    gravity_work: np.ndarray  # (N,) J, cumulative


class Materials(NamedTuple):
    young_modulus: np.ndarray  # (M,) Pa
    poisson_ratio: np.ndarray  # (M,) Yade's k_s/k_n (the true Poisson ratio for Hertz-Mindlin)
    tan_friction: np.ndarray  # (M,) tan(friction angle)
    friction_angle: np.ndarray  # (M,) rad


class Pairs(NamedTuple):
    """Half neighbour list (i < j) in CSR rows by i, with per-pair constants, history and stored energy (the
    forces go straight to the bodies' interaction sums; :func:`pair_force_on_owner` recomputes them)."""

    row_start: np.ndarray  # (N+1,) int64: pairs of particle i are row_start[i]:row_start[i+1]
    other: np.ndarray  # (P,) int32 j of each pair
    owner: np.ndarray  # (P,) int32 i of each pair
    normal_coefficient: np.ndarray  # (P,) the law's k_n [N/m] (linear) or K_no [N/m^1.5] (Hertz), set at the build
    shear_coefficient: np.ndarray  # (P,) k_s [N/m] (linear) or K_so [N/m^1.5] (Hertz), set at the build
    tan_friction: np.ndarray  # (P,) tan φ of the pair (the smaller of the two materials'), set at the build
    shear_force: np.ndarray  # (P, 3) N, Yade's incrementally updated shear force (history)
    normal: np.ndarray  # (P, 3) contact normal of the last step (history, for the frame rotation)
    penetration: np.ndarray  # (P,) m, u_n while touching; -1 when not (the gap itself is not computed)
    elastic_energy: np.ndarray  # (P,) J
    friction_dissipation: np.ndarray  # (P,) J slipped since the list was built (booked to the bodies at the next)
    chunk_start: np.ndarray  # (chunks+1,) int64: the pair kernel's chunk k is pairs chunk_start[k]:chunk_start[k+1]


class Links(NamedTuple):
    """Foil bonds, fixed topology. Link stiffnesses are all alike (one lattice), see LinkLaw."""

    first: np.ndarray  # (L,) int32
    second: np.ndarray  # (L,) int32
    rest_length: np.ndarray  # (L,) m
    shear_force: np.ndarray  # (L, 3) N history
    bending_moment: np.ndarray  # (L, 3) N m history
    normal: np.ndarray  # (L, 3) last-step normal
    force_on_first: np.ndarray  # (L, 3) N, output (forces and torques go to the bodies' interaction sums)
    elastic_energy: np.ndarray  # (L,) J
    partners: np.ndarray  # (N, 4) int32 bonded partners of each particle, -1 padded (contact exclusion)


class PressureCentres(NamedTuple):
    centre: np.ndarray  # (C,) int32 particle index
    neighbours: np.ndarray  # (C, 4) int32, cyclic, outward tributary area (Eqs 3-4)
    area: np.ndarray  # (C, 3) m^2 output: tributary area vector A_j
    force: np.ndarray  # (C, 3) N output: F_j = -p A_j (Eq 5, underpressure pushes inward)


class Walls(NamedTuple):
    """Plane walls (W) and the optional rigid cylinder; per particle-wall shear history."""

    point: np.ndarray  # (W, 3) m
    normal: np.ndarray  # (W, 3) unit, towards the particles
    motion: np.ndarray  # (W,) int8 Motion
    active: np.ndarray  # (W,) int8, set per stage (the top plate appears after filling)
    is_membrane: np.ndarray  # (W,) int8, one-way fill membrane
    young_modulus: np.ndarray  # (W,)
    poisson_ratio: np.ndarray  # (W,)
    tan_friction: np.ndarray  # (W,)
    shear_force: np.ndarray  # (N, W+1, 3) history; the last slot is the cylinder
    contact_normal: np.ndarray  # (N, W+1, 3) history
    force_on_particle: np.ndarray  # (N, W+1, 3) output
    penetration: np.ndarray  # (N, W+1) output (<= 0 when not touching)
    elastic_energy: np.ndarray  # (N, W+1) output
    cylinder: np.ndarray  # (5,) radius, E, poisson, tan friction, granules-only flag (1 = fill tube)
    # the particle-wall list, set at a list build (kernels/walls.py): the M particles that may touch a wall, and the
    # K candidate walls of each with the contact law's constants
    candidate_particle: np.ndarray  # (M,) int32 particle index
    candidate_start: np.ndarray  # (M+1,) int64 CSR: particle m's candidates are candidate_start[m]:candidate_start[m+1]
    candidate_wall: np.ndarray  # (K,) int32 wall index (W = the cylinder)
    candidate_normal_coefficient: np.ndarray  # (K,) the law's k_n [N/m] (linear) or K_no [N/m^1.5] (Hertz)
    candidate_shear_coefficient: np.ndarray  # (K,) k_s [N/m] (linear) or K_so [N/m^1.5] (Hertz)
    candidate_tan_friction: np.ndarray  # (K,) tan φ, the smaller of the particle's and the wall's
    reference_point: np.ndarray  # (W, 3) m, the plane points at the last list build


class Params(NamedTuple):
    """Scalars fixed for a run (values, never compile-time flags)."""

    time_step: float
    local_damping: float
    link_normal_stiffness: float
    link_shear_stiffness: float
    link_compression_factor: float
    link_bending_stiffness: float
    skin: float  # m


#: Time-dependent loads of a stage as the compiled loop reads them: ``time`` (s at the start of the call), then the
#: fields of :class:`vppsim.engine.driver.Loads` under the same names (one record for Python and the loop).
Controls = namedtuple("Controls", ("time",) + LOAD_NAMES)


def _zeros3(n: int) -> np.ndarray:
    return np.zeros((n, 3), dtype=np.float64)


def make_bodies(scene: Scene) -> Bodies:
    """Copy the scene's particles into engine arrays (the scene itself is never modified)."""
    n = scene.n_particles
    centre_index = np.full(n, -1, dtype=np.int32)
    if scene.lattice is not None and scene.effects.pressure:
        centre_index[scene.lattice.centres] = np.arange(scene.lattice.centres.shape[0], dtype=np.int32)
    velocity = _zeros3(n) if scene.velocities is None else np.array(scene.velocities, dtype=np.float64)
    velocity[scene.motion != Motion.FREE] = 0.0
    position = np.ascontiguousarray(scene.positions, dtype=np.float64).copy()
    return Bodies(
        position=position,
        velocity=velocity,
        angular_velocity=_zeros3(n),
        force=_zeros3(n),
        torque=_zeros3(n),
        radius=np.ascontiguousarray(scene.radii, dtype=np.float64).copy(),
        mass=np.ascontiguousarray(scene.masses, dtype=np.float64).copy(),
        inertia=np.ascontiguousarray(scene.moments_of_inertia, dtype=np.float64),
        physical_mass=np.ascontiguousarray(scene.masses, dtype=np.float64).copy(),
        weight_ratio=np.ones(n),
        material=np.ascontiguousarray(scene.material, dtype=np.int32).copy(),
        motion=np.ascontiguousarray(scene.motion, dtype=np.int8).copy(),
        kind=np.ascontiguousarray(scene.kind, dtype=np.int8).copy(),
        centre_index=centre_index,
        entered=np.zeros(n, dtype=np.int8),
        reference_position=position.copy(),
        friction_dissipation=np.zeros(n),
        damping_dissipation=np.zeros(n),
        drive_work=np.zeros(n),
        pressure_work=np.zeros(n),
        gravity_work=np.zeros(n),
    )


def make_materials(scene: Scene) -> Materials:
    table = scene.materials
    return Materials(
        young_modulus=np.asarray(table.young_modulus, dtype=np.float64),
        poisson_ratio=np.asarray(table.poisson_ratio, dtype=np.float64),
        tan_friction=np.tan(np.asarray(table.friction_angle, dtype=np.float64)),
        friction_angle=np.asarray(table.friction_angle, dtype=np.float64),
    )


def make_links(scene: Scene) -> Links:
    """Link arrays and each particle's bonded partners (empty when the scene has no foil net)."""
    n = scene.n_particles
    if scene.lattice is None or not scene.effects.foil_links:
        pairs = np.zeros((0, 2), dtype=np.int32)
        rest = np.zeros(0)
    else:
        pairs = np.ascontiguousarray(scene.lattice.links, dtype=np.int32)
        rest = np.ascontiguousarray(scene.lattice.link_rest_length, dtype=np.float64)
    n_links = pairs.shape[0]
    partners = np.full((n, 4), -1, dtype=np.int32)
    fill = np.zeros(n, dtype=np.int64)
    for a, b in pairs:
        for me, other in ((a, b), (b, a)):
            if fill[me] < 4:
                partners[me, fill[me]] = other
            fill[me] += 1
    if n and fill.max(initial=0) > 4:
        raise ValueError("a foil sphere has more than 4 bonded partners; the lattice topology is broken")
    return Links(
        first=np.ascontiguousarray(pairs[:, 0]),
        second=np.ascontiguousarray(pairs[:, 1]),
        rest_length=rest,
        shear_force=_zeros3(n_links),
        bending_moment=_zeros3(n_links),
        normal=_zeros3(n_links),
        force_on_first=_zeros3(n_links),
        elastic_energy=np.zeros(n_links),
        partners=partners,
    )


def make_pressure_centres(scene: Scene) -> PressureCentres:
    if scene.lattice is None or not scene.effects.pressure:
        centres = np.zeros(0, dtype=np.int32)
        neighbours = np.zeros((0, 4), dtype=np.int32)
    else:
        centres = np.ascontiguousarray(scene.lattice.centres, dtype=np.int32)
        neighbours = np.ascontiguousarray(scene.lattice.centre_neighbours, dtype=np.int32)
    c = centres.shape[0]
    return PressureCentres(centre=centres, neighbours=neighbours, area=_zeros3(c), force=_zeros3(c))


def make_walls(scene: Scene) -> Walls:
    n = scene.n_particles
    planes = scene.planes
    w = len(planes)
    cylinder = np.zeros(5)
    if scene.cylinder is not None:
        cyl = scene.cylinder
        cylinder[:] = (cyl.radius, cyl.young_modulus, cyl.poisson_ratio, np.tan(cyl.friction_angle), 0.0)
    elif scene.fill_tube is not None:
        # the fill tube stands from t = 0 until the fill ends (granules only); math.tan, not np.tan: the two may
        # differ in the last bit, and the tube's law has always used math.tan
        tube = scene.fill_tube
        cylinder[:] = (tube.radius, tube.young_modulus, tube.poisson_ratio, math.tan(tube.friction_angle), 1.0)
    return Walls(
        point=np.array([p.point for p in planes], dtype=np.float64).reshape(w, 3),
        normal=np.array([p.normal for p in planes], dtype=np.float64).reshape(w, 3),
        motion=np.array([p.motion for p in planes], dtype=np.int8),
        active=np.ones(w, dtype=np.int8),
        is_membrane=np.array([p.kind == WallKind.FILL_MEMBRANE for p in planes], dtype=np.int8),
        young_modulus=np.array([p.young_modulus for p in planes], dtype=np.float64),
        poisson_ratio=np.array([p.poisson_ratio for p in planes], dtype=np.float64),
        tan_friction=np.tan(np.array([p.friction_angle for p in planes], dtype=np.float64)),
        shear_force=np.zeros((n, w + 1, 3)),
        contact_normal=np.zeros((n, w + 1, 3)),
        force_on_particle=np.zeros((n, w + 1, 3)),
        penetration=np.zeros((n, w + 1)),
        elastic_energy=np.zeros((n, w + 1)),
        cylinder=cylinder,
        candidate_particle=np.zeros(0, dtype=np.int32),
        candidate_start=np.zeros(1, dtype=np.int64),
        candidate_wall=np.zeros(0, dtype=np.int32),
        candidate_normal_coefficient=np.zeros(0),
        candidate_shear_coefficient=np.zeros(0),
        candidate_tan_friction=np.zeros(0),
        reference_point=np.array([p.point for p in planes], dtype=np.float64).reshape(w, 3),
    )


def make_params(scene: Scene, time_step: float, local_damping: float, skin: float) -> Params:
    law = scene.link_law
    return Params(
        time_step=float(time_step),
        local_damping=float(local_damping),
        link_normal_stiffness=0.0 if law is None else float(law.normal_stiffness),
        link_shear_stiffness=0.0 if law is None else float(law.shear_stiffness),
        link_compression_factor=1.0 if law is None else float(law.compression_factor),
        link_bending_stiffness=0.0 if law is None else float(law.bending_stiffness),
        skin=float(skin),
    )


__all__ = [
    "Bodies",
    "Controls",
    "Links",
    "Materials",
    "Motion",
    "Pairs",
    "Params",
    "ParticleKind",
    "PressureCentres",
    "Walls",
]

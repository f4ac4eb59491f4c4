"""Small hand-made scenes of free spheres and walls: analytic checks, benchmarks, and the `column` scene.

These build :class:`Scene` objects directly (no spec), with one granular material unless told otherwise.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vppsim.scene.scene import (
    CylinderWall,
    EffectSet,
    MaterialTable,
    Motion,
    ParticleKind,
    PlaneWall,
    Scene,
    WallKind,
)


def granular_scene(
    positions: np.ndarray,
    radii: np.ndarray | float,
    *,
    young_modulus: float = 1.0e9,
    poisson_ratio: float = 0.25,
    friction_angle: float = 0.5,
    density: float = 1050.0,
    planes: list[PlaneWall] | None = None,
    cylinder_radius: float | None = None,
    gravity: float = 0.0,
    velocities: np.ndarray | None = None,
    motion: np.ndarray | None = None,
    local_damping: bool = False,
    hertz_mindlin: bool = False,
) -> Scene:
    """A scene of free granules (N, 3 positions in m) with optional plane walls and a rigid cylinder.

    Walls take the granules' material. ``gravity`` (m/s², positive) acts along -z. The EffectSet holds only
    what the arguments call for: friction iff ``friction_angle`` > 0, gravity iff ``gravity`` > 0, and so on.
    """
    positions = np.atleast_2d(np.asarray(positions, dtype=np.float64))
    n = positions.shape[0]
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,)).copy()
    masses = density * 4.0 / 3.0 * math.pi * radii**3
    materials = MaterialTable(
        names=("granule",),
        young_modulus=np.array([young_modulus]),
        poisson_ratio=np.array([poisson_ratio]),
        friction_angle=np.array([friction_angle]),
        density=np.array([density]),
    )
    cylinder = None
    if cylinder_radius is not None:
        cylinder = CylinderWall(cylinder_radius, young_modulus, poisson_ratio, friction_angle)
    planes = list(planes or [])
    effects = EffectSet(
        granular_contact=n > 1,
        friction=friction_angle > 0,
        hertz_mindlin=hertz_mindlin,
        gravity=gravity > 0,
        local_damping=local_damping,
        plane_walls=bool(planes),
        cylinder_wall=cylinder is not None,
        drive=any(p.motion == Motion.DRIVEN for p in planes) or (motion is not None and bool((motion == Motion.DRIVEN).any())),
    )
    return Scene(
        positions=positions,
        radii=radii,
        masses=masses,
        material=np.zeros(n, dtype=np.int32),
        kind=np.full(n, ParticleKind.GRANULE, dtype=np.int8),
        motion=np.zeros(n, dtype=np.int8) if motion is None else np.asarray(motion, dtype=np.int8),
        materials=materials,
        planes=planes,
        cylinder=cylinder,
        gravity=np.array([0.0, 0.0, -gravity]),
        effects=effects,
        velocities=None if velocities is None else np.asarray(velocities, dtype=np.float64),
    )


def plane(
    z: float,
    *,
    facing_up: bool = True,
    kind: WallKind = WallKind.BOTTOM_PLATE,
    motion: Motion = Motion.FIXED,
    young_modulus: float = 1.0e9,
    poisson_ratio: float = 0.25,
    friction_angle: float = 0.5,
    normal: tuple[float, float, float] | None = None,
) -> PlaneWall:
    """A horizontal plane at height z (m) whose particles lie above (``facing_up``) or below it."""
    if normal is None:
        normal = (0.0, 0.0, 1.0 if facing_up else -1.0)
    unit = np.asarray(normal, dtype=np.float64)
    unit = unit / np.linalg.norm(unit)
    return PlaneWall(kind, np.array([0.0, 0.0, z]), unit, motion, young_modulus, poisson_ratio, friction_angle)


def _column_in_cylinder(positions: np.ndarray, radius: float, cylinder_radius: float) -> Scene:
    """Granules of ``radius`` [m] at ``positions`` (n, 3) [m] in a rigid cylinder of ``cylinder_radius`` [m] on
    the plate z = 0, under gravity with local damping (the benchmark column's scene)."""
    return granular_scene(
        positions, radius, planes=[plane(0.0)], cylinder_radius=cylinder_radius, gravity=9.81, local_damping=True
    )


def column_scene(n_granules: int = 10_000, radius: float = 0.001, *, seed: int = 1) -> Scene:
    """The benchmark ``column``: a dense frictional column of granules in a rigid cylinder on a plate.

    Granules sit on a hexagonal close-packed lattice touching its neighbours (jittered deterministically per seed)
    inside a cylinder ~10 granules across, under gravity with local damping: a few thousand steps close the
    lattice contacts loaded by the weight above them: a dense, settled, frictional packing.
    """
    rng = np.random.default_rng(seed)
    cylinder_radius = 10.0 * radius
    spacing = 2.0 * (1.0 - 1e-8) * radius  # overlaps of order m g / k_n: the lattice starts near equilibrium
    usable = cylinder_radius - 1.01 * radius
    rows = int(usable / spacing) + 2
    positions = []
    layer_height = spacing * math.sqrt(2.0 / 3.0)
    layer = 0
    while sum(len(p) for p in positions) < n_granules:
        offset_x = 0.5 * spacing * (layer % 2)
        offset_y = spacing * math.sqrt(3.0) / 6.0 * (layer % 2)
        ii, jj = np.meshgrid(np.arange(-rows, rows + 1), np.arange(-2 * rows, 2 * rows + 1), indexing="ij")
        x = (ii + 0.5 * (jj % 2)) * spacing + offset_x
        y = jj * spacing * math.sqrt(3.0) / 2.0 + offset_y
        inside = x**2 + y**2 <= usable**2
        z = np.full(int(inside.sum()), radius + layer * layer_height)
        positions.append(np.column_stack([x[inside], y[inside], z]))
        layer += 1
    positions = np.concatenate(positions)[:n_granules]
    positions += rng.uniform(-1e-9, 1e-9, size=positions.shape) * radius
    return _column_in_cylinder(positions, radius, cylinder_radius)


POURED_COLUMN = Path(__file__).resolve().parent.parent / "data" / "column_10000.npz"


def poured_column_scene() -> Scene:
    """The benchmark ``column``: 10 000 granules poured into a rigid cylinder under gravity.

    Positions come from ``vppsim/data/column_10000.npz``, written by ``benchmarks/make_column.py`` (a real
    deposition with this engine: a loose jittered lattice falling onto the plate), so the packing is random
    rather than a lattice: poured under 20 g until calm, then relaxed at 1 g (about 1.9 contacts per granule).
    """
    with np.load(POURED_COLUMN) as data:
        positions = data["positions"]
        radius = float(data["radius"])
        cylinder_radius = float(data["cylinder_radius"])
    return _column_in_cylinder(positions, radius, cylinder_radius)

"""Builders of small engine scenes and simulations for the engine tests (SI units throughout).

The default granule is 1 mm, E = 1 GPa, Yade ν = k_s/k_n = 0.25, ρ = 1050 kg/m³: for a pair of equal spheres
k_n = E R = 1e6 N/m and m = 4.4e-6 kg, so √(m/k_n) ≈ 2.1 µs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from vppsim.engine.numba.simulation import Simulation
from vppsim.scene.primitives import granular_scene, plane
from vppsim.scene.scene import MaterialTable, Motion, Scene
from vppsim_tests_seeds import seed as suite_seed

RADIUS = 1.0e-3  # m
YOUNG = 1.0e9  # Pa
RATIO = 0.25  # Yade k_s/k_n
DENSITY = 1050.0  # kg/m^3
HEAVY = 1.0e30  # kg: a mass so large that contact forces cannot change its velocity (kinematic driving)


def sphere_mass(radius: float = RADIUS, density: float = DENSITY) -> float:
    """Mass of a solid sphere (kg)."""
    return density * 4.0 / 3.0 * math.pi * radius**3


def simulation(scene: Scene, time_step: float, *, local_damping: float = 0.0, skin: float = 0.2 * RADIUS, threads: int = 1, **options) -> Simulation:
    """A Simulation with the tests' defaults: one thread (serial kernels below 3000 particles anyway)."""
    return Simulation(scene, time_step=time_step, local_damping=local_damping, skin=skin, threads=threads, **options)


def with_effects(scene: Scene, **flags) -> Scene:
    """The same scene with some EffectSet flags changed (e.g. friction on with a zero friction angle)."""
    return dataclasses.replace(scene, effects=dataclasses.replace(scene.effects, **flags))


def two_material_scene(
    positions,
    radii,
    *,
    young=(2.0e9, 7.0e8),
    ratio=(0.3, 0.2),
    friction_angle=(0.4, 0.6),
    masses=None,
    motion=None,
    hertz_mindlin: bool = False,
) -> Scene:
    """Spheres where sphere i has material i mod M: exercises the mixing rules of Yade's FrictPhys."""
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    base = granular_scene(positions, radii, friction_angle=0.5, motion=motion, hertz_mindlin=hertz_mindlin)
    table = MaterialTable(
        names=tuple(f"material_{i}" for i in range(len(young))),
        young_modulus=np.array(young, dtype=float),
        poisson_ratio=np.array(ratio, dtype=float),
        friction_angle=np.array(friction_angle, dtype=float),
        density=np.full(len(young), DENSITY),
    )
    return dataclasses.replace(
        base,
        materials=table,
        material=np.arange(n, dtype=np.int32) % len(young),
        masses=base.masses if masses is None else np.asarray(masses, dtype=float),
    )


def jittered_lattice(n: int, spacing: float, *, seed: int = 0, jitter: float = 0.1, columns: int = 8, z0: float = 0.0) -> np.ndarray:
    """(n, 3) centres on a cubic lattice of ``columns`` x ``columns`` per layer, each moved by ±jitter·spacing/2."""
    rng = np.random.default_rng(suite_seed(seed))
    index = np.arange(n)
    grid = np.column_stack([index % columns, (index // columns) % columns, index // (columns * columns)]).astype(float)
    return grid * spacing + rng.uniform(-0.5, 0.5, size=(n, 3)) * jitter * spacing + np.array([0.0, 0.0, z0])


def granular_box(
    n: int,
    *,
    seed: int = 0,
    spacing: float = 2.4 * RADIUS,
    speed: float = 0.0,
    gravity: float = 9.81,
    friction_angle: float = 0.0,
    local_damping: bool = False,
    young_modulus: float = YOUNG,
    columns: int = 8,
) -> Scene:
    """``n`` loose granules above a floor, boxed in by four side planes: a bouncing/packing run.

    Random initial velocities of size ``speed`` (m/s). The walls share the granules' material.
    """
    positions = jittered_lattice(n, spacing, seed=seed, columns=columns, z0=spacing)
    low = -0.5 * spacing - RADIUS
    high = (columns - 0.5) * spacing + RADIUS
    walls = [
        plane(0.0, friction_angle=friction_angle, young_modulus=young_modulus),
        _side_plane((low, 0.0, 0.0), (1.0, 0.0, 0.0), friction_angle, young_modulus),
        _side_plane((high, 0.0, 0.0), (-1.0, 0.0, 0.0), friction_angle, young_modulus),
        _side_plane((0.0, low, 0.0), (0.0, 1.0, 0.0), friction_angle, young_modulus),
        _side_plane((0.0, high, 0.0), (0.0, -1.0, 0.0), friction_angle, young_modulus),
    ]
    rng = np.random.default_rng(suite_seed(seed + 1))
    velocities = rng.normal(size=(n, 3)) * speed / math.sqrt(3.0)
    return granular_scene(
        positions,
        RADIUS,
        young_modulus=young_modulus,
        friction_angle=friction_angle,
        planes=walls,
        gravity=gravity,
        velocities=velocities,
        local_damping=local_damping,
    )


def _side_plane(point, normal, friction_angle, young_modulus):
    wall = plane(0.0, normal=normal, friction_angle=friction_angle, young_modulus=young_modulus)
    return dataclasses.replace(wall, point=np.array(point, dtype=float))


__all__ = [
    "DENSITY",
    "HEAVY",
    "Motion",
    "RADIUS",
    "RATIO",
    "YOUNG",
    "granular_box",
    "granular_scene",
    "jittered_lattice",
    "plane",
    "simulation",
    "sphere_mass",
    "two_material_scene",
    "with_effects",
]

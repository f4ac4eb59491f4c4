"""Pour the benchmark ``column``: 10 000 granules settle under gravity in a rigid cylinder (writes vppsim/data).

Granules start on a loose jittered lattice (spacing 2.3 r) and fall onto the plate with local damping 0.5 under
20 g, then relax at 1 g; the granules are 100 times denser than Table 1's so the time step is 10 times longer
(the packing that results does not depend on inertia once it is at rest). Each phase ends when the kinetic
energy per granule is below 1e-10 J (20 g) and 2e-9 J (1 g: a creep of a few mm/s at this density).
Run: .venv/bin/python benchmarks/make_column.py  (tens of minutes on 2 cores; rerun to continue a pour that has
not come to rest — it starts from the saved positions)
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vppsim.engine.numba.simulation import Simulation
from vppsim.scene.primitives import granular_scene, plane

OUT = Path(__file__).resolve().parent.parent / "vppsim" / "data" / "column_10000.npz"


def loose_lattice(n: int, radius: float, cylinder_radius: float, rng: np.random.Generator) -> np.ndarray:
    spacing = 2.3 * radius
    lateral = np.arange(-cylinder_radius + 1.2 * radius, cylinder_radius - 1.2 * radius, spacing)
    gx, gy = np.meshgrid(lateral, lateral, indexing="ij")
    inside = gx**2 + gy**2 <= (cylinder_radius - 1.2 * radius) ** 2
    layer = np.column_stack([gx[inside], gy[inside]])
    layers = math.ceil(n / layer.shape[0])
    z = 1.2 * radius + spacing * np.arange(layers)
    positions = np.column_stack([np.tile(layer, (layers, 1)), np.repeat(z, layer.shape[0])])[:n]
    positions += rng.uniform(-0.1, 0.1, size=positions.shape) * radius
    return positions


def main(n: int = 10_000, radius: float = 0.001) -> None:
    rng = np.random.default_rng(2026)
    cylinder_radius = 10.0 * radius
    if OUT.exists():
        # continue a pour that stopped before coming to rest (from rest, at the saved positions)
        with np.load(OUT) as saved:
            positions = saved["positions"]
    else:
        positions = loose_lattice(n, radius, cylinder_radius, rng)
    scene = granular_scene(
        positions, radius, density=1050.0 * 100, planes=[plane(0.0)], cylinder_radius=cylinder_radius,
        gravity=9.81, local_damping=True,
    )
    sim = Simulation(scene, time_step=3.0e-6, local_damping=0.5, skin=0.2 * radius)
    # Pour under 20 g (about four times faster; 100 g tripped the 5 % overlap guard), then relax at 1 g.
    for gravity, energy_limit in ((20 * 9.81, 1e-10), (9.81, 2e-9)):
        sim.controls.gravity_z = -gravity
        for chunk in range(400):
            sim.advance(1000)
            energy = sim.kinetic_energy() / n
            print(f"g = {gravity:.4g}  t = {sim.time:.3f} s  kinetic energy per granule {energy:.3g} J  "
                  f"contacts/granule {sim.contact_count() / n:.2f}  top {sim.bodies.position[:, 2].max():.4f} m",
                  flush=True)
            if energy < energy_limit and chunk > 10:
                break
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT, positions=sim.bodies.position, radius=radius, cylinder_radius=cylinder_radius)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()

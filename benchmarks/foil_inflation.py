"""Foil-only cylinder inflated by a small internal overpressure: the sphere net against thin-shell theory.

Run: ``.venv/bin/python benchmarks/foil_inflation.py [--table1]`` prints, per case, the mean radial
displacement of the spheres of the three complete rings (odd rows) nearest mid-height over the thin-shell value u = p s_rm² / (E_f t_f), and the
ratio the lattice analysis predicts (see vppsim.scene.envelope, ``MEMBRANE_EQUIVALENT_FACTOR``):

    measured / theory = (E_f t_f / k_n) · 2 cos(π/n_kfc) · (2⌊n_kfc/2⌋ / n_kfc)

(k_n = E_kf r_kf the link stiffness; paper rule k_n = E_f t_f → about 2; membrane-equivalent k_n = 2 E_f t_f →
about 1; the cos and seam factors are the chord-cell area and the 1/n_kfc seam deficit of the load).

The scene: ``granules.count = none``, gravity off, the bottom row fixed and the top three rows driven but at
rest (the drive is off while pressurising), ``loading.underpressure = −1 kPa`` ramped over 5 ms, Cundall damping
0.5, held until the kinetic energy is below 1e-9 of the elastic energy. The overpressure is small enough that
the response is linear (strain ~1e-5). The test suite (tests/physics/test_physics_foil_inflation.py) imports
:func:`inflate` from this file.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from vppsim.engine import driver
from vppsim.engine.backend import scene_geometry
from vppsim.engine.numba.backend import NumbaBackend
from vppsim.scene.build import build_protocol, build_scene
from vppsim.scene.scene import Motion
from vppsim.spec.study import StudySpec

OVERPRESSURE = 1000.0  # Pa inside above outside (loading.underpressure = −OVERPRESSURE)
MID_HEIGHT_RINGS = 3  # complete rings (odd rows) nearest mid-height whose spheres are averaged

#: Geometries (spec ``geometry`` sections). r_kf = 0.4 mm, t_f = 2 r_kf as in studies/quick.yaml.
QUICK_EVEN = dict(envelope_radius=0.00612, envelope_height=0.024, foil_sphere_radius=0.0004, foil_thickness=0.0008)
QUICK_ODD = dict(envelope_radius=0.006, envelope_height=0.024, foil_sphere_radius=0.0004, foil_thickness=0.0008)
TABLE1 = dict(envelope_radius=0.01, envelope_height=0.05, foil_sphere_radius=0.00025, foil_thickness=0.0005)


@dataclasses.dataclass(frozen=True)
class InflationResult:
    """One inflation run.

    ratio: mean radial displacement of all spheres of the MID_HEIGHT_RINGS complete rings (odd rows) nearest
    mid-height / thin-shell u. The mean over a whole ring is its hoop stretch (perimeter change / 2π) to first
    order, what thin-shell theory predicts; between_rings_ratio: the same for the even rows just above those
    rings, which hold only the odd-column spheres between two rings (they carry no pressure and follow the
    loaded centres, so they sit 1–15 % further out);
    predicted: the lattice analysis' ratio; ring_shift_ratio: lateral shift of the mid-height ring's centroid / u
    (0 for an axisymmetric response); seam_ratio: mean radial displacement of the seam spheres (k = 0) of those
    rows / u; row_ratios: (rows,) mean radial displacement / u of every lattice row j = 2..n_kfh−1;
    kinetic_to_elastic: kinetic / elastic energy at the end (equilibrium check); n_kfc, link_stiffness [N/m],
    theory_displacement [m], simulated_time [s], wall_time [s].
    """

    ratio: float
    between_rings_ratio: float
    predicted: float
    ring_shift_ratio: float
    seam_ratio: float
    row_ratios: np.ndarray
    kinetic_to_elastic: float
    n_kfc: int
    link_stiffness: float
    theory_displacement: float
    simulated_time: float
    wall_time: float


def inflation_spec(geometry: dict, modulus_rule: str = "paper", bending_factor: float = 0.0, hold_max_time: float = 0.04) -> StudySpec:
    """The foil-only inflation study of ``geometry`` (a spec ``geometry`` section) and foil rule."""
    return StudySpec(
        name="foil-inflation",
        geometry=geometry,
        granules={"count": "none"},
        foil={"modulus_rule": modulus_rule, "bending_factor": bending_factor},
        loading={
            "underpressure": -OVERPRESSURE,
            "ramp_time": 0.005,
            "hold_time": 0.0,
            "hold_max_time": hold_max_time,
            "hold_unbalanced_force": 1e-9,  # no early end: hold to hold_max_time
        },
        numerics={"local_damping": 0.5, "threads": 1},
    )


def predicted_ratio(n_kfc: int, link_stiffness: float, membrane_stiffness: float) -> float:
    """measured/theory the lattice analysis predicts (module docstring); stiffnesses in N/m."""
    return (membrane_stiffness / link_stiffness) * 2.0 * math.cos(math.pi / n_kfc) * (2 * (n_kfc // 2) / n_kfc)


def inflate(spec: StudySpec) -> InflationResult:
    """Run the pressurise stage of the foil-only ``spec`` and measure the radial displacements."""
    scene = build_scene(spec)
    assert scene.n_granules == 0 and not scene.effects.gravity
    protocol = build_protocol(spec)
    port = NumbaBackend().port(scene, protocol)
    start = time.perf_counter()
    driver.ProtocolRun(port, dataclasses.asdict(protocol), scene_geometry(scene)).run(until="pressurise")
    wall_time = time.perf_counter() - start
    simulation = port.sim
    lattice = scene.lattice
    n_foil = scene.n_foil
    before = scene.positions[:n_foil]
    after = simulation.bodies.position[:n_foil]
    radial = np.hypot(after[:, 0], after[:, 1]) - np.hypot(before[:, 0], before[:, 1])
    membrane_stiffness = spec.foil.young_modulus * spec.geometry.foil_thickness
    theory = OVERPRESSURE * lattice.s_rm**2 / membrane_stiffness
    rows = np.arange(2, lattice.n_kfh)
    row_ratios = np.array([radial[lattice.site_j == j].mean() / theory for j in rows])
    free = simulation.bodies.motion[:n_foil] == Motion.FREE
    free_rows = rows[~np.isin(rows, lattice.fixed_rows + lattice.driven_rows)]
    middle_row = free_rows[len(free_rows) // 2]
    ring_rows = [middle_row + offset for offset in range(-6, 7) if (middle_row + offset) % 2 == 1]
    ring_rows = sorted(ring_rows, key=lambda j: abs(j - middle_row))[:MID_HEIGHT_RINGS]
    in_rings = np.isin(lattice.site_j, ring_rows) & free
    between_rings = np.isin(lattice.site_j, [j + 1 for j in ring_rows]) & free
    ring = in_rings & (lattice.site_j == ring_rows[0])
    shift = after[ring, :2].mean(axis=0) - before[ring, :2].mean(axis=0)
    seam = in_rings & (lattice.site_k == 0)
    link_stiffness = scene.link_law.normal_stiffness
    return InflationResult(
        ratio=float(radial[in_rings].mean() / theory),
        between_rings_ratio=float(radial[between_rings].mean() / theory),
        predicted=predicted_ratio(lattice.n_kfc, link_stiffness, membrane_stiffness),
        ring_shift_ratio=float(np.linalg.norm(shift) / theory),
        seam_ratio=float(radial[seam].mean() / theory) if seam.any() else float("nan"),
        row_ratios=row_ratios,
        kinetic_to_elastic=simulation.kinetic_energy() / max(simulation.elastic_energy(), 1e-300),
        n_kfc=lattice.n_kfc,
        link_stiffness=link_stiffness,
        theory_displacement=theory,
        simulated_time=simulation.time,
        wall_time=wall_time,
    )


CASES = (
    ("n_kfc 48 (even), no bending", QUICK_EVEN, 0.0),
    ("n_kfc 47 (odd, quick), bending 1", QUICK_ODD, 1.0),
    ("n_kfc 47 (odd, quick), no bending", QUICK_ODD, 0.0),
)
TABLE1_CASES = (("Table 1, n_kfc 125, bending 1", TABLE1, 1.0),)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table1", action="store_true", help="add the Table-1 envelope (9163 spheres, minutes)")
    arguments = parser.parse_args()
    cases = CASES + (TABLE1_CASES if arguments.table1 else ())
    print(f"internal overpressure {OVERPRESSURE:g} Pa; ratio = mean radial displacement of the 3 mid-height rings / u, u = p s_rm^2 / (E_f t_f)")
    header = f"{'case':36s} {'rule':20s} {'k_n [N/m]':>10s} {'measured':>9s} {'predicted':>9s} {'between':>8s} {'ring shift':>10s} {'seam':>8s} {'KE/EL':>8s} {'wall s':>7s}"
    print(header)
    print("-" * len(header))
    for label, geometry, bending in cases:
        for rule in ("paper", "membrane-equivalent"):
            result = inflate(inflation_spec(geometry, rule, bending))
            print(
                f"{label:36s} {rule:20s} {result.link_stiffness:10.4g} {result.ratio:9.4f} {result.predicted:9.4f} {result.between_rings_ratio:8.4f} "
                f"{result.ring_shift_ratio:10.2f} {result.seam_ratio:8.2f} {result.kinetic_to_elastic:8.1e} {result.wall_time:7.1f}"
            )
    print("between: the same for the even rows between those rings (odd-column spheres, no pressure on them)")
    print("ring shift, seam: lateral shift of a mid-height ring and radial displacement of its seam spheres (k = 0), in units of u")


if __name__ == "__main__":
    main()

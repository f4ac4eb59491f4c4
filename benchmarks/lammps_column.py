"""The benchmark column in LAMMPS beside vppsim, window by window: a mature engine's rate as the yardstick.

    python benchmarks/lammps_column.py [--rounds 6] [--steps 2000] [--lmp lmp]

The settled column of ``vppsim bench`` (vppsim/bench.py: 10 000 granules of r = 1 mm, E = 1 GPa, ν = 0.25,
tan φ = tan 0.5, 1050 kg/m³, on a plate in a rigid cylinder of r = 10 mm, gravity, dt = 3e-7 s, skin 0.1 mm) is
written as a LAMMPS data file and run with ``pair_style gran/hooke/history`` and ``fix wall/gran
hooke/history`` at the stiffnesses Yade's linear law gives these granules (k_n = E r = 1e6 N/m, k_s = ν k_n, the
same for the walls), the same friction, time step and skin, ``fix nve/sphere`` and ``fix gravity``, all read off the
column's scene (:class:`Column`). LAMMPS has no Cundall damping: it runs with its viscous damping instead
(:data:`DAMPING_FRACTION`; a few multiplications per contact), vppsim with the bench column's
(``bench.COLUMN_DAMPING``).

LAMMPS settles the column once (its shear history starts empty, :data:`LAMMPS_SETTLE_STEPS`) and writes a
restart; each window reads it and times ``--steps`` steps (its "Loop time") on one or two processes (``mpirun
-np 2``, cut along z). vppsim's windows are those of ``vppsim bench`` (one and two threads). The entries take turns
window by window; per entry the best window, with the touching pairs per granule at its end (each engine times its
own settled packing: the two laws hold different ones).
Needs ``apt-get install lammps`` (Debian's build has the GRANULAR package and Open MPI); not part of the tests.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from vppsim import bench
from vppsim.engine.numba.laws import linear_stiffness

#: Steps of LAMMPS's own settling. The poured positions hold the stresses that vppsim's friction history locks
#: in; LAMMPS starts without that history, so the packing first comes apart (from 1.7 to 0.03 touching pairs per
#: granule within 1000 steps at 0.1 of critical damping) and then compacts under gravity again.
LAMMPS_SETTLE_STEPS = 200_000
#: LAMMPS's viscous normal damping in place of Cundall's, as a fraction of a critically damped contact of two
#: granules (γ_n = 2 sqrt(k_n / m_eff); the tangential γ_t is half of it), in the settling and the timed windows.
DAMPING_FRACTION = 0.9


@dataclasses.dataclass(frozen=True)
class Column:
    """The bench column's granules and walls, read off its scene (one material, which the walls share)."""

    radius: float  # m
    density: float  # kg/m³
    normal_stiffness: float  # N/m, of a pair and of a wall contact alike (laws.linear_stiffness)
    shear_stiffness: float  # N/m
    tan_friction: float
    cylinder_radius: float  # m
    gravity: float  # m/s², along -z

    @classmethod
    def of(cls, scene) -> "Column":
        materials = scene.materials
        radius = float(scene.radii[0])
        young, ratio, angle = (float(materials.young_modulus[0]), float(materials.poisson_ratio[0]),
                               float(materials.friction_angle[0]))
        cylinder = scene.cylinder
        if (
            not np.all(scene.radii == radius) or len(materials.names) != 1
            or (cylinder.young_modulus, cylinder.poisson_ratio, cylinder.friction_angle) != (young, ratio, angle)
        ):
            raise ValueError("the LAMMPS column takes equal granules of one material, shared by the walls")
        # a wall contact takes the sphere's radius twice (Yade's convention), so it has the pair's stiffnesses
        normal_stiffness, shear_stiffness = linear_stiffness(young, radius, ratio, young, radius, ratio)
        return cls(
            radius=radius, density=float(materials.density[0]), normal_stiffness=normal_stiffness,
            shear_stiffness=shear_stiffness, tan_friction=math.tan(angle), cylinder_radius=cylinder.radius,
            gravity=-float(scene.gravity[2]),
        )

    def law(self) -> str:
        """Arguments of gran/hooke/history and wall/gran hooke/history: K_n K_t γ_n γ_t (NULL: γ_n / 2) μ
        dampflag."""
        effective_mass = 0.5 * self.density * 4.0 / 3.0 * math.pi * self.radius**3
        damping = DAMPING_FRACTION * 2.0 * math.sqrt(self.normal_stiffness / effective_mass)
        return f"{self.normal_stiffness} {self.shear_stiffness} {damping} NULL {self.tan_friction} 1"


def write_data(path: Path, column: Column, positions: np.ndarray) -> None:
    """The granules as a LAMMPS data file (atom_style sphere: id type diameter density x y z)."""
    top = float(positions[:, 2].max()) + 10.0 * column.radius
    side = column.cylinder_radius + column.radius
    lines = [
        "vppsim benchmark column", "", f"{positions.shape[0]} atoms", "1 atom types", "",
        f"{-side} {side} xlo xhi", f"{-side} {side} ylo yhi", f"{-column.radius} {top} zlo zhi", "",
        "Atoms # sphere", "",
    ]
    lines += [
        f"{k + 1} 1 {2.0 * column.radius} {column.density} {x:.17g} {y:.17g} {z:.17g}"
        for k, (x, y, z) in enumerate(positions)
    ]
    path.write_text("\n".join(lines) + "\n")


#: The input's first lines: SI units, finite spheres in a fixed box, velocities sent with the ghost atoms (the
#: granular pair styles need them).
PREAMBLE = ("units si", "atom_style sphere", "atom_modify map array", "boundary f f f", "comm_modify vel yes")


def _model(column: Column) -> list[str]:
    """The column's law, walls, gravity, integrator and neighbour list (after the atoms are read)."""
    law = column.law()
    return [
        f"pair_style gran/hooke/history {law}", "pair_coeff * *",
        f"neighbor {0.1 * column.radius} bin", "neigh_modify delay 0 every 1 check yes",
        f"fix plate all wall/gran hooke/history {law} zplane 0.0 NULL",
        f"fix cylinder all wall/gran hooke/history {law} zcylinder {column.cylinder_radius}",
        f"fix gravity all gravity {column.gravity} vector 0 0 -1", "fix integrate all nve/sphere",
        f"timestep {bench.COLUMN_TIME_STEP}",
        "compute contacts all contact/atom", "compute contact_sum all reduce sum c_contacts",
        "thermo_style custom step atoms c_contact_sum ke", "thermo 1000",
    ]


def _run_lammps(lmp: str, folder: Path, script: str, processes: int) -> str:
    """Run a LAMMPS input in ``folder``; returns what it printed."""
    (folder / "in.column").write_text(script)
    command = [lmp, "-in", "in.column", "-log", "none", "-screen", "screen.txt"]
    if processes > 1:
        command = ["mpirun", "--allow-run-as-root", "-np", str(processes), *command]
    subprocess.run(command, check=True, cwd=folder, capture_output=True)
    return (folder / "screen.txt").read_text()


def _touching_pairs_per_granule(text: str, n: int) -> float:
    """Touching pairs per granule at the last thermo line (contact/atom counts each pair at both granules)."""
    rows = [line.split() for line in text.splitlines() if re.match(r"\s*\d+\s+\d+\s+[0-9.eE+-]+\s+", line)]
    return float(rows[-1][2]) / 2.0 / n


def settle_lammps(lmp: str, folder: Path, column: Column, positions: np.ndarray) -> float:
    """Settle the column in LAMMPS (:data:`LAMMPS_SETTLE_STEPS`) and write ``column.restart`` (positions,
    velocities and shear histories) in ``folder``; returns the touching pairs per granule it ends with."""
    write_data(folder / "column.data", column, positions)
    script = [
        *PREAMBLE, "read_data column.data", *_model(column), f"run {LAMMPS_SETTLE_STEPS}",
        "write_restart column.restart",
    ]
    text = _run_lammps(lmp, folder, "\n".join(script) + "\n", 1)
    return _touching_pairs_per_granule(text, positions.shape[0])


def lammps_window(lmp: str, folder: Path, column: Column, n: int, steps: int, processes: int) -> tuple[float, float]:
    """Wall time [s] of ``steps`` steps ("Loop time") from the settled restart on ``processes`` MPI ranks (cut along
    z), and the touching pairs per granule at their end."""
    script = [
        *PREAMBLE, f"processors 1 1 {processes}", "read_restart column.restart", *_model(column), f"run {steps}",
    ]
    text = _run_lammps(lmp, folder, "\n".join(script) + "\n", processes)
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms", text)
    if len(loops) != 1 or int(loops[0][1]) != steps or int(loops[0][2]) != n:
        raise RuntimeError(f"LAMMPS did not run the {steps} timed steps with every granule:\n{text[-2000:]}")
    return float(loops[0][0]), _touching_pairs_per_granule(text, n)


def vppsim_window(sim, steps: int) -> tuple[float, float]:
    """Wall time [s] of ``steps`` steps of a copy of the bench entry ``sim`` (compiled and warm beforehand), and
    the touching pairs per granule at their end."""
    sim = copy.deepcopy(sim)
    start = time.perf_counter()
    sim.advance(steps)
    wall = time.perf_counter() - start
    return wall, bench.touching_pairs_per_particle(sim)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=6, help="windows per entry")
    parser.add_argument("--steps", type=int, default=2000, help="timed steps per window")
    parser.add_argument("--lmp", default="lmp", help="the LAMMPS executable")
    arguments = parser.parse_args()
    if shutil.which(arguments.lmp) is None:
        parser.error(f"{arguments.lmp!r} is not on the PATH: apt-get install lammps")
    settled = bench.settled_column()
    n = settled.bodies.radius.shape[0]
    entries = {}
    for threads in (1, 2):
        sim = bench.column_simulation(settled, threads)
        copy.deepcopy(sim).advance(50)  # compiled and warm
        entries[f"vppsim, {threads} thread(s)"] = lambda sim=sim: vppsim_window(sim, arguments.steps)
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        column = Column.of(settled.scene)
        settled_contacts = settle_lammps(arguments.lmp, folder, column, settled.bodies.position)
        print(f"LAMMPS settled: {settled_contacts:.2f} touching pairs per granule after {LAMMPS_SETTLE_STEPS} steps")
        for processes in (1, 2):
            entries[f"LAMMPS gran/hooke/history, {processes} process(es)"] = (
                lambda processes=processes: lammps_window(arguments.lmp, folder, column, n, arguments.steps, processes)
            )
        best = dict.fromkeys(entries, (float("inf"), 0.0))
        for _ in range(arguments.rounds):
            for label, window in entries.items():
                best[label] = min(best[label], window())
    for label, (wall, contacts) in best.items():
        print(
            f"{label:<55} {n * arguments.steps / wall:.3g} particle-steps/s (best of {arguments.rounds}; "
            f"{contacts:.2f} touching pairs per granule)"
        )


if __name__ == "__main__":
    main()

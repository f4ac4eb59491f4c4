"""Fill and pressurise the Table 1 damper, and save the packing the drive starts from (writes vppsim/data).

Runs studies/paper_table1.yaml through its fill and pressurise stages with the driver, as ``vppsim run`` does,
and saves the state at the end of the hold: every particle's position, velocity and spin (foil spheres first,
then the granules that stayed inside), the foil links' shear forces, and the shear history of every touching
contact and wall contact (without them the loaded net and packing would spring back when restarted). The bench
scene ``table1-drive`` (vppsim/bench.py) rebuilds the scene from the study with that many granules (all
granules of the study are alike: one radius, one material), restores that state and times the drive from there.
Run: .venv/bin/python benchmarks/make_table1_drive.py  (17–21 minutes on a 2-core AMD EPYC)
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from vppsim.engine import driver
from vppsim.engine.backend import scene_geometry
from vppsim.engine.numba.backend import NumbaBackend
from vppsim.scene.build import build_protocol, build_scene
from vppsim.spec.load import load_spec

ROOT = Path(__file__).resolve().parent.parent
STUDY = ROOT / "studies" / "paper_table1.yaml"
OUT = ROOT / "vppsim" / "data" / "table1_drive.npz"


def main() -> None:
    spec = load_spec(STUDY, [])
    scene = build_scene(spec)
    protocol = build_protocol(spec, scene)
    port = NumbaBackend().port(scene, protocol)
    run = driver.ProtocolRun(port, dataclasses.asdict(protocol), scene_geometry(scene))
    start = time.perf_counter()
    run.run(until="pressurise")
    for stage in run.recorder.stages:
        print(f"{stage['name']}: {stage['steps']} steps, {stage['wall_time']:.0f} s; {stage['note']}", flush=True)
    sim = port.sim
    pairs, walls, links = sim.pairs, sim.walls, sim.links
    touching = pairs.penetration > 0.0
    wall_particle, wall_slot = np.nonzero(walls.penetration > 0.0)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        OUT,
        positions=sim.bodies.position,
        velocities=sim.bodies.velocity,
        angular_velocities=sim.bodies.angular_velocity,
        link_shear_force=links.shear_force,
        link_normal=links.normal,
        pair_owner=pairs.owner[touching],
        pair_other=pairs.other[touching],
        pair_shear_force=pairs.shear_force[touching],
        pair_normal=pairs.normal[touching],
        pair_penetration=pairs.penetration[touching],
        wall_particle=wall_particle,
        wall_slot=wall_slot,
        wall_shear_force=walls.shear_force[wall_particle, wall_slot],
        wall_contact_normal=walls.contact_normal[wall_particle, wall_slot],
        wall_penetration=walls.penetration[wall_particle, wall_slot],
        n_foil=scene.n_foil,
        underpressure=sim.controls.pressure,
        time=sim.time,
    )
    print(f"wrote {OUT}: {scene.n_foil} foil spheres, {port.granule_count()} granules, "
          f"{time.perf_counter() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main()

"""The interaction pass of a step: pairs, foil links, pressure and wall contacts in one parallel region.

Each of the ``sums.shape[0]`` chunks (one per thread) runs its share of all four: its pairs (at
``pairs.chunk_start``, balanced by cost), its run of links, of pressure centres and of particle-wall particles,
adding into its own layer ``sums[chunk]`` of the interaction sums in that order; the body kernel then adds the
layers in chunk order. A layer receives the same adds in the same order as when the four ran as passes of their
own, so the results are bit for bit those of separate passes, at every thread count.

One region instead of four passes: one barrier a step before the body pass, and a thread's shares of all four add
up before it. Measured side by side with the four passes (12 rounds): the bench column 1.09× on one thread, the
Table-1 drive 1.03×, both 1.00× on two threads (so the barriers were not what two threads lose). Each chunk's
share is a function compiled on its own, not inlined: in one function the four made LLVM give up on the loops'
optimisations (the pairs ran 1.5× slower).
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from vppsim.engine.numba.compile import KERNEL_OPTIONS, compile_variant, with_globals
from vppsim.engine.numba.kernels.contacts import make_pair_chunk
from vppsim.engine.numba.kernels.links import make_link_chunk
from vppsim.engine.numba.kernels.pressure import pressure_chunk
from vppsim.engine.numba.kernels.walls import make_wall_chunk


@functools.lru_cache(maxsize=None)
def make_interaction_kernel(
    granular_contact: bool,
    friction: bool,
    hertz_mindlin: bool,
    foil_links: bool,
    foil_bending: bool,
    pressure: bool,
    plane_walls: bool,
    cylinder_wall: bool,
    fill_tube: bool,
    drive: bool,
    parallel: bool = True,
):
    """Return ``interaction_forces(bodies, pairs, near, near_end, sums, links, centres, walls, params, pressure,
    drive_velocity, store_outputs) -> (largest overlap ratio of the pairs and wall contacts, shear-kinematics work
    of the step [J])``, for the given effects (each flag is the EffectSet field of that name; an absent effect is
    compiled out). The work is summed per chunk (pairs, links, walls in their order) and then in chunk order.

    ``near``, ``near_end``: the pairs that can touch in this step, chunk by chunk (contacts.make_near_pairs).
    ``pressure`` is the step's underpressure [Pa], ``drive_velocity`` the driven plates' velocity [m/s];
    ``store_outputs``: write the outputs read only between calls (stored energies, link and wall forces), which the
    time loop asks for on a call's last step.
    """
    GRANULAR_CONTACT = granular_contact
    FOIL_LINKS = foil_links
    PRESSURE = pressure
    WALLS = plane_walls or cylinder_wall or fill_tube
    kernels = {
        "pair_chunk": make_pair_chunk(friction, hertz_mindlin),
        "link_chunk": make_link_chunk(foil_bending),
        "pressure_chunk": pressure_chunk,
        "wall_chunk": make_wall_chunk(plane_walls, cylinder_wall, fill_tube, friction, hertz_mindlin, drive),
    }

    # pair_chunk, link_chunk, pressure_chunk and wall_chunk below are the ``kernels``, given to the pass as its
    # globals (compile.with_globals)
    def interaction_forces(
        bodies, pairs, near, near_end, sums, links, centres, walls, params, pressure, drive_velocity, store_outputs
    ):
        chunk_start = pairs.chunk_start
        n_links = links.first.shape[0]
        n_centres = centres.centre.shape[0]
        n_wall_particles = walls.candidate_particle.shape[0]
        n_chunks = sums.shape[0]
        # each chunk's largest overlap ratio in its own slot: as a reduction variable of the prange, Numba's parfor
        # pass fails on the wall chunk's loop nest ("unexpected cycle in lookup()")
        chunk_max_overlap = np.zeros(n_chunks)
        chunk_work = np.zeros(n_chunks)
        for chunk in numba.prange(n_chunks):
            out = sums[chunk].reshape(-1)  # the chunk's layer as a flat view (kernels/flat.py)
            largest = 0.0
            work = 0.0
            if GRANULAR_CONTACT:
                largest, work = pair_chunk(
                    bodies, pairs, near, out, chunk_start[chunk], near_end[chunk], params.time_step, store_outputs
                )
            if FOIL_LINKS:
                work += link_chunk(
                    bodies, links, params, out, chunk * n_links // n_chunks, (chunk + 1) * n_links // n_chunks,
                    store_outputs,
                )
            if PRESSURE:
                pressure_chunk(
                    bodies, centres, chunk * n_centres // n_chunks, (chunk + 1) * n_centres // n_chunks, pressure
                )
            if WALLS:
                wall_largest, wall_work = wall_chunk(
                    bodies, walls, params, out, chunk * n_wall_particles // n_chunks,
                    (chunk + 1) * n_wall_particles // n_chunks, drive_velocity, store_outputs,
                )
                largest = max(largest, wall_largest)
                work += wall_work
            chunk_max_overlap[chunk] = largest
            chunk_work[chunk] = work
        step_work = 0.0
        for chunk in range(n_chunks):
            step_work += chunk_work[chunk]
        return chunk_max_overlap.max(), step_work

    interaction_forces = with_globals(interaction_forces, kernels)
    if not parallel:
        # Numba inlines the serial pass into the time loop (its prange a plain loop), so the loop calls the chunks
        # itself: a compiled layer of its own would optimise and emit the chunks' code once more (Numba links a
        # callee's whole module into its caller's and optimises the two together), about 2.7 s of a cold compile per
        # variant of the loop
        return numba.njit(inline="always", **KERNEL_OPTIONS)(interaction_forces)
    return compile_variant(
        interaction_forces,
        parallel,
        granular_contact=granular_contact,
        friction=friction,
        hertz_mindlin=hertz_mindlin,
        foil_links=foil_links,
        foil_bending=foil_bending,
        pressure=pressure,
        plane_walls=plane_walls,
        cylinder_wall=cylinder_wall,
        fill_tube=fill_tube,
        drive=drive,
    )

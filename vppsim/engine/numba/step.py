"""The compiled time loop, specialised per EffectSet (an absent effect is compiled out, so it costs nothing).

``build_advance(effects)`` returns ``advance(bodies, pairs, sums, links, centres, walls, params, controls,
max_steps, max_overlap_ratio, kinematics_work) -> (steps_done, status, max_overlap, kinematics_work)``, the last the
cumulative shear-kinematics work [J] with the steps' added (step by step, so the same whatever the calls);
``sums`` (chunks, N, 6) are the interaction pass's per-chunk sums (zero between calls). It runs many steps per
call and returns early when the neighbour list must be rebuilt or the overlap guard trips. Flags are closure
constants (Numba prunes their dead branches); all values are arguments, so a sweep compiles once.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math

import numba
import numpy as np

from vppsim.engine import driver
from vppsim.engine.numba.compile import compile_variant, with_globals
from vppsim.engine.numba.kernels.bodies import make_body_kernel
from vppsim.engine.numba.kernels.contacts import (
    NEAR_GATHER_STEPS, NEAR_MARGIN_FLOOR, NEAR_MARGIN_USED, make_near_pairs,
)
from vppsim.engine.numba.kernels.interactions import make_interaction_kernel
from vppsim.engine.numba.kernels.walls import pass_membrane
from vppsim.scene.scene import EffectSet

#: ``advance`` status codes
FINISHED = 0
REBUILD_NEIGHBOURS = 1
OVERLAP_GUARD = 2

DRIVEN = 2  # Motion.DRIVEN


def _subset(flags: dict[str, bool], factory) -> dict[str, bool]:
    """The effect flags a kernel factory takes: its parameters are named as the EffectSet fields."""
    names = inspect.signature(factory.__wrapped__).parameters
    return {name: value for name, value in flags.items() if name in names}


@functools.lru_cache(maxsize=None)
def build_advance(effects: EffectSet, parallel: bool = True):
    """Compile (once per EffectSet and parallel/serial choice) the multi-step loop for a scene's effects.

    Serial kernels win on small scenes, where launching a parallel region costs more than the work in it.
    """
    GRANULAR_CONTACT = effects.granular_contact
    PRESSURE = effects.pressure
    WALLS = effects.plane_walls or effects.cylinder_wall or effects.fill_tube
    FILL_MEMBRANE = effects.fill_membrane
    DRIVE = effects.drive
    flags = dataclasses.asdict(effects)
    kernels = {
        "interaction_forces": make_interaction_kernel(**_subset(flags, make_interaction_kernel), parallel=parallel),
        "near_pairs": make_near_pairs(parallel),
        "pass_membrane": pass_membrane,
        "advance_bodies": make_body_kernel(**_subset(flags, make_body_kernel), parallel=parallel),
        "ramp_pressure": numba.njit(cache=True)(driver.ramp_pressure),
        "drive_position": numba.njit(cache=True)(driver.drive_position),
    }

    # interaction_forces, near_pairs, pass_membrane, advance_bodies, ramp_pressure and drive_position below are the
    # ``kernels``, given to the loop as its globals (compile.with_globals)
    def advance(
        bodies, pairs, sums, links, centres, walls, params, controls, max_steps, max_overlap_ratio, kinematics_work
    ):
        dt = params.time_step
        half_skin = 0.5 * params.skin
        half_skin_sq = half_skin * half_skin
        max_overlap = 0.0
        # the near pairs (contacts.make_near_pairs), gathered at the start of every call and whenever the bodies may
        # have used up their margin since (``drift``: the sum over steps of the largest speed times dt)
        smallest_margin = NEAR_MARGIN_FLOOR * params.skin
        near_margin = smallest_margin
        near = np.empty(pairs.other.shape[0], dtype=np.int64)
        near_end = np.empty(sums.shape[0], dtype=np.int64)
        drift = 0.0
        steps_since_gathering = 0
        if GRANULAR_CONTACT:
            near_pairs(bodies, pairs, near, near_end, near_margin)
        for step in range(max_steps):
            t = controls.time + step * dt
            # the stored energies and the forces on bodies, links and wall contacts are read only between calls: the
            # last step writes them
            last_step = step == max_steps - 1
            p = 0.0
            if PRESSURE:
                p = ramp_pressure(controls.pressure, controls.pressure_rate, controls.pressure_target, step, dt)
            drive_velocity = 0.0
            if DRIVE:
                amplitude = controls.drive_amplitude
                omega = controls.drive_omega
                ramp = controls.drive_ramp_time
                phase = t - controls.drive_time_origin
                # exact path increment: the driven bodies land on the drive's path every step
                drive_velocity = (
                    drive_position(phase + dt, amplitude, omega, ramp) - drive_position(phase, amplitude, omega, ramp)
                ) / dt
            if WALLS and FILL_MEMBRANE:
                pass_membrane(bodies.kind, bodies.entered, bodies.position, bodies.radius, controls.membrane_height)
            max_overlap, step_work = interaction_forces(
                bodies, pairs, near, near_end, sums, links, centres, walls, params, p, drive_velocity, last_step
            )
            kinematics_work += step_work  # each step's in chunk order (kernels/interactions.py)
            shift_sq, speed_sq = advance_bodies(
                bodies, sums, centres, params, controls.gravity_z, drive_velocity, last_step
            )
            if GRANULAR_CONTACT:
                # a driven body moves at the drive's speed
                drift += math.sqrt(max(speed_sq, drive_velocity * drive_velocity)) * dt
                steps_since_gathering += 1
                if 2.0 * drift > NEAR_MARGIN_USED * near_margin:
                    wanted = 2.0 * drift / steps_since_gathering * NEAR_GATHER_STEPS / NEAR_MARGIN_USED
                    near_margin = min(max(wanted, smallest_margin), params.skin)
                    near_pairs(bodies, pairs, near, near_end, near_margin)
                    drift = 0.0
                    steps_since_gathering = 0
            plate_moved_far = False
            if DRIVE:
                plate_points = walls.point
                plate_motion = walls.motion
                for w in range(plate_points.shape[0]):
                    if plate_motion[w] == DRIVEN:
                        plate_points[w, 2] += drive_velocity * dt
                        # the particle-wall list holds while no wall moved more than skin/2 (kernels/walls.py)
                        if abs(plate_points[w, 2] - walls.reference_point[w, 2]) > half_skin:
                            plate_moved_far = True
            if max_overlap > max_overlap_ratio:
                return step + 1, OVERLAP_GUARD, max_overlap, kinematics_work
            if shift_sq > half_skin_sq or plate_moved_far:
                return step + 1, REBUILD_NEIGHBOURS, max_overlap, kinematics_work
        return max_steps, FINISHED, max_overlap, kinematics_work

    advance = with_globals(advance, kernels)
    return compile_variant(advance, False, kernels_parallel=parallel, **dataclasses.asdict(effects))

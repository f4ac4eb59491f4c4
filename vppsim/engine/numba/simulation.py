"""A running Numba simulation: owns the engine arrays, advances them in compiled chunks, reports the ledger.

Python only orchestrates here: it calls the compiled multi-step loop, rebuilds the neighbour list when the
loop asks for it, checks the runtime guard, and evaluates the energy ledger with numpy between chunks.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from collections import namedtuple
import os

import numba
import numpy as np

from vppsim.engine.driver import LEDGER_NAMES, Loads, ramp_pressure
from vppsim.engine.numba import state as engine_state
from vppsim.engine.numba.kernels.contacts import SUM_SLOTS, add_pair_friction, balanced_chunks
from vppsim.engine.numba.kernels.walls import wall_candidates
from vppsim.engine.numba.neighbours import build_pairs, empty_pairs
from vppsim.engine.numba.step import FINISHED, OVERLAP_GUARD, REBUILD_NEIGHBOURS, build_advance
from vppsim.scene.scene import EffectSet, Motion, ParticleKind, Scene


#: Below this many particles the serial kernels are faster than launching parallel regions every step.
PARALLEL_THRESHOLD = 3000

#: Runtime guard: kinetic energy above this multiple of all the work put in means the integration diverges.
KINETIC_BLOWUP_FACTOR = 10.0


class SimulationUnstable(RuntimeError):
    """The runtime guard stopped the run; the message names the likely cause and the fix."""


#: Energy ledger (J): cumulative works and dissipations since the simulation began, under the driver's names.
Ledger = namedtuple("Ledger", LEDGER_NAMES)

#: Per-body accumulators of the ledger (cumulative J); a removed particle's share stays in the ledger. The
#: shear-kinematics work is booked in total (:attr:`Simulation.shear_kinematics_work`): the ledger needs no more.
ACCUMULATED_NAMES = ("friction_dissipation", "damping_dissipation", "drive_work", "pressure_work", "gravity_work")


class Simulation:
    """Numba DEM state of one scene plus the compiled step of the current effects.

    Parameters: ``time_step`` (s), ``local_damping`` (Yade's λ), ``skin`` (m, Verlet skin),
    ``max_overlap_ratio`` (guard: largest admissible u_n / min radius), ``threads`` (0 = all cores),
    ``parallel_threshold`` (particles from which the kernels run in parallel, when threads > 1).
    """

    def __init__(
        self,
        scene: Scene,
        *,
        time_step: float,
        local_damping: float,
        skin: float,
        max_overlap_ratio: float = 0.05,
        threads: int = 0,
        parallel_threshold: int = PARALLEL_THRESHOLD,
    ) -> None:
        self.scene = scene
        self.effects = scene.effects
        self.threads = threads if threads > 0 else numba.config.NUMBA_NUM_THREADS
        numba.set_num_threads(self.threads)
        self.parallel = self.threads > 1 and scene.n_particles >= parallel_threshold
        self.bodies = engine_state.make_bodies(scene)
        self.materials = engine_state.make_materials(scene)
        self.links = engine_state.make_links(scene)
        self.centres = engine_state.make_pressure_centres(scene)
        self.walls = engine_state.make_walls(scene)
        self.params = engine_state.make_params(scene, time_step, local_damping, skin)
        self.max_overlap_ratio = max_overlap_ratio
        self.controls = Loads(gravity_z=float(scene.gravity[2]))
        self.time = 0.0
        self.steps = 0
        self.particle_steps = 0
        self.neighbour_builds = 0
        self.pairs = empty_pairs(scene.n_particles)
        self.interaction_sums = np.zeros((0, 0, SUM_SLOTS))
        self._needs_rebuild = True
        self._removed = dict.fromkeys(ACCUMULATED_NAMES, 0.0)
        self.shear_kinematics_work = 0.0  # J, cumulative: what the contacts' and links' shear kinematics put in
        self._energy_offset = 0.0
        self._energy_offset = -self._stored_energy()
        # Contacts present at t = 0 are first evaluated by step 0; their energy is booked then (see advance).
        self._initial_elastic_pending = True

    # -- configuration -------------------------------------------------------------------------------
    @property
    def time_step(self) -> float:
        return self.params.time_step

    def set_effects(self, effects: EffectSet) -> None:
        """Switch the compiled step (e.g. gravity only while filling); the state carries over unchanged (another
        contact law rebuilds the neighbour and particle-wall lists, which hold the law's constants)."""
        if effects.hertz_mindlin != self.effects.hertz_mindlin:
            self._needs_rebuild = True
        self.effects = effects

    def set_numerics(self, granule_mass_scaling: float, foil_mass_scaling: float, local_damping: float,
                     time_step: float) -> None:
        """Masses (and inertias) = the physical ones × the class's factor, Cundall's λ and the time step of the
        next stage. Velocities are kept, so the kinetic energy changes with the masses; that change is booked in
        the ledger (the residual stays continuous). The weight stays the physical mass × g."""
        with self._booking_the_stored_energy_change():
            b = self.bodies
            factors = np.where(b.kind == ParticleKind.GRANULE, float(granule_mass_scaling), float(foil_mass_scaling))
            b.mass[:] = b.physical_mass * factors
            b.inertia[:] = 0.4 * b.mass * b.radius**2
            b.weight_ratio[:] = 1.0 / factors
            self.params = self.params._replace(time_step=float(time_step), local_damping=float(local_damping))

    def set_skin(self, skin: float) -> None:
        """The Verlet skin [m] of the next steps. The neighbour and particle-wall lists reach r_i + r_j + skin, so
        they are rebuilt before the next step; no force changes, since every touching pair is in the list at any
        skin (tests/engine/test_engine_neighbours.py)."""
        if not (math.isfinite(skin) and skin > 0.0):
            raise ValueError(f"the Verlet skin must be a positive length in metres, got {skin!r}")
        self.params = self.params._replace(skin=float(skin))
        self._needs_rebuild = True

    @contextlib.contextmanager
    def _booking_the_stored_energy_change(self):
        """Book what the block changes in the stored energy (masses, contacts or particles taken away) in the
        energy offset, so the residual stays continuous across it."""
        before = self.ledger().energy_residual
        yield
        self._energy_offset += self.ledger().energy_residual - before

    def set_wall_active(self, wall: int, active: bool) -> None:
        self.walls.active[wall] = 1 if active else 0

    def move_wall(self, wall: int, point: np.ndarray) -> None:
        self.walls.point[wall] = point
        self._needs_rebuild = True  # the particle-wall list was built for the old place

    def remove_cylinder(self) -> None:
        """Take the cylinder away (the fill tube after filling), clearing its contact slots and history.

        The elastic energy its contacts held leaves with it; it is booked so the energy residual stays continuous.
        """
        with self._booking_the_stored_energy_change():
            w = self.walls
            w.cylinder[0] = 0.0
            self._needs_rebuild = True  # the particle-wall list holds the cylinder's candidates
            for slots in (w.shear_force, w.contact_normal, w.force_on_particle):
                slots[:, -1] = 0.0
            w.penetration[:, -1] = -1.0
            w.elastic_energy[:, -1] = 0.0

    # -- restart -------------------------------------------------------------------------------------
    _STATE_TUPLES = ("bodies", "materials", "pairs", "links", "centres", "walls")
    _STATE_SCALARS = ("time", "steps", "particle_steps", "neighbour_builds", "_needs_rebuild", "_energy_offset",
                      "_initial_elastic_pending", "_removed", "shear_kinematics_work")

    def save_state(self, directory: str) -> None:
        """Write the whole engine state into ``directory``: ``engine.npz`` (every array of the state tuples, bit
        for bit, the neighbour list and contact histories included) and ``engine.json`` (scalars, loads,
        effects, parameters). :meth:`load_state` then continues exactly as this simulation would."""
        arrays = {
            f"{group}.{name}": value
            for group in self._STATE_TUPLES
            for name, value in getattr(self, group)._asdict().items()
        }
        with open(os.path.join(directory, "engine.npz"), "wb") as handle:
            np.savez(handle, **arrays)
        scalars = {name: getattr(self, name) for name in self._STATE_SCALARS}
        scalars.update(
            controls=vars(self.controls), effects=dataclasses.asdict(self.effects), params=self.params._asdict()
        )
        with open(os.path.join(directory, "engine.json"), "w") as handle:
            json.dump(scalars, handle)

    def load_state(self, directory: str) -> None:
        """Restore the state :meth:`save_state` wrote (same scene and settings)."""
        with open(os.path.join(directory, "engine.json")) as handle:
            scalars = json.load(handle)
        with np.load(os.path.join(directory, "engine.npz")) as stored:
            for group in self._STATE_TUPLES:
                current = getattr(self, group)
                setattr(self, group, type(current)(**{name: stored[f"{group}.{name}"] for name in current._fields}))
        for name in self._STATE_SCALARS:
            setattr(self, name, scalars[name])
        self.controls = Loads(**scalars["controls"])
        self.effects = EffectSet(**scalars["effects"])
        self.params = engine_state.Params(**scalars["params"])

    # -- time loop -----------------------------------------------------------------------------------
    def _book_pair_friction(self) -> None:
        """Book the pairs' slip since the list was built to their bodies' ``friction_dissipation``."""
        pairs = self.pairs
        add_pair_friction(pairs.owner, pairs.other, pairs.friction_dissipation, self.bodies.friction_dissipation)
        pairs.friction_dissipation[:] = 0.0

    def friction_dissipation_per_body(self) -> np.ndarray:
        """Energy dissipated by friction at each particle since the start (N,) J: its wall contacts' slip and half
        of each of its pairs' (the pairs' since the last list build included)."""
        per_body = self.bodies.friction_dissipation.copy()
        pairs = self.pairs
        add_pair_friction(pairs.owner, pairs.other, pairs.friction_dissipation, per_body)
        return per_body

    def _rebuild(self) -> None:
        b = self.bodies
        self._book_pair_friction()  # the new list starts with none
        if self.effects.granular_contact:
            self.pairs = build_pairs(
                b, self.materials, self.links.partners, self.params.skin, self.effects.hertz_mindlin, self.pairs
            )
        w = self.walls
        m = self.materials
        particle, start, wall, normal_coefficient, shear_coefficient, tan_friction = wall_candidates(
            b.position, b.radius, b.kind, b.material, m.young_modulus, m.poisson_ratio, m.tan_friction, w.point,
            w.normal, w.young_modulus, w.poisson_ratio, w.tan_friction, w.cylinder, self.params.skin,
            self.effects.hertz_mindlin,
        )
        self.walls = w._replace(
            candidate_particle=particle, candidate_start=start, candidate_wall=wall,
            candidate_normal_coefficient=normal_coefficient, candidate_shear_coefficient=shear_coefficient,
            candidate_tan_friction=tan_friction, reference_point=w.point.copy(),
        )
        b.reference_position[:] = b.position
        self.neighbour_builds += 1
        self._needs_rebuild = False

    def _chunk_count(self) -> int:
        """Chunks the interaction kernels cut their work into: one per thread when they run in parallel."""
        return self.threads if self.parallel else 1

    def _interaction_sums(self) -> np.ndarray:
        """The pair, link and wall kernels' per-chunk sums, (chunks, N, 6).
        They are zero between steps (the body kernel clears what it adds), so a new shape starts from zeros."""
        shape = (self._chunk_count(), self.bodies.radius.shape[0], SUM_SLOTS)
        if self.interaction_sums.shape != shape:
            self.interaction_sums = np.zeros(shape)
        return self.interaction_sums

    def _chunked_pairs(self) -> engine_state.Pairs:
        """The pair list with chunk bounds balanced by cost for this run's chunk count: computed once per list
        (a list is built, or set from elsewhere, with one chunk), kept while the list holds."""
        pairs = self.pairs
        n_chunks = self._chunk_count()
        bounds = pairs.chunk_start
        if bounds.shape[0] != n_chunks + 1 or bounds[-1] != pairs.other.shape[0]:
            self.pairs = pairs = pairs._replace(chunk_start=balanced_chunks(pairs.penetration, n_chunks))
        return pairs

    def advance(self, n_steps: int) -> None:
        """Advance ``n_steps`` time steps under the current controls; raises SimulationUnstable on the guard."""
        advance = build_advance(self.effects, self.parallel)
        # per call: another Simulation of this process may have set its own. A serial simulation runs the neighbour
        # build's parallel passes on one thread: woken for every build (every few dozen steps in the small scenes), the
        # second OpenMP thread then spins on after it, and two such runs started side by side on two cores took 52 s
        # against 13.5 s with numerics.threads=1 (the reduced quick study, 2 cycles).
        numba.set_num_threads(self.threads if self.parallel else 1)
        kinetic_at_start = self.kinetic_energy()
        done = 0
        while done < n_steps:
            if self._needs_rebuild:
                self._check_finite()  # a cell grid cannot be built over NaN/inf positions
                self._rebuild()
            c = self.controls
            controls = engine_state.Controls(self.time, **vars(c))
            first_step = self._initial_elastic_pending
            steps, status, max_overlap, self.shear_kinematics_work = advance(
                self.bodies, self._chunked_pairs(), self._interaction_sums(), self.links, self.centres, self.walls,
                self.params, controls, 1 if first_step else n_steps - done, self.max_overlap_ratio,
                self.shear_kinematics_work,
            )
            if first_step:
                # the energy of the overlaps the scene starts with belongs to the initial stored energy
                self._energy_offset -= self.elastic_energy()
                self._initial_elastic_pending = False
            done += steps
            self.steps += steps
            self.particle_steps += steps * self.bodies.radius.shape[0]
            self.time += steps * self.params.time_step
            c.pressure = ramp_pressure(c.pressure, c.pressure_rate, c.pressure_target, steps, self.params.time_step)
            if status == REBUILD_NEIGHBOURS:
                self._needs_rebuild = True
            elif status == OVERLAP_GUARD:
                raise SimulationUnstable(
                    f"overlap {max_overlap:.3g} of a particle radius exceeded the guard "
                    f"{self.max_overlap_ratio:.3g} at t = {self.time:.6g} s (step {self.steps}). Likely causes: a time "
                    "step too close to the stability limit, a load (pressure, drive) applied too fast for the "
                    "contact stiffness, or too soft granules. Fix: lower numerics.time_step_safety, lengthen "
                    "loading.ramp_time, or raise the mass scaling."
                )
            elif status != FINISHED:
                raise RuntimeError(f"unknown engine status {status}")
        self._check_finite()
        self._check_energy(kinetic_at_start)

    def _check_finite(self) -> None:
        b = self.bodies
        if not (np.isfinite(b.position).all() and np.isfinite(b.velocity).all()):
            raise SimulationUnstable(
                f"non-finite positions or velocities at t = {self.time:.6g} s (step {self.steps}): the integration "
                "diverged. Likely cause: a time step above the stability limit (numerics.time_step or "
                "force_time_step). Fix: lower numerics.time_step_safety or raise numerics.mass_scaling."
            )

    def _check_energy(self, kinetic_at_start: float) -> None:
        """Kinetic-energy blow-up: far more kinetic energy than the call started with plus all work ever put in
        (and what was stored at t = 0). The call's starting energy covers velocities set from outside."""
        ledger = self.ledger()
        budget = (
            abs(ledger.gravity_work)
            + abs(ledger.pressure_work)
            + abs(ledger.drive_work)
            + abs(self._energy_offset)
            + kinetic_at_start
        )
        if ledger.kinetic_energy > KINETIC_BLOWUP_FACTOR * budget + 1e-30:
            raise SimulationUnstable(
                f"kinetic energy {ledger.kinetic_energy:.3g} J exceeds {KINETIC_BLOWUP_FACTOR:g} times all the work "
                f"put in ({budget:.3g} J) at t = {self.time:.6g} s (step {self.steps}): energy is being created, "
                "the integration is unstable. Likely cause: a time step above the stability limit. Fix: lower "
                "numerics.time_step_safety or raise numerics.mass_scaling."
            )

    # -- measurements --------------------------------------------------------------------------------
    def free_mask(self) -> np.ndarray:
        return self.bodies.motion == Motion.FREE

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy of the free bodies (J).

        Summed with einsum, not ``np.dot``: a dot product over more than 10 000 elements wakes OpenBLAS's own
        threads, which then spin for about 0.1 s on the cores the engine's threads run on (two-thread windows of the
        Table-1 drive ran at about half the rate they reach without), and their split of the sum depends on the
        machine's core count."""
        b = self.bodies
        free = self.free_mask()
        translational = np.einsum("i,ij,ij->", b.mass[free], b.velocity[free], b.velocity[free])
        rotational = np.einsum("i,ij,ij->", b.inertia[free], b.angular_velocity[free], b.angular_velocity[free])
        return float(0.5 * translational + 0.5 * rotational)

    def link_elastic_energy(self) -> float:
        """Energy stored in the foil links (J), as evaluated in the last step."""
        return float(self.links.elastic_energy.sum()) if self.effects.foil_links else 0.0

    def elastic_energy(self) -> float:
        """Energy stored in contacts, wall contacts and links (J), as evaluated in the last step."""
        total = float(self.pairs.elastic_energy.sum()) if self.effects.granular_contact else 0.0
        return total + float(self.walls.elastic_energy.sum()) + self.link_elastic_energy()

    def _stored_energy(self) -> float:
        return self.kinetic_energy() + self.elastic_energy()

    def ledger(self) -> Ledger:
        b = self.bodies
        gone = self._removed
        gravity = float(b.gravity_work.sum()) + gone["gravity_work"]
        pressure = float(b.pressure_work.sum()) + gone["pressure_work"]
        drive = float(b.drive_work.sum()) + gone["drive_work"]
        booked = float(b.friction_dissipation.sum())
        friction = booked + float(self.pairs.friction_dissipation.sum()) + gone["friction_dissipation"]
        damping = float(b.damping_dissipation.sum()) + gone["damping_dissipation"]
        kinematics = self.shear_kinematics_work
        kinetic = self.kinetic_energy()
        elastic = self.elastic_energy()
        works = gravity + pressure + drive + kinematics
        residual = works - (kinetic + elastic + self._energy_offset) - friction - damping
        return Ledger(
            kinetic_energy=kinetic, elastic_energy=elastic, link_elastic_energy=self.link_elastic_energy(),
            friction_dissipation=friction, damping_dissipation=damping,
            gravity_work=gravity, pressure_work=pressure, drive_work=drive, shear_kinematics_work=kinematics,
            energy_residual=residual,
        )

    def remove_particles(self, remove: np.ndarray) -> int:
        """Delete the particles where ``remove`` (N,) is True (granules left above the membrane after filling).

        The removed particles' accumulated works and dissipations stay in the ledger, and the stored energy
        they carried away is booked so that the energy residual stays continuous. Returns how many went.
        """
        remove = np.asarray(remove, dtype=bool)
        if not remove.any():
            return 0
        if self.scene.lattice is not None and remove[: self.scene.n_foil].any():
            raise ValueError("only granules can be removed; the foil lattice indices must stay valid")
        with self._booking_the_stored_energy_change():
            self._book_pair_friction()
            keep = ~remove
            b = self.bodies
            for name in ACCUMULATED_NAMES:
                self._removed[name] += float(getattr(b, name)[remove].sum())
            self.bodies = engine_state.Bodies(*(np.ascontiguousarray(field[keep]) for field in b))
            w = self.walls
            self.walls = w._replace(
                **{
                    name: np.ascontiguousarray(getattr(w, name)[keep])
                    for name in ("shear_force", "contact_normal", "force_on_particle", "penetration", "elastic_energy")
                }
            )
            n = int(keep.sum())
            self.links = self.links._replace(partners=np.ascontiguousarray(self.links.partners[keep]))
            self.pairs = empty_pairs(n)
            self._needs_rebuild = True
        return int(remove.sum())

    def contact_count(self) -> int:
        n = int(np.count_nonzero(self.pairs.penetration > 0.0)) if self.effects.granular_contact else 0
        return n + int(np.count_nonzero(self.walls.penetration > 0.0))

    def max_overlap_ratio_now(self) -> float:
        ratio = 0.0
        if self.effects.granular_contact and self.pairs.other.shape[0]:
            r = self.bodies.radius
            smaller = np.minimum(r[self.pairs.owner], r[self.pairs.other])
            ratio = float(np.max(self.pairs.penetration / smaller, initial=0.0))
        wall = self.walls.penetration / self.bodies.radius[:, None]
        return max(ratio, float(np.max(wall, initial=0.0)))

    def drive_reaction(self) -> float:
        """Force the drive applies to hold the driven bodies and plates on their path, along +z (N)."""
        b = self.bodies
        driven = b.motion == Motion.DRIVEN
        on_driven_particles = float(b.force[driven, 2].sum())
        driven_walls = np.flatnonzero((self.walls.motion == Motion.DRIVEN) & (self.walls.active == 1))
        on_plates = -float(self.walls.force_on_particle[:, driven_walls, 2].sum())
        return -(on_driven_particles + on_plates)

    def fixed_reaction(self) -> float:
        """Force the damper exerts on its fixed side along +z (N): on the fixed bodies, the active fixed plates and
        the cylinder. In quasi-static equilibrium it equals :meth:`drive_reaction` but for the weight."""
        b = self.bodies
        on_fixed_particles = float(b.force[b.motion == Motion.FIXED, 2].sum())
        w = self.walls
        fixed_walls = np.flatnonzero((w.motion == Motion.FIXED) & (w.active == 1))
        on_walls = -float(w.force_on_particle[:, fixed_walls, 2].sum()) - float(w.force_on_particle[:, -1, 2].sum())
        return on_fixed_particles + on_walls

    def unbalanced_force(self) -> float:
        """Mean resultant force on the free bodies (interactions, pressure and physical weight) over the mean
        interaction force (touching pairs, links, wall contacts), as of the last step; Yade's unbalancedForce.
        0 with neither; inf with a resultant and no interaction."""
        b = self.bodies
        free = self.free_mask()
        resultant = b.force[free].copy()
        if self.effects.gravity:
            resultant[:, 2] += self.controls.gravity_z * b.physical_mass[free]
        mean_resultant = float(np.linalg.norm(resultant, axis=1).mean()) if free.any() else 0.0
        magnitudes = [np.linalg.norm(self.walls.force_on_particle[self.walls.penetration > 0.0], axis=1)]
        if self.effects.granular_contact and self.pairs.other.shape[0]:
            magnitudes.append(np.linalg.norm(self.pair_force_on_owner()[self.pairs.penetration > 0.0], axis=1))
        if self.effects.foil_links:
            magnitudes.append(np.linalg.norm(self.links.force_on_first, axis=1))
        magnitudes = np.concatenate(magnitudes)
        if magnitudes.size == 0 or not magnitudes.any():
            return 0.0 if mean_resultant == 0.0 else math.inf
        return mean_resultant / float(magnitudes.mean())

    def pair_force_on_owner(self) -> np.ndarray:
        """Force on the owner i of each list pair as of the last step, (P, 3) N: -(F_n n + F_s) from the stored
        overlap, normal and shear force (what the pair kernel added to the bodies); zero where not touching."""
        pairs = self.pairs
        overlap = np.maximum(pairs.penetration, 0.0)
        exponent = 1.5 if self.effects.hertz_mindlin else 1.0
        normal_force = pairs.normal_coefficient * overlap**exponent
        force = -(normal_force[:, None] * pairs.normal + pairs.shear_force)
        force[pairs.penetration <= 0.0] = 0.0
        return force

    def granule_indices(self) -> np.ndarray:
        return np.flatnonzero(self.bodies.kind == ParticleKind.GRANULE)

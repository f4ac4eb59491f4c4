"""The Yade side of vppsim's 'yade' backend: the engine port of the protocol driver, inside Yade.

Executed by ``yade -n -x`` (Yade's own Python, not vppsim's environment: this file imports only numpy and
Yade). The work directory in ``$VPPSIM_YADE_WORKDIR`` holds the inputs written by
:mod:`vppsim.engine.yade.backend`:

* ``scene.npz``: the Scene's arrays (SI units, particle order of the Scene; Yade body id = Scene index);
* ``run.json``: protocol, time step, link law, effects, mode (``run`` or ``bench``), restart directory;
* ``driver.py``: vppsim's protocol driver (:mod:`vppsim.engine.driver`), shipped as it is and imported here
  under its own name, plus the module files of any registered stages that are not built in.

and receives the outputs: ``outputs.npz`` (the driver's histories, and ``summary``: a JSON string of attributes,
stage records, completion), or ``bench.json`` in bench mode. The stages, sampling, stop criteria, checkpoints
and restart files are the driver's; this file is the engine side only (:class:`YadePort`).

The physics reproduces vppsim's Numba engine on Yade's own engines:

* granules and foil spheres: ``FrictMat`` spheres with masses and inertias set explicitly: the Scene's
  (physical) masses × the stage's factor of the sphere's class (``YadePort.set_numerics``, at the start of every
  stage, with Newton's damping λ and O.dt of the stage);
* the weight: the physical mass × g in every stage, whatever the mass scaling, as a permanent force on each
  free sphere (Newton's own gravity, which would act on the scaled masses, stays 0); its work is
  Σ m_phys g Δz;
  contacts by ``Ig2_Sphere_Sphere_ScGeom6D`` + ``Ip2_FrictMat_FrictMat_FrictPhys`` +
  ``Law2_ScGeom_FrictPhys_CundallStrack`` (Yade's linear Cundall-Strack law);
* foil links: a ``CohFrictPhys`` put on each linked pair (``Law2_ScGeom6D_CohFrictPhys_CohesionMoment``) with
  k_n, k_s of the link law, unbreakable (infinite adhesion), rest length through ``unp``; the α of Eq 6 by
  switching k_n every step for the links that change between tension and compression; bending springs with
  the incremental moment law (k_r, no twist spring, no rolling plasticity);
* plates: axis-aligned ``utils.wall`` bodies (Yade uses the sphere radius on both sides of a wall contact);
* the one-way fill membrane: frictionless, so its force is a normal spring k_n (z + r - h) on the granules
  that have fully passed below it, applied from Python (Yade has no one-way wall);
* the fill tube (the scene's ``fill_tube``, filling a foil envelope only): a rigid vertical cylinder about the
  z axis that touches granules only, applied from Python like the membrane (Yade has no inward-facing
  cylinder wall). Its law is the Numba engine's cylinder contact term for term: Yade's linear law with the
  sphere radius on both sides, normal radially outward, gap = radius - r_xy, the incremental shear force
  carried with the contact frame (ScGeom::rotate), the ratcheting factor 2R/(2R - u_n) on the translational
  relative velocity, and the Coulomb cap at the smaller friction of granule and tube;
* pressure (Eqs 3-5): F_j = -p A_j on the centre spheres, recomputed every step from current positions, p on
  the driver's ramp (``driver.ramp_pressure``);
* drive: driven spheres and the top plate get the velocity that lands them on the drive's path
  (``driver.drive_position``: A r(t) sin(ω t), the amplitude ramped in) exactly each step, t from the
  simulated time (the step changes between stages, so not from the iteration count).

Engine order of one step (the Numba engine's order, so both see the same state):
ForceResetter, collider, ``before_interactions`` (positions, plate velocity, Eq 6 stiffness switch),
InteractionLoop, ``after_interactions`` (pressure, membrane, fill tube, drive reaction and works), the driven
spheres' velocity, NewtonIntegrator (leapfrog with Cundall local damping of the whole force, weight included).

Partial results: when the driver asks for one (stage ends, and every ``driver.PARTIAL_INTERVAL`` s of wall
time), the script writes the histories so far and their summary as one file (``partial_outputs.npz``, by an
atomic rename, so the backend never reads half a file) and prints ``VPPSIM_CHECKPOINT``; the backend hands them
to the store. If the script has written a newer one by the time the backend reads it, the backend gets the
newer one, which is as valid.
"""

import dataclasses
import importlib.util
import json
import math
import os
import pickle
import sys
import time
import types

import numpy as np
from yade import (
    O,
    Bo1_Facet_Aabb,
    Bo1_Sphere_Aabb,
    Bo1_Wall_Aabb,
    CohFrictPhys,
    ForceResetter,
    FrictMat,
    Ig2_Facet_Sphere_ScGeom,
    Ig2_Sphere_Sphere_ScGeom6D,
    Ig2_Wall_Sphere_ScGeom,
    InsertionSortCollider,
    InteractionLoop,
    Ip2_FrictMat_FrictMat_FrictPhys,
    Law2_ScGeom6D_CohFrictPhys_CohesionMoment,
    Law2_ScGeom_FrictPhys_CundallStrack,
    NewtonIntegrator,
    PyRunner,
    TranslationEngine,
    Vector3,
    geom,
    utils,
)
from yade.config import version

# Particle kinds, motions and wall roles: the integer codes of vppsim.scene.scene.
GRANULE, FOIL, FOIL_CENTRE = 0, 1, 2
FREE, FIXED, DRIVEN = 0, 1, 2
BOTTOM_PLATE, TOP_PLATE, FILL_MEMBRANE = 0, 1, 2
#: Collision masks: spheres that share KINEMATIC_MASK (fixed or driven ones) are not paired by the collider.
FREE_MASK, KINEMATIC_MASK = 0b01, 0b10
#: Bond adhesion large enough that a link never yields in tension or shear (the links are unbreakable).
UNBREAKABLE = 1.0e300
CHECKPOINT_LINE = "VPPSIM_CHECKPOINT"


def linear_stiffness(young_a, radius_a, ratio_a, young_b, radius_b, ratio_b):
    """Yade FrictPhys stiffnesses (k_n, k_s) [N/m]; broadcasts over numpy arrays."""
    stiff_a = young_a * radius_a
    stiff_b = young_b * radius_b
    shear_a = ratio_a * stiff_a
    shear_b = ratio_b * stiff_b
    return 2.0 * stiff_a * stiff_b / (stiff_a + stiff_b), 2.0 * shear_a * shear_b / (shear_a + shear_b)


def rotate_shear(shear, old_normal, normal, twist_angle):
    """Yade's ScGeom::rotate on (M, 3) rows: carry the shear forces [N] with the contact frame.

    First the change of normal (old_normal -> normal, both (M, 3) unit rows), then the twist about the old
    normal by ``twist_angle`` (M,) [rad]; the first-order update of the Numba engine's ``rotate_shear``.
    """
    axis = np.cross(old_normal, normal)
    turned = shear - np.cross(shear, axis)
    return turned - np.cross(turned, twist_angle[:, None] * old_normal)


def coulomb_cap(shear, normal_force, tan_friction, shear_stiffness):
    """Cap the (M, 3) shear forces at |F_n| tan φ; returns (capped (M, 3) [N], Yade's plastic dissipation (M,) [J]).

    The dissipation is ((trial - capped)/k_s)·capped, clipped at zero, as in Law2_ScGeom_FrictPhys_CundallStrack.
    """
    limit_sq = (normal_force * tan_friction) ** 2
    size_sq = np.einsum("ij,ij->i", shear, shear)
    sliding = size_sq > limit_sq
    ratio = np.ones_like(size_sq)
    ratio[sliding] = np.sqrt(limit_sq[sliding] / size_sq[sliding])
    capped = shear * ratio[:, None]
    dissipation = np.where(sliding, np.einsum("ij,ij->i", shear - capped, capped) / shear_stiffness, 0.0)
    return capped, np.maximum(dissipation, 0.0)


class YadeScene:
    """Builds the Yade bodies of the Scene and keeps the index maps between Yade ids and array rows."""

    def __init__(self, arrays, config):
        self.config = config
        self.effects = config["effects"]
        self.positions0 = arrays["positions"]
        self.radius = arrays["radii"].astype(float)
        self.physical_mass = arrays["masses"].astype(float)  # kg; the weight is always this x g
        self.mass = self.physical_mass.copy()  # kg, what Newton integrates with: physical x the stage's factor
        self.kind = arrays["kind"].astype(int)
        self.motion = arrays["motion"].astype(int)
        self.material = arrays["material"].astype(int)
        self.young = arrays["material_young_modulus"]
        self.ratio = arrays["material_poisson_ratio"]
        self.friction = arrays["material_friction_angle"]
        self.n_particles = self.radius.shape[0]
        self.n_foil = int(np.count_nonzero(self.kind != GRANULE))
        self.links = arrays["links"].astype(int)
        self.link_rest = arrays["link_rest_length"].astype(float)
        self.centres = arrays["centres"].astype(int)
        self.centre_neighbours = arrays["centre_neighbours"].astype(int)
        self.planes = config["planes"]
        bottoms = [p["point"][2] for p in self.planes if p["kind"] == BOTTOM_PLATE]
        self.bottom = bottoms[0] if bottoms else None
        self.wall_materials = []
        self.wall_ids = {}  # plane index -> Yade body id (while the wall exists)
        self.alive = np.ones(self.n_particles, dtype=bool)
        self.entered = np.zeros(self.n_particles, dtype=bool)
        self._build_spheres(arrays)
        self.refresh_ids()

    # -- construction ----------------------------------------------------------------------------------
    def _build_spheres(self, arrays):
        materials = [
            O.materials.append(
                FrictMat(young=float(e), poisson=float(nu), frictionAngle=float(phi), density=1.0)
            )
            for e, nu, phi in zip(self.young, self.ratio, self.friction)
        ]
        velocities = arrays["velocities"]
        bodies = []
        for i in range(self.n_particles):
            body = utils.sphere(
                tuple(float(c) for c in self.positions0[i]), float(self.radius[i]), material=materials[self.material[i]]
            )
            body.state.mass = float(self.mass[i])
            inertia = 0.4 * float(self.mass[i]) * float(self.radius[i]) ** 2
            body.state.inertia = Vector3(inertia, inertia, inertia)
            if self.motion[i] == FREE:
                body.state.vel = Vector3(*(float(c) for c in velocities[i]))
            else:
                body.state.blockedDOFs = "xyzXYZ"
                # two kinematic spheres get no contact (their motion is prescribed; the Numba engine skips them)
                body.mask = FREE_MASK | KINEMATIC_MASK
            bodies.append(body)
        ids = O.bodies.append(bodies)
        if list(ids) != list(range(self.n_particles)):
            raise RuntimeError("Yade did not give the spheres the ids 0..N-1 of the Scene's particle order")
        self.states = [O.bodies[i].state for i in range(self.n_particles)]
        for plane in self.planes:
            self.wall_materials.append(
                O.materials.append(
                    FrictMat(
                        young=plane["young_modulus"],
                        poisson=plane["poisson_ratio"],
                        frictionAngle=plane["friction_angle"],
                        density=1.0,
                    )
                )
            )

    def build_links(self):
        """One CohFrictPhys per foil link, with the link law's stiffnesses and the link's rest length.

        Needs the engines in place: ``utils.createInteraction`` runs the InteractionLoop's geometry functor.
        """
        if not (self.effects["foil_links"] and self.links.shape[0]):
            return
        law = self.config["link_law"]
        radius = self.radius
        for (a, b), rest in zip(self.links, self.link_rest):
            interaction = utils.createInteraction(int(a), int(b))
            interaction.phys = CohFrictPhys(
                kn=law["normal_stiffness"],
                ks=law["shear_stiffness"],
                kr=law["bending_stiffness"],
                ktw=0.0,
                momentRotationLaw=law["bending_stiffness"] > 0.0,
                cohesionBroken=False,
                fragile=False,
                normalAdhesion=UNBREAKABLE,
                shearAdhesion=UNBREAKABLE,
                # Fn = kn (u_n - unp) with u_n = r_a + r_b - d: zero force at the link's rest length
                unp=float(radius[a] + radius[b] - rest),
                maxRollPl=-1.0,
                maxTwistPl=-1.0,
                tangensOfFrictionAngle=0.0,
            )

    def add_wall(self, index):
        """Create the Yade wall of plane ``index`` (an axis-aligned plate); returns its body id."""
        plane = self.planes[index]
        axis = plane["axis"]
        body = utils.wall(plane["point"][axis], axis=axis, sense=plane["sense"], material=self.wall_materials[index])
        body_id = O.bodies.append(body)
        self.wall_ids[index] = body_id
        self.refresh_ids()
        return body_id

    def add_cylinder_facets(self, segments):
        """Benchmark only: the rigid cylinder as a ring of facets (Yade has no inward-facing cylinder wall)."""
        cylinder = self.config["cylinder"]
        material = O.materials.append(
            FrictMat(
                young=cylinder["young_modulus"],
                poisson=cylinder["poisson_ratio"],
                frictionAngle=cylinder["friction_angle"],
                density=1.0,
            )
        )
        top = float(self.positions0[:, 2].max() + 2.0 * self.radius.max())
        facets = geom.facetCylinder(
            (0.0, 0.0, 0.5 * top), cylinder["radius"], top, segmentsNumber=segments, wallMask=4, material=material
        )
        O.bodies.append(facets)
        self.refresh_ids()

    def remove_granules(self, remove):
        """Erase the granules where ``remove`` (N,) is True; returns how many went."""
        for i in np.flatnonzero(remove & self.alive):
            O.bodies.erase(int(i))
        count = int(np.count_nonzero(remove & self.alive))
        self.alive &= ~remove
        self.refresh_ids()
        return count

    def refresh_ids(self):
        """Rows of the bulk position read (``utils.coordsAndDisplacements`` lists bodies in id order)."""
        self.body_ids = np.array([body.id for body in O.bodies], dtype=int)
        self.row_of_id = np.full(self.body_ids.max() + 1, -1, dtype=int)
        self.row_of_id[self.body_ids] = np.arange(self.body_ids.shape[0])
        self.granule_ids = np.flatnonzero(self.alive & (self.kind == GRANULE))
        self.free_ids = np.flatnonzero(self.alive & (self.motion == FREE))

    # -- bulk reads ------------------------------------------------------------------------------------
    def positions(self):
        """(N, 3) positions of all particles [m] (rows of erased granules hold NaN)."""
        rows = np.column_stack([utils.coordsAndDisplacements(axis)[0] for axis in range(3)])
        out = np.full((self.n_particles, 3), np.nan)
        alive = np.flatnonzero(self.alive)
        out[alive] = rows[self.row_of_id[alive]]
        return out

    def velocities(self, ids):
        """(len(ids), 3) velocities and angular velocities of the given particles."""
        velocity = np.empty((len(ids), 3))
        spin = np.empty((len(ids), 3))
        for row, i in enumerate(ids):
            state = self.states[i]
            v = state.vel
            w = state.angVel
            velocity[row] = (v[0], v[1], v[2])
            spin[row] = (w[0], w[1], w[2])
        return velocity, spin


class StepHooks:
    """The Python parts of every step: loads Yade cannot apply itself, and the works they do."""

    def __init__(self, scene, config):
        self.scene = scene
        self.config = config
        self.dt = config["time_step"]
        effects = config["effects"]
        law = config["link_law"]
        self.pressure_on = effects["pressure"] and scene.centres.shape[0] > 0
        self.alpha = law["compression_factor"] if effects["foil_links"] else 1.0
        self.switch_links = self.alpha != 1.0 and scene.links.shape[0] > 0
        self.link_normal_stiffness = law["normal_stiffness"]
        self.link_compressed = np.zeros(scene.links.shape[0], dtype=bool)
        driven = np.flatnonzero(scene.motion == DRIVEN)
        self.driven_ids = [int(i) for i in driven]
        self.fixed_ids = [int(i) for i in np.flatnonzero(scene.motion == FIXED)]
        self.driven_centre = np.isin(scene.centres, driven)
        # loads of the current stage
        self.pressure = 0.0
        self.pressure_target = 0.0
        self.pressure_rate = 0.0
        self.pressure_origin_iter = 0
        self.pressure_start = 0.0
        self.drive_amplitude = 0.0
        self.drive_omega = 0.0
        self.drive_ramp_time = 0.0
        self.drive_time_origin = None  # s; None while the drive is off
        self.drive_velocity = 0.0
        # the time [s] and iteration at the start of the current advance: a step's time is advance_time +
        # (O.iter - advance_iter) dt, as the Numba loop's t = controls.time + step dt (dt changes between stages)
        self.advance_time = 0.0
        self.advance_iter = 0
        self.membrane_height = None
        self.membrane_stiffness = None
        self.membrane_elastic = 0.0
        self.membrane_contacts = 0
        self.membrane_max_overlap = 0.0
        self.membrane_force_sizes = np.zeros(0)  # |F| of each membrane contact of the last step [N]
        # the fill tube (None when off) and its contact state per particle row
        self.tube = None
        self.tube_shear = np.zeros((scene.n_particles, 3))  # incremental shear force on the tube side [N]
        self.tube_normal = np.zeros((scene.n_particles, 3))  # contact normal of the last step (unit)
        self.tube_elastic = 0.0
        self.tube_contacts = 0
        self.tube_max_overlap = 0.0
        self.tube_force_sizes = np.zeros(0)  # |F| of each tube contact of the last step [N]
        self.tube_dissipation = 0.0  # cumulative friction dissipation at the tube [J]
        # cumulative works (J)
        self.pressure_work = 0.0
        self.drive_work = 0.0
        self._positions = None
        self._centre_force = np.zeros((scene.centres.shape[0], 3))
        self._centre_previous = None

    # -- stage controls --------------------------------------------------------------------------------
    def set_pressure_ramp(self, start, target, rate):
        self.pressure_start = start
        self.pressure_target = target
        self.pressure_rate = rate
        self.pressure_origin_iter = O.iter

    def restart_pressure_work(self):
        """Pressure switched on: its work is counted from the positions of the next step on."""
        self._centre_previous = None
        self._centre_force[:] = 0.0

    def start_membrane(self, height):
        """One-way membrane at ``height`` [m] (frictionless plane, normal -z, acting on entered granules)."""
        index = next(k for k, plane in enumerate(self.config["planes"]) if plane["kind"] == FILL_MEMBRANE)
        plane = self.config["planes"][index]
        scene = self.scene
        e = scene.young[scene.material]
        nu = scene.ratio[scene.material]
        # walls use the sphere radius on both sides (Yade's convention, the Numba engine's too)
        self.membrane_stiffness, _ = linear_stiffness(
            e, scene.radius, nu, plane["young_modulus"], scene.radius, plane["poisson_ratio"]
        )
        self.membrane_height = height

    def start_tube(self, tube):
        """The fill tube of ``tube`` (run.json's ``fill_tube``: radius [m], Young modulus [Pa], Poisson ratio,
        friction tangent) on the granules, with the Numba engine's cylinder contact law."""
        scene = self.scene
        friction = self.config["effects"]["friction"]
        self.tube = tube
        self.tube_stiffness, self.tube_shear_stiffness = linear_stiffness(
            scene.young[scene.material], scene.radius, scene.ratio[scene.material],
            tube["young_modulus"], scene.radius, tube["poisson_ratio"],
        )
        self.tube_tan = np.minimum(np.tan(scene.friction[scene.material]), tube["tan_friction"]) if friction else None
        self.tube_shear[:] = 0.0
        self.tube_normal[:] = 0.0

    def stop_tube(self):
        """Take the tube away (after filling), with its contact histories and stored energy."""
        self.tube = None
        self.tube_shear[:] = 0.0
        self.tube_normal[:] = 0.0
        self.tube_elastic = 0.0
        self.tube_contacts = 0
        self.tube_max_overlap = 0.0
        self.tube_force_sizes = np.zeros(0)

    def stop_membrane(self):
        self.membrane_height = None
        self.membrane_elastic = 0.0
        self.membrane_contacts = 0
        self.membrane_max_overlap = 0.0
        self.membrane_force_sizes = np.zeros(0)

    def start_drive(self, amplitude, omega, time_origin, ramp_time):
        """The drive x = driver.drive_position(t - time_origin, amplitude, omega, ramp_time) from now on."""
        self.drive_amplitude = amplitude
        self.drive_omega = omega
        self.drive_time_origin = time_origin
        self.drive_ramp_time = ramp_time

    def step_time(self):
        """Simulated time at the start of the step about to run [s]."""
        return self.advance_time + (O.iter - self.advance_iter) * self.dt

    def current_pressure(self):
        """Pressure of the current step [Pa]: the driver's ramp from the start of the current advance."""
        return driver.ramp_pressure(self.pressure_start, self.pressure_rate, self.pressure_target,
                                    O.iter - self.pressure_origin_iter, self.dt)

    # -- the step --------------------------------------------------------------------------------------
    def needs_positions(self):
        return self.pressure_on or self.switch_links or self.membrane_height is not None or self.tube is not None

    def before_interactions(self):
        """Read positions, set the plate's velocity for this step, switch compressed links to α k_n (Eq 6)."""
        self._positions = self.scene.positions() if self.needs_positions() else None
        if self.drive_time_origin is not None:
            # the phase from the time, not the iteration count: the step changes between stages
            phase = self.step_time() - self.drive_time_origin
            amplitude, omega, ramp, dt = self.drive_amplitude, self.drive_omega, self.drive_ramp_time, self.dt
            # the exact increment of the drive's path over this step, so it is followed without drift
            self.drive_velocity = (
                driver.drive_position(phase + dt, amplitude, omega, ramp)
                - driver.drive_position(phase, amplitude, omega, ramp)
            ) / dt
        else:
            self.drive_velocity = 0.0
        plate.velocity = self.drive_velocity
        particle_drive.velocity = self.drive_velocity
        if self.switch_links:
            self._switch_link_stiffness()

    def _switch_link_stiffness(self):
        scene = self.scene
        ends = self._positions[scene.links]
        length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
        compressed = scene.link_rest - length > 0.0
        for q in np.flatnonzero(compressed != self.link_compressed):
            a, b = scene.links[q]
            stiffness = self.link_normal_stiffness * (self.alpha if compressed[q] else 1.0)
            O.interactions[int(a), int(b)].phys.kn = stiffness
        self.link_compressed = compressed

    def after_interactions(self):
        """Pressure forces, membrane forces, and the drive's reaction and work for this step."""
        positions = self._positions
        if self.pressure_on:
            self._apply_pressure(positions)
        if self.membrane_height is not None:
            self._apply_membrane(positions)
        if self.tube is not None:
            self._apply_tube(positions)
        if self.drive_time_origin is not None:
            self.drive_work += drive_reaction() * self.drive_velocity * self.dt

    def _apply_pressure(self, positions):
        scene = self.scene
        centres = positions[scene.centres]
        if self._centre_previous is not None:
            # work of last step's pressure force over the displacement it produced
            self.pressure_work += float(np.sum(self._centre_force * (centres - self._centre_previous)))
        self._centre_previous = centres
        self.pressure = self.current_pressure()
        areas = driver.tributary_area_vectors(positions, scene.centres, scene.centre_neighbours)
        self._centre_force = -self.pressure * areas  # Eq 5, oriented so an underpressure pushes inward
        if self.pressure != 0.0:
            for particle, force in zip(scene.centres, self._centre_force):
                O.forces.addF(int(particle), Vector3(force[0], force[1], force[2]))

    def _apply_membrane(self, positions):
        scene = self.scene
        granules = scene.granule_ids
        top = positions[granules, 2] + scene.radius[granules]
        newly = (~scene.entered[granules]) & (top <= self.membrane_height)
        scene.entered[granules[newly]] = True
        overlap = np.where(scene.entered[granules], top - self.membrane_height, 0.0)
        touching = np.flatnonzero(overlap > 0.0)
        stiffness = self.membrane_stiffness[granules]
        self.membrane_elastic = float(np.sum(0.5 * stiffness[touching] * overlap[touching] ** 2))
        self.membrane_contacts = int(touching.shape[0])
        self.membrane_force_sizes = stiffness[touching] * overlap[touching]
        self.membrane_max_overlap = float(
            np.max(overlap[touching] / scene.radius[granules[touching]], initial=0.0)
        )
        for row in touching:
            O.forces.addF(int(granules[row]), Vector3(0.0, 0.0, -float(stiffness[row] * overlap[row])))


    def _apply_tube(self, positions):
        """Forces and torques of the fill tube on the granules touching it (see the module docstring)."""
        scene = self.scene
        granules = scene.granule_ids
        xy = positions[granules, :2]
        radial = np.hypot(xy[:, 0], xy[:, 1])
        overlap = scene.radius[granules] - (self.tube["radius"] - radial)
        touching = overlap > 0.0
        # a contact that opened loses its shear history, as the Numba engine's slots are zeroed
        released = granules[~touching]
        self.tube_shear[released] = 0.0
        self.tube_normal[released] = 0.0
        ids = granules[touching]
        self.tube_contacts = int(ids.shape[0])
        if ids.shape[0] == 0:
            self.tube_elastic = 0.0
            self.tube_max_overlap = 0.0
            self.tube_force_sizes = np.zeros(0)
            return
        u_n = overlap[touching]
        r_xy = radial[touching]
        radius = scene.radius[ids]
        normal = np.zeros((ids.shape[0], 3))
        normal[:, 0] = np.where(r_xy > 0.0, xy[touching, 0] / np.where(r_xy > 0.0, r_xy, 1.0), 1.0)
        normal[:, 1] = np.where(r_xy > 0.0, xy[touching, 1] / np.where(r_xy > 0.0, r_xy, 1.0), 0.0)
        stiffness = self.tube_stiffness[ids]
        normal_force = stiffness * u_n
        energy = 0.5 * stiffness * u_n**2
        shear = np.zeros((ids.shape[0], 3))
        if self.tube_tan is not None:
            velocity, spin = scene.velocities(ids)
            shear_stiffness = self.tube_shear_stiffness[ids]
            old_normal = self.tube_normal[ids]
            twist = 0.5 * self.dt * np.einsum("ij,ij->i", old_normal, spin)
            shear = rotate_shear(self.tube_shear[ids], old_normal, normal, twist)
            # Yade's Ig2_Wall_Sphere_ScGeom avoids ratcheting: translation x 2R/(2R - u_n); the tube stands still
            alpha = 2.0 * radius / (2.0 * radius - u_n)
            relative = -alpha[:, None] * velocity - radius[:, None] * np.cross(spin, normal)
            along_normal = np.einsum("ij,ij->i", relative, normal)
            shear -= shear_stiffness[:, None] * (relative - along_normal[:, None] * normal) * self.dt
            shear, slip = coulomb_cap(shear, normal_force, self.tube_tan[ids], shear_stiffness)
            self.tube_dissipation += float(np.sum(slip))
            energy = energy + 0.5 * np.einsum("ij,ij->i", shear, shear) / shear_stiffness
        self.tube_shear[ids] = shear
        self.tube_normal[ids] = normal
        self.tube_elastic = float(np.sum(energy))
        self.tube_max_overlap = float(np.max(u_n / radius))
        force = -(normal_force[:, None] * normal + shear)  # on the granule
        self.tube_force_sizes = np.linalg.norm(force, axis=1)
        torque = (radius - 0.5 * u_n)[:, None] * np.cross(normal, force)
        for row, particle in enumerate(ids):
            O.forces.addF(int(particle), Vector3(*(float(c) for c in force[row])))
            O.forces.addT(int(particle), Vector3(*(float(c) for c in torque[row])))


def drive_reaction():
    """Force the drive applies along +z to hold the driven spheres and the top plate on their path [N]."""
    total = 0.0
    for body_id in hooks.driven_ids:
        total += O.forces.f(body_id, sync=True)[2]
    for body_id in plate.ids:
        total += O.forces.f(body_id, sync=True)[2]
    return -total


def fixed_reaction():
    """Force the damper exerts along +z on its fixed side, the fixed spheres and the fixed plates [N]."""
    total = 0.0
    for body_id in hooks.fixed_ids:
        total += O.forces.f(body_id, sync=True)[2]
    for index, body_id in yade_scene.wall_ids.items():
        if config["planes"][index]["motion"] == FIXED:
            total += O.forces.f(body_id, sync=True)[2]
    return total


def energy_term(name):
    """Yade's O.energy[name] (J), 0 when no engine has booked that term yet."""
    return float(O.energy[name]) if name in O.energy.keys() else 0.0


class YadePort:
    """The protocol driver's engine port on Yade (see vppsim.engine.driver.EnginePort).

    Mapping of the ledger (vppsim name <- Yade): kinetic_energy <- computed here over the free spheres
    (translation + rotation, half-step velocities, like the Numba engine); elastic_energy <- O.energy
    'elastPotential' (contacts and walls) + the bond law's normal, shear (and bending) energies + the
    membrane's springs + the fill tube's contacts; friction_dissipation <- 'plastDissip' + the fill tube's
    slip; damping_dissipation <- 'nonviscDamp' (Yade's estimate dt λ Σ|F||v| per component, the weight
    included in F); gravity_work <- computed here, Σ m_phys g Δz over the free spheres (the weight is not Yade's
    gravity, see :meth:`_apply_weight`); pressure_work and drive_work are accumulated by the step hooks (Yade
    does not see these loads as work); link_elastic_energy <- the bond law's energies (part of elastic_energy).

    Numerics per stage (:meth:`set_numerics`): masses and inertias = physical × the class's factor, Newton's
    damping λ, O.dt. The weight is the physical mass × g whatever the factors: NewtonIntegrator.gravity would
    put g on every (scaled) mass, so Newton's gravity stays 0 and every free sphere carries its weight
    m_phys g as a permanent force (``O.forces.setPermF``), which Newton adds to the interaction forces before
    it damps them: the Numba engine's a = F/m + g m_phys/m, damped as a whole.
    """

    def __init__(self, scene, hooks):
        self.scene = scene
        self.hooks = hooks
        self.scene_effects = config["effects"]
        self._time = 0.0  # s, summed per advance as the Numba engine does (the step changes between stages)
        self._time_step = float(config["time_step"])
        self._damping = 0.0
        self._loads = driver.Loads(gravity_z=float(config["gravity"][2]))
        self.effects = {"gravity": self.scene_effects["gravity"], "fill_membrane": False, "fill_tube": False,
                        "pressure": self.scene_effects["pressure"], "drive": False}
        self.plate_on = False
        self.particle_steps = 0
        self._bond_energy = (-1, 0.0)  # (O.iter, J) of the last bond energy the law summed
        self._law_has_run = True  # False from O.load to the next step
        self._unbalanced_at = (-1, 0.0)  # (O.iter, value) saved with a checkpoint (Yade's forces are not)
        # the weight: g [m/s^2] of the permanent forces now on the free spheres, the gravity work booked at the
        # last change [J] and the heights [m] it is counted from since
        self._weight_g = 0.0
        self._gravity_booked = 0.0
        self._gravity_z0 = np.array(self.scene.positions0[:, 2], dtype=float)
        self.energy_offset = 0.0
        self.energy_offset = -self.stored_energy()
        self._contacts_at = None
        self._apply()

    # -- time and loads --------------------------------------------------------------------------------
    @property
    def time(self):
        return self._time

    @property
    def time_step(self):
        return self._time_step

    @property
    def steps(self):
        return O.iter

    def particle_count(self):
        return int(np.count_nonzero(self.scene.alive))

    def advance(self, steps):
        """``steps`` Yade steps under the current loads, then the runtime guard (as the Numba engine's)."""
        hooks = self.hooks
        loads = self._loads
        hooks.pressure_start, hooks.pressure_origin_iter = loads.pressure, O.iter
        hooks.advance_time, hooks.advance_iter = self._time, O.iter
        # O.step() runs synchronously; O.run(n, True) polls for completion every ~40 ms, too slow for short chunks
        for _ in range(int(steps)):
            O.step()
        self._law_has_run = True
        self._time += int(steps) * self._time_step
        self.particle_steps += int(steps) * self.particle_count()
        loads.pressure = driver.ramp_pressure(loads.pressure, loads.pressure_rate, loads.pressure_target, steps,
                                              self.time_step)
        positions = self.scene.positions()
        if not np.isfinite(positions[self.scene.alive]).all():
            raise driver.RunStopped(
                f"non-finite positions at t = {self.time:.6g} s (step {O.iter}): the integration diverged. Likely "
                "cause: a time step above the stability limit. Fix: lower numerics.time_step_safety."
            )
        _, overlap = self.contacts()
        guard = config["numerics"]["max_overlap_ratio"]
        if overlap > guard:
            raise driver.RunStopped(
                f"overlap {overlap:.3g} of a particle radius exceeded the guard {guard:.3g} at t = {self.time:.6g} s "
                f"(step {O.iter}). Likely causes: a time step too close to the stability limit, a load applied "
                "too fast for the contact stiffness, or too soft granules. Fix: lower numerics.time_step_safety, "
                "lengthen loading.ramp_time, or raise the mass scaling."
            )

    def loads(self):
        return dataclasses.asdict(self._loads)

    def set_loads(self, **changes):
        for name, value in changes.items():
            setattr(self._loads, name, value)
        self._apply()

    def set_effects(self, **flags):
        self.effects.update(flags)
        self._apply()

    def set_numerics(self, granule_mass_scaling, foil_mass_scaling, local_damping, time_step):
        """The stage's masses and inertias (physical × the class's factor; velocities kept, the kinetic-energy
        change booked in the offset so the residual stays continuous), Newton's damping and O.dt. The weight
        (the permanent forces) stays the physical one."""
        before = self.ledger()["energy_residual"]
        scene = self.scene
        factors = np.where(scene.kind == GRANULE, float(granule_mass_scaling), float(foil_mass_scaling))
        scene.mass = scene.physical_mass * factors
        for i in np.flatnonzero(scene.alive):
            state = scene.states[i]
            mass = float(scene.mass[i])
            inertia = 0.4 * mass * float(scene.radius[i]) ** 2
            state.mass = mass
            state.inertia = Vector3(inertia, inertia, inertia)
        self._damping = float(local_damping) if self.scene_effects["local_damping"] else 0.0
        self._time_step = float(time_step)
        self._apply_numerics()
        self.energy_offset += self.ledger()["energy_residual"] - before

    def _apply_numerics(self):
        newton.damping = self._damping
        O.dt = self._time_step
        self.hooks.dt = self._time_step

    # -- the weight ------------------------------------------------------------------------------------
    def gravity_work(self):
        """Work of the weight since t = 0 [J]: what was booked at the last change of g, and m_phys g Δz of the
        free spheres present since (exact: the sum of the steps' m_phys g v_z dt, as the Numba engine books it)."""
        if self._weight_g == 0.0:
            return self._gravity_booked
        ids = self.scene.free_ids
        z = self.scene.positions()[ids, 2]
        return self._gravity_booked + self._weight_g * float(np.dot(self.scene.physical_mass[ids],
                                                                     z - self._gravity_z0[ids]))

    def _book_gravity(self):
        """Book the weight's work so far and count the rest from the heights now."""
        self._gravity_booked = self.gravity_work()
        z = self.scene.positions()[:, 2]
        alive = self.scene.alive
        self._gravity_z0[alive] = z[alive]

    def _apply_weight(self, force=False):
        """The permanent force m_phys g_z on every free sphere present, g_z of the loads while gravity is on
        (0 off); ``force``: set them even when g did not change (after O.load, which does not keep them)."""
        g = float(self._loads.gravity_z) if self.effects["gravity"] else 0.0
        if g == self._weight_g and not force:
            return
        if g != self._weight_g:
            self._book_gravity()
            self._weight_g = g
        mass = self.scene.physical_mass
        for i in self.scene.free_ids:
            O.forces.setPermF(int(i), Vector3(0.0, 0.0, float(mass[i]) * g))

    def _apply(self):
        """Bring the weight and the step hooks in line with the current effects and loads."""
        hooks, loads, effects = self.hooks, self._loads, self.effects
        self._apply_weight()
        if effects["fill_membrane"] and hooks.membrane_height != loads.membrane_height:
            hooks.start_membrane(loads.membrane_height)
        if effects["fill_tube"] and hooks.tube is None:
            hooks.start_tube(config["fill_tube"])
        hooks.set_pressure_ramp(loads.pressure, loads.pressure_target, loads.pressure_rate)
        pressure_on = effects["pressure"] and self.scene.centres.shape[0] > 0
        if pressure_on and not hooks.pressure_on:
            hooks.restart_pressure_work()
        hooks.pressure_on = pressure_on
        if effects["drive"]:
            hooks.start_drive(loads.drive_amplitude, loads.drive_omega, loads.drive_time_origin,
                              loads.drive_ramp_time)
        else:
            hooks.drive_time_origin = None

    def set_top_plate(self, on):
        if on and not self.plate_on:
            add_walls(self.scene, include_top_plate=True)
        self.plate_on = on and any(p["kind"] == TOP_PLATE for p in config["planes"])

    def end_fill(self):
        before = self.ledger()["energy_residual"]
        outside = (self.scene.kind == GRANULE) & ~self.scene.entered
        # the weight's work of the granules that go stays booked; they lose their permanent forces
        self._book_gravity()
        for i in np.flatnonzero(outside & self.scene.alive):
            O.forces.setPermF(int(i), Vector3(0.0, 0.0, 0.0))
        removed = self.scene.remove_granules(outside)
        self.hooks.stop_membrane()
        self.hooks.stop_tube()
        self.effects.update(fill_membrane=False, fill_tube=False)
        self._contacts_at = None
        # the stored energy carried away by the removed granules, the membrane and the tube is booked, so the
        # residual stays continuous
        self.energy_offset += self.ledger()["energy_residual"] - before
        self.set_top_plate(True)
        return removed

    # -- observables -----------------------------------------------------------------------------------
    def kinetic_energy(self):
        ids = self.scene.free_ids
        if ids.shape[0] == 0:
            return 0.0
        velocity, spin = self.scene.velocities(ids)
        mass = self.scene.mass[ids]
        inertia = 0.4 * mass * self.scene.radius[ids] ** 2
        return float(0.5 * np.dot(mass, np.sum(velocity**2, axis=1)) + 0.5 * np.dot(inertia, np.sum(spin**2, axis=1)))

    def elastic_energy(self):
        return (energy_term("elastPotential") + self.hooks.membrane_elastic + self.hooks.tube_elastic
                + self.bond_energy())

    def bond_energy(self):
        """Normal, shear (and bending) energy of the foil links [J], as the bond law sums it.

        The law knows its scene only once it has run: before the first step (the links, built at rest, store
        nothing) and after O.load until the next step (the energy saved with the checkpoint, of this very
        state) it is not asked."""
        if not (self.scene.effects["foil_links"] and self.scene.links.shape[0] and O.iter > 0):
            return 0.0
        if self._bond_energy[0] == O.iter and not self._law_has_run:
            return self._bond_energy[1]
        energy = bond_law.normElastEnergy() + bond_law.shearElastEnergy()
        if config["link_law"]["bending_stiffness"] > 0.0:
            energy += bond_law.bendingElastEnergy()
        self._bond_energy = (O.iter, energy)
        return energy

    def stored_energy(self):
        return self.kinetic_energy() + self.elastic_energy()

    def ledger(self):
        kinetic = self.kinetic_energy()
        elastic = self.elastic_energy()
        friction = energy_term("plastDissip") + self.hooks.tube_dissipation
        damping = energy_term("nonviscDamp")
        gravity = self.gravity_work()
        pressure = self.hooks.pressure_work
        drive = self.hooks.drive_work
        residual = gravity + pressure + drive - (kinetic + elastic + self.energy_offset) - friction - damping
        return {
            "kinetic_energy": kinetic,
            "elastic_energy": elastic,
            "link_elastic_energy": self.bond_energy(),
            "friction_dissipation": friction,
            "damping_dissipation": damping,
            "gravity_work": gravity,
            "pressure_work": pressure,
            "drive_work": drive,
            "shear_kinematics_work": math.nan,  # Yade's energy tracker does not book it: it is in the residual
            "energy_residual": residual,
        }

    def particles(self):
        alive = self.scene.alive
        return self.scene.positions()[alive], self.scene.radius[alive], self.scene.kind[alive] == GRANULE

    def drive_reaction(self):
        return drive_reaction()

    def fixed_reaction(self):
        return fixed_reaction()

    def contacts(self):
        """(contacts, largest overlap / smaller radius) over sphere and wall contacts, links excluded."""
        if self._contacts_at is not None and self._contacts_at[0] == O.iter:
            return self._contacts_at[1]
        radius = self.scene.radius
        n = self.scene.n_particles
        count = 0
        largest = 0.0
        for interaction in O.interactions:
            if not interaction.isReal or isinstance(interaction.phys, CohFrictPhys):
                continue
            depth = interaction.geom.penetrationDepth
            if depth <= 0.0:
                continue
            count += 1
            smaller = min(radius[i] for i in (interaction.id1, interaction.id2) if i < n)
            largest = max(largest, depth / smaller)
        hooks = self.hooks
        found = (count + hooks.membrane_contacts + hooks.tube_contacts,
                 max(largest, hooks.membrane_max_overlap, hooks.tube_max_overlap))
        self._contacts_at = (O.iter, found)
        return found

    def unbalanced_force(self):
        """Mean |resultant force| on the free spheres (interactions, pressure, membrane, tube and the weight, as
        Newton sums them) over the mean |force| of the interactions: touching contacts and wall contacts, every
        foil link, the membrane's and the tube's contacts; as of the last step (the Numba engine's
        ``unbalanced_force``; Yade's own unbalancedForce leaves Newton's gravity out). 0 with neither, inf with
        a resultant and no interaction."""
        if self._unbalanced_at[0] == O.iter and not self._law_has_run:
            return self._unbalanced_at[1]  # just after O.load: Yade's forces of this step are not restored
        ids = self.scene.free_ids
        resultant = 0.0
        if ids.shape[0]:
            sizes = np.empty(ids.shape[0])
            for row, i in enumerate(ids):
                sizes[row] = O.forces.f(int(i), sync=True).norm()
            resultant = float(sizes.mean())
        magnitudes = []
        for interaction in O.interactions:
            if not interaction.isReal:
                continue
            phys = interaction.phys
            if not isinstance(phys, CohFrictPhys) and interaction.geom.penetrationDepth <= 0.0:
                continue
            magnitudes.append((phys.normalForce + phys.shearForce).norm())
        hooks = self.hooks
        magnitudes = np.concatenate([np.asarray(magnitudes, dtype=float), hooks.membrane_force_sizes,
                                     hooks.tube_force_sizes])
        if magnitudes.size == 0 or not magnitudes.any():
            return 0.0 if resultant == 0.0 else math.inf
        return resultant / float(magnitudes.mean())

    def top_plate_z(self):
        if plate.ids:
            return float(O.bodies[plate.ids[0]].state.pos[2])
        driven = self.hooks.driven_ids
        if driven:
            return float(np.mean([O.bodies[i].state.pos[2] for i in driven]))
        return 0.0

    def granule_count(self):
        return int(self.scene.granule_ids.shape[0])

    def entered_granules(self):
        return int(np.count_nonzero(self.scene.entered))

    def granule_kinetic_energy(self):
        ids = self.scene.granule_ids
        if ids.shape[0] == 0:
            return 0.0
        velocity, _ = self.scene.velocities(ids)
        return 0.5 * float(np.dot(self.scene.mass[ids], np.sum(velocity**2, axis=1)))

    def snapshot(self):
        return None  # particle snapshots are the Numba backend's

    # -- restart ---------------------------------------------------------------------------------------
    _PORT_STATE = ("energy_offset", "particle_steps", "plate_on", "effects", "_bond_energy", "_time",
                   "_time_step", "_damping", "_weight_g", "_gravity_booked", "_gravity_z0", "_unbalanced_at")
    _SCENE_STATE = ("alive", "entered", "wall_ids", "mass")

    def save(self, directory):
        """Yade's scene by O.save (a binary archive: doubles bit for bit) and the Python side's state (the step
        hooks, this port, the particle bookkeeping) by pickle."""
        O.save(os.path.join(directory, "yade.bin.gz"), quiet=True)
        self._unbalanced_at = (O.iter, self.unbalanced_force())
        state = {
            "hooks": {name: value for name, value in vars(self.hooks).items() if name not in ("scene", "config")},
            "port": {name: getattr(self, name) for name in self._PORT_STATE},
            "loads": dataclasses.asdict(self._loads),
            "scene": {name: getattr(self.scene, name) for name in self._SCENE_STATE},
        }
        with open(os.path.join(directory, "yade_state.pickle"), "wb") as handle:
            pickle.dump(state, handle)

    def load(self, directory):
        """Restore what :meth:`save` wrote, with this script's names of labelled objects pointed at the loaded ones."""
        O.load(os.path.join(directory, "yade.bin.gz"), quiet=True)
        rebind_labels()
        with open(os.path.join(directory, "yade_state.pickle"), "rb") as handle:
            state = pickle.load(handle)
        vars(self.hooks).update(state["hooks"])
        for name, value in state["port"].items():
            setattr(self, name, value)
        self._loads = driver.Loads(**state["loads"])
        for name, value in state["scene"].items():
            setattr(self.scene, name, value)
        scene = self.scene
        scene.states = [O.bodies[i].state if scene.alive[i] else None for i in range(scene.n_particles)]
        scene.refresh_ids()
        self._contacts_at = None
        self._law_has_run = False
        # the stage's numerics, and the weight: Yade's archive does not keep the permanent forces
        self._apply_numerics()
        self._apply_weight(force=True)


class ProgressLines:
    """The driver's progress as ``VPPSIM_PROGRESS <stage> <done> <total>`` lines for the backend to relay."""

    def start_stage(self, name, total, unit):
        self.stage, self.total = name, total

    def advance_to(self, done):
        print(f"VPPSIM_PROGRESS {self.stage} {done:.9g} {self.total:.9g}", flush=True)

    def end_stage(self):
        pass

def build_engines(scene, with_hooks, damping=0.0, gravity=(0.0, 0.0, 0.0)):
    """The engine list of one step (see the module docstring for the order and why). A run starts undamped
    and without Newton's gravity (the port sets the stage's damping and applies the weight itself); the
    benchmark gives both."""
    engines = [
        ForceResetter(),
        InsertionSortCollider(
            [Bo1_Sphere_Aabb(), Bo1_Wall_Aabb(), Bo1_Facet_Aabb()], avoidSelfInteractionMask=KINEMATIC_MASK,
            label="collider",
        ),
    ]
    if with_hooks:
        engines.append(PyRunner(command="hooks.before_interactions()", iterPeriod=1, initRun=True, label="before"))
    engines += [
        TranslationEngine(ids=[], translationAxis=(0, 0, 1), velocity=0.0, label="plate"),
        InteractionLoop(
            [Ig2_Sphere_Sphere_ScGeom6D(), Ig2_Wall_Sphere_ScGeom(), Ig2_Facet_Sphere_ScGeom()],
            [Ip2_FrictMat_FrictMat_FrictPhys()],
            [
                Law2_ScGeom_FrictPhys_CundallStrack(label="contact_law"),
                Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=True, label="bond_law"),
            ],
        ),
    ]
    if with_hooks:
        engines.append(PyRunner(command="hooks.after_interactions()", iterPeriod=1, initRun=True, label="after"))
    engines += [
        TranslationEngine(ids=[], translationAxis=(0, 0, 1), velocity=0.0, label="particle_drive"),
        NewtonIntegrator(damping=damping, gravity=tuple(float(g) for g in gravity), label="newton"),
    ]
    O.engines = engines


def add_walls(scene, include_top_plate):
    """Create the Yade walls of the scene's plates not created yet (never the membrane); driven ones join the drive."""
    for index, plane in enumerate(config["planes"]):
        if plane["kind"] == FILL_MEMBRANE or index in scene.wall_ids:
            continue
        if plane["kind"] == TOP_PLATE and not include_top_plate:
            continue
        body_id = scene.add_wall(index)
        if plane["motion"] == DRIVEN:
            plate.ids = list(plate.ids) + [body_id]


def write_json(path, payload):
    with open(path, "w") as handle:
        json.dump(payload, handle)


def rebind_labels():
    """Point this script's names of labelled engines and functors at the objects O.load created: the old ones
    belong to the scene O.load replaced (a call on one, e.g. the bond law's energy sums, reads freed memory)."""
    found = {}
    for engine in O.engines:
        found[engine.label] = engine
        for dispatcher in ("boundDispatcher", "geomDispatcher", "physDispatcher", "lawDispatcher"):
            for functor in getattr(getattr(engine, dispatcher, None), "functors", ()):
                found[functor.label] = functor
    found.pop("", None)
    globals().update(found)


def write_outputs(run, port, path, completed, failure, start_wall):
    """The driver's histories and a summary (attributes, stage records, completion; a JSON string) as ``path``
    (.npz), written to a temporary name and renamed, so the backend never reads half a file."""
    summary = {
        "completed": completed,
        "failure": failure,
        "stages": run.recorder.stages,
        "stage_names": list(driver.stage_names()),
        "wall_time": time.perf_counter() - start_wall,
        "particle_steps": port.particle_steps,
        "yade_version": version,
        "threads": O.numThreads,
        "resumed_from": run.resumed_from,
        "warnings": list(run.recorder.warnings),
    }
    temporary = path + ".tmp"
    with open(temporary, "wb") as handle:
        np.savez(handle, summary=np.asarray(json.dumps(summary)), **run.recorder.arrays())
    os.replace(temporary, path)


def run_protocol(workdir, scene):
    """Mode 'run': the protocol driver on this engine, histories and summary written to ``workdir``."""
    global hooks
    hooks = StepHooks(scene, config)
    build_engines(scene, with_hooks=True)
    scene.build_links()
    particle_drive.ids = hooks.driven_ids
    O.dt = config["time_step"]
    O.trackEnergy = True
    # the top plate goes on after filling (it lies at the membrane height); the membrane is a Python load
    add_walls(scene, include_top_plate=config["protocol"]["fill"] is None)
    port = YadePort(scene, hooks)
    port.plate_on = bool(plate.ids)
    if config["first_numerics"] is not None:
        port.set_numerics(**config["first_numerics"])
    start_wall = time.perf_counter()
    geometry = driver.SceneGeometry(scene.centres, scene.centre_neighbours, scene.n_foil,
                                    scene.bottom, None if config["cylinder"] is None else config["cylinder"]["radius"])

    def partial():
        write_outputs(run, port, os.path.join(workdir, "partial_outputs.npz"), False, "", start_wall)
        print(CHECKPOINT_LINE, flush=True)

    run = driver.ProtocolRun(port, config["protocol"], geometry, progress=ProgressLines(), on_partial=partial,
                             restart_directory=config["restart_directory"],
                             restart_interval=config["protocol"]["restart_interval"])
    completed, failure = run.run()
    write_outputs(run, port, os.path.join(workdir, "outputs.npz"), completed, failure, start_wall)


def run_benchmark(workdir, scene):
    """Mode 'bench': Yade's own step rate on the scene (no Python hooks), timed inside Yade."""
    bench = config["bench"]
    damping = config["numerics"]["local_damping"] if scene.effects["local_damping"] else 0.0
    build_engines(scene, with_hooks=False, damping=damping, gravity=config["gravity"])
    scene.build_links()
    O.dt = config["time_step"]
    O.trackEnergy = True
    add_walls(scene, include_top_plate=True)
    if config["cylinder"] is not None:
        scene.add_cylinder_facets(bench["cylinder_segments"])
    O.run(bench["warmup_steps"], True)
    start = time.perf_counter()
    O.run(bench["steps"], True)
    wall = time.perf_counter() - start
    write_json(
        os.path.join(workdir, "bench.json"),
        {"wall_time": wall, "steps": bench["steps"], "particles": scene.n_particles, "threads": O.numThreads,
         "yade_version": version},
    )


def import_file(name, path):
    """Import the module file ``path`` as ``name``."""
    specification = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(specification)
    sys.modules[name] = module
    specification.loader.exec_module(module)
    return module


workdir = os.environ["VPPSIM_YADE_WORKDIR"]
with open(os.path.join(workdir, "run.json")) as handle:
    config = json.load(handle)
# The protocol driver, shipped by the backend: the very module the Numba backend runs, under its own name, so
# that stage modules written against vppsim.engine.driver import it here too.
for package in ("vppsim", "vppsim.engine"):
    sys.modules.setdefault(package, types.ModuleType(package)).__path__ = []
driver = import_file("vppsim.engine.driver", os.path.join(workdir, "driver.py"))
sys.modules["vppsim.engine"].driver = driver
for index, stage_file in enumerate(config["stage_modules"]):
    import_file(f"vppsim_stage_{index}", stage_file)
yade_scene = YadeScene(dict(np.load(os.path.join(workdir, "scene.npz"))), config)
if config["mode"] == "bench":
    run_benchmark(workdir, yade_scene)
else:
    run_protocol(workdir, yade_scene)
sys.stdout.flush()

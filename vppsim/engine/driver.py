"""The stage protocol of a run, written once for every backend: stages, sampling, stop criteria, stage records,
partial results and restart checkpoints.

This module imports only the standard library and numpy: the Yade backend ships this very file into its work
directory and imports it inside Yade's own Python (which cannot import vppsim), so both backends run the same
code. An engine takes part through a small port (:class:`EnginePort`): advance, loads, effects, the ledger, a few
observables, the end of the fill, save and load of its state. Everything else lives here.

A stage is a sequence of phases; each phase that applies is one :class:`Segment` of simulated time, sampled at
its interval and optionally cut short by a named stop criterion. The driver's position (stage, phase, steps done
in the phase) and each stage's state are plain JSON values, so a run can be checkpointed at any sample and
resumed from it: the restart checkpoint holds the driver's position and recorder and the engine's full state,
and a resumed run takes the same steps in the same chunks as an uninterrupted one.

Registering a stage: subclass :class:`Stage` in a module that imports only this one (and numpy), call
:func:`register_stage` on it, and name it in the spec's ``stages.order``; its parameters come from
``stages.options.<name>``. The Yade backend ships the module of every registered stage that is not built in.
"""

import dataclasses
import json
import math
import os
import shutil
import sys
import time

import numpy as np

#: The stages every run knows, in their order and with their codes (the ``stage`` history of run.nc).
BUILT_IN_STAGES = ("build", "fill", "pressurise", "oscillate")

#: The energy ledger of every engine (J), in this order. Cumulative works and dissipations since t = 0;
#: ``link_elastic_energy`` is the foil links' share of ``elastic_energy`` (the rest is in contacts and walls);
#: ``shear_kinematics_work`` is what Yade's ratcheting-free shear kinematics put in (see
#: vppsim.engine.numba.laws.shear_kinematics_work), NaN where an engine does not book it (it then stays in the
#: residual). residual = gravity + pressure + drive (+ shear kinematics) work − stored − dissipated.
LEDGER_NAMES = (
    "kinetic_energy",
    "elastic_energy",
    "link_elastic_energy",
    "friction_dissipation",
    "damping_dissipation",
    "gravity_work",
    "pressure_work",
    "drive_work",
    "shear_kinematics_work",
    "energy_residual",
)

#: Scalar histories of run.nc, one row per sample, in this order (units and long names: vppsim.engine.result).
HISTORY_NAMES = (
    "displacement",
    "force",
    "force_fixed",
    "underpressure",
    "envelope_volume",
    "contacts",
    "max_overlap_ratio",
    "escaped_granules",
) + LEDGER_NAMES

#: Seconds of wall time between partial results handed to the store (at samples; stage ends always).
PARTIAL_INTERVAL = 20.0

#: Name of the pointer file that names the newest complete restart checkpoint of a restart directory.
CURRENT_CHECKPOINT = "current"


class RunStopped(Exception):
    """The runtime guard stopped the run (overlap beyond the guard, non-finite state, energy blow-up)."""


@dataclasses.dataclass
class Loads:
    """The loads of the current stage (SI), the one record shared by the driver, the ports and the compiled loop.

    The pressure ramps linearly from ``pressure`` at ``pressure_rate`` [Pa/s] and stops at ``pressure_target``
    (:func:`ramp_pressure`); the drive moves the driven bodies along A sin(ω (t - t0)).
    """

    gravity_z: float = 0.0  # m/s^2 (negative = down)
    pressure: float = 0.0  # Pa, underpressure now (> 0 pushes the foil inward)
    pressure_rate: float = 0.0  # Pa/s
    pressure_target: float = 0.0  # Pa, where the ramp stops
    drive_amplitude: float = 0.0  # m
    drive_omega: float = 0.0  # rad/s
    drive_time_origin: float = 0.0  # s
    drive_ramp_time: float = 0.0  # s over which the amplitude ramps in (drive_position)
    membrane_height: float = 0.0  # m, z of the one-way fill membrane


#: The field names of :class:`Loads`, in order (the compiled loop's record has these after ``time``).
LOAD_NAMES = tuple(field.name for field in dataclasses.fields(Loads))


def ramp_pressure(start, rate, target, steps, time_step):
    """The underpressure [Pa] ``steps`` time steps after it was ``start``: the linear ramp at ``rate`` [Pa/s],
    stopped at ``target``. The one definition of the ramp: the Numba loop compiles it, the ports call it."""
    p = start + rate * steps * time_step
    if rate > 0.0 and p > target:
        p = target
    elif rate < 0.0 and p < target:
        p = target
    return p


def drive_position(phase, amplitude, omega, ramp_time):
    """The driven bodies' offset [m] ``phase`` s after the drive began: A r(t) sin(ω t), the amplitude ramping
    in as r = (1 − cos(π t / T_r)) / 2 over ``ramp_time`` T_r (then 1), so the drive starts at rest with zero
    acceleration instead of a velocity jump of A ω. The one definition: the Numba loop compiles it, the Yade
    script calls it."""
    ramp = 1.0
    if phase < ramp_time:
        ramp = 0.5 * (1.0 - math.cos(math.pi * phase / ramp_time))
    return amplitude * ramp * math.sin(omega * phase)


@dataclasses.dataclass
class Segment:
    """A stretch of one phase: ``duration`` s of simulated time, a sample every ``sample_interval`` s, cut short
    at a sample where the stage's criterion ``stop`` (a name, or None) holds; ``snapshots`` particle snapshots
    spread evenly over it."""

    duration: float
    sample_interval: float
    stop: str | None = None
    snapshots: int = 0


# -- geometry observables, the same for every engine -----------------------------------------------------------
def tributary_area_vectors(positions, centres, centre_neighbours):
    """A_j of Eqs 3–4 for every pressure centre, (C, 3) m², from particle positions (N, 3) m:
    A_j = Σ_i (P_i − S_j) × (P_{(i+1) mod 4} − S_j)."""
    arms = positions[centre_neighbours] - positions[centres][:, None, :]  # (C, 4, 3)
    return np.cross(arms, np.roll(arms, -1, axis=1)).sum(axis=1)  # Eq 3, Eq 4


class SceneGeometry:
    """What the observables need of a scene: the pressure centres, the number of foil spheres (rows 0..n_foil-1),
    the bottom plate's height and the rigid cylinder's radius (None when absent). Built from plain values, so
    both backends hand it over the same way."""

    def __init__(self, centres, centre_neighbours, n_foil, bottom, cylinder_radius):
        self.centres = np.asarray(centres, dtype=np.int64)
        self.centre_neighbours = np.asarray(centre_neighbours, dtype=np.int64).reshape(-1, 4)
        self.n_foil = int(n_foil)
        self.bottom = None if bottom is None else float(bottom)
        self.cylinder_radius = None if cylinder_radius is None else float(cylinder_radius)

    def envelope_volume(self, positions, top_plate_z):
        """Volume enclosed by the envelope (m³): ½ Σ_j (S_j · A_j) over the centres, in the xy-plane.

        The divergence theorem with the horizontal position field (x, y, 0) turns the enclosed volume into a sum
        over the lateral surface alone, so the open ends need no caps. The rigid envelope gives π R² h.
        """
        if self.centres.shape[0] == 0:
            if self.cylinder_radius is None:
                return math.nan
            height = top_plate_z - (self.bottom if self.bottom is not None else 0.0)
            return math.pi * self.cylinder_radius**2 * height
        areas = tributary_area_vectors(positions, self.centres, self.centre_neighbours)
        s = positions[self.centres]
        return float(0.5 * np.sum(s[:, 0] * areas[:, 0] + s[:, 1] * areas[:, 1]))

    def escaped_granules(self, positions, radii, granule, top_plate_z):
        """Granules whose centre is outside the envelope's radial extent, below the bottom plate or above the top
        plate (``top_plate_z`` None while the top plate is off)."""
        if not granule.any():
            return 0
        pos = positions[granule]
        radial = np.hypot(pos[:, 0], pos[:, 1])
        if self.n_foil:
            foil = positions[: self.n_foil]
            limit = float(np.hypot(foil[:, 0], foil[:, 1]).max()) + float(radii[: self.n_foil].max())
        elif self.cylinder_radius is not None:
            limit = self.cylinder_radius
        else:
            limit = math.inf  # no lateral boundary: nothing to escape from sideways
        outside = radial > limit
        if self.bottom is not None:
            outside |= pos[:, 2] < self.bottom
        if top_plate_z is not None:
            outside |= pos[:, 2] > top_plate_z
        return int(np.count_nonzero(outside))


class EnginePort:
    """What the driver needs of an engine (documentation of the protocol; the ports need not subclass it).

    ``time`` [s] and ``steps`` of the engine; ``advance(steps)`` under the current loads, raising
    :class:`RunStopped` when the runtime guard trips; ``loads()`` / ``set_loads(**changes)``, where the engine
    updates ``pressure`` along :func:`ramp_pressure` as it advances; ``set_effects(**flags)`` with the stage's
    switches (gravity, fill_membrane, fill_tube, pressure, drive); ``scene_effects`` (dict of the scene's
    EffectSet); ``ledger()`` ({name: J} of :data:`LEDGER_NAMES`); ``particles()`` ((N, 3) positions, (N,) radii,
    (N,) bool granule mask of the particles present); ``drive_reaction()`` and ``fixed_reaction()`` [N]; ``contacts()`` (count, largest
    overlap / smaller radius); ``top_plate_z()`` [m]; ``granule_kinetic_energy()`` [J], ``entered_granules()``;
    ``set_top_plate(on)``; ``end_fill()`` (remove the granules left above the membrane, take the tube and membrane away, put the top
    plate on; returns how many went); ``snapshot()`` (a dict of arrays, or None when unsupported);
    ``save(directory)`` / ``load(directory)`` of its whole state; ``particle_count()``, ``granule_count()``,
    ``time_step`` [s]; ``set_numerics(granule_mass_scaling, foil_mass_scaling, local_damping, time_step)``: the
    stage's masses (physical × the class's factor, velocities kept, the kinetic-energy change booked so the
    residual stays continuous), damping and step; the weight is the physical mass × ``gravity_z`` whatever the
    factors; ``unbalanced_force()``: the mean resultant force (weight included) on the free bodies over the mean
    interaction force (contacts, walls, links; 0 without interactions and resultant, inf with a resultant
    and no interaction).
    """


# -- stages ----------------------------------------------------------------------------------------------------
class Stage:
    """One stage of the protocol. ``phases`` names its phases in order; :meth:`begin_phase` sets the phase up and
    returns its Segment, or None when the phase does not apply. ``state`` (a JSON dict in ``run.stage_state``)
    carries what a stage must remember, so a resumed stage goes on where it stopped."""

    name = ""
    phases = ("run",)
    #: {parameter: default} of a registered stage, set in the spec under stages.options.<name>
    parameters: dict = {}

    def applies(self, run):
        return True

    def begin(self, run):
        """Set the stage up (effects, loads); called once when the stage starts, not again on resume."""

    def begin_phase(self, run, phase):
        return None

    def criterion(self, run, name):
        """Stop criterion ``name`` of a segment: True ends the segment at this sample."""
        raise KeyError(f"stage '{self.name}' has no stop criterion '{name}'")

    def end_phase(self, run, phase, elapsed):
        """Called after each phase that ran, with the simulated time it took [s]."""

    def end(self, run):
        """Finish the stage; returns its note for the stage record."""
        return ""

    def total_time(self, run):
        """Simulated time the stage takes at most [s], for progress bars."""
        return 0.0


class BuildStage(Stage):
    name = "build"
    phases = ()

    def end(self, run):
        return f"{run.port.particle_count()} particles"


class FillStage(Stage):
    """Granules fall under gravity through the one-way membrane (and, in a foil envelope, the fill tube) until
    no granule entered for the quiet time and the granules are calm; then the granules still above the membrane
    are removed, the tube and membrane taken away and the top plate put on."""

    name = "fill"
    phases = ("pour",)

    def applies(self, run):
        return run.protocol["fill"] is not None

    def total_time(self, run):
        return run.protocol["fill"]["max_time"]

    def begin(self, run):
        run.set_stage_effects(gravity=True, fill_membrane=True, fill_tube=run.port.scene_effects["fill_tube"],
                              pressure=False, drive=False)
        run.port.set_loads(gravity_z=-run.protocol["gravity"], membrane_height=run.protocol["fill"]["membrane_height"])
        run.port.set_top_plate(False)
        run.stage_state.update(quiet_since=0.0, entered=-1)

    def begin_phase(self, run, phase):
        fill = run.protocol["fill"]
        interval = min(run.protocol["oscillate"]["sample_interval"] * 10, fill["quiet_time"] / 10)
        return Segment(fill["max_time"], interval, stop="full")

    def criterion(self, run, name):
        fill = run.protocol["fill"]
        state = run.stage_state
        entered = run.port.entered_granules()
        if entered != state["entered"]:
            state.update(quiet_since=run.port.time, entered=entered)
            return False
        if run.port.time - state["quiet_since"] < fill["quiet_time"]:
            return False
        granules = run.port.granule_count()
        return granules == 0 or run.port.granule_kinetic_energy() < fill["kinetic_energy_per_granule"] * granules

    def end(self, run):
        reached = self.criterion(run, "full")
        removed = run.port.end_fill()
        run.recorder.top_plate_on = True
        run.sample("fill")
        kept = run.port.granule_count()
        criterion = "full (no granule entered for the quiet time, granules calm)" if reached else "stopped at max_time"
        return f"{kept} granules inside, {removed} removed above the membrane; {criterion}"


def after_fill_effects(run, drive):
    """The switches of every stage after the fill: gravity only when it stays on in the drive (acting on the
    physical masses, as in every stage: mass scaling changes inertia only)."""
    protocol = run.protocol
    gravity = protocol["gravity_in_drive"] and protocol["gravity"] > 0 and run.port.scene_effects["gravity"]
    run.set_stage_effects(gravity=gravity, fill_membrane=False, fill_tube=False,
                          pressure=run.port.scene_effects["pressure"], drive=drive)
    run.port.set_loads(gravity_z=-protocol["gravity"] if gravity else 0.0)


class PressuriseStage(Stage):
    """Ramp the underpressure from 0 to its target, hold for the hold time, then on to equilibrium (the
    unbalanced force at most ``hold_unbalanced_force``, as Yade's ``unbalancedForce``) or the hold's maximum
    time, which is a warning of the run."""

    name = "pressurise"
    phases = ("ramp", "hold", "hold_to_equilibrium")

    def _target(self, run):
        return run.protocol["pressurise"]["underpressure"] if run.port.scene_effects["pressure"] else 0.0

    def total_time(self, run):
        stage = run.protocol["pressurise"]
        return stage["ramp_time"] + stage["hold_max_time"]

    def begin(self, run):
        after_fill_effects(run, drive=False)
        run.stage_state["held"] = 0.0

    def begin_phase(self, run, phase):
        stage = run.protocol["pressurise"]
        target = self._target(run)
        interval = run.protocol["oscillate"]["sample_interval"] * 4
        if phase == "ramp":
            if not (stage["ramp_time"] > 0 and target != 0.0):
                return None
            run.port.set_loads(pressure=0.0, pressure_target=target, pressure_rate=target / stage["ramp_time"])
            return Segment(stage["ramp_time"], interval)
        if phase == "hold":
            run.port.set_loads(pressure=target, pressure_target=target, pressure_rate=0.0)
            return Segment(stage["hold_time"], interval)
        if self.criterion(run, "equilibrium") or stage["hold_max_time"] <= stage["hold_time"]:
            return None
        return Segment(stage["hold_max_time"] - stage["hold_time"], interval, stop="equilibrium")

    def end_phase(self, run, phase, elapsed):
        if phase != "ramp":
            run.stage_state["held"] += elapsed

    def criterion(self, run, name):
        return run.port.unbalanced_force() <= run.protocol["pressurise"]["hold_unbalanced_force"]

    def end(self, run):
        unbalanced = run.port.unbalanced_force()
        limit = run.protocol["pressurise"]["hold_unbalanced_force"]
        if unbalanced <= limit:
            reached = f"equilibrium reached (unbalanced force {unbalanced:.3g} <= {limit:g})"
        else:
            reached = f"hold_max_time reached before equilibrium (unbalanced force {unbalanced:.3g} > {limit:g})"
            run.warn(f"the hold timed out: after {run.stage_state['held']:.4g} s the unbalanced force is "
                     f"{unbalanced:.3g} > loading.hold_unbalanced_force = {limit:g}; the drive started from a "
                     f"state not at rest (raise loading.hold_max_time)")
        return f"p = {self._target(run):.6g} Pa, held {run.stage_state['held']:.4g} s; {reached}"


class OscillateStage(Stage):
    """x = A r(t) sin(2π f (t − t0)) of the driven rings and the top plate for the protocol's cycles, the
    amplitude ramping in over the first ``ramp_cycles`` (:func:`drive_position`)."""

    name = "oscillate"

    def total_time(self, run):
        stage = run.protocol["oscillate"]
        return stage["cycles"] / stage["frequency"]

    def begin(self, run):
        stage = run.protocol["oscillate"]
        after_fill_effects(run, drive=True)
        run.port.set_loads(drive_amplitude=stage["amplitude"], drive_omega=2.0 * math.pi * stage["frequency"],
                           drive_time_origin=run.port.time,
                           drive_ramp_time=stage["ramp_cycles"] / stage["frequency"])
        run.recorder.displacement_origin = run.port.top_plate_z()
        run.sample("oscillate")

    def begin_phase(self, run, phase):
        stage = run.protocol["oscillate"]
        return Segment(self.total_time(run), stage["sample_interval"], snapshots=stage["snapshot_frames"])

    def end(self, run):
        stage = run.protocol["oscillate"]
        return f"{stage['cycles']} cycles, A = {stage['amplitude']:.4g} m, f = {stage['frequency']:.4g} Hz"


#: name -> Stage class; the built-in ones first, in :data:`BUILT_IN_STAGES` order. Codes are the positions.
STAGES = {cls.name: cls for cls in (BuildStage, FillStage, PressuriseStage, OscillateStage)}


def register_stage(stage_class):
    """Add a stage (a :class:`Stage` subclass with a new ``name``) to :data:`STAGES`; its code is the next one.
    Registering the same class again is a no-op. Returns the class, so it works as a decorator."""
    known = STAGES.get(stage_class.name)
    if known is not None and known.__qualname__ != stage_class.__qualname__:
        raise ValueError(f"a different stage is already registered as '{stage_class.name}'")
    STAGES[stage_class.name] = stage_class
    return stage_class


def stage_names():
    """Names of every registered stage, in code order."""
    return tuple(STAGES)


def stage_modules(order):
    """Source files of the modules defining the stages of ``order`` that are not built in (what a backend in
    another process must import to know them)."""
    files = []
    for name in order:
        module = sys.modules[STAGES[name].__module__]
        if name not in BUILT_IN_STAGES and module.__file__ not in files:
            files.append(module.__file__)
    return files


# -- recording -------------------------------------------------------------------------------------------------
class Recorder:
    """One row of every history per sample, the stage records and the snapshots; all of it JSON/npz-able."""

    def __init__(self):
        self.time = []
        self.stage = []
        self.rows = {name: [] for name in HISTORY_NAMES}
        self.stages = []  # dicts: name, steps, simulated_time, wall_time, note
        self.snapshots = []  # dicts of arrays from the port
        self.displacement_origin = 0.0
        self.top_plate_on = False
        self.warnings = []  # sentences: what the run must warn of

    def append(self, time_now, code, row):
        """Record one row; a second sample at the same instant (a stage boundary) replaces the first."""
        if self.time and self.time[-1] == time_now:
            self.time.pop()
            self.stage.pop()
            for values in self.rows.values():
                values.pop()
        self.time.append(time_now)
        self.stage.append(code)
        for name in HISTORY_NAMES:
            self.rows[name].append(float(row[name]))

    def arrays(self):
        """{"time": (T,), "stage": (T,) int8, name: (T,) for every history}."""
        out = {"time": np.asarray(self.time, dtype=np.float64), "stage": np.asarray(self.stage, dtype=np.int8)}
        out.update({name: np.asarray(values, dtype=np.float64) for name, values in self.rows.items()})
        return out

    def state(self):
        return {"stages": self.stages, "displacement_origin": self.displacement_origin,
                "top_plate_on": self.top_plate_on, "snapshots": len(self.snapshots), "warnings": self.warnings}

    def save(self, directory):
        arrays = self.arrays()
        for k, snapshot in enumerate(self.snapshots):
            arrays.update({f"snapshot{k}.{key}": np.asarray(value) for key, value in snapshot.items()})
        with open(os.path.join(directory, "recorder.npz"), "wb") as handle:
            np.savez(handle, **arrays)

    def load(self, directory, state):
        with np.load(os.path.join(directory, "recorder.npz")) as stored:
            arrays = dict(stored)
        self.time = arrays["time"].tolist()
        self.stage = arrays["stage"].tolist()
        self.rows = {name: arrays[name].tolist() for name in HISTORY_NAMES}
        self.stages = state["stages"]
        self.displacement_origin = state["displacement_origin"]
        self.top_plate_on = state["top_plate_on"]
        self.warnings = list(state.get("warnings", []))
        self.snapshots = []
        for k in range(state["snapshots"]):
            prefix = f"snapshot{k}."
            snapshot = {key[len(prefix):]: value for key, value in arrays.items() if key.startswith(prefix)}
            snapshot["time"] = float(snapshot["time"])
            self.snapshots.append(snapshot)


# -- restart checkpoints ---------------------------------------------------------------------------------------
def latest_checkpoint(restart_directory):
    """The newest complete restart checkpoint (a directory) in ``restart_directory``, or None."""
    if restart_directory is None:
        return None
    try:
        with open(os.path.join(restart_directory, CURRENT_CHECKPOINT)) as handle:
            name = handle.read().strip()
    except OSError:
        return None
    path = os.path.join(restart_directory, name)
    return path if os.path.isdir(path) else None


def _write_checkpoint(restart_directory, write):
    """Write a checkpoint with ``write(directory)`` into a fresh directory, then point ``current`` at it by an
    atomic rename, then remove the older ones: a kill at any moment leaves the previous or the new one whole."""
    os.makedirs(restart_directory, exist_ok=True)
    previous = latest_checkpoint(restart_directory)
    number = 0 if previous is None else int(os.path.basename(previous).split("-")[1]) + 1
    name = f"checkpoint-{number:06d}"
    target = os.path.join(restart_directory, name)
    shutil.rmtree(target, ignore_errors=True)
    os.makedirs(target)
    write(target)
    pointer = os.path.join(restart_directory, CURRENT_CHECKPOINT + ".tmp")
    with open(pointer, "w") as handle:
        handle.write(name + "\n")
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(pointer, os.path.join(restart_directory, CURRENT_CHECKPOINT))
    for entry in os.listdir(restart_directory):
        if entry.startswith("checkpoint-") and entry != name:
            shutil.rmtree(os.path.join(restart_directory, entry), ignore_errors=True)


# -- the driver ------------------------------------------------------------------------------------------------
class ProtocolRun:
    """One run of the protocol on an engine port.

    ``protocol``: the Protocol as a plain dict (``dataclasses.asdict``), with ``stages`` (the order of stage
    names) and ``stage_options`` ({stage name: {parameter: value}}) for the stages that are not built in.
    ``geometry``: a :class:`SceneGeometry`. ``progress``: an object with start_stage(name, total, unit),
    advance_to(done), end_stage(), or None. ``on_partial``: called (no arguments) when a partial result is due.
    ``restart_directory``: where restart checkpoints go (None: no checkpoints); ``restart_interval``: seconds of
    wall time between checkpoints within a stage (they are also written at every stage end).
    """

    def __init__(self, port, protocol, geometry, *, progress=None, on_partial=None, restart_directory=None,
                 restart_interval=120.0, clock=time.perf_counter):
        self.port = port
        self.protocol = protocol
        self.geometry = geometry
        self.order = tuple(protocol.get("stages") or BUILT_IN_STAGES)
        unknown = [name for name in self.order if name not in STAGES]
        if unknown:
            raise KeyError(f"unknown stage(s) {unknown}; registered: {list(STAGES)}")
        self.stages = [STAGES[name]() for name in self.order]
        self.codes = {name: code for code, name in enumerate(STAGES)}
        self.progress = progress
        self.on_partial = on_partial
        self.restart_directory = restart_directory
        self.restart_interval = restart_interval
        self.clock = clock
        self.recorder = Recorder()
        # the position: stage index, whether it began, phase index, the running segment and steps done in it
        self.stage_index = 0
        self.in_stage = False
        self.phase_index = 0
        self.segment = None
        self.segment_done = 0
        self.stage_state = {}
        self.stage_start = {}
        self.resumed_from = None
        self._last_partial = self._last_restart = clock()

    # -- helpers for stages -----------------------------------------------------------------------------
    @property
    def stage(self):
        return self.stages[self.stage_index]

    def options(self, name):
        """The parameters of stage ``name``: its defaults, updated by the spec's ``stages.options.<name>``."""
        return {**STAGES[name].parameters, **(self.protocol.get("stage_options") or {}).get(name, {})}

    def set_stage_effects(self, **flags):
        self.port.set_effects(**flags)

    def warn(self, message):
        """A warning of the run (run.log, run.nc); kept once."""
        if message not in self.recorder.warnings:
            self.recorder.warnings.append(message)

    def apply_numerics(self, stage_name):
        """Give the port the numerics of ``stage_name`` (protocol ``stage_numerics``; a registered stage runs
        with the drive's); nothing when the protocol sets none."""
        numerics = self.protocol.get("stage_numerics") or {}
        if numerics:
            self.port.set_numerics(**numerics.get(stage_name, numerics["oscillate"]))

    def sample(self, stage_name):
        """One row of every history now, filed under ``stage_name``."""
        port = self.port
        positions, radii, granule = port.particles()
        top = port.top_plate_z()
        contacts, overlap = port.contacts()
        row = {
            "displacement": top - self.recorder.displacement_origin if stage_name == "oscillate" else 0.0,
            "force": port.drive_reaction(),
            "force_fixed": port.fixed_reaction(),
            "underpressure": port.loads()["pressure"],
            "envelope_volume": self.geometry.envelope_volume(positions, top),
            "contacts": contacts,
            "max_overlap_ratio": overlap,
            "escaped_granules": self.geometry.escaped_granules(
                positions, radii, granule, top if self.recorder.top_plate_on else None),
        }
        row.update(port.ledger())
        self.recorder.append(port.time, self.codes[stage_name], row)

    # -- the run --------------------------------------------------------------------------------------------
    def run(self, until=None):
        """Run (or resume, when the restart directory holds a checkpoint) every stage of the order, or those up
        to and including ``until`` (a later call goes on from there).

        Returns (completed, failure): completed once the last stage ran, failure the guard's message if it
        stopped the run.
        """
        checkpoint = latest_checkpoint(self.restart_directory) if self.stage_index == 0 else None
        if checkpoint is not None:
            self._load(checkpoint)
        last = len(self.stages) if until is None else self.order.index(until) + 1
        try:
            while self.stage_index < last:
                self._run_stage()
        except RunStopped as error:
            self.sample(self.order[self.stage_index])
            return False, str(error)
        return self.stage_index == len(self.stages), ""

    def _run_stage(self):
        stage = self.stage
        if not self.in_stage:
            if not stage.applies(self):
                self.stage_index += 1
                return
            self.stage_start = {"steps": self.port.steps, "time": self.port.time, "wall_before": 0.0}
            self.stage_state = {}
            self.phase_index = 0
            self.segment = None
            self.in_stage = True
            if self.progress is not None:
                self.progress.start_stage(stage.name, stage.total_time(self), "s")
            if not stage.phases:
                self.sample(stage.name)
            else:
                self.apply_numerics(stage.name)
            stage.begin(self)
        self._wall_entered = self.clock()
        while self.phase_index < len(stage.phases):
            phase = stage.phases[self.phase_index]
            if self.segment is None:
                segment = stage.begin_phase(self, phase)
                if segment is None:
                    self.phase_index += 1
                    continue
                self.segment, self.segment_done = dataclasses.asdict(segment), 0
            elapsed = self._run_segment(stage, Segment(**self.segment))
            stage.end_phase(self, phase, elapsed)
            self.segment = None
            self.phase_index += 1
        note = stage.end(self)
        if self.progress is not None:
            self.progress.end_stage()
        start = self.stage_start
        steps = self.port.steps - start["steps"]
        self.recorder.stages.append({
            "name": stage.name,
            "steps": steps,
            "simulated_time": self.port.time - start["time"],
            "wall_time": start["wall_before"] + self.clock() - self._wall_entered if steps else 0.0,
            "note": note,
        })
        self.in_stage = False
        self.stage_index += 1
        # the restart checkpoint first: a partial result on disk then always has one to resume from
        self._checkpoint()
        self._partial(force=True)

    def _run_segment(self, stage, segment):
        """Advance the segment from the steps already done, sampling; returns its simulated time [s]."""
        dt = self.port.time_step
        steps_per_sample = max(1, int(round(segment.sample_interval / dt)))
        total = int(math.ceil(segment.duration / dt - 1e-9))
        snapshots = segment.snapshots
        snapshot_steps = {int(round(total * (k + 1) / snapshots)) for k in range(snapshots)} if snapshots else set()
        start_time = self.stage_start["time"]
        while self.segment_done < total:
            done = self.segment_done
            chunk = min(steps_per_sample, total - done)
            upcoming = [s for s in snapshot_steps if done < s < done + chunk]
            if upcoming:
                chunk = min(upcoming) - done
            self.port.advance(chunk)
            self.segment_done = done = done + chunk
            self.sample(stage.name)
            if done in snapshot_steps:
                snapshot = self.port.snapshot()
                if snapshot is not None:
                    self.recorder.snapshots.append(snapshot)
            if self.progress is not None:
                self.progress.advance_to(self.port.time - start_time)
            if segment.stop is not None and stage.criterion(self, segment.stop):
                break
            self._partial()
            if self.clock() - self._last_restart > self.restart_interval:
                self._checkpoint()
        return self.segment_done * dt

    def _partial(self, force=False):
        now = self.clock()
        if self.on_partial is not None and (force or now - self._last_partial > PARTIAL_INTERVAL):
            self.on_partial()
            self._last_partial = now

    # -- restart checkpoints ------------------------------------------------------------------------------
    def _position(self):
        start = dict(self.stage_start)
        if self.in_stage:
            start["wall_before"] = start.get("wall_before", 0.0) + self.clock() - self._wall_entered
        return {
            "order": list(self.order),
            "stage_name": self.order[min(self.stage_index, len(self.order) - 1)],
            "time": self.port.time,
            "stage_index": self.stage_index,
            "in_stage": self.in_stage,
            "phase_index": self.phase_index,
            "segment": self.segment,
            "segment_done": self.segment_done,
            "stage_state": self.stage_state,
            "stage_start": start,
            "recorder": self.recorder.state(),
        }

    def _checkpoint(self):
        if self.restart_directory is None:
            return

        def write(directory):
            self.port.save(directory)
            self.recorder.save(directory)
            with open(os.path.join(directory, "driver.json"), "w") as handle:
                json.dump(self._position(), handle)

        _write_checkpoint(self.restart_directory, write)
        self._last_restart = self.clock()

    def _load(self, directory):
        with open(os.path.join(directory, "driver.json")) as handle:
            position = json.load(handle)
        if tuple(position["order"]) != self.order:
            raise ValueError(f"the checkpoint {directory} is of the stages {position['order']}, not {list(self.order)}")
        self.port.load(directory)
        self.recorder.load(directory, position["recorder"])
        self.stage_index = position["stage_index"]
        self.in_stage = position["in_stage"]
        self.phase_index = position["phase_index"]
        self.segment = position["segment"]
        self.segment_done = position["segment_done"]
        self.stage_state = position["stage_state"]
        self.stage_start = position["stage_start"]
        self.resumed_from = {"stage": self.order[min(self.stage_index, len(self.order) - 1)],
                             "time": self.port.time, "checkpoint": os.path.basename(directory)}
        if self.in_stage and self.progress is not None:
            self.progress.start_stage(self.stage.name, self.stage.total_time(self), "s")

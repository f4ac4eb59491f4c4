"""Hard cases of the stability suite and their runs: each case runs as an ensemble of members, each member with
its half-time-step twin.

A case is the quick study (studies/quick.yaml) shrunk for CI by :data:`REDUCED` plus the overrides that make
it hard. It runs through the real protocol driver on the Numba backend's port with two additions that only
observe or branch, never change the physics:

* :class:`OverlapRun` also keeps, at every sample, per stage and contact class, the largest overlap relative to the
  radius its bound is stated in: the smaller granule of the contact for granule–granule and granule–wall
  contacts, the foil sphere for contacts with foil spheres (:data:`CONTACT_CLASSES`).
* :func:`run_member` fills once, then forks the run: the member goes on with its time step, the twin with
  half of it, through pressurise and drive. Forking keeps the packing, so the pair differs by the integration
  error of the loop and by the chaos that any perturbation of the trajectory sets off.

A DEM loop of 40 granules is chaotic: a single pair says little about the step (the stiff-granule case's pairs
moved by +16 %, −15 % and −16 % at seeds 1–3 here, by 35 % on another machine in issue 13). The half-step test therefore compares ensembles: the members of
a case are independent granule placements (seeds; the suite's seeds, shifted by ``VPPSIM_TEST_SEED_OFFSET``),
or, for an envelope without granules, time steps a few per cent apart (which change the integration error by
as little). :func:`compare_half_step` judges the members' paired differences against their own standard error,
measured in the same run, and against a stated relative bound.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from vppsim.analysis.loops import add_cycle_metrics
from vppsim.engine import driver
from vppsim.engine.backend import check_time_steps, scene_geometry
from vppsim.engine.numba.backend import NumbaBackend
from vppsim.engine.result import RunResult
from vppsim.scene.build import build_protocol, build_scene
from vppsim.scene.scene import ParticleKind, Scene
from vppsim.spec.load import dump_spec, load_spec, spec_hash
from vppsim.spec.study import StudySpec
from vppsim.store.dataset import result_to_dataset
from vppsim_tests_ensembles import student_t_quantile
from vppsim_tests_seeds import seed_override

QUICK_STUDY = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"

#: The quick study shrunk for CI: an 8 mm × 12 mm envelope (~290 foil spheres, ~38 granules), a short
#: fill (under 4 g), ramp and hold, and 6 drive cycles at 40 Hz (the first two are dropped as transient).
REDUCED: tuple[str, ...] = (
    "geometry.envelope_radius=0.004",
    "geometry.envelope_height=0.012",
    "granules.count=40",
    "stages.fill.quiet_time=0.005",
    # Granules pour 2x faster under 4 g; the drive runs without gravity (the weight of ~40 granules, 0.2 N,
    # is far below the ~50 N loop force).
    "stages.fill.gravity=40",
    "stages.fill.gravity_in_drive=false",
    "loading.ramp_time=0.005",
    "loading.hold_time=0.005",
    "loading.hold_max_time=0.01",
    "excitation.frequency=40",
    "excitation.cycles=6",
)

#: One engine thread a run: `make test` runs two pytest workers on two cores, and two runs whose idle OpenMP
#: threads spin on the other's core slow each other several-fold.
ONE_THREAD = "numerics.threads=1"

#: Contact classes and the radius each one's overlap is measured in: the smaller granule of the contact, or
#: the foil sphere.
CONTACT_CLASSES: dict[str, str] = {
    "granule-granule": "granule",
    "granule-wall": "granule",
    "granule-foil": "foil",
    "foil-foil": "foil",
    "foil-wall": "foil",
}

#: Cycles dropped at the start of the drive before averaging the dissipated energy (the loop settles in).
TRANSIENT_CYCLES = 2

#: Members of an ensemble case without granules: its time step × these factors (no placement to vary). Five: with
#: three the half-step test's t quantile (31.6 at 2 degrees of freedom) left only its 25 % bound to decide, and the
#: residual test judges the ensemble's mean, whose scatter five members bring to 0.08 % (below).
ENSEMBLE_STEP_FACTORS: tuple[float, ...] = (1.0, 0.98, 0.96, 0.94, 0.92)

#: Drive cycles of a case the half-step test does not judge (fewer than 3 members): the ramp and two cycles at the
#: full amplitude carry every bound its tests assert (the drive is 80 % of a member's cost).
BOUNDS_ONLY_CYCLES = 3


@dataclasses.dataclass(frozen=True)
class HardCase:
    """A named hard case: ``overrides`` on top of the (reduced) quick study.

    ``time_step_fraction``, when set, fixes numerics.time_step to that fraction of the scene's critical step.
    ``members``:
    the size of the case's ensemble (member k: the suite's seed k, or for an envelope without granules the
    k-th of :data:`ENSEMBLE_STEP_FACTORS`); with 3 or more the half-step test judges the case, and the bound tests
    check every member. ``slow_ensemble`` marks an ensemble that costs minutes: every test of it is slow, and
    ``make test`` checks the bounds on a bounds-only variant of the case (one member, :data:`BOUNDS_ONLY_CYCLES`)."""

    name: str
    overrides: tuple[str, ...] = ()
    time_step_fraction: float | None = None
    members: int = 1
    slow_ensemble: bool = False

    @property
    def has_granules(self) -> bool:
        return "granules.count=none" not in self.overrides


#: Ensemble size of the cases with granules that the half-step test judges (5: t quantile 8.6 at a 1e-3 false
#: alarm, so the 25 % bound decides where the standard error exceeds 3 %).
ENSEMBLE = 5

HARD_CASES: tuple[HardCase, ...] = (
    HardCase("reference", members=ENSEMBLE),
    HardCase("underpressure-0.09MPa", ("loading.underpressure=0.09e6",)),
    HardCase("underpressure-0.2MPa", ("loading.underpressure=0.2e6",)),
    # Ten times stiffer granules set a 3x shorter step for the whole run: 40 s a member alone on the CI machine.
    HardCase("granule-E-x10", ("granules.young_modulus=1.0e10",)),
    HardCase("granule-E-x10-ensemble", ("granules.young_modulus=1.0e10",), members=ENSEMBLE, slow_ensemble=True),
    # t_f = 0.6 mm < 2 r_kf = 0.8 mm; Eq 6 softens compressed links by alpha = 0.5.
    HardCase("thin-foil-alpha-0.5", ("geometry.foil_thickness=0.0006", "foil.compression_factor=0.5")),
    HardCase("frictionless-granules", ("granules.friction_angle=0.0",)),
    # 10 % of the reduced 12 mm height (the full-size variant scales the amplitude to its 20 mm height).
    HardCase("amplitude-10pct", ("excitation.amplitude=0.0012",)),
    HardCase("pressure-step", ("loading.ramp_time=0.0",)),
    HardCase("polydisperse-20pct", ("granules.radius_spread=0.2",)),
    HardCase("time-step-0.9-limit", (), time_step_fraction=0.9, members=ENSEMBLE),
    # An empty envelope has nothing to lean on: under underpressure it collapses into folds (chaotic, see the
    # collapsed case); inflated by a small overpressure it is the empty envelope's steady, well-posed loop.
    HardCase(
        "no-granules", ("granules.count=none", "loading.underpressure=-0.01e6"), members=len(ENSEMBLE_STEP_FACTORS)
    ),
    HardCase("no-granules-collapsed", ("granules.count=none",)),
    # 7 granules of 2 mm in an envelope of ~7 mm inner diameter: one layer on the bottom plate.
    HardCase("single-layer", ("granules.count=7",)),
)

#: A step the suite must reject: 2 × the critical estimate, forced (the runtime guard lets it through: the estimate
#: is conservative, so the run stays bounded; 2.2 × diverges in the undamped drive), its twin at 1 ×. The numerics
#: make energy there, and the ledger shows it: residual 92 % and 83 % of the work at seeds 1-2 (their twins 0.86 %,
#: 1.08 %), while E_d, the drive's work per cycle, moved by −12 % and +6 % only: friction takes up what the step
#: makes. Three members: each decides alone.
TOO_COARSE = HardCase("time-step-2-limit", ("numerics.force_time_step=true",), time_step_fraction=2.0, members=3)


def ensemble_size(case: HardCase, reduced: bool) -> int:
    """Members the half-step test judges ``case`` on at this size: its own at reduced size; at full size only
    the reference's (a member costs minutes there), the other cases 1 (not judged)."""
    return case.members if reduced or case.name == "reference" else 1


class OverlapRun(driver.ProtocolRun):
    """A run of the protocol driver that also keeps, per (stage, contact class), the largest overlap over the
    radius the class's bound is stated in (:data:`CONTACT_CLASSES`), at every sample."""

    def __init__(self, port, protocol) -> None:
        super().__init__(port, dataclasses.asdict(protocol), scene_geometry(port.scene))
        self.largest_overlap: dict[tuple[str, str], float] = {}

    def _keep(self, stage: str, contact_class: str, ratios: np.ndarray) -> None:
        if ratios.size:
            key = (stage, contact_class)
            self.largest_overlap[key] = max(self.largest_overlap.get(key, 0.0), float(ratios.max()))

    def sample(self, stage: str) -> None:
        super().sample(stage)
        sim = self.port.sim
        granule = sim.bodies.kind == ParticleKind.GRANULE
        radius = sim.bodies.radius
        if sim.effects.granular_contact and sim.pairs.other.size:
            owner, other, overlap = sim.pairs.owner, sim.pairs.other, sim.pairs.penetration
            touching = overlap > 0.0
            both = granule[owner] & granule[other]
            self._keep(stage, "granule-granule",
                       (overlap / np.minimum(radius[owner], radius[other]))[touching & both])
            # One foil sphere at least: its radius (the foil's r_kf; a foil pair has two of them).
            foil_radius = np.where(granule[owner], radius[other], radius[owner])
            mixed = granule[owner] ^ granule[other]
            self._keep(stage, "granule-foil", (overlap / foil_radius)[touching & mixed])
            self._keep(stage, "foil-foil", (overlap / foil_radius)[touching & ~granule[owner] & ~granule[other]])
        walls = sim.walls
        active = np.concatenate([walls.active.astype(bool), [walls.cylinder[0] > 0.0]])
        wall_overlap = walls.penetration[:, active]
        if wall_overlap.size:
            ratio = wall_overlap.max(axis=1) / radius
            self._keep(stage, "granule-wall", ratio[granule & (ratio > 0.0)])
            self._keep(stage, "foil-wall", ratio[~granule & (ratio > 0.0)])


@dataclasses.dataclass
class CaseRun:
    """One run of a member: its run dataset (histories + per-cycle metrics), the largest overlaps
    {(stage, contact class): overlap / radius}, the granule heights above the bottom plate at the end of the
    fill [m] and the fill's impact bound on granule overlaps (:func:`fill_impact_overlap`)."""

    dataset: xr.Dataset
    largest_overlap: dict[tuple[str, str], float]
    granule_radius: float
    time_step: float
    time_step_limit: float
    granule_heights_after_fill: np.ndarray
    fill_impact_bound: float

    @property
    def completed(self) -> bool:
        return bool(int(self.dataset.attrs["completed"]))

    def overlaps_by_class(self, stages: tuple[str, ...] | None = None) -> dict[str, float]:
        """{contact class: largest overlap / its radius} over ``stages`` (default: all)."""
        result: dict[str, float] = {}
        for (stage, contact_class), value in self.largest_overlap.items():
            if stages is None or stage in stages:
                result[contact_class] = max(result.get(contact_class, 0.0), value)
        return result

    def energy_residual_over_work(self) -> float:
        """max |energy residual| over the run ÷ the work put in at its largest (max over the samples of |gravity| +
        |pressure| + |drive| work). Not the work at the end: an elastic envelope returns most of the drive's work
        each cycle (the empty envelope's drive work swings to 13 mJ and ends at 3 mJ), while the ledger's
        integration error grows with what it integrated."""
        ds = self.dataset
        work = sum(np.abs(ds[name].values) for name in ("gravity_work", "pressure_work", "drive_work"))
        return float(np.abs(ds["energy_residual"].values).max()) / float(work.max())

    def steady_dissipated_energies(self) -> np.ndarray:
        """Dissipated energy [J] of each drive cycle after the first :data:`TRANSIENT_CYCLES`."""
        return np.asarray(self.dataset["dissipated_energy"].values[TRANSIENT_CYCLES:], dtype=np.float64)

    def steady_dissipated_energy(self) -> float:
        """Mean dissipated energy per steady cycle [J]."""
        return float(self.steady_dissipated_energies().mean())


@dataclasses.dataclass
class Member:
    """One member of a case: the run with the case's step and its half-step twin, forked after one fill.

    A member the half-step test judges (``judged``: its case's ensemble has 3 or more) runs its twin with the run.
    Another runs its twin only when a test asks for :attr:`twin` (the residual test, where the run's residual
    exceeds its bound): the twin is two thirds of a member's cost, and its bounds, at half the step, are those
    of an easier run."""

    label: str
    run: CaseRun
    judged: bool
    _twin: CaseRun | Callable[[], CaseRun]

    @property
    def twin(self) -> CaseRun:
        """The half-step twin, run now if it was deferred."""
        if not isinstance(self._twin, CaseRun):
            self._twin = self._twin()
        return self._twin

    @property
    def runs(self) -> tuple[CaseRun, ...]:
        """The runs the bound tests check: the run and, for a judged member, its twin."""
        return (self.run, self.twin) if self.judged else (self.run,)


def _dataset(result: RunResult, spec: StudySpec) -> xr.Dataset:
    dataset = result_to_dataset(
        result, spec_yaml=dump_spec(spec), spec_hash=spec_hash(spec), study_name=spec.name, seed=spec.numerics.seed
    )
    return add_cycle_metrics(dataset) if result.completed else dataset


class _ForkingRun:
    """An :class:`OverlapRun` of a case, run to the end of the fill, that can be forked and finished."""

    def __init__(self, spec: StudySpec) -> None:
        self.scene, self.protocol = build_scene(spec), build_protocol(spec)
        self.port = NumbaBackend().port(self.scene, self.protocol)
        self.run = OverlapRun(self.port, self.protocol)
        self.started = time.perf_counter()

    def start(self) -> None:
        completed, failure = self.run.run(until="fill")
        if failure:
            raise RuntimeError(f"the shared fill failed: {failure}")

    def scale_time_step(self, factor: float) -> None:
        """The stages after the fill run with their time steps x ``factor`` (the driver gives the port each
        stage's numerics when the stage begins)."""
        for name, numerics in self.run.protocol["stage_numerics"].items():
            if name != "fill":
                numerics["time_step"] *= factor
        self.port.attrs["time_step"] = self.run.protocol["stage_numerics"]["oscillate"]["time_step"]

    def finish(self) -> RunResult:
        completed, failure = self.run.run()
        return self.port.result(self.run, self.started, completed=completed, failure=failure)


def case_spec(case: HardCase, *, reduced: bool = True, seed: int = 1, extra: tuple[str, ...] = ()) -> StudySpec:
    """The validated spec of ``case`` (reduced for CI unless ``reduced`` is False) with the suite's seed ``seed``,
    plus ``extra`` overrides."""
    case_overrides = case.overrides
    if not reduced and case.name == "amplitude-10pct":
        case_overrides = ("excitation.amplitude=0.002",)  # 10 % of the quick study's 20 mm
    if reduced and case.members < 3:
        case_overrides = case_overrides + (f"excitation.cycles={BOUNDS_ONLY_CYCLES}",)
    overrides = (REDUCED if reduced else ()) + (ONE_THREAD, seed_override(seed)) + case_overrides + extra
    spec = load_spec(QUICK_STUDY, overrides)
    if case.time_step_fraction is not None:
        critical = stage_stability_limits(spec)[0]
        spec = load_spec(QUICK_STUDY, overrides + (f"numerics.time_step={case.time_step_fraction * critical!r}",))
    return spec


def stage_stability_limits(spec: StudySpec) -> tuple[float, float]:
    """(smallest, largest) stability limit [s] over the stages of ``spec``, each at its stage's masses."""
    scene = build_scene(spec)
    limits = [limit for _, limit in check_time_steps(scene, build_protocol(spec, scene)).values()]
    return min(limits), max(limits)


def fill_impact_overlap(scene: Scene, gravity: float) -> float:
    """The deepest granule overlap, over the smaller granule's radius, that the pour can make without energy being
    created: two granules meeting head-on, each at the speed v = √(2 g Δz) of a fall from the highest seeded
    granule to the bottom plate, on an undamped linear contact. The smaller granule (radius r, mass m) against
    any partner or wall: k_n ≥ E r and m_eff ≤ m, so the overlap u = 2 v √(m_eff / k_n) ≤ 2 v √(m / (E r)).
    The physical masses of ``scene`` give the bound at any mass scaling S of the fill: the physical weight
    accelerates S m at g / S, so v² ∝ 1 / S and v² m S does not change. 0 without granules."""
    granule = scene.kind == ParticleKind.GRANULE
    if not granule.any():
        return 0.0
    bottom = min(plane.point[2] for plane in scene.planes)
    speed = math.sqrt(2.0 * gravity * float(scene.positions[granule, 2].max() - bottom))
    young = scene.materials.young_modulus[scene.material[granule]]
    radius, mass = scene.radii[granule], scene.masses[granule]
    return float(np.max(2.0 * speed * np.sqrt(mass / (young * radius)) / radius))


def _finish(branch: _ForkingRun, spec: StudySpec, heights: np.ndarray, fill_impact_bound: float) -> CaseRun:
    """Pressurise and drive ``branch`` (a filled runner of ``spec``) and pack its run."""
    result = branch.finish()
    return CaseRun(
        dataset=_dataset(result, spec),
        largest_overlap=dict(branch.run.largest_overlap),
        granule_radius=spec.granules.radius,
        time_step=branch.port.time_step,
        time_step_limit=branch.port.time_step_limit,
        granule_heights_after_fill=heights,
        fill_impact_bound=fill_impact_bound,
    )


def run_member(spec: StudySpec, label: str, step_factor: float, judged: bool) -> Member:
    """Fill ``spec`` once, then run it with its time step × ``step_factor`` and its twin with half of that (the
    twin deferred unless ``judged``: :class:`Member`)."""
    runner = _ForkingRun(spec)
    impact = fill_impact_overlap(runner.scene, runner.protocol.gravity)
    runner.start()
    runner.scale_time_step(step_factor)
    bodies = runner.port.sim.bodies
    granules = bodies.kind == ParticleKind.GRANULE
    bottom = min(plane.point[2] for plane in runner.scene.planes)
    heights = bodies.position[granules, 2] - bottom
    twin = copy.deepcopy(runner)
    twin.scale_time_step(0.5)
    finish_twin = functools.partial(_finish, twin, spec, heights.copy(), impact)
    run = _finish(runner, spec, heights.copy(), impact)
    return Member(label, run, judged, finish_twin() if judged else finish_twin)


def run_member_of(case: HardCase, index: int, reduced: bool = True) -> Member:
    """Member ``index`` of ``case`` (0-based): the suite's seed index + 1, or the index-th step factor."""
    judged = ensemble_size(case, reduced) >= 3
    if case.has_granules:
        seed = index + 1
        return run_member(case_spec(case, reduced=reduced, seed=seed), f"seed {seed}", 1.0, judged)
    factor = ENSEMBLE_STEP_FACTORS[index]
    return run_member(case_spec(case, reduced=reduced), f"step x {factor}", factor, judged)


class CaseRuns:
    """Session cache of members: each (case, size, member) runs once, whichever test asks first."""

    def __init__(self) -> None:
        self._members: dict[tuple[str, bool, int], Member] = {}

    def members(self, case: HardCase, reduced: bool = True, count: int = 1) -> list[Member]:
        """The first ``count`` members of ``case`` at this size."""
        for index in range(count):
            key = (case.name, reduced, index)
            if key not in self._members:
                self._members[key] = run_member_of(case, index, reduced)
        return [self._members[(case.name, reduced, index)] for index in range(count)]

    def ensemble(self, case: HardCase, reduced: bool = True) -> list[Member]:
        """The members the half-step test judges (:func:`ensemble_size`)."""
        return self.members(case, reduced, ensemble_size(case, reduced))

    def checked(self, case: HardCase, reduced: bool = True) -> list[Member]:
        """The members the bound tests check: the whole ensemble (:func:`ensemble_size`)."""
        return self.ensemble(case, reduced)


#: Probability that the half-step test fails a case whose loop does not depend on the step (two-sided).
FALSE_ALARM = 1e-3

#: Halving the step must not change the mean E_d by more than this (relative), whatever the noise: the bound an
#: ensemble of 8 noisy members can hold without false alarms. Measured standard errors: reference 2.7 %, 0.9 limit
#: 5.4 %, empty envelope 1.9 % (25 % is 4.6 or more of them); the stiff granules (slow) 7.4 %, where 25 % is 3.4 of
#: them, a false alarm about once in a hundred runs.
HALF_STEP_BOUND = 0.25


@dataclasses.dataclass(frozen=True)
class HalfStepComparison:
    """The paired comparison of a case's members with their half-step twins.

    ``change``: mean over members of (E_d twin − E_d run), over the members' mean E_d; ``standard_error``: its
    standard error from the spread of the paired differences; ``limit``: the t quantile of :data:`FALSE_ALARM`
    × that standard error — a change beyond it is a step dependence, not chaos."""

    energies: tuple[float, ...]
    twin_energies: tuple[float, ...]
    change: float
    standard_error: float
    limit: float

    @property
    def within_noise(self) -> bool:
        return abs(self.change) <= self.limit

    @property
    def within_bound(self) -> bool:
        return abs(self.change) <= HALF_STEP_BOUND

    @property
    def passes(self) -> bool:
        return self.within_noise and self.within_bound


def compare_half_step(members: list[Member]) -> HalfStepComparison:
    """Paired comparison of the steady E_d of each member's run and twin (at least 3 members)."""
    energies = np.array([member.run.steady_dissipated_energy() for member in members])
    twins = np.array([member.twin.steady_dissipated_energy() for member in members])
    n = energies.size
    if n < 3:
        raise ValueError(f"an ensemble needs at least 3 members, got {n}")
    mean = energies.mean()
    differences = (twins - energies) / abs(mean)
    standard_error = float(differences.std(ddof=1) / math.sqrt(n))
    limit = student_t_quantile(1.0 - FALSE_ALARM / 2, n - 1) * standard_error
    return HalfStepComparison(
        tuple(energies.tolist()), tuple(twins.tolist()), float(differences.mean()), standard_error, float(limit)
    )


def describe(case: HardCase, members: list[Member]) -> dict[str, Any]:
    """The numbers of a case, for messages and the report."""
    def energies(case_run: CaseRun) -> list[float]:
        if "dissipated_energy" not in case_run.dataset:
            return []  # stopped before a full cycle
        return [round(float(value), 7) for value in case_run.steady_dissipated_energies()]

    first = members[0].run
    overlaps: dict[str, float] = {}
    for member in members:
        for run in member.runs:
            for name, value in run.overlaps_by_class().items():
                overlaps[name] = max(overlaps.get(name, 0.0), round(value, 5))
    return {
        "case": case.name,
        "members": [member.label for member in members],
        "completed": [run.completed for member in members for run in member.runs].count(True),
        "time_step / limit": first.time_step / first.time_step_limit,
        "largest overlap / radius by class": overlaps,
        "largest residual / work": max(run.energy_residual_over_work() for member in members for run in member.runs),
        "E_d per cycle [J] (first member's runs)": [energies(run) for run in members[0].runs],
        "failures": sorted({run.dataset.attrs["failure"][:90] for member in members for run in member.runs} - {""}),
        "escaped": max(int(np.nanmax(run.dataset["escaped_granules"].values)) for m in members for run in m.runs),
    }

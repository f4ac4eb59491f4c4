"""Hard cases of the stability suite and their runs: each case runs once, with its half-time-step twin.

A case is the quick study (studies/quick.yaml) shrunk for CI by :data:`REDUCED` plus the overrides that make
it hard. It runs through the real engine stages (:class:`StageRunner` of the Numba backend) with two
additions that only observe or branch, never change the physics:

* :class:`OverlapRecorder` also keeps, per stage, the largest *absolute* overlap [m] of each contact class
  (granule–granule, granule–foil, foil–foil, granule–wall, foil–wall) at every sample; run.nc's
  ``max_overlap_ratio`` divides by the smaller radius of each contact (r_kf for foil contacts), which is not
  the "1 % of r_kg" the suite asserts.
* :func:`run_with_half_step_twin` fills once, then forks the runner: the case goes on with its time step,
  the twin with half of it, through pressurise and drive. Pouring the granules with another step gives
  another random packing (as another seed would); forking keeps the packing, so the twin's difference is
  the integration error of the loop. The seed-to-seed spread is measured separately (the seed_spread
  fixture), and for the cases without granules the spread over time steps within 3 % of the case's
  (:func:`steady_energies_near_the_time_step`, the time_step_jitter_spread fixture).
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from vppsim.analysis.loops import add_cycle_metrics
from vppsim.engine.numba.backend import StageRunner
from vppsim.engine.numba.recorder import HistoryRecorder
from vppsim.engine.result import RunResult
from vppsim.scene.build import build_protocol, build_scene
from vppsim.scene.scene import ParticleKind
from vppsim.scene.timestep import critical_time_step
from vppsim.spec.load import dump_spec, load_spec, spec_hash
from vppsim.spec.study import StudySpec
from vppsim.store.dataset import result_to_dataset

QUICK_STUDY = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"

#: The quick study shrunk for CI: an 8 mm × 12 mm envelope (~290 foil spheres, ~38 granules), a short
#: fill (under 4 g), ramp and hold, and 3 drive cycles at 40 Hz (the first is dropped as transient).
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
    "excitation.cycles=3",
)

CONTACT_CLASSES: tuple[str, ...] = ("granule-granule", "granule-foil", "foil-foil", "granule-wall", "foil-wall")

#: Cycles dropped at the start of the drive before averaging the dissipated energy (the loop settles in).
TRANSIENT_CYCLES = 1


@dataclasses.dataclass(frozen=True)
class HardCase:
    """A named hard case: ``overrides`` on top of the (reduced) quick study. ``time_step_fraction``, when
    set, fixes numerics.time_step to that fraction of the scene's critical step."""

    name: str
    overrides: tuple[str, ...] = ()
    time_step_fraction: float | None = None


HARD_CASES: tuple[HardCase, ...] = (
    HardCase("reference"),
    HardCase("underpressure-0.09MPa", ("loading.underpressure=0.09e6",)),
    HardCase("underpressure-0.2MPa", ("loading.underpressure=0.2e6",)),
    HardCase("granule-E-x10", ("granules.young_modulus=1.0e10",)),
    # t_f = 0.6 mm < 2 r_kf = 0.8 mm; Eq 6 softens compressed links by alpha = 0.5.
    HardCase("thin-foil-alpha-0.5", ("geometry.foil_thickness=0.0006", "foil.compression_factor=0.5")),
    HardCase("frictionless-granules", ("granules.friction_angle=0.0",)),
    # 10 % of the reduced 12 mm height (the full-size variant scales the amplitude to its 20 mm height).
    HardCase("amplitude-10pct", ("excitation.amplitude=0.0012",)),
    HardCase("pressure-step", ("loading.ramp_time=0.0",)),
    HardCase("polydisperse-20pct", ("granules.radius_spread=0.2",)),
    HardCase("time-step-0.9-limit", (), time_step_fraction=0.9),
    # An empty envelope has nothing to lean on: under underpressure it collapses into folds (chaotic, see the
    # collapsed case); inflated by a small overpressure it is the empty envelope's steady, well-posed loop.
    HardCase("no-granules", ("granules.count=none", "loading.underpressure=-0.01e6")),
    HardCase("no-granules-collapsed", ("granules.count=none",)),
    # 7 granules of 2 mm in an envelope of ~7 mm inner diameter: one layer on the bottom plate.
    HardCase("single-layer", ("granules.count=7",)),
)


class OverlapRecorder(HistoryRecorder):
    """A HistoryRecorder that also keeps the largest absolute overlap [m] per (stage, contact class)."""

    def __init__(self, simulation, attrs: dict) -> None:
        super().__init__(simulation, attrs)
        self.largest_overlap: dict[tuple[str, str], float] = {}

    def _keep(self, stage: str, contact_class: str, overlaps: np.ndarray) -> None:
        assert contact_class in CONTACT_CLASSES, contact_class
        if overlaps.size:
            key = (stage, contact_class)
            self.largest_overlap[key] = max(self.largest_overlap.get(key, 0.0), float(overlaps.max()))

    def sample(self, stage: str, underpressure: float) -> None:
        super().sample(stage, underpressure)
        sim = self.simulation
        granule = sim.bodies.kind == ParticleKind.GRANULE
        if sim.effects.granular_contact and sim.pairs.other.size:
            owner, other, overlap = sim.pairs.owner, sim.pairs.other, sim.pairs.penetration
            touching = overlap > 0.0
            granules_in_pair = granule[owner].astype(int) + granule[other].astype(int)
            for contact_class, count in (("granule-granule", 2), ("granule-foil", 1), ("foil-foil", 0)):
                self._keep(stage, contact_class, overlap[touching & (granules_in_pair == count)])
        walls = sim.walls
        active = np.concatenate([walls.active.astype(bool), [walls.cylinder[0] > 0.0]])
        wall_overlap = walls.penetration[:, active]
        if wall_overlap.size:
            largest = wall_overlap.max(axis=1)
            self._keep(stage, "granule-wall", largest[granule & (largest > 0.0)])
            self._keep(stage, "foil-wall", largest[~granule & (largest > 0.0)])


@dataclasses.dataclass
class CaseRun:
    """One run of a case: its run dataset (histories + per-cycle metrics), the largest absolute overlaps
    {(stage, contact class): m}, the granule radius r_kg [m] and the granule heights above the bottom plate
    at the end of the fill [m]."""

    dataset: xr.Dataset
    largest_overlap: dict[tuple[str, str], float]
    granule_radius: float
    time_step: float
    time_step_limit: float
    granule_heights_after_fill: np.ndarray

    @property
    def completed(self) -> bool:
        return bool(int(self.dataset.attrs["completed"]))

    def overlap_over_granule_radius(self) -> float:
        """Largest overlap of any contact, any stage, divided by r_kg."""
        return max(self.largest_overlap.values(), default=0.0) / self.granule_radius

    def overlaps_by_class(self) -> dict[str, float]:
        """{contact class (of :data:`CONTACT_CLASSES`): largest overlap / r_kg} over all stages."""
        result = {}
        for (stage, contact_class), value in self.largest_overlap.items():
            result[contact_class] = max(result.get(contact_class, 0.0), value / self.granule_radius)
        return result

    def energy_residual_over_work(self) -> float:
        """max |energy residual| over the run ÷ the work put in (|gravity| + |pressure| + |drive| work at the end)."""
        ds = self.dataset
        work = sum(abs(float(ds[name].values[-1])) for name in ("gravity_work", "pressure_work", "drive_work"))
        return float(np.abs(ds["energy_residual"].values).max()) / work

    def steady_dissipated_energies(self) -> np.ndarray:
        """Dissipated energy [J] of each drive cycle after the first :data:`TRANSIENT_CYCLES`."""
        return np.asarray(self.dataset["dissipated_energy"].values[TRANSIENT_CYCLES:], dtype=np.float64)


def _dataset(result: RunResult, spec: StudySpec) -> xr.Dataset:
    dataset = result_to_dataset(
        result, spec_yaml=dump_spec(spec), spec_hash=spec_hash(spec), study_name=spec.name, seed=spec.numerics.seed
    )
    return add_cycle_metrics(dataset) if result.completed else dataset


class _ForkingRunner(StageRunner):
    """StageRunner with the stages of :meth:`StageRunner.run` split at the end of the fill."""

    def start(self) -> None:
        self.recorder = OverlapRecorder(self.sim, self.recorder.attrs)
        filled = self.run_stages(("build", "fill"))
        if filled.failure:
            raise RuntimeError(f"the shared fill failed: {filled.failure}")

    def scale_time_step(self, factor: float) -> None:
        self.time_step *= factor
        self.sim.params = self.sim.params._replace(time_step=self.time_step)
        self.recorder.attrs["time_step"] = self.time_step

    def finish(self) -> RunResult:
        return self.run_stages(("pressurise", "oscillate"))


def case_spec(case: HardCase, *, reduced: bool = True, extra: tuple[str, ...] = ()) -> StudySpec:
    """The validated spec of ``case`` (reduced for CI unless ``reduced`` is False), plus ``extra`` overrides."""
    case_overrides = case.overrides
    if not reduced and case.name == "amplitude-10pct":
        case_overrides = ("excitation.amplitude=0.002",)  # 10 % of the quick study's 20 mm
    overrides = (REDUCED if reduced else ()) + case_overrides + extra
    spec = load_spec(QUICK_STUDY, overrides)
    if case.time_step_fraction is not None:
        critical = critical_time_step(build_scene(spec), spec.numerics)["critical"]
        spec = load_spec(QUICK_STUDY, overrides + (f"numerics.time_step={case.time_step_fraction * critical!r}",))
    return spec


def _filled(spec: StudySpec) -> _ForkingRunner:
    """A runner of ``spec`` that has built the scene and run the fill."""
    runner = _ForkingRunner(build_scene(spec), build_protocol(spec), None, None, {})
    runner.start()
    return runner


def _finish(branch: _ForkingRunner, spec: StudySpec, granule_heights_after_fill: np.ndarray) -> CaseRun:
    """Pressurise and drive ``branch`` (a filled runner of ``spec``) and pack its run."""
    result = branch.finish()
    return CaseRun(
        dataset=_dataset(result, spec),
        largest_overlap=dict(branch.recorder.largest_overlap),
        granule_radius=spec.granules.radius,
        time_step=branch.time_step,
        time_step_limit=branch.time_step_limit,
        granule_heights_after_fill=granule_heights_after_fill,
    )


def run_with_half_step_twin(spec: StudySpec) -> tuple[CaseRun, CaseRun]:
    """Run ``spec`` and its twin that halves the time step after the (shared) fill; returns (case, twin)."""
    runner = _filled(spec)
    granules = runner.sim.bodies.kind == ParticleKind.GRANULE
    bottom = min(plane.point[2] for plane in runner.scene.planes)
    heights = runner.sim.bodies.position[granules, 2] - bottom
    twin = copy.deepcopy(runner)
    twin.scale_time_step(0.5)
    return _finish(runner, spec, heights.copy()), _finish(twin, spec, heights.copy())


def run_single(spec: StudySpec) -> CaseRun:
    """Run ``spec`` through all stages once, without a twin (for the seed-to-seed spread)."""
    return _finish(_filled(spec), spec, np.empty(0))


def steady_energies_near_the_time_step(spec: StudySpec, factors: tuple[float, ...]) -> dict[float, float]:
    """Mean steady dissipated energy [J] of ``spec`` run with its time step × each of ``factors`` after one
    shared fill: {factor: E_d}. Factors a few per cent from 1 change the integration error by as little; what
    they move E_d by is the system's sensitivity to any small perturbation (chaos), not convergence."""
    runner = _filled(spec)
    energies = {}
    for factor in factors:
        branch = copy.deepcopy(runner)
        branch.scale_time_step(factor)
        run = _finish(branch, spec, np.empty(0))
        if not run.completed:
            raise RuntimeError(f"the run at {factor} x the time step stopped: {run.dataset.attrs['failure']}")
        energies[factor] = float(run.steady_dissipated_energies().mean())
    return energies


class CaseRuns:
    """Session cache: each (case, size) runs once with its twin, whichever test asks first."""

    def __init__(self) -> None:
        self._runs: dict[tuple[str, bool], tuple[CaseRun, CaseRun]] = {}

    def get(self, case: HardCase, reduced: bool = True) -> tuple[CaseRun, CaseRun]:
        key = (case.name, reduced)
        if key not in self._runs:
            self._runs[key] = run_with_half_step_twin(case_spec(case, reduced=reduced))
        return self._runs[key]


def describe(case: HardCase, run: CaseRun, twin: CaseRun) -> dict[str, Any]:
    """The numbers of a case, for messages and the report."""
    def energies(case_run: CaseRun) -> list[float]:
        if "dissipated_energy" not in case_run.dataset:
            return []  # stopped before a full cycle
        return [round(float(value), 7) for value in case_run.steady_dissipated_energies()]

    return {
        "case": case.name,
        "completed": (run.completed, twin.completed),
        "time_step / limit": run.time_step / run.time_step_limit,
        "overlap / r_kg by class": {k: round(v, 5) for k, v in run.overlaps_by_class().items()},
        "twin overlap / r_kg": round(twin.overlap_over_granule_radius(), 5),
        "residual / work": (run.energy_residual_over_work(), twin.energy_residual_over_work()),
        "E_d per cycle [J]": (energies(run), energies(twin)),
        "failure": (run.dataset.attrs["failure"][:90], twin.dataset.attrs["failure"][:90]),
        "escaped": int(np.nanmax(run.dataset["escaped_granules"].values)),
    }

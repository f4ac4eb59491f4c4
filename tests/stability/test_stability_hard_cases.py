"""Hard cases stay numerically sound: no NaN, no escaped granule, overlaps within their bounds, the energy
ledger closed to 1 % of the work, and the loop independent of the time step.

Each case (tests/stability/hard_cases.py: HARD_CASES) is the quick study reduced for CI plus the overrides
that make it hard; its members run with their half-time-step twins (session cache). The full-size variants
(the unreduced quick study) are marked slow. Every bound is asserted in every case and member, and in the twins of
the ensembles the half-step test judges; a case with one member runs its twin only where the residual test needs
it (hard_cases.Member): at half the step its bounds are those of an easier run, and it cost two thirds of the case.

**Overlaps** (the decision of issue 8), in every stage's samples:

* granule–granule and granule–plate contacts under load (pressurise, drive) below 1 % of the smaller granule's
  radius of the contact at the quick study's load (0.06 MPa, 0.4 mm), the bound scaled by how much harder a case
  loads (:func:`load_factor`; a linear contact's overlap over its radius is F / (E r²)). A run's largest overlap is
  an extreme value, and the maximum over more runs only grows: the bound holds for the median run of a case's
  members and twins, and twice the bound for every run (seeds 201–208: the reference's runs reached 1.09 % once
  among 16). Measured: the 10 %-strain case, driven 3 × as far, pressed a granule into the driven plate by 1.5 %
  at seed 101 (bound 3 %); at 0.2 MPa a granule–plate contact reached 0.93 % at seed 1 (any stage), the full-size
  case 1.22 % in the previous session's run (bound 3.3 %); the polydisperse case's 0.8 r_kg granules 0.96 % on
  the plate (bound 1.56 %);
* the same contacts while the granules pour: their deepest overlaps are impacts, not load (the polydisperse
  case's 1.6 % of a 0.8 r_kg granule, granules of 100 × their mass falling under the reduced scene's 4 g), so
  the bound is the overlap of a head-on impact at free-fall speed on an undamped contact
  (hard_cases.fill_impact_overlap; 7.9 % for that case), which a pour that creates no energy cannot pass;
* contacts with foil spheres below 15 % of the foil sphere's radius r_kf. The foil of Eq 2 is soft by design (a
  granule on a foil sphere: k_n = 1.5e5 N/m in the quick study, against 1e6 N/m between two granules), so the
  driven top rings indent the outer granules into it by several per cent of r_kf (up to 9 % here, Table 1 at
  0.06 MPa: 12.6 %), and at that depth the net still keeps a granule out of its gaps: a granule of
  r_kg ≥ 2 r_kf passes between two foil spheres only past an overlap of about r_kf.

**The time step.** A loop of 40 granules is chaotic: its E_d moves by 10–20 % between granule placements and
between cycles, so one run and its half-step twin cannot tell a step dependence from noise (the stiff-granule case's
pairs moved by +16 %, −15 % and −16 % at seeds 1–3 here). An ensemble case (``HardCase.members`` ≥ 3) runs members — granule
placements (seeds 1–5, shifted with the suite's seed offset), or for the empty envelope time steps 0–4 %
shorter — and each member forks into the case's step and half of it after one shared fill. The paired
differences of the steady E_d (cycles 3–6) decide (:func:`compare_half_step`): the mean change must be within
the t quantile of a 1e-3 false-alarm probability times its standard error (measured from the members in the
same run, on the same machine), and within 25 % (hard_cases.HALF_STEP_BOUND). E_d is the drive's work per cycle,
and friction takes up energy a bad step makes, so E_d alone is a weak judge of the step: at 2 × the critical
estimate (:data:`TOO_COARSE`, forced) it moves by −12 % and +6 %, while the ledger's residual reaches 92 % and 83 %
of the work; the residual bound rejects that step. The collapsing empty envelope is not judged by it: its folds are chaotic without a placement to vary
(E_d over steps 0–3 % shorter spread by 82 %), so no ensemble of affordable size resolves 25 %. The stiff-granule
case's ensemble costs 25 s a member (its step is 3 × shorter) and is marked slow; ``make test`` checks its bounds
on a bounds-only variant. A case the half-step test does not judge (one member) drives 3 cycles, the ramp and two
at full amplitude (hard_cases.BOUNDS_ONLY_CYCLES): its bounds need no steady E_d.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vppsim.spec.load import load_spec
from vppsim.spec.study import NumericsSpec
from vppsim_tests_ensembles import student_t_quantile
from vppsim_tests_stability_hard_cases import (
    CONTACT_CLASSES,
    HARD_CASES,
    QUICK_STUDY,
    TOO_COARSE,
    case_spec,
    compare_half_step,
    describe,
    ensemble_size,
)

#: Bounds on the overlap over the radius it is measured in (hard_cases.CONTACT_CLASSES): granule contacts under
#: load, contacts with foil spheres in any stage.
GRANULE_OVERLAP_BOUND = 0.01
FOIL_OVERLAP_BOUND = 0.15
LOADED_STAGES = ("pressurise", "oscillate")

#: The quick study, whose load (underpressure 0.06 MPa, drive amplitude 0.4 mm) the granule bound is stated at.
QUICK = load_spec(QUICK_STUDY)


def load_factor(case, reduced: bool) -> float:
    """How much harder than the quick study ``case`` loads its granules (≥ 1): its underpressure and drive
    amplitude over the quick study's, where larger, and (r_kg / smallest radius)² for a size spread. On the linear
    law an overlap is the contact force over k_n = E r, so u / r = F / (E r²): the forces of a confined, driven
    packing grow with the confining pressure and the imposed displacement, and the same force presses a smaller
    granule deeper relative to its radius. The granule bound stated at the quick study's load scales with it."""
    spec = case_spec(case, reduced=reduced)
    pressure = max(1.0, spec.loading.underpressure / QUICK.loading.underpressure)
    amplitude = max(1.0, spec.excitation.amplitude / QUICK.excitation.amplitude)
    return pressure * amplitude / (1.0 - spec.granules.radius_spread) ** 2


RESIDUAL_LIMIT = 0.01  # of the work put in (CaseRun.energy_residual_over_work)
#: Where the default step leaves a residual above RESIDUAL_LIMIT, the half step must shrink it by at least this
#: factor. The ledger books friction per step (Yade's plastic dissipation) while the leapfrog applies the force over
#: the neighbouring half steps, so every stick-slip transition leaves an error of the order of F_s v dt: a residual
#: first order in dt (halving the step halves it), which the undamped drive's rattling contacts accumulate. A
#: missing or double-counted term does not shrink with the step: the work of the shear kinematics, before the
#: ledger booked it, left the 10 %-strain case at −3.0 %, −2.5 %, −3.0 % of the work at 1, 1/2 and 1/4 of its
#: step (booked: 0.29 %, 0.53 %). The undamped 400-granule column: 0.84 %, 0.67 %, 0.42 % at 1, 1/2, 1/4 of its
#: step.
RESIDUAL_CONVERGENCE = 1.3
#: numerics.time_step_safety's default, the step RESIDUAL_LIMIT is stated at
DEFAULT_TIME_STEP_SAFETY = NumericsSpec().time_step_safety


def _cases(test: str) -> list:
    """(case, reduced) parameters of ``test``: every hard case at both sizes (the half-step test: those with an
    ensemble), the full size and slow ensembles marked slow; one xdist group per case and size, so the cases
    spread over the workers and each member runs once."""
    parameters = []
    for reduced, size in ((True, "reduced"), (False, "full")):
        for case in HARD_CASES:
            half_step = test == "time-step"
            if half_step and ensemble_size(case, reduced) < 3:
                continue
            if not reduced and case.slow_ensemble:
                continue  # at full size the case runs once, as its bounds-only variant
            marks = [pytest.mark.xdist_group(f"stability-{size}-{case.name}")]
            if not reduced or case.slow_ensemble:
                marks.append(pytest.mark.slow)
            parameters.append(pytest.param(case, reduced, id=f"{size}-{case.name}", marks=marks))
    return parameters


def _runs(case_runs, case, reduced):
    return [run for member in case_runs.checked(case, reduced) for run in member.runs]


@pytest.mark.parametrize(("case", "reduced"), _cases("complete"))
def test_no_nan_and_run_completes(case_runs, case, reduced):
    """Every run finishes (no guard trip) and every recorded history is finite (the histories on ``time``: a cycle
    metric may be NaN where it is not defined, as the foil's share of a stroke inside the drive's ramp)."""
    for run in _runs(case_runs, case, reduced):
        assert run.completed, run.dataset.attrs["failure"]
        for name, variable in run.dataset.data_vars.items():
            if variable.dtype.kind == "f" and "time" in variable.dims:
                assert np.isfinite(variable.values).all(), f"{name} has NaN/inf in case {case.name}"


@pytest.mark.parametrize(("case", "reduced"), _cases("escape"))
def test_no_granule_escapes(case_runs, case, reduced):
    """No granule centre leaves the envelope (radially, below the bottom plate, above the top plate)."""
    for run in _runs(case_runs, case, reduced):
        assert int(np.max(run.dataset["escaped_granules"].values)) == 0


@pytest.mark.parametrize(("case", "reduced"), _cases("overlap"))
def test_overlaps_stay_within_their_bounds(case_runs, case, reduced):
    """Largest overlap of every contact class at the recorded samples: granule–granule and granule–plate contacts
    under load (pressurise, drive) below 1 % of the smaller granule's radius × the case's :func:`load_factor` in the
    median run and below twice that in every run; while the granules pour, below the overlap a head-on impact at
    free-fall speed makes; contacts with foil spheres below 15 % of r_kf, in every stage of every run."""
    runs = _runs(case_runs, case, reduced)
    loaded_bound = GRANULE_OVERLAP_BOUND * load_factor(case, reduced)
    numbers = describe(case, case_runs.checked(case, reduced))
    for run in runs:
        for contact_class, overlap in run.overlaps_by_class().items():
            if CONTACT_CLASSES[contact_class] == "foil":
                assert overlap < FOIL_OVERLAP_BOUND, (contact_class, overlap, numbers)
        for contact_class, overlap in run.overlaps_by_class(("fill",)).items():
            if CONTACT_CLASSES[contact_class] == "granule":
                assert overlap < run.fill_impact_bound, (contact_class, "fill", overlap, run.fill_impact_bound, numbers)
    for contact_class in (name for name, radius in CONTACT_CLASSES.items() if radius == "granule"):
        loaded = np.array([run.overlaps_by_class(LOADED_STAGES).get(contact_class, 0.0) for run in runs])
        assert np.median(loaded) < loaded_bound, (contact_class, loaded.tolist(), loaded_bound, numbers)
        assert loaded.max() < 2.0 * loaded_bound, (contact_class, loaded.tolist(), loaded_bound, numbers)


@pytest.mark.parametrize(("case", "reduced"), _cases("residual"))
def test_energy_residual_is_below_one_percent_of_the_work_or_the_step_s(case_runs, case, reduced):
    """max |work in − (Δ stored + dissipated)| over the run below 1 % of the work of gravity, pressure and drive,
    or, where the default step leaves more, RESIDUAL_CONVERGENCE times smaller at half the step in every member
    and below 1 % there on the ensemble's mean: the ledger's integration error, not a term it misses (a member
    the half-step test does not judge runs its twin only then; an ensemble's twins are all held to the mean). The mean,
    not each member, because a chaotic member's residual scatters: the inflated empty envelope's half-step
    residual was 0.53–1.06 % over six members on two engine versions (mean 0.83 %, standard deviation 0.18 %;
    1.7–3.2 % at its default step), so one member in six exceeded 1 % while every one shrank by 1.6–3.6 times.
    A case run at a fraction f of the stability limit (0.9) has its residual bound scaled by the step,
    1 % × f / 0.3 (the default safety), at both steps: the error is first order in the step over an ensemble, but
    one chaotic member need not shrink (measured at 0.9: 1.70 % at the step, 1.73 % at half of it, at most 1.94 %
    over the 16 runs, against the bound's 3 %)."""
    members = case_runs.checked(case, reduced)
    half_step_residuals = []
    for member in members:
        if case.time_step_fraction is not None:
            limit = RESIDUAL_LIMIT * case.time_step_fraction / DEFAULT_TIME_STEP_SAFETY
            assert max(run.energy_residual_over_work() for run in member.runs) < limit, describe(case, members)
            continue
        at_step = member.run.energy_residual_over_work()
        if at_step < RESIDUAL_LIMIT and not member.judged:
            continue  # within the bound, and no ensemble to judge: its twin is not needed
        at_half_step = member.twin.energy_residual_over_work()
        assert at_step < RESIDUAL_LIMIT or at_step > RESIDUAL_CONVERGENCE * at_half_step, describe(case, members)
        half_step_residuals.append(at_half_step)
    if half_step_residuals:
        assert float(np.mean(half_step_residuals)) < RESIDUAL_LIMIT, (half_step_residuals, describe(case, members))


@pytest.mark.parametrize(("case", "reduced"), _cases("time-step"))
def test_halving_the_time_step_keeps_the_dissipated_energy(case_runs, case, reduced):
    """Over the case's members, halving the step changes the mean steady E_d by no more than the noise allows
    (t quantile × standard error, measured here) and by less than 25 %."""
    members = case_runs.ensemble(case, reduced)
    assert all(run.completed for member in members for run in member.runs), describe(case, members)
    comparison = compare_half_step(members)
    assert math.isfinite(comparison.change) and comparison.standard_error > 0.0
    assert comparison.passes, (comparison, describe(case, members))


@pytest.mark.xdist_group("stability-reduced-too-coarse")
def test_a_step_beyond_the_limit_fails_the_residual_bound(case_runs):
    """The suite has teeth: at 2 × the critical estimate (forced; the runs stay bounded) every member's ledger
    residual exceeds the bound a case at that fraction of the limit must keep (1 % × 2 / 0.3), while its twin at
    the limit keeps it: the numerics make energy that friction then dissipates, which the drive's work per cycle
    (E_d) alone hides (measured: E_d −12 %, +6 % with half the step; residual 92 %, 83 %)."""
    members = case_runs.ensemble(TOO_COARSE)
    assert all(run.completed for member in members for run in member.runs), describe(TOO_COARSE, members)
    bound = RESIDUAL_LIMIT * TOO_COARSE.time_step_fraction / DEFAULT_TIME_STEP_SAFETY
    for member in members:
        assert member.run.energy_residual_over_work() > bound, describe(TOO_COARSE, members)
        assert member.twin.energy_residual_over_work() < bound / 2.0, describe(TOO_COARSE, members)


def test_student_t_quantiles_match_the_tables():
    """The quantiles the comparison uses, against printed tables (two-sided 5 % and 0.1 %)."""
    assert student_t_quantile(0.975, 1) == pytest.approx(12.706, abs=2e-3)
    assert student_t_quantile(0.975, 10) == pytest.approx(2.228, abs=1e-3)
    assert student_t_quantile(0.9995, 5) == pytest.approx(6.869, abs=2e-3)
    assert student_t_quantile(0.9995, 7) == pytest.approx(5.408, abs=1e-3)
    assert student_t_quantile(0.9995, 1000) == pytest.approx(3.300, abs=2e-3)


@pytest.mark.xdist_group("stability-reduced-single-layer")
def test_single_layer_case_is_one_layer(case_runs):
    """The single-layer case really is one layer: every granule centre within 1.2 r_kg of the bottom plate
    after the fill (a second layer would sit at ~2.4 r_kg or higher)."""
    case = next(case for case in HARD_CASES if case.name == "single-layer")
    run = case_runs.checked(case)[0].run
    heights = run.granule_heights_after_fill / run.granule_radius
    assert heights.size == 7
    assert heights.max() < 1.2, heights


@pytest.mark.xdist_group("stability-reduced-time-step-0.9-limit")
def test_time_step_case_runs_at_nine_tenths_of_the_limit(case_runs):
    """The engine runs the 0.9 case at 0.9 of the limit it derives itself (its twin at 0.45)."""
    case = next(case for case in HARD_CASES if case.name == "time-step-0.9-limit")
    member = case_runs.checked(case)[0]
    assert member.run.time_step / member.run.time_step_limit == pytest.approx(0.9, rel=1e-9)
    assert member.twin.time_step / member.twin.time_step_limit == pytest.approx(0.45, rel=1e-9)


@pytest.mark.parametrize(("case", "reduced"), _cases("report"))
def test_report(case_runs, case, reduced, capsys):
    """Print the case's numbers (run with -s to see them); its ensemble comparison where it has one."""
    members = case_runs.checked(case, reduced)
    with capsys.disabled():
        print(f"\n{describe(case, members)}")
        if len(members) >= 3:
            print(f"  half step: {compare_half_step(members)}")
    energies = [run.steady_dissipated_energy() for member in members for run in member.runs]
    assert all(math.isfinite(energy) and energy > 0.0 for energy in energies), energies

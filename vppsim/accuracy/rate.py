"""Rate dependence: dissipated energy per cycle against drive frequency, with the inertial number.

Friction loops are nearly rate-independent in experiments; a DEM drive that is too fast (or particles
made too heavy by mass scaling) adds inertia. The inertial number I = γ̇ d √(ρ / p) measures how far from
quasi-static a shear is (GDR MiDi 2004); it is :func:`vppsim.analysis.inertia.inertial_number` (γ̇ = 2π f A / h
with the time scaling applied, ρ with the granules' mass scaling of the drive or without it, p the underpressure
or, without one, the gravity pressure; +inf when nothing confines the granules). With the default auto mass
scaling each frequency gets its own S_g, the largest that keeps I at numerics.inertial_number_max. I < 1e-3 is the quasi-static regime; I ≳ 1e-2 is
dense-inertial.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from vppsim.accuracy.study import measure_run, spec_with
from vppsim.analysis.inertia import inertial_number
from vppsim.pipeline import run_study
from vppsim.scene.build import build_protocol
from vppsim.spec.study import StudySpec

#: Frequencies [Hz] of the default sweep on the quick study (20 Hz is the study's own).
DEFAULT_FREQUENCIES: tuple[float, ...] = (5.0, 10.0, 20.0, 40.0, 80.0)


@dataclasses.dataclass(frozen=True)
class RatePoint:
    """One drive frequency: f [Hz], I (with and without mass scaling), steady E_d [J] ± cycle std, peak
    force [N] ± std, wall time [s], run directory."""

    frequency: float
    inertial_number: float
    physical_inertial_number: float
    dissipated_energy: float
    dissipated_energy_std: float
    peak_force: float
    peak_force_std: float
    wall_time: float
    completed: bool
    run_directory: str


def rate_dependence(
    spec: StudySpec,
    frequencies: Sequence[float] = DEFAULT_FREQUENCIES,
    results_root: Path | str = "results",
    *,
    progress=None,
) -> list[RatePoint]:
    """Run ``spec`` at each drive frequency (excitation.frequency; the other fields unchanged) and return one
    :class:`RatePoint` per frequency, in the given order. Finished runs are reused."""
    points = []
    for index, frequency in enumerate(frequencies):
        if progress is not None:
            progress(index, len(frequencies), frequency)
        variant = spec_with(spec, {"excitation.frequency": float(frequency)})
        outcome = run_study(variant, results_root=results_root)
        values = measure_run(outcome.directory)
        points.append(
            RatePoint(
                frequency=float(frequency),
                inertial_number=inertial_number(
                    variant, build_protocol(variant).numerics_of("oscillate").granule_mass_scaling
                ),
                physical_inertial_number=inertial_number(variant),
                dissipated_energy=values["dissipated_energy"],
                dissipated_energy_std=values["dissipated_energy_std"],
                peak_force=values["peak_force"],
                peak_force_std=values["peak_force_std"],
                wall_time=values["wall_time"],
                completed=values["completed"],
                run_directory=str(outcome.directory),
            )
        )
    return points

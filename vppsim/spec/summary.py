"""A one-line human summary of a study, for ``vppsim validate`` and logs."""

from __future__ import annotations

import math

from vppsim.spec.study import StudySpec


def sweep_run_count(spec: StudySpec) -> int:
    """Number of runs the study stands for: 1 without a sweep, the grid size or the common zip length."""
    if spec.sweep is None or not spec.sweep.axes:
        return 1
    lengths = [len(axis.values) for axis in spec.sweep.axes]
    return math.prod(lengths) if spec.sweep.combine == "grid" else min(lengths)


def summarize_spec(spec: StudySpec) -> str:
    """E.g. "study 'quick': foil envelope s_r=0.006 m, s_h=0.02 m, r_kf=0.0005 m; granules r=0.001 m (fill); ..."."""
    geometry, granules, excitation = spec.geometry, spec.granules, spec.excitation
    parts = [
        f"study '{spec.name}': {geometry.envelope} envelope s_r={geometry.envelope_radius:g} m, "
        f"s_h={geometry.envelope_height:g} m, r_kf={geometry.foil_sphere_radius:g} m",
        f"granules r={granules.radius:g} m ({granules.count})",
        f"p={spec.loading.underpressure:g} Pa",
        f"{excitation.cycles} cycles of {excitation.amplitude:g} m at {excitation.frequency:g} Hz",
        f"backend {spec.backend.name}",
    ]
    if spec.sweep is not None and spec.sweep.axes:
        fields = ", ".join(axis.field for axis in spec.sweep.axes)
        parts.append(f"sweep of {sweep_run_count(spec)} runs over {fields} ({spec.sweep.combine})")
    return "; ".join(parts)

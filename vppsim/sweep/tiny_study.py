"""The tiny study: overrides that shrink studies/quick.yaml to a whole run of a few seconds.

Used by the sweep tests (tests/sweep) and the sweep benchmark (benchmarks/bench_sweep.py, ``--size tiny``), so
both time and check the same runs.
"""

from __future__ import annotations

#: studies/quick.yaml shrunk to a short whole protocol (fill, pressurise, 2 drive cycles): a 4 mm x 12 mm envelope
#: of 0.5 mm spheres (185 of them), 30 granules, a 50 Hz drive of 0.4 mm, short fill and hold. Measured on the
#: 2-core development machine, one thread: 5.7 s a run in a process whose kernels are loaded (4.3 s of it in the
#: compiled loop), 10 s as a new `vppsim run` process with a warm Numba cache, 66 s with a cold one. Every geometry
#: value is set here, so changes to quick.yaml do not resize it.
TINY_OVERRIDES: tuple[str, ...] = (
    "geometry.envelope_radius=0.004",
    "geometry.envelope_height=0.012",
    "geometry.foil_sphere_radius=0.0005",
    "geometry.foil_thickness=0.001",
    "excitation.amplitude=0.0004",
    "granules.count=30",
    "stages.fill.quiet_time=0.005",
    "stages.fill.max_time=0.03",
    "loading.hold_max_time=0.01",
    "excitation.frequency=50",
    "excitation.cycles=2",
)

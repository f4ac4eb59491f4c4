"""Inertial number of the oscillation stage: how far time and mass scaling push the granules from quasi-static.

I = γ̇ d √(ρ / p) (GDR MiDi 2004; da Cruz et al. 2005): the ratio of the time a grain needs to rearrange under
the confining pressure p, d √(ρ/p), to the shear time 1/γ̇. Below about 1e-3 a dense granular flow is
quasi-static (its stress does not depend on the rate); from about 1e-3 to 0.1 it is the dense inertial regime,
where the friction coefficient rises with I; above, collisional. A faster drive (numerics.time_scaling) or heavier
granules (numerics.mass_scaling) buy speed only while I stays quasi-static (ARCHITECTURE §3).

Quantities of the spec (SI):

* γ̇ = 2π f A / s_h: the peak shear rate of the drive, amplitude A over the damper height, f with the time
  scaling applied (excitation.frequency × numerics.time_scaling);
* d = 2 r_kg, the granule diameter;
* ρ = granules.density × S_g, the density the engine integrates in the drive (S_g the granules' mass scaling;
  1 gives the physical granule density);
* p = loading.underpressure when it is positive (the foil presses the granules together); otherwise the
  gravity pressure at mid-height of a granular column of solid fraction GRAVITY_SOLID_FRACTION,
  p_g = φ ρ_phys g s_h / 2 with g = stages.fill.gravity when gravity stays on in the drive (the weight is the
  physical one whatever the mass scaling).

Nothing confining the granules (p = 0: no underpressure and no gravity in the drive) gives I = +inf, not NaN:
the spec always has γ̇ > 0 (amplitude and frequency are positive), so I = γ̇ d √(ρ/p) grows without bound as
p → 0 — unconfined grains never rearrange under a pressure, they fly apart, the collisional (gas-like) limit. The
number is then still an answer to "is this quasi-static?" (``I < 1e-3`` is False, ``I > 0.1`` is True), where
NaN would make every such comparison False.

This is the one definition: the run's ``inertial_number`` attribute (vppsim.pipeline) and the rate-dependence
study (vppsim.accuracy.rate) both use it.
"""

from __future__ import annotations

import math

from vppsim.spec.study import StudySpec

#: Solid fraction assumed for the gravity pressure of the filled damper (random loose packing of spheres).
GRAVITY_SOLID_FRACTION = 0.6


def confining_pressure(spec: StudySpec) -> float:
    """p [Pa] of the inertial number: the underpressure when > 0, else the mid-height gravity pressure of the
    granules' physical weight.

    Returns 0 when the underpressure is ≤ 0 and there is no gravity in the drive (nothing confines the grains).
    """
    if spec.loading.underpressure > 0.0:
        return spec.loading.underpressure
    fill = spec.stages.fill
    if not fill.gravity_in_drive or fill.gravity <= 0.0:
        return 0.0
    return GRAVITY_SOLID_FRACTION * spec.granules.density * fill.gravity * spec.geometry.envelope_height / 2.0


def shear_rate(spec: StudySpec) -> float:
    """Peak shear rate of the drive γ̇ = 2π f A / s_h [1/s], f with the time scaling applied."""
    frequency = spec.excitation.frequency * spec.numerics.time_scaling
    return 2.0 * math.pi * frequency * spec.excitation.amplitude / spec.geometry.envelope_height


def inertial_number(spec: StudySpec, granule_mass_scaling: float = 1.0) -> float:
    """I = γ̇ d √(ρ S_g / p) of the oscillation stage (dimensionless), ρ the physical granule density and S_g
    ``granule_mass_scaling`` (1: the physical inertial number).

    ``inf`` when nothing confines the granules (p = 0; see the module docstring for why not NaN).
    """
    pressure = confining_pressure(spec)
    if pressure <= 0.0:
        return math.inf
    diameter = 2.0 * spec.granules.radius
    return shear_rate(spec) * diameter * math.sqrt(spec.granules.density * granule_mass_scaling / pressure)

"""Mass scaling per body class: which factors S_g (granules) and S_f (foil spheres) a stage runs at, and why.

Mass scaling multiplies masses (inertia) only; the weight stays the physical mass × g. It buys a time step
√S longer for the class it scales, and costs inertia: the granules' inertia changes the loop, the foil's hardly.

* Auto S_g: the largest factor that keeps the drive quasi-static, I = γ̇ d √(ρ S_g / p) ≤ I_max
  (:func:`vppsim.analysis.inertia.inertial_number`; I_max = numerics.inertial_number_max), so
  S_g = max(1, (I_max / I_1)²) with I_1 the physical inertial number. Where I_1 > I_max already, S_g = 1; the
  frequency at which the drive would be quasi-static, f I_max / I_1 (I is proportional to f), is reported
  (``quasi_static_frequency``; the run's warning names it, :func:`vppsim.analysis.loops.quasi_static_warnings`).
* Auto S_f: the smallest factor that lifts the foil spheres' critical step to the granules' at S_g,
  S_f = max(1, (t_g √S_g / t_f)²) with t_g, t_f the classes' physical critical steps, bounded so that the
  envelope's lowest axial mode stays above AXIAL_MODE_MARGIN × the drive frequency. That mode is the one of a
  uniform rod held at both ends, f_ax = ½ √(K_ax / M), K_ax the net's axial stiffness under a uniform axial
  strain between the fixed and the driven rows (Σ_links k (Δz² / L)² / H²; for vertical links it is
  lines × k / links per line) and M the free foil spheres' mass × S_f.

A given factor (a number) is used as is; the bound and the inertial number are still reported.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from vppsim.analysis.inertia import inertial_number
from vppsim.scene.scene import Motion, ParticleKind, Scene
from vppsim.scene.timestep import particle_time_steps
from vppsim.spec.study import MassScalingSpec, StudySpec

#: The envelope's lowest axial mode must stay above this multiple of the drive frequency (auto S_f).
AXIAL_MODE_MARGIN = 10.0


@dataclasses.dataclass(frozen=True)
class MassScalingChoice:
    """The factors of one stage and the numbers they were chosen by.

    ``granules`` S_g and ``foil`` S_f (≥ 1); ``inertial_number`` of the drive at S_g and ``physical_inertial_number``
    at 1; ``granule_time_step`` and ``foil_time_step``: the classes' critical steps at their factors [s] (inf for
    an absent class); ``axial_mode_frequency``: the envelope's lowest axial mode at S_f [Hz] (inf without a foil
    envelope); ``foil_bound``: the largest S_f the axial-mode bound allows; ``quasi_static_frequency``: the drive
    frequency [Hz] at which physical masses give I = I_max (0 when nothing confines the granules, inf without granules);
    ``warnings``: sentences for run.log.
    """

    granules: float
    foil: float
    inertial_number: float
    physical_inertial_number: float
    granule_time_step: float
    foil_time_step: float
    axial_mode_frequency: float
    foil_bound: float
    quasi_static_frequency: float
    warnings: tuple[str, ...] = ()


def _class_step(steps: np.ndarray, mask: np.ndarray) -> float:
    return float(steps[mask].min()) if mask.any() else math.inf


def envelope_axial_mode(scene: Scene) -> float:
    """Lowest axial mode of the foil net at the scene's masses [Hz], f_ax = ½ √(K_ax / M); inf without a net."""
    lattice, law = scene.lattice, scene.link_law
    if lattice is None or law is None or lattice.links.shape[0] == 0:
        return math.inf
    z = scene.positions[:, 2]
    motion = scene.motion
    foil = scene.kind != ParticleKind.GRANULE
    fixed, driven = foil & (motion == Motion.FIXED), foil & (motion == Motion.DRIVEN)
    free = foil & (motion == Motion.FREE)
    if not (fixed.any() and driven.any() and free.any()):
        return math.inf
    span = float(z[driven].min() - z[fixed].max())
    ends = scene.positions[lattice.links]  # (L, 2, 3)
    delta = ends[:, 1] - ends[:, 0]
    length = np.linalg.norm(delta, axis=1)
    axial_stiffness = float(np.sum(law.normal_stiffness * (delta[:, 2] ** 2 / length) ** 2)) / span**2
    return 0.5 * math.sqrt(axial_stiffness / float(scene.masses[free].sum()))


def choose_mass_scaling(spec: StudySpec, scene: Scene, setting: MassScalingSpec) -> MassScalingChoice:
    """Resolve ``setting`` (a stage's {granules, foil}, numbers or 'auto') for ``scene`` (physical masses)."""
    steps = particle_time_steps(scene)["critical"]
    granule = scene.kind == ParticleKind.GRANULE
    physical_granule_step = _class_step(steps, granule)
    physical_foil_step = _class_step(steps, ~granule)
    physical_inertia = inertial_number(spec) if granule.any() else math.inf
    limit = spec.numerics.inertial_number_max
    frequency = spec.excitation.frequency * spec.numerics.time_scaling
    warnings = []

    if setting.granules != "auto":
        granules = float(setting.granules)
    elif not granule.any() or not math.isfinite(physical_inertia):
        granules = 1.0
        if granule.any():
            warnings.append("nothing confines the granules in the drive (no underpressure, no gravity): the drive "
                            "is not quasi-static at any frequency; the granules keep their physical masses")
    elif physical_inertia > limit:
        granules = 1.0
    else:
        granules = (limit / physical_inertia) ** 2 * (1.0 - 1e-12)  # so rounding never lifts I above the limit

    axial_mode = envelope_axial_mode(scene)
    foil_bound = (axial_mode / (AXIAL_MODE_MARGIN * frequency)) ** 2 if math.isfinite(axial_mode) else math.inf
    if setting.foil != "auto":
        foil = float(setting.foil)
    elif math.isfinite(physical_foil_step) and math.isfinite(physical_granule_step):
        foil = max(1.0, min((physical_granule_step * math.sqrt(granules) / physical_foil_step) ** 2, foil_bound))
    else:
        foil = 1.0
    if foil > foil_bound:
        warnings.append(
            f"foil mass scaling {foil:g} lowers the envelope's axial mode to {axial_mode / math.sqrt(foil):.3g} Hz, "
            f"below {AXIAL_MODE_MARGIN:g} x the drive frequency ({frequency:g} Hz): the envelope's inertia enters "
            f"the loop; use at most {foil_bound:.3g}"
        )
    return MassScalingChoice(
        granules=granules,
        foil=foil,
        inertial_number=inertial_number(spec, granules) if granule.any() else math.inf,
        physical_inertial_number=physical_inertia,
        granule_time_step=physical_granule_step * math.sqrt(granules),
        foil_time_step=physical_foil_step * math.sqrt(foil),
        axial_mode_frequency=axial_mode / math.sqrt(foil),
        foil_bound=foil_bound,
        quasi_static_frequency=frequency * limit / physical_inertia if granule.any() else math.inf,
        warnings=tuple(warnings),
    )

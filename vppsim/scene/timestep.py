"""Critical time step of a scene: the P-wave estimate and the √(m/k) estimate of the stiffest contact or link.

Formulas (SI units; per particle i with radius R_i, mass m_i, material Young modulus E_i):

* P-wave: t_p = min_i R_i / √(E_i / ρ_i), with ρ_i = m_i / ((4/3) π R_i³) the density the integrator sees
  (mass scaling and the foil's mass rule included; the foil uses E_kf of Eq 2).
* spring: t_s = min_i √(m_i / k_i) with k_i = (number of links of i) × k_n,link + the stiffest single contact
  i can make, using Yade's linear law k_n = 2 (E_a R_a)(E_b R_b) / (E_a R_a + E_b R_b) against the largest
  particle of every material in the scene and against every wall (a wall contributes E_w R_a, Yade's
  convention of the sphere radius on both sides). A pressure centre has 4 links. When the links carry
  bending springs k_r, the rotational estimate √(I_i / (n_links k_r)) with I_i = (2/5) m_i R_i² is included
  too. For the Hertz–Mindlin law the linear stiffness stands in (its stiffness grows with overlap; the
  runtime overlap guard keeps it near).
* critical = min(t_p, t_s); time_step = numerics.time_step when given, else numerics.time_step_safety × critical.

The engine refuses a time step above :func:`stable_time_step_limit` unless ``numerics.force_time_step``.
"""

from __future__ import annotations

import math
from typing import Protocol as TypingProtocol

import numpy as np

from vppsim.scene.scene import Scene
from vppsim.spec.study import NumericsSpec


class TimeStepSettings(TypingProtocol):
    """What the time step needs of the numerics: NumericsSpec and the Protocol's Numerics both fit."""

    time_step: float | None
    time_step_safety: float


def yade_linear_stiffness(modulus_a, radius_a, modulus_b, radius_b):
    """Yade FrictPhys normal stiffness [N/m]: 2 (E_a R_a)(E_b R_b) / (E_a R_a + E_b R_b). Broadcasts."""
    product_a = modulus_a * radius_a
    product_b = modulus_b * radius_b
    return 2.0 * product_a * product_b / (product_a + product_b)


def _links_per_particle(scene: Scene) -> np.ndarray:
    """(N,) number of foil links attached to each particle (0 for granules)."""
    if scene.lattice is None or scene.link_law is None:
        return np.zeros(scene.n_particles)
    return np.bincount(scene.lattice.links.ravel(), minlength=scene.n_particles).astype(float)


def _stiffest_contact(scene: Scene) -> np.ndarray:
    """(N,) stiffness [N/m] of the stiffest single contact each particle can make (other particles, walls)."""
    modulus = scene.materials.young_modulus[scene.material]
    partner_stiffness = []
    for material in np.unique(scene.material):
        of_material = scene.material == material
        partner_stiffness.append(
            yade_linear_stiffness(
                modulus, scene.radii, scene.materials.young_modulus[material], scene.radii[of_material].max()
            )
        )
    wall_moduli = [plane.young_modulus for plane in scene.planes]
    if scene.cylinder is not None:
        wall_moduli.append(scene.cylinder.young_modulus)
    for wall_modulus in wall_moduli:
        partner_stiffness.append(yade_linear_stiffness(modulus, scene.radii, wall_modulus, scene.radii))
    return np.max(partner_stiffness, axis=0)


def particle_time_steps(scene: Scene) -> dict[str, np.ndarray]:
    """Per-particle estimates [s], (N,) each: ``p_wave``, ``spring`` (rotational included where links bend) and
    ``critical`` (their minimum). Each scales exactly with √(the particle's mass factor): the stiffnesses do not
    depend on the masses."""
    modulus = scene.materials.young_modulus[scene.material]
    density = scene.masses / (4.0 / 3.0 * math.pi * scene.radii**3)
    p_wave = scene.radii / np.sqrt(modulus / density)
    links = _links_per_particle(scene)
    link_normal = scene.link_law.normal_stiffness if scene.link_law is not None else 0.0
    stiffness = links * link_normal + _stiffest_contact(scene)
    spring = np.sqrt(scene.masses / stiffness)
    if scene.link_law is not None and scene.link_law.bending_stiffness > 0.0:
        bent = links > 0
        rotational = np.sqrt(scene.moments_of_inertia[bent] / (links[bent] * scene.link_law.bending_stiffness))
        spring[bent] = np.minimum(spring[bent], rotational)
    return {"p_wave": p_wave, "spring": spring, "critical": np.minimum(p_wave, spring)}


def critical_time_step(scene: Scene, numerics: TimeStepSettings | None = None) -> dict[str, float]:
    """Time-step estimates [s] of ``scene`` at its masses: keys ``p_wave``, ``spring``, ``critical``,
    ``time_step``.

    ``numerics`` (default: NumericsSpec defaults) supplies the explicit step or the safety factor.
    Raises ValueError for a scene without particles.
    """
    if scene.n_particles == 0:
        raise ValueError("a scene without particles has no time step")
    numerics = numerics if numerics is not None else NumericsSpec()
    steps = particle_time_steps(scene)
    p_wave = float(steps["p_wave"].min())
    spring = float(steps["spring"].min())
    critical = min(p_wave, spring)
    time_step = numerics.time_step if numerics.time_step is not None else numerics.time_step_safety * critical
    return {"p_wave": p_wave, "spring": spring, "critical": critical, "time_step": float(time_step)}


def stable_time_step_limit(scene: Scene) -> float:
    """The largest time step [s] the engine accepts without ``numerics.force_time_step``: the critical step."""
    return critical_time_step(scene)["critical"]

"""Slow, obvious twins of the Numba engine's contact law and time step (cf. STUMPY's tests/naive.py).

Everything here is written for reading, not speed: plain numpy vectors, one contact at a time, brute-force
all pairs, Yade's formulas spelled out as in ../shared/ARCHITECTURE.md §3 (FrictPhys,
Law2_ScGeom_FrictPhys_CundallStrack, ScGeom::precompute/rotate, NewtonIntegrator with Cundall local
damping). The fast kernels are checked against these, step by step.

Conventions (Yade's): for a pair (i, j) body 1 is i, the normal ``n`` points from i to j, ``u_n`` > 0 is the
penetration depth, the shear force ``F_s`` is the history stored on the contact, and the force on body 1 is
``-(F_n n + F_s)``. A wall is body 2 of a sphere–wall contact and uses the sphere radius on both sides.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def yade_linear_stiffness(young_a, radius_a, ratio_a, young_b, radius_b, ratio_b) -> tuple[float, float]:
    """Yade FrictPhys stiffnesses (N/m): k_n = 2 (E_a R_a)(E_b R_b)/(E_a R_a + E_b R_b), k_s likewise with ν E R.

    ``ratio`` is Yade's "poisson", the ratio k_s/k_n of the material.
    """
    stiff_a = young_a * radius_a
    stiff_b = young_b * radius_b
    shear_a = ratio_a * stiff_a
    shear_b = ratio_b * stiff_b
    return 2.0 * stiff_a * stiff_b / (stiff_a + stiff_b), 2.0 * shear_a * shear_b / (shear_a + shear_b)


def hertz_mindlin_coefficients(young_a, radius_a, poisson_a, young_b, radius_b, poisson_b) -> tuple[float, float]:
    """Yade Ip2_FrictMat_FrictMat_MindlinPhys: (K_no, K_so) with F_n = K_no u_n^1.5 and k_s = K_so √u_n."""
    e_star = young_a * young_b / ((1.0 - poisson_a**2) * young_b + (1.0 - poisson_b**2) * young_a)
    r_star = radius_a * radius_b / (radius_a + radius_b)
    shear_modulus = 0.5 * (young_a / (2.0 * (1.0 + poisson_a)) + young_b / (2.0 * (1.0 + poisson_b)))
    poisson = 0.5 * (poisson_a + poisson_b)
    return 4.0 / 3.0 * e_star * math.sqrt(r_star), 2.0 * math.sqrt(4.0 * r_star) * shear_modulus / (2.0 - poisson)


def rotate_shear(shear, old_normal, normal, twist_angle) -> np.ndarray:
    """Yade ScGeom::rotate: F_s -= F_s × (n_old × n), then F_s -= F_s × (twist n_old)."""
    shear = shear - np.cross(shear, np.cross(old_normal, normal))
    return shear - np.cross(shear, twist_angle * old_normal)


def coulomb_cap(shear, normal_force, tan_friction, shear_stiffness) -> tuple[np.ndarray, float]:
    """Cap |F_s| at F_n tan φ; return the capped force and Yade's plastic dissipation (trial − F_s)·F_s / k_s."""
    limit = normal_force * tan_friction
    size = float(np.linalg.norm(shear))
    if size <= limit:
        return shear, 0.0
    capped = shear * (limit / size)
    return capped, max(0.0, float(np.dot(shear - capped, capped)) / shear_stiffness)


@dataclasses.dataclass
class ContactHistory:
    """What a Yade interaction remembers between steps: the shear force (N) and the normal of the last step."""

    shear: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    normal: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))


@dataclasses.dataclass
class ContactResult:
    """One contact's outcome for one step: force on body 1 (N), torques (N m), energy (J)."""

    force_on_first: np.ndarray
    torque_on_first: np.ndarray
    torque_on_second: np.ndarray
    penetration: float
    normal_force: float
    shear: np.ndarray
    elastic_energy: float
    dissipation: float


def cundall_strack(
    normal,
    penetration,
    relative_velocity,
    history: ContactHistory,
    spin_sum,
    radius_first,
    radius_second,
    normal_stiffness,
    shear_stiffness,
    tan_friction,
    time_step,
    friction: bool = True,
) -> ContactResult:
    """Yade's linear law for one touching contact; updates ``history`` in place.

    ``relative_velocity`` is that of body 2 with respect to body 1 at the contact point (m/s), ``spin_sum``
    ω_1 + ω_2 (rad/s, for the twist of the frame). ``radius_second`` is the sphere radius for a wall.
    """
    normal_force = normal_stiffness * penetration
    shear = np.zeros(3)
    dissipation = 0.0
    if friction:
        twist = 0.5 * time_step * float(np.dot(history.normal, spin_sum))
        shear = rotate_shear(history.shear, history.normal, normal, twist)
        tangential_velocity = relative_velocity - np.dot(relative_velocity, normal) * normal
        shear = shear - shear_stiffness * tangential_velocity * time_step
        shear, dissipation = coulomb_cap(shear, normal_force, tan_friction, shear_stiffness)
    history.shear = shear
    history.normal = normal.copy()
    force = -(normal_force * normal + shear)
    energy = 0.5 * normal_stiffness * penetration**2
    if friction:
        energy += 0.5 * float(np.dot(shear, shear)) / shear_stiffness
    return ContactResult(
        force_on_first=force,
        torque_on_first=(radius_first - 0.5 * penetration) * np.cross(normal, force),
        torque_on_second=(radius_second - 0.5 * penetration) * np.cross(normal, force),
        penetration=penetration,
        normal_force=normal_force,
        shear=shear,
        elastic_energy=energy,
        dissipation=dissipation,
    )


def sphere_sphere(position, velocity, spin, radius, young, ratio, tan_friction, i, j, history, time_step, friction=True):
    """The contact of spheres i and j (arrays of all particles), or None when they do not touch."""
    branch = position[j] - position[i]
    distance = float(np.linalg.norm(branch))
    penetration = radius[i] + radius[j] - distance
    if penetration <= 0.0:
        return None
    normal = branch / distance
    kn, ks = yade_linear_stiffness(young[i], radius[i], ratio[i], young[j], radius[j], ratio[j])
    # Yade's avoidGranularRatcheting: the translational part scaled by (R1+R2)/(R1+R2-u_n)
    alpha = (radius[i] + radius[j]) / distance
    relative = (
        alpha * (velocity[j] - velocity[i])
        + np.cross(spin[j], -radius[j] * normal)
        - np.cross(spin[i], radius[i] * normal)
    )
    return cundall_strack(
        normal,
        penetration,
        relative,
        history,
        spin[i] + spin[j],
        radius[i],
        radius[j],
        kn,
        ks,
        min(tan_friction[i], tan_friction[j]),
        time_step,
        friction,
    )


@dataclasses.dataclass
class NaivePlane:
    """A fixed plane wall: a point (m), the unit normal towards the particles, and its material."""

    point: np.ndarray
    normal: np.ndarray
    young_modulus: float
    ratio: float
    tan_friction: float


def sphere_plane(position, velocity, spin, radius, young, ratio, tan_friction, a, wall: NaivePlane, history, time_step, friction=True):
    """The contact of sphere a with a fixed plane (wall = body 2), or None when they do not touch."""
    gap = float(np.dot(position[a] - wall.point, wall.normal))
    penetration = radius[a] - gap
    if penetration <= 0.0:
        return None
    normal = -np.asarray(wall.normal, dtype=float)
    kn, ks = yade_linear_stiffness(young[a], radius[a], ratio[a], wall.young_modulus, radius[a], wall.ratio)
    # Yade's wall contact avoids ratcheting like sphere pairs: translation scaled by 2R/(2R - u_n)
    alpha = 2.0 * radius[a] / (2.0 * radius[a] - penetration)
    relative = -alpha * velocity[a] - np.cross(spin[a], radius[a] * normal)
    return cundall_strack(
        normal,
        penetration,
        relative,
        history,
        spin[a],
        radius[a],
        radius[a],
        kn,
        ks,
        min(tan_friction[a], wall.tan_friction),
        time_step,
        friction,
    )


def cundall_damping(acceleration, velocity, time_step, damping) -> np.ndarray:
    """Yade NewtonIntegrator::cundallDamp2nd, per component: a (1 − λ sign(a (v + a dt/2)))."""
    return acceleration * (1.0 - damping * np.sign(acceleration * (velocity + 0.5 * time_step * acceleration)))


@dataclasses.dataclass
class NaiveSystem:
    """Free spheres (N) with fixed plane walls, advanced by :meth:`step` exactly as Yade orders a time step."""

    position: np.ndarray  # (N, 3) m
    velocity: np.ndarray  # (N, 3) m/s, half step
    spin: np.ndarray  # (N, 3) rad/s
    radius: np.ndarray  # (N,) m
    mass: np.ndarray  # (N,) kg
    young: np.ndarray  # (N,) Pa
    ratio: np.ndarray  # (N,) k_s/k_n
    tan_friction: np.ndarray  # (N,)
    planes: list[NaivePlane]
    time_step: float
    gravity_z: float = 0.0
    local_damping: float = 0.0
    friction: bool = True
    pair_history: dict = dataclasses.field(default_factory=dict)
    wall_history: dict = dataclasses.field(default_factory=dict)
    force: np.ndarray | None = None  # (N, 3) interaction forces of the last step
    elastic_energy: float = 0.0
    friction_dissipation: float = 0.0

    @property
    def inertia(self) -> np.ndarray:
        return 0.4 * self.mass * self.radius**2

    def interaction_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """Forces and torques (N, 3) of all contacts at the current positions; updates the histories."""
        n = self.position.shape[0]
        force = np.zeros((n, 3))
        torque = np.zeros((n, 3))
        args = (self.position, self.velocity, self.spin, self.radius, self.young, self.ratio, self.tan_friction)
        self.elastic_energy = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                history = self.pair_history.setdefault((i, j), ContactHistory())
                contact = sphere_sphere(*args, i, j, history, self.time_step, self.friction)
                if contact is None:
                    self.pair_history[(i, j)] = ContactHistory(normal=history.normal)
                    continue
                force[i] += contact.force_on_first
                force[j] -= contact.force_on_first
                torque[i] += contact.torque_on_first
                torque[j] += contact.torque_on_second
                self.elastic_energy += contact.elastic_energy
                self.friction_dissipation += contact.dissipation
            for w, wall in enumerate(self.planes):
                history = self.wall_history.setdefault((i, w), ContactHistory())
                contact = sphere_plane(*args, i, wall, history, self.time_step, self.friction)
                if contact is None:
                    self.wall_history[(i, w)] = ContactHistory(normal=history.normal)
                    continue
                force[i] += contact.force_on_first
                torque[i] += contact.torque_on_first
                self.elastic_energy += contact.elastic_energy
                self.friction_dissipation += contact.dissipation
        return force, torque

    def step(self) -> None:
        """One Yade time step: contacts at x_n with v_{n-1/2}, then leapfrog with gravity before damping."""
        force, torque = self.interaction_forces()
        self.force = force
        dt = self.time_step
        acceleration = force / self.mass[:, None]
        acceleration[:, 2] += self.gravity_z
        acceleration = cundall_damping(acceleration, self.velocity, dt, self.local_damping)
        self.velocity = self.velocity + dt * acceleration
        self.position = self.position + dt * self.velocity
        angular = cundall_damping(torque / self.inertia[:, None], self.spin, dt, self.local_damping)
        self.spin = self.spin + dt * angular

    def kinetic_energy(self) -> float:
        translation = 0.5 * np.sum(self.mass * np.einsum("ij,ij->i", self.velocity, self.velocity))
        rotation = 0.5 * np.sum(self.inertia * np.einsum("ij,ij->i", self.spin, self.spin))
        return float(translation + rotation)


def free_flight(position, velocity, gravity_z, time_step, n_steps) -> tuple[np.ndarray, np.ndarray]:
    """Closed form of leapfrog under constant gravity after ``n_steps`` from (x_0, v_{-1/2}).

    v_{n-1/2} = v_{-1/2} + n g dt and x_n = x_0 + n dt v_{-1/2} + g dt² n (n+1)/2: the exact parabola of a body
    that had velocity v_{-1/2} + g dt/2 at t = 0 (the leapfrog velocity lives half a step behind).
    """
    gravity = np.array([0.0, 0.0, gravity_z])
    t = n_steps * time_step
    return (
        position + velocity * t + gravity * time_step**2 * n_steps * (n_steps + 1) / 2.0,
        velocity + gravity * t,
    )


@dataclasses.dataclass
class LinkHistory:
    """What a foil link remembers: shear force (N), bending moment (N m), and the normal of the last step."""

    shear: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    moment: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    normal: np.ndarray | None = None


def foil_link(position, velocity, spin, radius, a, b, rest_length, history: LinkHistory, kn_tension, kn_compression,
              ks, kr, time_step):
    """One step of the foil link (a, b): (force on a, torque on a, torque on b, stored energy, shear-kinematics
    work); updates ``history``.

    Normal force k_n (L_0 − d), k_n = ``kn_compression`` when shorter than the rest length (Eq 6); the shear force
    carried with the frame like a contact's and incremented by −k_s v_t dt with Yade's ratcheting-free velocity
    (translation × (R_a + R_b)/d, spin at the full radii), never capped; with ``kr`` > 0 a bending moment
    incremented by −k_r (ω_b − ω_a)_t dt. The torque arms are R − (R_a + R_b − d)/2; the moment acts −M on a, +M
    on b. The shear-kinematics work is F̄_s · [(1 − α)(v_b − v_a) + (overlap/2)(ω_a + ω_b) × n] dt.
    """
    branch = position[b] - position[a]
    distance = float(np.linalg.norm(branch))
    normal = branch / distance
    stretch = rest_length - distance
    kn = kn_compression if stretch > 0.0 else kn_tension
    old_normal = normal if history.normal is None else history.normal
    spin_sum = spin[a] + spin[b]
    twist = 0.5 * time_step * float(np.dot(old_normal, spin_sum))
    rotated = rotate_shear(history.shear, old_normal, normal, twist)
    alpha = (radius[a] + radius[b]) / distance
    relative = (
        alpha * (velocity[b] - velocity[a])
        - np.cross(spin[b], radius[b] * normal)
        - np.cross(spin[a], radius[a] * normal)
    )
    tangential = relative - np.dot(relative, normal) * normal
    shear = rotated - ks * tangential * time_step
    overlap = radius[a] + radius[b] - distance
    slip_velocity = (1.0 - alpha) * (velocity[b] - velocity[a]) + 0.5 * overlap * np.cross(spin_sum, normal)
    kinematics_work = 0.5 * float(np.dot(rotated + shear, slip_velocity)) * time_step
    force = -(kn * stretch * normal + shear)
    energy = 0.5 * kn * stretch**2 + 0.5 * float(np.dot(shear, shear)) / ks
    moment = np.zeros(3)
    if kr > 0.0:
        moment = rotate_shear(history.moment, old_normal, normal, twist)
        relative_spin = spin[b] - spin[a]
        moment = moment - kr * (relative_spin - np.dot(relative_spin, normal) * normal) * time_step
        energy += 0.5 * float(np.dot(moment, moment)) / kr
    history.shear, history.moment, history.normal = shear, moment, normal
    contact_torque = np.cross(normal, force)
    torque_a = (radius[a] - 0.5 * overlap) * contact_torque - moment
    torque_b = (radius[b] - 0.5 * overlap) * contact_torque + moment
    return force, torque_a, torque_b, energy, kinematics_work

"""A run dataset of an analytic damper with a known energy ledger, built from closed-form histories (no engine).

The drive is x = A r(t) sin ω(t − t₀), its amplitude ramping in as r = (1 − cos(π (t − t₀)/T_r))/2 over
``ramp_cycles`` cycles (then 1). The force on the drive is F = k x + F_y tanh(ẋ / v_s) + c ẋ: a spring, a smoothed
Coulomb friction and a viscous part standing for local damping. The ledger is integrated on a grid
``ledger_resolution`` times finer than the samples and then sampled, as an engine sums it every time step:

* friction_dissipation = ∫ F_y tanh(ẋ / v_s) ẋ dt, damping_dissipation = ∫ c ẋ² dt, drive_work = ∫ F ẋ dt;
* elastic_energy = E₀ + ½ k x², of which the foil links hold link_elastic_energy = E₀,l + ½ k_l x² + β x (β makes
  the share at x = +A differ from the share at x = −A);
* force_fixed = F − W − M ẍ / 2: the fixed side carries the drive's force less the sample's weight W and the force
  that accelerates its centre of mass (which moves with half the drive), M the sample's mass.

Steady-cycle values are closed forms (:func:`friction_per_cycle`, :func:`damping_per_cycle`, ...), so the tests
compare the loop code with numbers it does not compute itself.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import xarray as xr

from vppsim.engine.result import STAGE_CODES


@dataclasses.dataclass(frozen=True)
class LedgerLoop:
    """Parameters of the analytic damper (SI)."""

    amplitude: float = 4e-4  # A [m]
    frequency: float = 20.0  # f [Hz]
    stiffness: float = 5.0e4  # k [N/m]
    friction_force: float = 10.0  # F_y [N]
    viscous_damping: float = 1.0  # c [N s/m]
    smoothing_ratio: float = 20.0  # v_s = A ω / smoothing_ratio
    cycles: int = 6
    ramp_cycles: float = 0.0  # T_r f
    samples_per_cycle: int = 200
    ledger_resolution: int = 50  # ledger steps per sample
    pre_drive_samples: int = 20
    contact_energy_at_rest: float = 2e-3  # E_0 - E_0,l [J]
    link_energy_at_rest: float = 1e-3  # E_0,l [J]
    link_stiffness: float = 1.5e4  # k_l [N/m]
    link_asymmetry: float = 2.0  # beta [N]
    weight: float = 0.01  # W [N]
    sample_mass: float = 1e-3  # M [kg]

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.frequency

    def friction_per_cycle(self) -> float:
        """Friction dissipation of a full-amplitude cycle [J]: F_y A ∫₀^{2π} tanh(s cos θ) cos θ dθ."""
        theta = np.linspace(0.0, 2.0 * math.pi, 400_001)
        integral = float(np.trapezoid(np.tanh(self.smoothing_ratio * np.cos(theta)) * np.cos(theta), theta))
        return self.friction_force * self.amplitude * integral

    def damping_per_cycle(self) -> float:
        """Viscous (local-damping) dissipation of a full-amplitude cycle [J]: π c ω A²."""
        return math.pi * self.viscous_damping * self.omega * self.amplitude**2

    def foil_share_at_peak(self) -> float:
        """The links' share of the energy a full stroke stores, E(+A) + E(−A) − 2 E(0) of link_elastic_energy over
        that of elastic_energy: k_l A² / k A² (the energies at rest and the linear term β x cancel)."""
        return self.link_stiffness / self.stiffness

    def foil_share_of_the_energy_at_peak(self) -> float:
        """link_elastic_energy / elastic_energy at x = +A: what the stroke share must not be confused with."""
        a = self.amplitude
        link = self.link_energy_at_rest + 0.5 * self.link_stiffness * a**2 + self.link_asymmetry * a
        total = self.link_energy_at_rest + self.contact_energy_at_rest + 0.5 * self.stiffness * a**2
        return link / total

    def inertial_force(self) -> float:
        """Largest |F − F_fixed| of a full-amplitude cycle [N]: W + M ω² A / 2 (at x = +A, where ẍ = −ω² A)."""
        return self.weight + 0.5 * self.sample_mass * self.omega**2 * self.amplitude


def _drive(loop: LedgerLoop, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, ẋ, ẍ of the ramped drive at ``phase`` = t − t₀ ≥ 0 [s] (analytic derivatives)."""
    omega = loop.omega
    sine, cosine = np.sin(omega * phase), np.cos(omega * phase)
    if loop.ramp_cycles > 0:
        ramp_time = loop.ramp_cycles / loop.frequency
        rate = math.pi / ramp_time
        inside = phase < ramp_time
        ramp = np.where(inside, 0.5 * (1.0 - np.cos(rate * phase)), 1.0)
        ramp_rate = np.where(inside, 0.5 * rate * np.sin(rate * phase), 0.0)
        ramp_acceleration = np.where(inside, 0.5 * rate**2 * np.cos(rate * phase), 0.0)
    else:
        ramp, ramp_rate, ramp_acceleration = np.ones_like(phase), np.zeros_like(phase), np.zeros_like(phase)
    a = loop.amplitude
    position = a * ramp * sine
    velocity = a * (ramp_rate * sine + ramp * omega * cosine)
    acceleration = a * (ramp_acceleration * sine + 2.0 * ramp_rate * omega * cosine - ramp * omega**2 * sine)
    return position, velocity, acceleration


def _cumulative(integrand: np.ndarray, time: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(time))])


def ledger_loop_dataset(loop: LedgerLoop = LedgerLoop(), **attributes) -> xr.Dataset:
    """The run dataset (on ``time``, with ``stage``) of ``loop``: ``pre_drive_samples`` pressurise samples at
    rest, then ``cycles`` drive cycles from t₀; attributes drive_frequency, drive_amplitude, drive_ramp_cycles and
    ``attributes``."""
    sample_interval = 1.0 / (loop.frequency * loop.samples_per_cycle)
    drive_start = loop.pre_drive_samples * sample_interval
    samples = loop.pre_drive_samples + loop.cycles * loop.samples_per_cycle + 1
    fine_time = np.arange((samples - 1) * loop.ledger_resolution + 1) * (sample_interval / loop.ledger_resolution)
    driving = fine_time >= drive_start  # at rest before the drive
    position, velocity, acceleration = (
        np.where(driving, values, 0.0) for values in _drive(loop, np.clip(fine_time - drive_start, 0.0, None))
    )
    velocity_scale = loop.amplitude * loop.omega / loop.smoothing_ratio
    friction = loop.friction_force * np.tanh(velocity / velocity_scale)
    viscous = loop.viscous_damping * velocity
    force = loop.stiffness * position + friction + viscous
    fine = {
        "displacement": position,
        "force": force,
        "force_fixed": force - loop.weight - 0.5 * loop.sample_mass * acceleration,
        "drive_work": _cumulative(force * velocity, fine_time),
        "friction_dissipation": _cumulative(friction * velocity, fine_time),
        "damping_dissipation": _cumulative(viscous * velocity, fine_time),
        "elastic_energy": loop.link_energy_at_rest + loop.contact_energy_at_rest + 0.5 * loop.stiffness * position**2,
        "link_elastic_energy": loop.link_energy_at_rest + 0.5 * loop.link_stiffness * position**2
        + loop.link_asymmetry * position,
    }
    sampled = slice(None, None, loop.ledger_resolution)
    time = fine_time[sampled]
    stage = np.where(time < drive_start - 0.5 * sample_interval, STAGE_CODES["pressurise"], STAGE_CODES["oscillate"])
    data_vars = {name: ("time", values[sampled]) for name, values in fine.items()}
    data_vars["stage"] = ("time", stage.astype(np.int8))
    attrs = {
        "drive_frequency": loop.frequency,
        "drive_amplitude": loop.amplitude,
        "drive_ramp_cycles": loop.ramp_cycles,
        "completed": 1,
        "study_name": "ledger",
        **attributes,
    }
    return xr.Dataset(data_vars, coords={"time": time}, attrs=attrs)

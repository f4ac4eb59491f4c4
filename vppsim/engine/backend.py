"""The backend interface: anything that can run a Scene through a Protocol and return a RunResult.

A backend declares its capabilities (which effects it reproduces exactly); a scene asking for an effect a
backend lacks is refused with :class:`UnsupportedEffect` before anything runs, never silently approximated.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Protocol as TypingProtocol

import numpy as np

from vppsim.engine.driver import SceneGeometry
from vppsim.engine.result import RunResult
from vppsim.errors import UserError
from vppsim.scene.protocol import Protocol, StageNumerics
from vppsim.scene.scene import EffectSet, Scene, WallKind
from vppsim.scene.timestep import critical_time_step


class UnsupportedEffect(UserError):
    """The chosen backend cannot reproduce an effect the scene calls for."""


class BackendUnavailable(UserError):
    """The backend's software is missing on this machine (the message says how to install it)."""


class TimeStepTooLarge(UserError):
    """The requested time step exceeds the stability limit and the user did not force it."""


def first_numerics(protocol: Protocol) -> StageNumerics | None:
    """The numerics of the first stage that integrates (the engine starts with them); None when none are set."""
    for name in protocol.stages:
        if name != "build" and (name != "fill" or protocol.fill is not None):
            return protocol.numerics_of(name)
    return None


def check_time_steps(scene: Scene, protocol: Protocol) -> dict[str, tuple[float, float]]:
    """{stage: (time step, stability limit)} in s of the fill, pressurise and oscillate stages, each at its
    masses (the same for every backend); refuses a step above its limit unless numerics.force_time_step. A
    protocol without stage numerics gets one entry, "all", from numerics.time_step or its safety factor."""
    if not protocol.stage_numerics:
        estimate = critical_time_step(scene, protocol.numerics)
        steps = {"all": (float(estimate["time_step"]), float(estimate["critical"]))}
    else:
        steps = {}
        for name, numerics in protocol.stage_numerics.items():
            scaled = scene.scaled(numerics.granule_mass_scaling, numerics.foil_mass_scaling)
            steps[name] = (float(numerics.time_step), float(critical_time_step(scaled)["critical"]))
    for name, (step, limit) in steps.items():
        if step > limit and not protocol.numerics.force_time_step:
            raise TimeStepTooLarge(
                f"the time step {step:.4g} s of the {name} stage exceeds the stability limit {limit:.4g} s of the "
                f"scene at that stage's masses (P-wave and sqrt(m/k) estimates; the stiffest contact or link decides). Lower "
                f"numerics.time_step or numerics.time_step_safety (<= 1), raise numerics.mass_scaling, or set "
                f"numerics.force_time_step=true to run anyway (the runtime guard will stop a diverging run)."
            )
    return steps


def scene_geometry(scene: Scene) -> SceneGeometry:
    """What the driver's observables need of ``scene`` (pressure centres, foil count, bottom plate, cylinder)."""
    lattice = scene.lattice
    bottoms = [p.point[2] for p in scene.planes if p.kind == WallKind.BOTTOM_PLATE]
    return SceneGeometry(
        centres=np.zeros(0, np.int64) if lattice is None else lattice.centres,
        centre_neighbours=np.zeros((0, 4), np.int64) if lattice is None else lattice.centre_neighbours,
        n_foil=scene.n_foil,
        bottom=bottoms[0] if bottoms else None,
        cylinder_radius=None if scene.cylinder is None else scene.cylinder.radius,
    )


@dataclasses.dataclass(frozen=True)
class Capabilities:
    """Effects (EffectSet field names) a backend reproduces, and free-form notes for ``vppsim backends``."""

    effects: frozenset[str]
    notes: str = ""

    def check(self, backend_name: str, effects: EffectSet) -> None:
        """Raise UnsupportedEffect naming every effect of ``effects`` this backend lacks."""
        wanted = {f.name for f in dataclasses.fields(effects) if getattr(effects, f.name)}
        missing = sorted(wanted - self.effects)
        if missing:
            raise UnsupportedEffect(
                f"backend '{backend_name}' cannot reproduce the effect(s) {', '.join(missing)} that this study "
                f"calls for, and vppsim does not approximate silently. Use the 'numba' backend, or change the study "
                f"so it does not need them."
            )


#: Called by a backend with partial results while it runs (the store checkpoints them).
CheckpointSink = Callable[[RunResult], None]


class StageProgress(TypingProtocol):
    """Progress reporting of a running backend (a rich progress bar in the CLI, nothing in tests)."""

    def start_stage(self, name: str, total: float, unit: str) -> None: ...

    def advance_to(self, done: float) -> None: ...

    def end_stage(self) -> None: ...


class Backend(TypingProtocol):
    name: str

    def capabilities(self) -> Capabilities: ...

    def availability(self) -> str | None:
        """None when usable here, else a sentence saying what is missing and how to install it."""
        ...

    def run(
        self,
        scene: Scene,
        protocol: Protocol,
        *,
        progress: StageProgress | None = None,
        checkpoint: CheckpointSink | None = None,
        restart: Path | None = None,
    ) -> RunResult:
        """Run the protocol; ``checkpoint`` receives partial results, ``restart`` (a directory) holds the restart
        checkpoints: the run resumes from the newest one there, and writes new ones as it goes."""
        ...

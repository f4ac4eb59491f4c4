"""Everything a run refuses before it starts, in one function for ``vppsim validate`` and ``vppsim run``.

:func:`preflight` takes a loaded study (its fields and cross-field rules already checked, with file and line,
by ``vppsim.spec``: that includes ``backend.name`` and ``backend.options``) and goes as far as a run can go
without simulating: it instantiates the backend, builds the scene and the protocol, and applies the checks the
backend would otherwise apply once the run has started. Each refusal is a :class:`~vppsim.errors.UserError`
(exit code 2), with the same message from ``validate`` as from ``run``.

The order puts what is wrong with the study before what is missing on this machine: the effects the backend
cannot reproduce, walls it cannot represent, a time step above the stability limit; then whether the backend's
software is installed (the message says how to install it).
"""

from __future__ import annotations

from collections.abc import Callable

from vppsim.engine.backend import Backend, check_time_steps
from vppsim.engine.registry import check_available, get_backend
from vppsim.scene.build import build_protocol, build_scene
from vppsim.scene.protocol import Protocol
from vppsim.scene.scene import Scene
from vppsim.spec.study import StudySpec


def _yade_scene_checks(scene: Scene, protocol: Protocol) -> None:
    """What the Yade backend refuses only when it writes its inputs: plane walls that are not axis-aligned."""
    from vppsim.engine.yade.backend import _plane_record

    for plane in scene.planes:
        _plane_record(plane)


#: backend name -> checks of a built scene the backend makes only inside ``run`` (each raises a UserError).
SCENE_CHECKS: dict[str, Callable[[Scene, Protocol], None]] = {"yade": _yade_scene_checks}


def preflight(spec: StudySpec) -> tuple[Backend, Scene, Protocol]:
    """The backend, scene and protocol of ``spec``, once every check a run makes before starting has passed.

    Raises a UserError for: options that are not the backend's, effects the backend cannot reproduce
    (UnsupportedEffect), a scene it cannot represent, a time step above the stability limit without
    numerics.force_time_step (TimeStepTooLarge), and a backend not installed here (BackendUnavailable).
    """
    backend = get_backend(spec.backend.name, spec.backend.options, require_available=False)
    scene = build_scene(spec)
    protocol = build_protocol(spec, scene)
    backend.capabilities().check(backend.name, scene.effects)
    scene_checks = SCENE_CHECKS.get(backend.name)
    if scene_checks is not None:
        scene_checks(scene, protocol)
    check_time_steps(scene, protocol)
    check_available(backend)
    return backend, scene, protocol

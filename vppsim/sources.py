"""Digests of vppsim's own source files: they name a compiled engine variant and, with the spec, a run.

A run id that hashed only the spec, the backend and ``vppsim.__version__`` would hand back a finished run made by
older physics after an edit to a law, a kernel, the driver or the scene builder (the version string does not
move with every edit). The run id therefore carries :data:`PHYSICS_DIGEST`, a digest of every source file under
:data:`PHYSICS_PACKAGES`: any edit there gives new run ids, and the old runs stay on disk, never reused.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

from vppsim import __version__

PACKAGE_ROOT = Path(__file__).resolve().parent

#: Subpackages whose sources decide a run's numbers: the engines (laws, kernels, the protocol driver, the Yade
#: script) and the scene builder (geometry, materials, the protocol's values).
PHYSICS_PACKAGES = ("engine", "scene")


def source_digest(paths: Iterable[Path], root: Path) -> str:
    """12 hex digits of SHA-1 over ``paths`` (sorted by their names relative to ``root``), names and contents."""
    digest = hashlib.sha1()
    for path in sorted(paths, key=lambda p: str(p.relative_to(root))):
        content = path.read_bytes()
        digest.update(f"{path.relative_to(root)}\0{len(content)}\0".encode())
        digest.update(content)
    return digest.hexdigest()[:12]


def physics_digest(package_root: Path = PACKAGE_ROOT) -> str:
    """The digest of every ``.py`` file under :data:`PHYSICS_PACKAGES` of the package at ``package_root``."""
    files = [path for package in PHYSICS_PACKAGES for path in (package_root / package).rglob("*.py")]
    return source_digest(files, package_root)


#: The digest of this installation's physics sources.
PHYSICS_DIGEST = physics_digest()


def engine_version() -> str:
    """``<vppsim version>+<physics digest>``: what a run id and run.nc's provenance name as the engine."""
    return f"{__version__}+{PHYSICS_DIGEST}"

"""Compile one variant of a factory's closure (a kernel, or the time loop), with its own on-disk cache entry.

Numba names a function's cache index after its qualified name, so all closures made by one factory would
share one index; with several variants in use the cache then serves the code of one variant for another
(seen here: a scene without damping ran the damped kernel's compiled code). Giving every variant a qualified
name made from its flags keeps the entries apart, and each variant is compiled once per machine and version
of the engine's sources.

Numba checks only the timestamp of the file that defines a cached function, but the compiled code also holds
the functions it calls (the laws, the kernels inside the time loop), which live in other files. The name
therefore also carries a digest of every source file of this package and of the protocol driver (whose
pressure ramp the loop compiles): an edit to any of them (the recorder
too) gives every variant a new cache entry instead of stale code. The old entries stay in ``__pycache__``
until it is removed.
"""

from __future__ import annotations

import hashlib
import types
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

from vppsim.sources import source_digest

_PACKAGE = Path(__file__).resolve().parent

#: The protocol driver: the loop compiles its pressure ramp.
_DRIVER = _PACKAGE.parent / "driver.py"


def _source_digest() -> str:
    return source_digest([*_PACKAGE.rglob("*.py"), _DRIVER], _PACKAGE.parent)


#: Digest of every source file of the compiled engine (this package), part of every variant's cache name.
ENGINE_SOURCE_DIGEST = _source_digest()


#: Code generation of every kernel. ``error_model="numpy"``: a float division by zero gives inf or NaN (which the
#: engine's finiteness check catches) instead of a test and a branch before every division in the hot loops.
#: ``fastmath={"contract"}``: LLVM may fuse a multiply and an add into one FMA instruction (one rounding instead
#: of two); no other fast-math licence, so NaN and inf keep their meaning and no sum is reordered. Measured on the
#: column with the branch-free damping, side by side, one thread: 6.6e6 -> 8.0e6 particle-steps/s.
KERNEL_OPTIONS = {"error_model": "numpy", "fastmath": {"contract"}}


def compile_variant(function: Callable, parallel: bool, **flags: bool):
    """``numba.njit(cache=True, parallel=parallel, **KERNEL_OPTIONS)`` of ``function`` under a name unique to
    its flags and to the engine's sources. The flags enter the name as a 12-character digest: spelled out, the
    time loop's thirteen flags made cache file names of 220 bytes, near the 255 a file system allows."""
    if not all(isinstance(value, (bool, np.bool_)) for value in flags.values()):
        raise TypeError(f"compile_variant flags must be bools (they name the variant): {flags}")
    spelled = "_".join(f"{name}{int(bool(value))}" for name, value in sorted(flags.items()))
    tag = hashlib.sha1(spelled.encode()).hexdigest()[:12]
    mode = "parallel" if parallel else "serial"
    function.__qualname__ = f"{function.__name__}__{tag}_{mode}_{ENGINE_SOURCE_DIGEST}"
    return numba.njit(cache=True, parallel=parallel, **KERNEL_OPTIONS)(function)


def with_globals(function: Callable, kernels: dict[str, Callable]) -> Callable:
    """``function`` with the compiled ``kernels`` among its globals, under their names.

    A compiled function reaches the kernels it calls as globals of its own, not as closure cells: Numba keys a
    closure's cache entry on its pickled cells, and a pickled dispatcher differs from process to process, so a
    function closing over its kernels was compiled anew in every process (2-4 s per variant of the time loop).
    Globals are frozen into the compiled code and stay out of the key; the flags in the cached name
    (:func:`compile_variant`) tell the variants apart."""
    return types.FunctionType(
        function.__code__, {**function.__globals__, **kernels}, function.__name__, function.__defaults__,
        function.__closure__,
    )

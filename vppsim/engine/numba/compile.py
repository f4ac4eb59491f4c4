"""Compile one variant of a kernel factory's closure, with its own on-disk cache entry.

Numba names a function's cache index after its qualified name, so all closures made by one factory would
share one index; with several variants in use the cache then serves the code of one variant for another
(seen here: a scene without damping ran the damped kernel's compiled code). Giving every variant a qualified
name that spells out its flags keeps the entries apart, and each variant is compiled once per machine.

Numba checks only the timestamp of the file that defines a cached function, but the compiled code also holds
the functions it calls (the laws, the kernels inside the time loop), which live in other files. The name
therefore also carries a digest of the engine's sources: an edit to any of them gives every variant a new
cache entry instead of stale code.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

import numba

#: Digest of every source file of the compiled engine (this package), part of every variant's cache name.
ENGINE_SOURCE_DIGEST = hashlib.sha1(
    b"".join(path.read_bytes() for path in sorted(Path(__file__).resolve().parent.rglob("*.py")))
).hexdigest()[:12]


def compile_variant(function: Callable, parallel: bool, **flags: bool):
    """``numba.njit(cache=True, parallel=parallel)`` of ``function`` under a name unique to its flags and to
    the engine's sources."""
    tag = "".join(f"{name}{int(bool(value))}_" for name, value in sorted(flags.items()))
    mode = "parallel" if parallel else "serial"
    function.__qualname__ = f"{function.__name__}__{tag}{mode}_{ENGINE_SOURCE_DIGEST}"
    return numba.njit(cache=True, parallel=parallel)(function)

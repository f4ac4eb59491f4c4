"""Compile one variant of a kernel factory's closure, with its own on-disk cache entry.

Numba names a function's cache index after its qualified name, so all closures made by one factory would
share one index; with several variants in use the cache then serves the code of one variant for another
(seen here: a scene without damping ran the damped kernel's compiled code). Giving every variant a qualified
name that spells out its flags keeps the entries apart, and each variant is compiled once per machine.
"""

from __future__ import annotations

from collections.abc import Callable

import numba


def compile_variant(function: Callable, parallel: bool, **flags: bool):
    """``numba.njit(cache=True, parallel=parallel)`` of ``function`` under a name unique to its flags."""
    tag = "_".join(f"{name}{int(bool(value))}" for name, value in sorted(flags.items()))
    mode = "parallel" if parallel else "serial"
    function.__qualname__ = f"{function.__name__}__{tag}__{mode}" if tag else f"{function.__name__}__{mode}"
    return numba.njit(cache=True, parallel=parallel)(function)

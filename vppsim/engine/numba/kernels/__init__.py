"""Compiled kernels of the Numba engine, one file per effect; factories take compile-time flags only."""

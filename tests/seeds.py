"""The suite's seeds, shifted together by one environment variable.

DEM trajectories are chaotic: another CPU, compiler or package version takes another path through the same
spec. A test that decides for a reason decides the same way on another set of paths, and
``VPPSIM_TEST_SEED_OFFSET=100 make test`` runs the whole suite on one: every granule placement
(``numerics.seed``) and every random test scene the suite builds takes its seed from :func:`seed`.
"""

from __future__ import annotations

import os

#: Added to every seed of the suite (environment variable ``VPPSIM_TEST_SEED_OFFSET``, default 0).
SEED_OFFSET: int = int(os.environ.get("VPPSIM_TEST_SEED_OFFSET", "0"))


def seed(base: int) -> int:
    """The suite's seed ``base`` shifted by :data:`SEED_OFFSET`."""
    return base + SEED_OFFSET


def seed_override(base: int = 1) -> str:
    """The study override that places the granules with the suite's seed ``base``."""
    return f"numerics.seed={seed(base)}"

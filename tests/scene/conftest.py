"""Factories of small scenes' specs for the scene-builder tests (no studies/ files)."""

from __future__ import annotations

import pytest

from vppsim.spec.study import StudySpec

QUICK_GEOMETRY = dict(envelope_radius=0.0041, envelope_height=0.012, foil_sphere_radius=0.00025, foil_thickness=0.0005)


def quick_spec(**sections) -> StudySpec:
    """A small damper (n_kfc = 51, odd like Table 1; n_kfh = 24) with 0.5 mm granules; sections override."""
    geometry = {**QUICK_GEOMETRY, **sections.pop("geometry", {})}
    granules = {"radius": 0.0005, **sections.pop("granules", {})}
    return StudySpec(geometry=geometry, granules=granules, **sections)


@pytest.fixture
def make_quick_spec():
    return quick_spec


@pytest.fixture(scope="session")
def table1_spec() -> StudySpec:
    return StudySpec()

"""Foil stiffness: a foil-only cylinder, ends held, inflated by 1 kPa, against thin-shell u = p s_rm² / (E_f t_f).

The runs and the measurement are benchmarks/foil_inflation.py (:func:`inflate`); the lattice analysis that
predicts the ratios is in vppsim.scene.envelope.membrane_equivalent_modulus. Measured ratios (ring mean / u):
paper rule (Eq 2) ≈ 2 — the net is half as stiff as the foil — and membrane-equivalent ≈ 1 less the seam
deficit 1/n_kfc. Each default case runs ~2–10 s on one core (about 1300 spheres, 0.01–0.045 s simulated).
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from vppsim.scene.build import build_scene
from vppsim.scene.envelope import MEMBRANE_EQUIVALENT_FACTOR
from vppsim.spec.load import load_spec

_BENCHMARK = Path(__file__).resolve().parents[2] / "benchmarks" / "foil_inflation.py"
STUDIES = Path(__file__).resolve().parents[2] / "studies"

#: One worker runs the whole module under `pytest -n 2 --dist loadgroup`, so the shared runs happen once.
pytestmark = pytest.mark.xdist_group("physics-foil-inflation")


def _load_benchmark():
    name = "vppsim_benchmarks_foil_inflation"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, _BENCHMARK)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


inflation = _load_benchmark()


@pytest.fixture(scope="module")
def results():
    """Cache of inflation runs by (case, rule, bending): several tests read the same run."""
    cache = {}

    def run(geometry_name: str, rule: str, bending: float = 0.0):
        key = (geometry_name, rule, bending)
        if key not in cache:
            geometry = getattr(inflation, geometry_name)
            cache[key] = inflation.inflate(inflation.inflation_spec(geometry, rule, bending))
        return cache[key]

    return run


@pytest.mark.parametrize("study", ["quick", "paper_table1"])
def test_membrane_equivalent_factor_is_the_lattice_s(study):
    """The factor the membrane-equivalent rule divides by is the built net's: axial link lines a distance w apart
    around the circumference, each a chain of links of rest length l, give the net an axial membrane stiffness
    k_n l / w, so E_f t_f needs k_n = (w / l) E_f t_f. Counted on the envelope vppsim builds for the study."""
    lattice = build_scene(load_spec(STUDIES / f"{study}.yaml", ["granules.count=none"])).lattice
    first, second = lattice.links[:, 0], lattice.links[:, 1]  # foil particles come first: index = site
    axial = lattice.site_k[first] == lattice.site_k[second]
    lines = np.unique(lattice.site_k[first[axial]]).size
    spacing = 2 * math.pi * lattice.s_rm / lines
    length = float(np.mean(lattice.link_rest_length[axial]))
    assert spacing / length == pytest.approx(MEMBRANE_EQUIVALENT_FACTOR, rel=1.5 / lattice.n_kfc)


def test_prediction_formula():
    """(E_f t_f / k_n) 2 cos(π/n) (2⌊n/2⌋/n): n = 48 → 1.99572 (paper), n = 47 → 1.95308, n = 125 → 1.98338."""
    assert inflation.predicted_ratio(48, 8e4, 8e4) == pytest.approx(2 * math.cos(math.pi / 48), rel=1e-12)
    assert inflation.predicted_ratio(47, 8e4, 8e4) == pytest.approx(1.95308, abs=1e-5)
    assert inflation.predicted_ratio(125, 5e4, 5e4) == pytest.approx(1.98338, abs=1e-5)
    assert inflation.predicted_ratio(125, 1e5, 5e4) == pytest.approx(1.98338 / 2, abs=1e-5)


@pytest.mark.parametrize(
    ("rule", "expected"), [("paper", 1.9957), ("membrane-equivalent", 0.9979)], ids=["paper", "membrane-equivalent"]
)
def test_even_lattice_inflation_ratio(results, rule, expected):
    """n_kfc = 48 (no seam), no bending springs: measured 1.9960 (paper) and 0.9979 (membrane-equivalent).

    Assert the lattice prediction within 0.5 % and, for membrane-equivalent, 1 within 1 %; the response is
    axisymmetric (no ring shift) and at equilibrium (kinetic / elastic energy < 1e-8).
    """
    result = results("QUICK_EVEN", rule)
    assert result.n_kfc == 48
    assert result.predicted == pytest.approx(expected, abs=1e-4)
    assert result.ratio == pytest.approx(result.predicted, rel=0.005)
    assert result.ring_shift_ratio < 0.01
    assert result.kinetic_to_elastic < 1e-8
    if rule == "membrane-equivalent":
        assert result.ratio == pytest.approx(1.0, abs=0.01)


def test_ends_are_held_and_the_middle_is_uniform(results):
    """Rows at the held ends do not move; the mid-height rings agree with each other to 0.1 % (a tall enough tube)."""
    result = results("QUICK_EVEN", "paper")
    rows = result.row_ratios
    assert rows[0] == 0.0 and rows[-1] == rows[-2] == rows[-3] == 0.0  # fixed row j = 2, three driven rows
    middle = len(rows) // 2
    rings = [rows[i] for i in range(middle - 4, middle + 5) if (i + 2) % 2 == 1]  # index i is row j = i + 2
    assert max(rings) - min(rings) < 0.001 * result.ratio


@pytest.mark.parametrize(
    ("rule", "expected"), [("paper", 1.9531), ("membrane-equivalent", 0.9765)], ids=["paper", "membrane-equivalent"]
)
def test_odd_lattice_with_bending_springs(results, rule, expected):
    """The quick envelope's n_kfc = 47 (a seam), bending_factor 1: measured 1.9520 and 0.9761, prediction ± 1 %.

    The membrane-equivalent rule gives 1 within 3 % (the seam deficit 1/47 = 2.1 % of the load is missing).
    """
    result = results("QUICK_ODD", rule, 1.0)
    assert result.n_kfc == 47
    assert result.predicted == pytest.approx(expected, abs=1e-4)
    assert result.ratio == pytest.approx(result.predicted, rel=0.01)
    assert result.ring_shift_ratio < 3.0  # the seam resultant barely moves a tube with bending springs
    assert result.kinetic_to_elastic < 1e-8
    if rule == "membrane-equivalent":
        assert result.ratio == pytest.approx(1.0, abs=0.03)


def test_odd_lattice_without_bending_shears_sideways(results):
    """KNOWN PROBLEM, measured: n_kfc = 47, bending_factor 0 (the default), 1 kPa for 0.045 s.

    The seam's resultant (p 8 r_kf² per ring) meets a net without in-plane shear stiffness (free sphere rotations
    relax the link shear springs): the mid-height ring moves ~370 u sideways, the seam spheres ~770 u inward
    (u = 0.45 µm) and the ring mean is meaningless (−36 u). At physical foil masses (auto mass scaling of a
    foil-only scene) the sheared tube comes to rest within the hold (kinetic / elastic energy 5e-5); with masses
    100 times heavier it was still moving (kinetic ≈ elastic): the shear is the net's equilibrium, not a transient.
    This test pins the diagnosis; when the seam or the shear stiffness is fixed it must be rewritten.
    """
    result = results("QUICK_ODD", "paper", 0.0)
    assert result.ring_shift_ratio > 50.0
    assert result.seam_ratio < -100.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("rule", "expected"), [("paper", 1.9834), ("membrane-equivalent", 0.9917)], ids=["paper", "membrane-equivalent"]
)
def test_table1_envelope_inflation_ratio(rule, expected):
    """Table 1 (n_kfc = 125, 9163 spheres), bending_factor 1: the prediction within 1 %; membrane-equivalent 1 ± 1.5 %."""
    result = inflation.inflate(inflation.inflation_spec(inflation.TABLE1, rule, 1.0))
    assert result.n_kfc == 125
    assert result.predicted == pytest.approx(expected, abs=1e-4)
    assert result.ratio == pytest.approx(result.predicted, rel=0.01)
    if rule == "membrane-equivalent":
        assert result.ratio == pytest.approx(1.0, abs=0.015)

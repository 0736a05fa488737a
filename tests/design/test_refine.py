"""Refined eigenvalue bounds: guaranteed (never past any sampled value), tight (within the
tolerance of the sampled extreme), and enough to certify a realistic 3-link arm."""
from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from gainbench.design.refine import SymmetricMatrixFunction, extreme_eigenvalue

ROOT = Path(__file__).resolve().parents[2]


def _random_matrix_function(seed: int, n: int, dims: int):
    """A smooth symmetric matrix function with trigonometric entries (like an inertia matrix)."""
    rng = np.random.default_rng(seed)
    A0 = rng.normal(size=(n, n))
    base = A0 @ A0.T + 0.05 * np.eye(n)
    terms = [(rng.normal(size=(n, n)) * 0.3, rng.integers(0, dims), rng.uniform(0.5, 2.0)) for _ in range(3)]

    def build(x):
        S = ca.DM(base)
        for B, d, w in terms:
            S = S + ca.DM(B + B.T) * ca.cos(w * x[int(d)])
        return S
    return build


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3), dims=st.integers(1, 2), which=st.sampled_from(["min", "max"]))
def test_bounds_are_guaranteed_and_tight(seed, n, dims, which):
    build = _random_matrix_function(seed, n, dims)
    fn = SymmetricMatrixFunction(build, dims)
    box = (np.full(dims, -math.pi), np.full(dims, math.pi))
    result = extreme_eigenvalue(fn, [box], which, tolerance=0.02, max_cells=200_000)
    rng = np.random.default_rng(seed + 1)
    points = rng.uniform(-math.pi, math.pi, (20_000, dims))
    eig = np.linalg.eigvalsh(fn.matrices(points))
    if which == "min":
        truth = eig[:, 0].min()
        assert result.bound <= truth + 1e-12
    else:
        truth = eig[:, -1].max()
        assert result.bound >= truth - 1e-12
    if result.converged:
        assert abs(result.bound - result.sampled) <= 0.02 * abs(result.sampled) + 1e-12


def test_a_realistic_three_link_arm_certifies():
    """Links 0.8/0.6/0.4 m, 2/1.5/0.8 kg, motors at the joints: M(q) is badly conditioned
    (lambda_min about 0.019 against 11 kg m^2), and a plain interval enclosure gave a negative m1."""
    from gainbench.design.certificate import certify
    from gainbench.design.files import load_design

    design = load_design(ROOT / "examples" / "three_link_linear.toml")
    cert = certify(design)
    b = cert.bounds
    assert b.m1 > 0 and b.refinement["m1"].tightness <= 0.10
    assert 0.017 < b.m1 <= b.refinement["m1"].sampled < 0.0195
    assert cert.verdict == "proved" and cert.scope == "global"


def test_a_loose_m1_names_the_bound_its_sample_and_the_option():
    from dataclasses import replace

    from gainbench.design.certificate import certify
    from gainbench.design.files import load_design

    design = load_design(ROOT / "examples" / "three_link_linear.toml")
    coarse = replace(design.certificate_spec(), tolerance=50.0, refine_cells=0)  # the first cells only
    cert = certify(design, coarse)
    if cert.bounds.m1 > 0:
        pytest.skip("the first grid already resolves m1 for this arm")
    failure = next(c for c in cert.failures if c.key == "m1_positive")
    assert "sampled minimum" in failure.detail and "tolerance" in failure.detail and "refine_cells" in failure.detail

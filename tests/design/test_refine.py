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


def _bowl(centre, depth: float):
    """diag(f(x), 2), f with its minimum -depth at ``centre`` (not on any grid) and its maximum at a corner."""
    c = [float(v) for v in centre]

    def build(x):
        f = (x[0] - c[0]) ** 2 + 3 * (x[1] - c[1]) ** 2 + 0.5 * (x[0] - c[0]) * (x[1] - c[1]) - depth
        return ca.diag(ca.vertcat(f, 2.0))
    return SymmetricMatrixFunction(build, 2)


BOX = [(np.array([-1.0, -1.0]), np.array([1.0, 1.0]))]


def test_the_best_found_reaches_an_extreme_that_plain_sampling_misses():
    from gainbench.design.refine import LOCAL_SAMPLES, best_found

    centre, depth = (0.31415926, -0.27182818), 1.0
    fn = _bowl(centre, depth)
    found = best_found(fn, BOX, "min")
    assert abs(found - (-depth)) <= 1e-6
    rng = np.random.default_rng(0)
    points = BOX[0][0] + rng.uniform(size=(LOCAL_SAMPLES, 2)) * (BOX[0][1] - BOX[0][0])
    plain = float(np.linalg.eigvalsh(fn.matrices(points))[:, 0].min())
    assert plain - (-depth) > 1e-6  # the same number of samples alone is not within 1e-6
    result = extreme_eigenvalue(fn, BOX, "min", tolerance=0.02, max_cells=4_000_000)
    assert abs(result.sampled - (-depth)) <= 1e-6 and result.bound <= -depth
    assert best_found(fn, BOX, "min") == found  # deterministic: seeded, fixed iteration counts


def test_the_best_found_maximum_is_exact_and_never_past_the_guaranteed_bound():
    from gainbench.design.refine import best_found

    fn = SymmetricMatrixFunction(lambda x: ca.reshape(ca.sin(3 * x[0] + 0.2) * ca.cos(2 * x[1] - 0.4)
                                                      + 0.1 * x[0] * x[1], 1, 1), 2)
    from scipy.optimize import minimize

    starts = [np.array([a, b]) for a in np.linspace(-0.9, 0.9, 7) for b in np.linspace(-0.9, 0.9, 7)]
    truth = -min(minimize(lambda z: -(math.sin(3 * z[0] + 0.2) * math.cos(2 * z[1] - 0.4) + 0.1 * z[0] * z[1]), s,
                          bounds=[(-1, 1), (-1, 1)], tol=1e-14).fun for s in starts)
    found = best_found(fn, BOX, "max")
    assert abs(found - truth) <= 1e-6
    result = extreme_eigenvalue(fn, BOX, "max", tolerance=0.02, max_cells=4_000_000)
    assert result.bound >= truth and abs(result.sampled - truth) <= 1e-6


@pytest.mark.parametrize("example", ["paper_linear", "three_link_linear"])
def test_every_guaranteed_bound_is_on_the_right_side_of_its_best_found_value(example):
    from gainbench.design.files import load_design
    from gainbench.design.model_bounds import model_bounds

    design = load_design(ROOT / "examples" / f"{example}.toml")
    spec = design.certificate_spec()
    b = model_bounds(design.robot, design.trajectory, design.scenario, spec.uncertainty, "tight", spec.tolerance,
                     spec.refine_cells)
    assert b.refinement
    for name, r in b.refinement.items():
        if name == "m1":
            assert r.bound <= r.sampled, (name, r)
        else:
            assert r.bound >= r.sampled, (name, r)


def test_the_ur5_inertia_bounds_stay_on_the_right_side_of_the_best_found_values():
    """A short refinement of the UR5's M over four angles: guaranteed, and the best found between."""
    from gainbench.design.bounding_models import bounding_model
    from gainbench.design.files import load_design
    from gainbench.design.refine import best_found

    design = load_design(ROOT / "examples" / "ur5_linear.toml")
    robot, n = design.robot, design.robot.n
    box = [(np.full(n, -math.pi), np.full(n, math.pi))]
    for side, which in ((-1, "min"), (1, "max")):
        model = bounding_model(robot, side)
        fn = SymmetricMatrixFunction(lambda q, model=model: model.dynamics.M(model.q(q), 1.0), n)
        result = extreme_eigenvalue(fn, box, which, tolerance=0.02, max_cells=0)  # the first cells only
        found = best_found(fn, box, which)
        assert result.sampled == found or (result.sampled < found if which == "min" else result.sampled > found)
        assert (result.bound <= result.sampled) if which == "min" else (result.bound >= result.sampled)


@pytest.mark.slow
def test_the_ur5_bounds_are_compared_with_what_a_local_search_finds():
    """The UR5's k_C and k_C_delta against the best found operator norms (an independent
    multi-start search found at least 4.559 and 1.052, where plain sampling said 3.70 and 0.909),
    and every guaranteed bound on the right side of its best found value."""
    from gainbench.design.files import load_design
    from gainbench.design.model_bounds import model_bounds

    design = load_design(ROOT / "examples" / "ur5_linear.toml")
    spec = design.certificate_spec()
    b = model_bounds(design.robot, design.trajectory, design.scenario, spec.uncertainty, "tight", spec.tolerance,
                     spec.refine_cells)
    assert b.refinement["k_C"].sampled >= 4.55 and b.refinement["k_C_delta"].sampled >= 1.05
    for name, r in b.refinement.items():
        assert (r.bound <= r.sampled) if name == "m1" else (r.bound >= r.sampled), (name, r)


def test_the_queue_is_first_in_first_out_and_keeps_the_cells_taken_last_intact():
    """Random takes and pushes against a plain list: the same cells in the same order, and a
    push (which may move what is left to the buffer's front, or into a new buffer) never
    changes the view the last take returned."""
    from collections import deque

    from gainbench.design.refine import _Cells, _Queue

    rng = np.random.default_rng(11)
    counter = iter(range(10**9))

    def fresh(count):
        ids = np.array([next(counter) for _ in range(count)], float)
        return _Cells(np.tile(ids[:, None], (1, 3)), np.tile(ids[:, None] + 0.5, (1, 3)), ids)

    first = fresh(40)
    queue, model = _Queue(first), deque(first.plain.tolist())
    for _ in range(400):
        part = queue.take(int(rng.integers(1, 64)))
        expected = [model.popleft() for _ in range(len(part))]
        assert part.plain.tolist() == expected and part.lo[:, 2].tolist() == expected
        snapshot = (part.lo.copy(), part.hi.copy(), part.plain.copy())
        new = fresh(int(rng.integers(0, 2 * len(part) + 2)))
        queue.push(new)
        model.extend(new.plain.tolist())
        assert all(np.array_equal(a, b) for a, b in zip(snapshot, (part.lo, part.hi, part.plain)))
        assert len(queue) == len(model)
        if not len(queue):
            break

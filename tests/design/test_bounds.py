"""Model and gain bounds: the paper's numbers in paper mode, and guaranteed bounds (never below a sample)."""
from __future__ import annotations

import numpy as np
import pytest

from gainbench.design.bound_types import Region, UncertaintySet
from gainbench.design.gain_bounds import gain_bounds
from gainbench.design.model_bounds import model_bounds
from gainbench.design.trajectory_bounds import trajectory_bounds
from gainbench.design.families import get_family
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.errors import ConfigError

PAPER_SET = UncertaintySet(0.0, 1.0, 0.5)
PAPER_REGION = Region((1.6, 1.6), (10.0, 10.0))


@pytest.fixture(scope="module")
def bounds(paper_nonlinear):
    d = paper_nonlinear
    return {mode: model_bounds(d.robot, d.trajectory, d.scenario, PAPER_SET, mode) for mode in ("paper", "tight")}


def test_section_v_in_paper_mode(bounds):
    """Section V: k_C = 2 from C - C_n, and delta_C = k_C * ||q_d'|| with ||q_d'|| <= 1.1."""
    b = bounds["paper"]
    assert b.k_C_delta == pytest.approx(2.0, rel=1e-3)
    assert b.k_qd1 == pytest.approx(1.1, rel=0.02)  # sqrt(2) * pi / 4 = 1.1107, printed as 1.1
    assert b.delta_C == pytest.approx(2.2, rel=0.02)
    assert 2.0 <= b.k_C_delta <= 2.0 * (1 + 1e-4)  # a guaranteed bound, within 1e-4 of the exact 2


def test_tight_mode_is_no_larger(bounds):
    paper, tight = bounds["paper"], bounds["tight"]
    for key in ("k_C", "k_C_delta", "delta_C", "k_qd1", "k_qd2"):
        assert getattr(tight, key) <= getattr(paper, key) * (1 + 1e-12), key
    assert tight.delta_C < 0.5 * paper.delta_C
    assert "paper" in paper.methods["delta_C"] and "tight" in tight.methods["delta_C"]


def _samples(paper_nonlinear, count=4000, seed=1):
    rng = np.random.default_rng(seed)
    d = paper_nonlinear
    dyn = build_dynamics(d.robot)
    qs = rng.uniform(-np.pi, np.pi, size=(count, 2))
    ms = rng.choice([0.0, 1.0, 0.5], size=count)
    return dyn, qs, ms, rng


def test_bounds_are_never_below_sampled_values(bounds, paper_nonlinear):
    dyn, qs, ms, rng = _samples(paper_nonlinear)
    eig = np.array([np.linalg.eigvalsh(np.array(dyn.M(q, m))) for q, m in zip(qs, ms)])
    for b in bounds.values():
        assert b.m1 <= eig[:, 0].min() and b.m2 >= eig[:, -1].max()
        assert b.m1 >= 0.98 * eig[:, 0].min()  # and tight: within the refinement tolerance
    ratio_C, ratio_dC, dM, dg = 0.0, 0.0, 0.0, 0.0
    for q, m in zip(qs[:1000], ms[:1000]):
        y, z = rng.normal(size=2), rng.normal(size=2)
        C = np.array(dyn.C(q, y, m))
        ratio_C = max(ratio_C, np.linalg.norm(C @ z) / (np.linalg.norm(y) * np.linalg.norm(z)))
        for extreme in (0.0, 1.0):
            dC = np.array(dyn.C(q, y, extreme)) - np.array(dyn.C(q, y, 0.5))
            ratio_dC = max(ratio_dC, np.linalg.norm(dC, 2) / np.linalg.norm(y))
            dM = max(dM, np.linalg.norm(np.array(dyn.M(q, extreme)) - np.array(dyn.M(q, 0.5)), 2))
            dg = max(dg, np.linalg.norm(np.array(dyn.g(q, extreme)) - np.array(dyn.g(q, 0.5))))
    for b in bounds.values():
        assert b.k_C >= ratio_C and b.k_C_delta >= ratio_dC
        assert b.delta_M >= dM and b.delta_g >= dg
    assert bounds["tight"].delta_M <= 1.02 * dM  # the refined enclosure is close to the truth
    assert bounds["tight"].delta_g <= 1.02 * dg


def test_tight_delta_c_is_within_ten_percent_of_its_true_supremum(bounds, paper_nonlinear):
    """delta_C stands for sup_q sup_{|y| = 1} ||C(q, y) - C_n(q, y)||_2 * k_qd1; sampled densely, the
    supremum is about 0.81, and the guaranteed tight bound must lie within 10 % above it."""
    dyn = build_dynamics(paper_nonlinear.robot)
    q2 = np.linspace(-np.pi, np.pi, 721)
    angles = np.linspace(0, np.pi, 361)
    worst = 0.0
    for a in q2:
        for theta in angles[::4]:
            y = np.array([np.cos(theta), np.sin(theta)])
            dC = 0.5 * (np.array(dyn.C([0.0, a], y, 1.0)) - np.array(dyn.C([0.0, a], y, 0.0)))
            worst = max(worst, np.linalg.norm(dC, 2))
    true = worst * bounds["tight"].k_qd1
    assert 0.78 < true < 0.84
    assert true <= bounds["tight"].delta_C <= 1.10 * true
    refined = bounds["tight"].refinement["k_C_delta"]
    assert refined.sampled <= bounds["tight"].k_C_delta and refined.tightness <= 0.10


def test_trajectory_bounds_enclose_the_samples(paper_nonlinear):
    t = np.linspace(0, 10, 20001)
    _, v, a = paper_nonlinear.trajectory.evaluate(t)
    tb = trajectory_bounds(paper_nonlinear.trajectory, 10.0)
    assert np.linalg.norm(v, axis=1).max() <= tb["velocity_norm"] <= 1.001 * np.linalg.norm(v, axis=1).max()
    assert np.linalg.norm(a, axis=1).max() <= tb["acceleration_norm"]
    assert tb["velocity_componentwise"] == pytest.approx(np.sqrt(2) * np.pi / 4, rel=1e-3)


def test_paper_gains_satisfy_kd1_above_delta_c(paper_linear, paper_nonlinear, bounds):
    """The paper: for |q~_i| <= 1.6 and |q~'_i| <= 10 'it is readily verified that ... k_d1 > delta_C'."""
    delta_C = bounds["paper"].delta_C
    for design in (paper_linear, paper_nonlinear):
        g = gain_bounds(design.family, design.theta, PAPER_REGION)
        assert g.k_d1 > delta_C and g.structure_ok
    nl = gain_bounds(paper_nonlinear.family, paper_nonlinear.theta, PAPER_REGION)
    assert nl.scope == "regional"
    assert nl.k_d1 == pytest.approx(7.6 / ((0.1 + 1.6) * (1 + 0.07 * 10)), rel=1e-9)


def test_gain_bounds_enclose_sampled_gains(paper_nonlinear):
    d = paper_nonlinear
    g = gain_bounds(d.family, d.theta, PAPER_REGION)
    rng = np.random.default_rng(3)
    for _ in range(2000):
        e, ed = rng.uniform(-1.6, 1.6, 2), rng.uniform(-10, 10, 2)
        Kp, Kd = d.family.gain_matrices(e, ed, d.theta)
        assert np.all(np.array(g.kp_min) <= np.diag(Kp)) and np.all(np.diag(Kp) <= np.array(g.kp_max))
        eig = np.linalg.eigvalsh(Kd)
        assert g.k_d1 <= eig[0] and eig[-1] <= g.k_d2


def test_floored_family_is_global(paper_nonlinear):
    family = get_family("floored_nonlinear", 2)
    theta = family.theta({"kp_lo": [40, 20], "kp_hi": [300, 100], "kp_w": [0.1, 0.2], "kd_lo": [10, 4],
                          "kd_hi": [40, 10], "kd_w": [0.3, 0.3], "kd_vel": [0.1, 0.1]})
    g = gain_bounds(family, theta, PAPER_REGION)
    assert g.scope == "global" and g.kp_min == (40.0, 20.0) and g.k_d1 == 4.0


@pytest.mark.parametrize("make, key", [
    (lambda: UncertaintySet(1.0, 0.0, 0.5), "certificate.payload_min"),
    (lambda: UncertaintySet(-0.1, 1.0, 0.5), "certificate.payload_min"),
    (lambda: Region((), ()), "certificate.error_bound"),
    (lambda: Region((1.6, 0.0), (10.0, 10.0)), "certificate.error_bound"),
    (lambda: Region((1.6, 1.6), (10.0, -1.0)), "certificate.velocity_error_bound"),
])
def test_bad_sets_name_their_key(make, key):
    with pytest.raises(ConfigError) as info:
        make()
    assert info.value.key == key


def test_waypoint_bounds_in_closed_form_are_the_attained_sups():
    """Waypoints (with a dwell, a move cut by the horizon and one after it): the closed form is
    above dense sampling and within 0.1 % of it, and never above the generic enclosure."""
    import casadi as ca

    from gainbench.design.trajectory_bounds import _enclosed_trajectory_bounds, _waypoint_bounds, trajectory_bounds
    from gainbench.sim.trajectory import Waypoints

    rng = np.random.default_rng(3)
    points = [tuple(p) for p in rng.uniform(-1.0, 1.0, (6, 3))]
    points.insert(2, points[1])  # a dwell
    times = tuple(float(x) for x in np.cumsum(rng.uniform(0.4, 1.2, len(points))))
    w = Waypoints(tuple(points), times)
    horizon = 0.5 * (times[-2] + times[-1])  # the last move cut in half
    exact = trajectory_bounds(w, horizon)
    t = ca.SX.sym("t")
    q = w.position(t)
    v = ca.jacobian(q, t)
    fn = ca.Function("va", [t], [ca.vertcat(v, ca.jacobian(v, t))])
    ts = np.linspace(0.0, times[-1], 400_001)  # the whole last move: its sup counts whole
    va = np.array(fn(ts[None, :])).T
    vs, acc = np.abs(va[:, :3]), np.abs(va[:, 3:])
    sampled = {"velocity_componentwise": np.linalg.norm(vs.max(axis=0)),
               "velocity_norm": np.linalg.norm(vs, axis=1).max(),
               "acceleration_componentwise": np.linalg.norm(acc.max(axis=0)),
               "acceleration_norm": np.linalg.norm(acc, axis=1).max()}
    generic = _enclosed_trajectory_bounds(w, times[-1], 20000)  # the whole of every move
    for key, value in sampled.items():
        assert value <= exact[key] <= value * 1.001, (key, value, exact[key])
        assert exact[key] <= generic[key] * (1 + 1e-9), (key, exact[key], generic[key])
    assert _waypoint_bounds(w, times[0] * 0.5)["velocity_norm"] == 0.0  # at rest before the first move
    # held after the last point, waypoints are bounded for all time: a horizon before the first
    # move still gets the bounds of every move (the certificate claims all t >= 0)
    assert trajectory_bounds(w, times[0] * 0.5) == exact

"""Trajectories: the paper's (58) and exact derivatives for every kind."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from gainbench.sim.errors import ConfigError
from gainbench.sim.errors import ConfigError
from gainbench.sim.trajectory import Expression, FunctionTrajectory, Quintic, Sinusoids, Waypoints, paper_trajectory

TIMES = np.array([0.0, 0.37, 1.0, 2.5, 7.9])


def _central_differences(traj, times, h=1e-5):
    qp, _, _ = traj.evaluate(times + h)
    qm, _, _ = traj.evaluate(times - h)
    q, _, _ = traj.evaluate(times)
    return (qp - qm) / (2 * h), (qp - 2 * q + qm) / h**2


def test_paper_trajectory_is_eq_58():
    q, _, _ = paper_trajectory().evaluate(TIMES)
    expected = np.column_stack([0.25 * np.pi + 0.5 * (1 - np.cos(0.5 * np.pi * TIMES)),
                                0.5 * np.pi + 0.25 * (1 - np.cos(np.pi * TIMES))])
    np.testing.assert_allclose(q, expected, atol=1e-15)


@pytest.mark.parametrize("traj", [
    paper_trajectory(),
    Sinusoids((0.1, -0.2, 0.0), ((0.3, 0.1), (0.2, 0.05), (0.4, 0.0)), ((1.0, 3.0), (2.0, 0.5), (0.7, 1.0)),
              ((0.0, 0.3), (1.0, 0.0), (0.2, 0.0))),
    Quintic((0.0, 1.0), (1.0, -0.5), duration=3.0, t0=0.5),
    Expression(("0.25*pi + 0.5*(1 - cos(0.5*pi*t))", "sin(t)**2 + exp(-t)")),
    FunctionTrajectory(2, lambda t: [ca.sin(2 * t), 0.5 * ca.cos(t)]),
], ids=["paper", "sinusoids", "quintic", "expression", "python"])
def test_derivatives_are_exact(traj):
    times = TIMES[1:]  # away from the quintic's start kink
    _, v, a = traj.evaluate(times)
    v_fd, a_fd = _central_differences(traj, times)
    np.testing.assert_allclose(v, v_fd, atol=1e-7)
    np.testing.assert_allclose(a, a_fd, atol=2e-4)


def test_expression_matches_paper():
    e = Expression(("0.25*pi + 0.5*(1 - cos(0.5*pi*t))", "0.5*pi + 0.25*(1 - cos(pi*t))"))
    for a, b in zip(e.evaluate(TIMES), paper_trajectory().evaluate(TIMES)):
        np.testing.assert_allclose(a, b, atol=1e-14)


def test_quintic_is_rest_to_rest():
    traj = Quintic((0.2, -1.0), (1.2, 0.5), duration=2.0, t0=1.0)
    q, v, a = traj.evaluate([0.0, 1.0, 3.0, 5.0])
    np.testing.assert_allclose(q[[0, 1]], [[0.2, -1.0]] * 2)
    np.testing.assert_allclose(q[[2, 3]], [[1.2, 0.5]] * 2)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    np.testing.assert_allclose(a[[0, 3]], 0.0, atol=1e-12)
    q_mid, v_mid, _ = traj.evaluate([2.0])
    np.testing.assert_allclose(q_mid, [[0.7, -0.25]])
    assert math.isclose(v_mid[0, 0], 1.0 * 15 / 8 / 2.0)  # peak speed of a quintic: 15/8 * span / T


def test_waypoints_stop_at_every_point_and_chain_quintics():
    points = ((0.0, 1.0), (0.5, 1.0), (0.5, 1.0), (-0.5, 0.0))  # a move, a dwell, a move of both
    traj = Waypoints(points, (0.0, 1.0, 1.3, 3.3))
    q, v, a = traj.evaluate([0.0, 1.0, 1.15, 1.3, 3.3, 4.0])
    np.testing.assert_allclose(q, [points[0], points[1], points[1], points[2], points[3], points[3]], atol=1e-15)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)
    times = np.linspace(1.3, 3.3, 41)  # the last move is one quintic, from its own start
    single = Quintic(points[2], points[3], duration=2.0, t0=1.3)
    for x, y in zip(traj.evaluate(times), single.evaluate(times)):
        np.testing.assert_allclose(x, y, atol=1e-13)
    _, v, a = traj.evaluate(TIMES[1:])
    v_fd, a_fd = _central_differences(traj, TIMES[1:])
    np.testing.assert_allclose(v, v_fd, atol=1e-6)


@pytest.mark.parametrize("points, times, key", [
    (((0.0,),), (0.0,), "trajectory.points"),
    (((0.0,), (1.0,)), (0.0, 1.0, 2.0), "trajectory.times"),
    (((0.0, 1.0), (1.0,)), (0.0, 1.0), "trajectory.points[1]"),
    (((0.0,), (1.0,), (2.0,)), (0.0, 2.0, 2.0), "trajectory.times[2]"),
])
def test_waypoints_refuse_what_cannot_be_run(points, times, key):
    with pytest.raises(ConfigError) as info:
        Waypoints(points, times)
    assert info.value.key == key


@pytest.mark.parametrize("formula, bad", [("import_os(t)", "import_os"), ("t +", "t +"), ("x * t", "x"),
                                          ("__import__('os')", "__import__")])
def test_expression_refuses_what_is_not_a_formula(formula, bad):
    with pytest.raises(ConfigError) as info:
        Expression(("t", formula))
    assert info.value.key == "trajectory.q[2]"


@pytest.mark.parametrize("formula, needle", [
    ("sin(t, t)", "sin(...) with one argument"),
    ("min(t)", "min(...) with two or more arguments"),
    ("exp()", "exp(...) with one argument"),
    ("9" * 400 + " * t", "numbers that fit a 64-bit float"),
    ("True * t", "an arithmetic expression of t"),
    ("t" + "+t" * 1000, "at most 2000 characters"),
    ("(" * 51 + "t" + ")" * 51, "nested at most 50 levels deep"),
    ("(" * 300 + "t" + ")" * 300, "nested at most 50 levels deep"),  # beyond what Python's own parser takes
    ("sin(" * 51 + "t" + ")" * 51, "nested at most 50 levels deep"),
    ("-" * 60 + "t", "nested at most 50 levels deep"),
    ("t" + "**t" * 60, "nested at most 50 levels deep"),
])
def test_expression_limits_and_arity(formula, needle):
    with pytest.raises(ConfigError) as info:
        Expression((formula, "t"))
    assert info.value.key == "trajectory.q[1]" and needle in str(info.value), str(info.value)


def test_a_long_flat_sum_is_one_level_and_evaluates_without_recursion():
    flat = "+".join(["t"] * 999)  # 1997 characters: as a tree, 999 levels of left-nested additions
    traj = Expression((flat, "min(t, 1, 2*t)"))
    q, _, _ = traj.evaluate([2.0])
    np.testing.assert_allclose(q, [[999 * 2.0, 1.0]])


def test_constant_arithmetic_never_raises():
    """1/0 and 10.0**400 are not finite, as CasADi computes them (inf, or nan for 1/0 before
    CasADi 3.7); the finiteness check refuses them."""
    q, _, _ = Expression(("1/0", "10.0**400")).evaluate([0.0])
    assert not np.isfinite(q).any()


@pytest.mark.parametrize("formula, found", [
    ("1/0", "at t = 0 s"),  # inf, or nan before CasADi 3.7
    ("1/(t-t)", "at t = 0 s"),
    ("1/(t - 1)", "q = inf at t = 1 s"),  # a pole on the simulated grid
    ("log(t - 2)", "q = nan at t = 0 s"),
    ("sqrt(t)", "q' = inf at t = 0 s"),  # finite position, infinite velocity
    ("exp(40*t)", "q'' = 1.007e+12 at t = 0.5065 s"),  # beyond 1e12 before the horizon, q'' first
    ("t**3 / (t - 0.5)**2", "q'' = 1.199e+13 at t = 0.4995 s"),  # near a pole off the grid
])
def test_check_finite_refuses_a_reference_that_is_not_finite_on_the_grid(formula, found):
    from gainbench.sim.trajectory import check_finite

    with pytest.raises(ConfigError) as info:
        check_finite(Expression(("0.1*sin(t)", formula)), horizon=2.0, step=1e-3)
    message = str(info.value)
    assert info.value.key == "trajectory.q[2]" and found in message and "[0, 2] s" in message, message


def test_check_finite_accepts_the_paper_reference_and_names_the_joint_of_other_kinds():
    from gainbench.sim.trajectory import check_finite

    check_finite(paper_trajectory(), horizon=10.0, step=1e-3)
    fast = Sinusoids((0.0, 0.0), ((1.0,), (1.0,)), ((1.0,), (1e7,)), ((0.0,), (0.0,)))  # q'' = 1e14 rad/s^2
    with pytest.raises(ConfigError) as info:
        check_finite(fast, horizon=1.0, step=1e-3)
    assert info.value.key == "trajectory" and "joint 2: q'' = -1e+14 at t = 0 s" in str(info.value)


def test_check_finite_samples_a_very_long_run_densely():
    from gainbench.sim import trajectory as module

    calls = []
    original = Expression.evaluate

    def counting(self, times):
        calls.append(len(times))
        return original(self, times)

    traj = Expression(("0.1*sin(t)", "0.2*cos(t)"))
    try:
        Expression.evaluate = counting
        module.check_finite(traj, horizon=1e6, step=1e-3)  # 2e9 stage times: sampled, not all evaluated
    finally:
        Expression.evaluate = original
    assert sum(calls) == module.CHECK_POINTS and max(calls) <= 50_000


def test_which_references_are_bounded_for_all_time_and_what_time_covers_them():
    from gainbench.sim.trajectory import common_period

    assert paper_trajectory().bounded_for_all_time and paper_trajectory().covering_time == pytest.approx(4.0)
    three = Sinusoids((0.0,) * 3, ((0.4,), (0.3,), (0.3,)), ((1.0,), (1.5,), (2.0,)), ((0.0,),) * 3)
    assert three.covering_time == pytest.approx(4 * math.pi)  # the common period of 1, 3/2 and 2 rad/s
    assert common_period([0.8, 1.0, 1.2, 1.4, 1.6]) == pytest.approx(10 * math.pi)  # 4/5 .. 8/5: base 1/5
    assert common_period([1.0, math.sqrt(2.0)]) is None and common_period([0.0, 0.0]) == 0.0
    irrational = Sinusoids((0.0,), ((1.0, 0.5),), ((1.0, math.sqrt(2.0)),), ((0.0, 0.3),))
    assert irrational.bounded_for_all_time and irrational.covering_time is None
    move = Quintic((0.0,), (1.0,), 3.0, t0=2.0)
    assert move.bounded_for_all_time and move.covering_time == 5.0
    cycle = Waypoints(((0.0,), (1.0,), (0.5,)), (1.0, 2.0, 7.0))
    assert cycle.bounded_for_all_time and cycle.covering_time == 7.0
    formula = Expression(("0.1 * t",))
    assert not formula.bounded_for_all_time and formula.covering_time is None
    python = FunctionTrajectory(1, lambda t: ca.sin(t))
    assert not python.bounded_for_all_time and python.covering_time is None


@pytest.mark.parametrize("traj", [paper_trajectory(),
                                  Sinusoids((0.2, -0.1), ((0.5, 0.2), (0.3,)), ((1.0, 2.5), (1.5,)),
                                            ((0.1, 0.0), (1.0,))),
                                  Quintic((0.0, 1.0), (1.0, -0.5), 1.5, t0=0.7),
                                  Waypoints(((0.0, 0.0), (1.0, 0.5), (0.2, 0.5)), (0.5, 1.5, 4.0))])
def test_the_covering_time_covers_every_later_value(traj):
    """(q, q', q'') after the covering time repeat values taken before it (a period, or a hold)."""
    tau = traj.covering_time
    early = np.hstack(traj.evaluate(np.linspace(0.0, tau, 40001)))
    late = np.hstack(traj.evaluate(np.linspace(tau, 50.0 * max(tau, 1.0), 977)))
    distance = np.min(np.linalg.norm(late[:, None, :] - early[None, ::8, :], axis=2), axis=1)
    assert distance.max() < 0.05 * max(1.0, np.abs(early).max())

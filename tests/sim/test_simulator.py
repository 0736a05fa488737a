"""The compiled simulator: accuracy against scipy, the paper's facts, batches, divergence."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gainbench.design.families import linear_pd
from gainbench.sim import reference
from gainbench.sim.closed_loop import ClosedLoop
from gainbench.sim.robot import Friction, Link, PayloadMount, RobotSpec
from gainbench.sim.scenario import Disturbance, Scenario
from gainbench.sim.simulator import TAIL_TOLERANCE, Simulator, converged
from gainbench.sim.trajectory import Quintic


def _reference_run(design, scenario=None, **kw):
    scenario = scenario or design.scenario

    def trajectory(t):
        q, v, a = design.trajectory.evaluate([t])
        return q[0], v[0], a[0]

    def feedback(e, ed):
        return design.family.feedback_numpy(e, ed, design.theta)

    return reference.simulate(design.robot, trajectory, feedback, scenario, scenario.payload,
                              scenario.payload_nominal, **kw)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["paper_linear", "paper_nonlinear"])
def test_matches_dop853_on_the_paper_example(which, request):
    """RK4 at 1 ms against DOP853 (rtol 1e-10): final state within 1e-6, ISE within 0.1 %."""
    design = request.getfixturevalue(which)
    result = Simulator(design.closed_loop()).run(design.theta)
    y_ref, _ = _reference_run(design, rtol=1e-10, atol=1e-12)
    n = design.robot.n
    assert np.max(np.abs(np.array(result.final_state) - y_ref[:2 * n])) < 1e-6
    assert abs(result.ise - y_ref[2 * n:3 * n].sum()) < 1e-3 * y_ref[2 * n:3 * n].sum()
    assert abs(result.iae - y_ref[3 * n:4 * n].sum()) < 1e-3 * y_ref[3 * n:4 * n].sum()


def test_paper_gains_start_at_the_torque_limits(paper_linear, paper_nonlinear, linear_sim, nonlinear_sim):
    """Both published designs were tuned against the limits: the t = 0 torque sits on them."""
    for design, sim in ((paper_linear, linear_sim), (paper_nonlinear, nonlinear_sim)):
        r = sim.run(design.theta)
        limits = np.array(design.scenario.torque_limits)
        np.testing.assert_allclose(r.initial_torque, limits, rtol=5e-4)
        assert r.peak_torque == r.initial_torque  # the start is the worst moment
        assert r.torque_limits_ok


def test_nonlinear_design_tracks_better(paper_linear, paper_nonlinear, linear_sim, nonlinear_sim):
    lin = linear_sim.run(paper_linear.theta)
    nl = nonlinear_sim.run(paper_nonlinear.theta)
    assert nl.ise < lin.ise
    assert all(a < b for a, b in zip(nl.tail_max_error, lin.tail_max_error))
    assert not lin.diverged and not nl.diverged


def test_batch_equals_single_runs_and_payload_is_live(paper_nonlinear, nonlinear_sim):
    payloads = np.linspace(0.0, 1.0, 5)
    thetas = np.tile(paper_nonlinear.theta, (5, 1))
    thetas[:, 0] *= np.linspace(0.9, 1.0, 5)
    batch = nonlinear_sim.run_batch(thetas, payloads)
    for theta, m, b in zip(thetas, payloads, batch):
        single = nonlinear_sim.run(theta, payload=m)
        assert single.payload == m == b.payload
        np.testing.assert_allclose(b.final_state, single.final_state, rtol=0, atol=1e-13)
        assert math.isclose(b.ise, single.ise, rel_tol=1e-13)
    assert len({round(b.ise, 9) for b in batch}) == 5
    # the nominal payload is an input too: a perfect model removes the steady error
    exact = nonlinear_sim.run(paper_nonlinear.theta, payload=0.5, payload_nominal=0.5)
    assert max(exact.tail_max_error) < 1e-3 < max(batch[-1].tail_max_error)


def test_time_series_agrees_with_the_metrics(paper_linear, linear_sim):
    ts = linear_sim.series(paper_linear.theta)
    r = ts.result
    assert ts.t[0] == 0.0 and math.isclose(ts.t[-1], r.horizon)
    np.testing.assert_allclose(np.abs(ts.u).max(axis=0), r.peak_torque, rtol=1e-12)
    np.testing.assert_allclose(np.abs(ts.error[-1]), r.final_error, atol=1e-12)
    np.testing.assert_allclose(ts.q[-1], r.final_state[:2], atol=1e-12)
    ise = np.trapezoid(ts.error**2, ts.t, axis=0)
    np.testing.assert_allclose(ise, r.ise_per_joint, rtol=1e-4)
    tail = ts.t >= r.tail_start - 1e-9
    np.testing.assert_allclose(np.abs(ts.error[tail]).max(axis=0), r.tail_max_error, rtol=1e-12)


def test_divergence_is_a_result_not_a_crash(paper_linear):
    loop = paper_linear.closed_loop(replace(paper_linear.scenario, horizon=3.0, tail_start=None))
    sim = Simulator(loop)
    r = sim.run([-400.0, -400.0, 5.0, 5.0])  # positive feedback on the error
    assert r.diverged and not r.torque_limits_ok
    assert math.isinf(r.ise) and math.isinf(r.tail_max_error[0])
    assert r.to_dict()["ise"] is None  # JSON has no infinity
    healthy = sim.run(paper_linear.theta)
    assert not healthy.diverged and math.isfinite(healthy.ise)


def test_saturation_clips_the_applied_torque(paper_linear):
    scenario = replace(paper_linear.scenario, horizon=2.0, tail_start=None, torque_limits=(120.0, 50.0), saturate=True)
    sim = Simulator(paper_linear.closed_loop(scenario))
    ts = sim.series(paper_linear.theta)
    assert np.all(np.abs(ts.u_applied) <= np.array([120.0, 50.0]) + 1e-12)
    assert np.abs(ts.u[0]).max() > 150  # the demand exceeded the limit ...
    assert not ts.result.torque_limits_ok  # ... so the limits did not hold


def _arm_with_friction() -> RobotSpec:
    return RobotSpec(
        name="three-with-friction",
        links=(Link(0.8, 2.0, 0.35, 0.12), Link(0.6, 1.5, 0.3, 0.05), Link(0.4, 0.7, 0.15, 0.01)),
        payload=PayloadMount(2, 0.4),
        friction=Friction(viscous=(0.5, 0.3, 0.1), coulomb=(1.0, 0.5, 0.2), smooth_velocity=0.05),
    )


@pytest.mark.slow
def test_three_link_with_friction_and_disturbance_matches_reference():
    robot = _arm_with_friction()
    family = linear_pd(3)
    theta = family.theta({"kp": [400.0, 200.0, 80.0], "kd": [60.0, 30.0, 10.0]})
    scenario = Scenario(horizon=2.0, dt=1e-3, payload=0.8, payload_nominal=0.3,
                        disturbance=Disturbance((0.5, -0.2, 0.1), (1.0, 0.5, 0.2), (3.0, 5.0, 7.0), (0.0, 1.0, 2.0)))
    traj = Quintic((0.0, 0.0, 0.0), (1.0, -0.5, 0.8), duration=1.5)
    loop = ClosedLoop(robot, traj, family, scenario)
    r = Simulator(loop).run(theta)

    def trajectory(t):
        q, v, a = traj.evaluate([t])
        return q[0], v[0], a[0]

    y_ref, _ = reference.simulate(robot, trajectory, lambda e, ed: family.feedback_numpy(e, ed, theta),
                                  scenario, 0.8, 0.3, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(np.array(r.final_state) - y_ref[:6])) < 1e-6
    assert math.isclose(r.ise, y_ref[6:9].sum(), rel_tol=1e-3)


def test_a_structurally_zero_reference_keeps_the_series_aligned():
    """A joint whose reference is the constant 0 makes q_d a structural zero of the compiled
    output; the series must still hold the run itself (it once read shifted garbage)."""
    from gainbench.design.families import linear_pd
    from gainbench.sim.closed_loop import ClosedLoop
    from gainbench.sim.robot import Link, PayloadMount, RobotSpec
    from gainbench.sim.scenario import Disturbance, Scenario
    from gainbench.sim.simulator import TAIL_TOLERANCE, Simulator, converged
    from gainbench.sim.trajectory import Sinusoids

    robot = RobotSpec("pendulum", (Link(1.0, 1.0, 0.5, 1.0),), payload=PayloadMount(0, 1.0), gravity=0.0)
    traj = Sinusoids((0.0,), ((0.0,),), ((1.0,),), ((0.0,),))
    scenario = Scenario(horizon=3.0, payload=0.5, payload_nominal=0.5,
                        disturbance=Disturbance((2.0,), (0.0,), (0.0,), (0.0,)))
    family = linear_pd(1)
    theta = family.theta({"kp": [5.0], "kd": [20.0]})
    simulator = Simulator(ClosedLoop(robot, traj, family, scenario))
    series, result = simulator.series(theta), simulator.run(theta)
    assert np.allclose(series.t, np.arange(3001) * 1e-3)
    assert np.all(series.q_d == 0.0)
    assert abs(series.error[-1, 0]) == pytest.approx(result.final_error[0], rel=1e-12)
    assert np.all(np.diff(series.error[:, 0]) >= -1e-12)  # overdamped, pushed from rest: the error only grows


def test_converged_means_not_diverged_and_a_tail_error_within_the_tolerance(paper_linear, linear_sim):
    result = linear_sim.run(paper_linear.theta)
    tail = max(result.tail_max_error)
    assert TAIL_TOLERANCE == 0.25 and tail < TAIL_TOLERANCE and converged(result) is True
    assert converged(result, tolerance=tail) and not converged(result, tolerance=tail * 0.999)
    assert not converged(replace(result, diverged=True))  # however small its tail
    assert not converged(replace(result, tail_max_error=(TAIL_TOLERANCE * 1.01, 0.0)))
    assert converged(replace(result, tail_max_error=(TAIL_TOLERANCE, 0.0)))  # at most: the bound itself counts
    assert not converged(replace(result, tail_max_error=(math.nan, math.nan)))  # a tail not computed

"""Compiling only the metrics a caller asks for; the shared RK4 step and layouts; the direct call."""
from __future__ import annotations

import math
import re
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from gainbench.sim.closed_loop import METRICS, Layout, fields, metric_names, rk4_step
from gainbench.sim.compile import generate_source
from gainbench.sim.errors import ConfigError
from gainbench.sim.scenario import Noise, Sampling
from gainbench.sim.simulator import Simulator

# today's values of the default (all-metrics) simulator on the paper designs
PAPER_ISE = {"paper_linear": 1.0089912325025856, "paper_nonlinear": 0.6556704870223682}
PAPER_IAE = {"paper_linear": 2.0718554319866183, "paper_nonlinear": 0.8349334508876364}


def _close(a, b, tol=1e-12):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=tol, atol=0)


@pytest.mark.parametrize("which", ["paper_linear", "paper_nonlinear"])
def test_the_default_simulator_keeps_the_paper_values(which, request, linear_sim, nonlinear_sim):
    design = request.getfixturevalue(which)
    sim = linear_sim if which == "paper_linear" else nonlinear_sim
    r = sim.run(design.theta)
    assert r.metrics == METRICS
    assert r.ise == pytest.approx(PAPER_ISE[which], rel=1e-12)
    assert r.iae == pytest.approx(PAPER_IAE[which], rel=1e-12)


def _state_count(source: str) -> int:
    """Size of the augmented state: the input of the inlined block function."""
    return int(re.search(r"/\* block5:\(i0\[(\d+)\]", source).group(1))


def test_selected_metrics_are_the_full_ones_with_fewer_states(paper_nonlinear, nonlinear_sim):
    full = nonlinear_sim.run(paper_nonlinear.theta)
    sim = Simulator(paper_nonlinear.closed_loop(), metrics=("ise", "peak", "tail"))
    part = sim.run(paper_nonlinear.theta)
    assert part.metrics == ("ise", "peak", "tail")
    assert part.ise == pytest.approx(full.ise, rel=1e-12)
    _close(part.ise_per_joint, full.ise_per_joint)
    _close(part.peak_torque, full.peak_torque)
    _close(part.tail_max_error, full.tail_max_error)
    _close(part.final_state, full.final_state)
    _close(part.initial_torque, full.initial_torque)
    assert part.max_error == pytest.approx(full.max_error, rel=1e-12)
    assert part.torque_limits_ok is full.torque_limits_ok is True
    # no IAE/ITAE states (2n fewer) and the C differs, so the cache keys differ
    src_all = generate_source(paper_nonlinear.closed_loop().metrics_function())
    src_full = generate_source(replace(sim.loop, metrics=("ise", "iae", "itae", "peak", "tail")).metrics_function())
    src_part = generate_source(sim.loop.metrics_function())
    n = paper_nonlinear.robot.n
    assert _state_count(src_part) == _state_count(src_full) - 2 * n
    assert _state_count(generate_source(replace(sim.loop, metrics="ise").metrics_function())) == _state_count(src_full) - 4 * n
    # the limits beyond torque: peak velocity (n), torque rate and the last applied torque (2n),
    # position range and first excursion (2n + 2), and the position limits among the parameters (2n)
    assert _state_count(src_all) == _state_count(src_full) + 7 * n + 2
    assert sim.library != nonlinear_sim.library


def test_metrics_not_computed_are_nan(paper_nonlinear, nonlinear_sim):
    sim = Simulator(paper_nonlinear.closed_loop(), metrics="ise")
    r = sim.run(paper_nonlinear.theta)
    assert r == sim.run(paper_nonlinear.theta)  # NaN fields hold math.nan itself: equal runs compare equal
    full = nonlinear_sim.run(paper_nonlinear.theta)
    assert r.ise == pytest.approx(full.ise, rel=1e-12)
    assert math.isnan(r.iae) and math.isnan(r.itae)
    assert all(math.isnan(v) for v in r.iae_per_joint + r.itae_per_joint + r.peak_torque + r.tail_max_error)
    assert r.torque_limits_ok is None  # it would need the peaks
    _close(r.final_error, full.final_error)
    d = r.to_dict()
    assert d["iae"] is None and d["peak_torque"] == [None, None] and d["metrics"] == ["ise"]


def test_batches_and_series_with_selected_metrics(paper_nonlinear, nonlinear_sim):
    sim = Simulator(paper_nonlinear.closed_loop(), metrics=("ise", "peak"))
    thetas = np.tile(paper_nonlinear.theta, (3, 1))
    payloads = [0.0, 0.5, 1.0]
    for part, full in zip(sim.run_batch(thetas, payloads), nonlinear_sim.run_batch(thetas, payloads)):
        assert part.ise == pytest.approx(full.ise, rel=1e-12)
        _close(part.peak_torque, full.peak_torque)
    ts = sim.series(paper_nonlinear.theta)
    np.testing.assert_allclose(np.abs(ts.u).max(axis=0), ts.result.peak_torque, rtol=1e-12)


def test_divergence_with_selected_metrics(paper_linear):
    loop = paper_linear.closed_loop(replace(paper_linear.scenario, horizon=3.0, tail_start=None))
    r = Simulator(loop, metrics="ise").run([-400.0, -400.0, 5.0, 5.0])
    assert r.diverged and math.isinf(r.ise) and math.isnan(r.iae) and r.torque_limits_ok is False


@pytest.mark.parametrize("scenario", [
    {"sampling": Sampling(250, delay=True)},
    {"horizon": 2.0, "tail_start": 1.0, "sampling": Sampling(1000, delay=True, velocity="finite_difference"),
     "noise": Noise((2e-4, 2e-4), (0.0, 0.0), seed=5)},
])
def test_the_sampled_loop_selects_metrics_too(paper_nonlinear, scenario):
    loop = paper_nonlinear.closed_loop(replace(paper_nonlinear.scenario, **scenario))
    full = Simulator(loop).run(paper_nonlinear.theta)
    part = Simulator(loop, metrics=("ise", "tail")).run(paper_nonlinear.theta)
    assert part.ise == pytest.approx(full.ise, rel=1e-12)
    _close(part.tail_max_error, full.tail_max_error)
    _close(part.final_state, full.final_state)
    assert math.isnan(part.iae) and math.isnan(part.peak_torque[0])


def test_metric_names():
    assert metric_names("all") == METRICS
    assert metric_names("ise") == ("ise",)
    assert metric_names(("tail", "ise")) == ("ise", "tail")  # canonical order
    with pytest.raises(ConfigError, match="metrics"):
        metric_names(("ise", "energy"))


def test_state_and_output_layouts_come_from_one_list():
    lay = Layout(n=2, n_params=10, metrics=("ise", "tail"), extra=4)
    state, output = lay.state, lay.output
    assert state.names == ("x", "ise", "k", "tail", "max_error", "extras", "p")
    assert output.names == ("x", "ise", "tail", "max_error", "u0", "e_final", "steps")
    assert lay.y() == slice(0, 6) and state["ise"] == slice(4, 6)
    assert state.size == sum(f.size for f in fields(2, ("ise", "tail"), 4, lay.p_size) if f.state) == 4 + 2 + 1 + 2 + 1 + 4 + 15
    assert lay.params.names == ("theta", "payload", "payload_nominal", "tail_start", "torque_limits")


def test_rk4_step_is_the_classical_one():
    """On y' = a y one step multiplies y by the degree-4 Taylor polynomial of exp(a h); a
    stopped run (live = 0) stands still."""
    y, t, a = ca.SX.sym("y"), ca.SX.sym("t"), ca.SX.sym("a")
    f = ca.Function("f", [y, t, a], [a * y, t])
    live = ca.SX.sym("live")
    y_next, (first_t,) = rk4_step(f, y, t, 0.1, a, live=live)
    step = ca.Function("step", [y, t, a, live], [y_next, first_t])
    z = -0.7 * 0.1
    got, got_t = step(2.0, 0.3, -0.7, 1.0)
    assert float(got) == pytest.approx(2.0 * (1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24), rel=1e-15)
    assert float(got_t) == 0.3
    assert float(step(2.0, 0.3, -0.7, 0.0)[0]) == 2.0


def test_the_buffer_call_is_the_casadi_call(paper_nonlinear, nonlinear_sim):
    """Single runs go through CasADi's zero-copy buffers; the result is the ordinary call's."""
    sim = nonlinear_sim
    p = sim._p(paper_nonlinear.theta, None, None)
    x0 = sim.loop.initial_state()
    R = paper_nonlinear.closed_loop().reference_table
    direct = sim._call(x0, p, R)
    via_casadi = np.array(sim._metrics.function(x0, p, R)).ravel()
    assert np.array_equal(direct, via_casadi)


def test_single_runs_from_several_threads(paper_linear):
    from concurrent.futures import ThreadPoolExecutor
    sim = Simulator(paper_linear.closed_loop(replace(paper_linear.scenario, horizon=0.5, tail_start=None)))
    thetas = [paper_linear.theta * (1 + 0.01 * i) for i in range(12)]
    serial = [sim.run(t) for t in thetas]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(sim.run, thetas))
    assert threaded == serial


def test_the_reference_table_is_the_trajectory_at_the_block_times(paper_nonlinear):
    loop = paper_nonlinear.closed_loop(replace(paper_nonlinear.scenario, horizon=0.017, tail_start=None))
    table = loop.reference_table  # 17 steps: 3 blocks of 5 steps (11 times each), 2 single steps (3 each)
    assert table.shape == (6, 3 * 11 + 2 * 3) and table.flags["F_CONTIGUOUS"]
    h = loop.scenario.dt
    times = np.concatenate([loop.block_times(np.array([k * h]), 5) for k in (0, 5, 10)]
                           + [loop.block_times(np.array([k * h]), 1) for k in (15, 16)]).ravel()
    np.testing.assert_allclose(times[[0, 1, 2, 10, 11, 33, 35, 36, 38]],
                               np.array([0, 0.5, 1, 5, 5, 15, 16, 16, 17]) * h, rtol=1e-12, atol=1e-15)
    q, v, a = paper_nonlinear.trajectory.evaluate(times)
    np.testing.assert_allclose(table, np.vstack([q.T, v.T, a.T]), rtol=0, atol=1e-15)


def test_blocks_and_single_steps_give_the_same_run(paper_nonlinear):
    scenario = replace(paper_nonlinear.scenario, horizon=1.003, tail_start=0.5)  # 1003 steps: 200 blocks + 3
    blocked = Simulator(paper_nonlinear.closed_loop(scenario)).run(paper_nonlinear.theta)
    single = Simulator(replace(paper_nonlinear.closed_loop(scenario), block=1)).run(paper_nonlinear.theta)
    assert blocked.ise == pytest.approx(single.ise, rel=1e-12)
    _close(blocked.final_state, single.final_state, 1e-11)
    _close(blocked.tail_max_error, single.tail_max_error)

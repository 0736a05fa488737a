"""The sampled-data simulator: it reduces to the ideal one, it is reproducible, and slower
sampling costs the paper's designs accuracy."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gainbench.design.bound_types import UncertaintySet
from gainbench.design.model_bounds import model_bounds
from gainbench.sim.robot import Friction
from gainbench.sim.errors import ConfigError
from gainbench.sim.scenario import Noise, Sampling
from gainbench.sim.simulator import Simulator


def _run(design, **changes):
    scenario = replace(design.scenario, **changes)
    return Simulator(design.closed_loop(scenario)).run(design.theta)


def test_with_sampling_and_noise_off_it_is_the_ideal_simulator(paper_nonlinear, nonlinear_sim):
    ideal = nonlinear_sim.run(paper_nonlinear.theta)
    off = _run(paper_nonlinear, noise=Noise((0.0, 0.0), (0.0, 0.0), seed=3),
               friction=Friction((0.0, 0.0), (0.0, 0.0), 0.01))
    np.testing.assert_allclose(off.final_state, ideal.final_state, rtol=0, atol=1e-12)
    assert off.ise == pytest.approx(ideal.ise, rel=1e-12)


def test_fast_sampling_converges_to_continuous_control(paper_linear):
    fine = 1.0 / 8000
    continuous = _run(paper_linear, dt=fine, horizon=3.0, tail_start=None)
    sampled = _run(paper_linear, dt=fine, horizon=3.0, tail_start=None, sampling=Sampling(8000))
    coarse = _run(paper_linear, dt=fine, horizon=3.0, tail_start=None, sampling=Sampling(500))
    gap_fast = abs(sampled.ise - continuous.ise)
    gap_slow = abs(coarse.ise - continuous.ise)
    assert gap_fast < 2e-3 * continuous.ise and gap_fast < gap_slow / 8  # the ZOH error shrinks with the period
    np.testing.assert_allclose(sampled.final_state[:2], continuous.final_state[:2], atol=2e-4)


@pytest.mark.parametrize("which", ["paper_linear", "paper_nonlinear"])
def test_the_paper_designs_lose_accuracy_as_sampling_slows(which, request):
    """With a one-sample computation delay (how a digital controller runs), the ISE grows as
    the control rate falls from 1 kHz to 125 Hz, and the tail error does not shrink."""
    design = request.getfixturevalue(which)
    results = [_run(design, sampling=Sampling(rate, delay=True)) for rate in (1000, 500, 250, 125)]
    ise = [r.ise for r in results]
    assert all(a < b for a, b in zip(ise, ise[1:])), ise
    assert results[-1].tail_max_error[1] >= results[0].tail_max_error[1] - 1e-6


def test_noise_is_seeded_and_batched(paper_nonlinear):
    scenario = replace(paper_nonlinear.scenario, horizon=2.0, tail_start=None,
                       sampling=Sampling(1000, delay=True, velocity="finite_difference"),
                       noise=Noise((2e-4, 2e-4), (0.0, 0.0), seed=5))
    sim = Simulator(paper_nonlinear.closed_loop(scenario))
    a, b = sim.run(paper_nonlinear.theta), sim.run(paper_nonlinear.theta)
    c = sim.run(paper_nonlinear.theta, noise_seed=6)
    assert a == b and a.ise != c.ise
    batch = sim.run_batch(np.tile(paper_nonlinear.theta, (2, 1)), noise_seeds=[5, 6])
    assert batch[0] == a and batch[1] == c
    quiet = Simulator(paper_nonlinear.closed_loop(replace(scenario, noise=None))).run(paper_nonlinear.theta)
    assert abs(a.ise - quiet.ise) > 0 and not a.diverged
    ts = sim.series(paper_nonlinear.theta)
    np.testing.assert_allclose(np.abs(ts.u).max(axis=0), a.peak_torque, rtol=1e-12)
    assert np.allclose(np.diff(ts.t[:-1]), 1e-3)


def test_the_delay_holds_zero_torque_for_the_first_period(paper_linear):
    scenario = replace(paper_linear.scenario, horizon=0.5, tail_start=None, sampling=Sampling(100, delay=True))
    ts = Simulator(paper_linear.closed_loop(scenario)).series(paper_linear.theta)
    assert np.all(ts.u[0] == 0.0) and np.all(ts.u[1] != 0.0)


def test_scenario_friction_reaches_the_certificate(paper_linear):
    scenario = replace(paper_linear.scenario, friction=Friction((0.5, 0.2), (3.0, 4.0), 0.01))
    b = model_bounds(paper_linear.robot, paper_linear.trajectory, scenario, UncertaintySet(0.0, 1.0, 0.5))
    assert (b.k_fd1, b.k_fd2, b.k_fs) == (0.2, 0.5, 5.0)


def test_noise_without_sampling_is_refused(paper_linear):
    with pytest.raises(ConfigError, match="scenario.noise"):
        replace(paper_linear.scenario, noise=Noise((1e-3, 1e-3), (0.0, 0.0)))
    with pytest.raises(ConfigError, match="scenario.dt"):
        replace(paper_linear.scenario, dt=0.003, sampling=Sampling(1000))

"""Gain families: one definition, two backends that agree; parameter vectors; user families."""
from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from design.families import FAMILIES, GainFamily, Parameter, get_family, register_family
from sim.errors import ConfigError
from sim.simulator import Simulator


@pytest.mark.parametrize("name", ["linear_pd", "paper_nonlinear"])
def test_casadi_and_numpy_backends_agree(name):
    family = get_family(name, 2)
    rng = np.random.default_rng(0)
    lo = np.array([p.lower for p in family.parameters for _ in range(2)])
    hi = np.array([p.upper for p in family.parameters for _ in range(2)])
    e, ed, th = ca.SX.sym("e", 2), ca.SX.sym("ed", 2), ca.SX.sym("th", family.n_params)
    fn = ca.Function("u", [e, ed, th], [family.feedback(e, ed, th)])
    for _ in range(20):
        theta = lo + (hi - lo) * rng.random(lo.size)
        x, xd = rng.normal(size=2), rng.normal(scale=3, size=2)
        np.testing.assert_allclose(np.array(fn(x, xd, theta)).ravel(), family.feedback_numpy(x, xd, theta), rtol=1e-13)


def test_paper_nonlinear_gains_follow_section_v(paper_nonlinear):
    family, theta = paper_nonlinear.family, paper_nonlinear.theta
    Kp, Kd = family.gain_matrices(np.array([0.3, -0.1]), np.array([2.0, -4.0]), theta)
    np.testing.assert_allclose(np.diag(Kp), [194.2 / 0.5, 74.3 / 0.3])
    np.testing.assert_allclose(np.diag(Kd), [74.4 / (0.8 * 1.14), 7.6 / (0.2 * 1.28)])
    assert Kp[0, 1] == Kp[1, 0] == 0.0


def test_theta_round_trip_and_errors():
    family = get_family("paper_nonlinear", 2)
    values = {"kp_num": [1, 2], "kp_off": [3, 4], "kd_num": [5, 6], "kd_off": [7, 8], "kd_vel": [9, 10]}
    theta = family.theta(values)
    assert family.as_dict(theta) == {k: [float(v) for v in vs] for k, vs in values.items()}
    with pytest.raises(ConfigError, match="controller.gains.kp_num.*2 numbers"):
        family.theta({**values, "kp_num": [1, 2, 3]})
    with pytest.raises(ConfigError, match="controller.gains.kp_typo"):
        family.theta({**values, "kp_typo": [1, 2]})
    with pytest.raises(ConfigError, match="controller.gains.kd_vel"):
        family.theta({k: v for k, v in values.items() if k != "kd_vel"})
    with pytest.raises(ConfigError, match="controller.family"):
        get_family("no_such_family", 2)


def test_a_user_family_runs_without_touching_the_simulator(paper_linear, monkeypatch):
    def saturating(e, ed, p, ops):
        # k_pii(e) = kp_max * tanh(width |e|) / (width |e|) -> bounded above and below for all e
        x = p["width"] * ops.abs(e) + 1e-9
        return ops.diag(p["kp_max"] * ops.tanh(x) / x), ops.diag(p["kd"])

    def factory(n):
        return GainFamily("user_tanh", n, (Parameter("kp_max", 1, 500), Parameter("width", 0.1, 10),
                                           Parameter("kd", 1, 200)), saturating)

    monkeypatch.setitem(FAMILIES, "user_tanh", factory)
    register_family("user_tanh", factory)
    family = get_family("user_tanh", 2)
    theta = family.theta({"kp_max": [150.0, 40.0], "width": [1.0, 1.0], "kd": [60.0, 12.0]})
    design = replace(paper_linear, family=family, theta=theta)
    scenario = replace(design.scenario, horizon=2.0, tail_start=None)
    r = Simulator(design.closed_loop(scenario)).run(theta)
    assert not r.diverged and r.ise > 0

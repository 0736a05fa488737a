"""Gain families: one definition, two backends that agree; parameter vectors; user families."""
from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from gainbench.design.families import FAMILIES, GainFamily, Parameter, get_family, register_family
from gainbench.sim.errors import ConfigError
from gainbench.sim.simulator import Simulator


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_casadi_and_numpy_backends_agree(name, n):
    family = get_family(name, n)
    rng = np.random.default_rng(0)
    lo, hi = family.lower_bounds(), family.upper_bounds()
    assert lo.size == hi.size == family.n_params
    e, ed, th = ca.SX.sym("e", n), ca.SX.sym("ed", n), ca.SX.sym("th", family.n_params)
    fn = ca.Function("u", [e, ed, th], [family.feedback(e, ed, th)])
    for _ in range(20):
        theta = lo + (hi - lo) * rng.random(lo.size)
        x, xd = rng.normal(size=n), rng.normal(scale=3, size=n)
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


def test_coupled_family_builds_a_symmetric_k_p():
    family = get_family("paper_coupled", 3)
    values = {"kp_num": [100, 50, 20], "kp_off": [0.2] * 3, "kd_num": [50, 10, 5], "kd_off": [0.5] * 3,
              "kd_vel": [0.0] * 3, "kp_cpl": [1.0, 2.0, 3.0]}
    Kp, _ = family.gain_matrices(np.zeros(3), np.zeros(3), family.theta(values))
    np.testing.assert_allclose(Kp, Kp.T)
    assert (Kp[0, 1], Kp[0, 2], Kp[1, 2]) == (1.0, 2.0, 3.0)
    with pytest.raises(ConfigError, match="3 numbers .one per pair"):
        family.theta({**values, "kp_cpl": [1.0, 2.0]})


def test_floored_family_gains_stay_within_its_global_bounds():
    family = get_family("floored_nonlinear", 2)
    theta = family.theta({"kp_lo": [20, 10], "kp_hi": [300, 100], "kp_w": [0.1, 0.2], "kd_lo": [5, 3],
                          "kd_hi": [40, 10], "kd_w": [0.3, 0.3], "kd_vel": [0.1, 0.1]})
    kp_min, kp_max, kd_min, kd_max = family.global_bounds(family.split(theta))
    for scale in (0.0, 1e-3, 1.0, 1e3, 1e9):
        Kp, Kd = family.gain_matrices(np.array([scale, -scale]), np.array([scale, 2 * scale]), theta)
        assert np.all(kp_min <= np.diag(Kp) + 1e-12) and np.all(np.diag(Kp) <= kp_max + 1e-12)
        assert np.all(kd_min <= np.diag(Kd) + 1e-12) and np.all(np.diag(Kd) <= kd_max + 1e-12)


def test_inconsistent_parameter_bounds_are_refused():
    with pytest.raises(ConfigError, match="bounds.kp.*lower <= upper"):
        Parameter("kp", 10.0, 1.0)
    with pytest.raises(ConfigError, match="bounds.kp.*positive lower bound"):
        Parameter("kp", 0.0, 1.0, log_scale=True)


DOMAINS = {"kp": "non-negative", "kd": "non-negative", "kp_num": "non-negative", "kp_off": "positive",
           "kd_num": "non-negative", "kd_off": "positive", "kd_vel": "non-negative", "kp_cpl": "any",
           "kp_lo": "non-negative", "kp_hi": "non-negative", "kp_w": "positive", "kd_lo": "non-negative",
           "kd_hi": "non-negative", "kd_w": "positive"}


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_every_parameter_has_the_domain_its_meaning_needs(name):
    """Gains are non-negative, offsets and widths that divide are positive, couplings take any sign:
    the registry says so, and the default search bounds lie inside."""
    for p in get_family(name, 3).parameters:
        assert p.domain == DOMAINS[p.key], p.key


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_bounds_and_gains_outside_a_domain_are_refused_for_every_parameter(name):
    from gainbench.design.families import POSITIVE_FLOOR

    family = get_family(name, 2)
    for p in family.parameters:
        if p.domain == "any":
            continue
        with pytest.raises(ConfigError) as info:
            replace(p, lower=-5.0, upper=-1.0, log_scale=False)
        assert info.value.key == f"bounds.{p.key}" and p.key in str(info.value) and "lower >=" in str(info.value)
        bad = 0.0 if p.domain == "positive" else -1.0
        values = {q.key: [q.lower] * q.length(2) for q in family.parameters}
        values[p.key] = [bad] * p.length(2)
        with pytest.raises(ConfigError) as info:
            family.theta(values)
        assert info.value.key == f"controller.gains.{p.key}" and "makes no sense otherwise" in str(info.value)
        if p.domain == "positive":
            values[p.key] = [POSITIVE_FLOOR] * p.length(2)
            family.theta(values)  # the floor itself is allowed


def test_zero_gains_are_a_valid_if_useless_controller():
    assert get_family("linear_pd", 2).theta({"kp": [0.0, 0.0], "kd": [0.0, 0.0]}).tolist() == [0.0] * 4


def test_a_parameter_with_an_unknown_domain_is_refused():
    with pytest.raises(ConfigError, match="bounds.kp.domain"):
        Parameter("kp", 1.0, 2.0, domain="sometimes")

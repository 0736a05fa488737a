"""The Theorem 1 certificate: conditions with margins, constants, and what the simulator shows."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gainbench.design.bound_types import Region, UncertaintySet
from gainbench.design.certificate import certify
from gainbench.design.enclosures import potentials_population
from gainbench.design.files import CertificateSpec, Design
from gainbench.design.families import get_family, linear_pd
from gainbench.design.sdp import psd_margin
from gainbench.sim.closed_loop import ClosedLoop
from gainbench.sim.errors import ConfigError
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.robot import Link, PayloadMount, RobotSpec
from gainbench.sim.scenario import Disturbance, Scenario
from gainbench.sim.simulator import Simulator
from gainbench.sim.trajectory import Sinusoids

PAPER_SET = UncertaintySet(0.0, 1.0, 0.5)
PAPER_REGION = Region((1.6, 1.6), (10.0, 10.0))


def _potential(family, theta, e0) -> float:
    """int_0^e0 z^T K_p(z) dz by quadrature (the reference the guaranteed upper bound is checked against)."""
    from scipy.integrate import quad

    zeros, total = np.zeros(family.n_joints), 0.0
    for i in range(family.n_joints):
        def integrand(s, i=i):
            e = zeros.copy()
            e[i] = s
            return s * family.gain_matrices(e, zeros, theta)[0][i, i]
        total += quad(integrand, 0.0, float(e0[i]), epsabs=1e-12, epsrel=1e-12)[0]
    Kp0 = family.gain_matrices(zeros, zeros, theta)[0]
    return total + 0.5 * float(e0 @ (Kp0 - np.diag(np.diag(Kp0))) @ e0)


def test_the_potential_bound_is_an_upper_bound_and_tight(paper_nonlinear):
    qd0 = paper_nonlinear.trajectory.evaluate([0.0])[0][0]
    for e0 in (qd0, -qd0, np.array([1.6, -0.3])):
        exact = _potential(paper_nonlinear.family, paper_nonlinear.theta, e0)
        bound = potentials_population(paper_nonlinear.family, paper_nonlinear.theta[None, :], e0)[0]
        assert exact <= bound <= exact * 1.01


def _certify(design, theta=None, family=None, mode="paper"):
    candidate = replace(design, family=family or design.family, theta=design.theta if theta is None else theta)
    return certify(candidate, CertificateSpec(PAPER_SET, PAPER_REGION, mode))


@pytest.fixture(scope="module")
def nonlinear_certificate(paper_nonlinear):
    return _certify(paper_nonlinear)


def test_paper_designs_meet_the_conditions(paper_linear, paper_nonlinear, nonlinear_certificate):
    linear = _certify(paper_linear)
    for cert in (linear, nonlinear_certificate):
        assert cert.certified, cert.notes
        assert all(c.holds and c.margin >= 0 for c in cert.conditions)
        assert 0 < cert.constants.alpha <= cert.constants.alpha_max_27 and cert.mu > 0 and cert.r > 0
    assert linear.scope == "global" and linear.region_invariant
    nl = nonlinear_certificate
    assert nl.scope == "regional"
    # the theorem's ball is far larger than the region: the certificate must say so plainly
    assert not nl.region_invariant and not nl.ball_in_region
    # Theorem 1 alone leaves it conditional; the validated transient into the SDP set proves it (issue 23)
    assert nl.transient is not None and nl.transient.proved
    assert linear.verdict == "proved" and nl.verdict == "proved"
    theorem_only = certify(paper_nonlinear, CertificateSpec(PAPER_SET, PAPER_REGION, "paper", transient_steps=0))
    assert any(note.startswith("CONDITIONAL") for note in theorem_only.notes) and theorem_only.verdict == "conditional"
    d = nl.to_dict()
    assert d["verdict"] == "proved"
    for key in ("k_C", "k_C_delta", "delta_C", "delta_M", "delta_g", "m1", "m2", "k_qd1", "k_qd2", "k_p1", "k_p2",
                "k_d1", "k_d2", "alpha", "rho", "mu", "epsilon", "r", "conditions", "conditions_hold", "verdict", "scope",
                "region_invariant", "bounds_mode"):
        assert key in d, key


def test_the_simulated_errors_end_up_inside_the_ball(paper_nonlinear, nonlinear_sim, nonlinear_certificate):
    ts = nonlinear_sim.series(paper_nonlinear.theta)
    state = np.hstack([ts.error, ts.velocity_error])
    tail = np.linalg.norm(state[ts.t >= 5.0], axis=1).max()
    assert tail <= nonlinear_certificate.r


def _lyapunov(design, ts, alpha, payload):
    """V of (26) along a simulated run, at the actual payload."""
    dyn = build_dynamics(design.robot)
    values = []
    for k in range(0, len(ts.t), 50):
        e, ed = ts.error[k], ts.velocity_error[k]
        M = np.array(dyn.M(ts.q[k], payload))
        values.append(0.5 * ed @ M @ ed + _potential(design.family, design.theta, e) + alpha * e @ M @ ed)
    return ts.t[::50], np.array(values)


def test_lyapunov_function_obeys_the_comparison_bound(paper_nonlinear, nonlinear_sim, nonlinear_certificate):
    """Lemma 2: V(t) <= V0 exp(-mu t) + eps/mu (1 - exp(-mu t)), and V(t) >= c_lo ||x(t)||^2."""
    c = nonlinear_certificate.constants
    ts = nonlinear_sim.series(paper_nonlinear.theta)
    t, V = _lyapunov(paper_nonlinear, ts, c.alpha, paper_nonlinear.scenario.payload)
    assert V[0] <= c.V0 * (1 + 1e-9)
    envelope = c.V0 * np.exp(-c.mu * t) + c.epsilon / c.mu * (1 - np.exp(-c.mu * t))
    assert np.all(V <= envelope)
    state = np.hstack([ts.error, ts.velocity_error])[::50]
    assert np.all(c.c_lo * (state**2).sum(axis=1) <= V + 1e-12)


def test_a_small_ball_that_the_simulation_checks_closely():
    """One link, no Coriolis, a constant worst-case disturbance: the steady error is d/k_p exactly,
    and the theorem's r is within a factor 10 of it, so an r computed too small would fail here."""
    robot = RobotSpec("pendulum", (Link(1.0, 1.0, 0.5, 1.0),), payload=PayloadMount(0, 1.0), gravity=0.0)
    traj = Sinusoids((0.0,), ((0.0,),), ((1.0,),), ((0.0,),))
    scenario = Scenario(horizon=40.0, payload=0.5, payload_nominal=0.5,
                        disturbance=Disturbance((2.0,), (0.0,), (0.0,), (0.0,)))
    family = linear_pd(1)
    theta = family.theta({"kp": [5.0], "kd": [20.0]})
    design = Design("pendulum", robot, traj, scenario, family, theta)
    cert = certify(design, CertificateSpec(UncertaintySet(0.5, 0.5, 0.5), Region((2.0,), (10.0,)), "tight"))
    ts = Simulator(ClosedLoop(robot, traj, family, scenario)).series(theta)
    steady = np.linalg.norm(np.hstack([ts.error, ts.velocity_error])[ts.t >= 35.0], axis=1).max()
    assert steady == pytest.approx(2.0 / 5.0, rel=1e-3)
    assert cert.certified and steady <= cert.r <= 10 * steady


def test_a_non_positive_definite_kp_m_is_refused_with_its_margin(paper_nonlinear):
    family = get_family("paper_coupled", 2)
    values = {**paper_nonlinear.family.as_dict(paper_nonlinear.theta), "kp_cpl": [500.0]}
    theta = family.theta(values)
    cert = _certify(paper_nonlinear, theta, family)
    assert not cert.certified and cert.constants is None
    kp_m = next(c for c in cert.conditions if c.key == "kp_m_pd")
    assert not kp_m.holds
    assert kp_m.margin == pytest.approx(np.linalg.eigvalsh(cert.gains.Kp_m)[0], abs=1e-5)
    assert kp_m.margin < -300
    assert any("K_p^m" in note for note in cert.notes)


def test_too_little_damping_fails_kd1_above_delta_c(paper_nonlinear):
    values = paper_nonlinear.family.as_dict(paper_nonlinear.theta)
    values["kd_num"] = [74.4, 5.0]
    cert = _certify(paper_nonlinear, paper_nonlinear.family.theta(values))
    cond = next(c for c in cert.conditions if c.key == "kd_over_delta_C")
    assert not cond.holds and cond.margin == pytest.approx(5.0 / (1.7 * 1.7) - cert.bounds.delta_C, rel=1e-6)
    assert not cert.certified
    assert _certify(paper_nonlinear, paper_nonlinear.family.theta(values), mode="tight").certified  # tight delta_C ~ 0.93


def test_a_floored_design_gets_a_global_certificate(paper_nonlinear):
    family = get_family("floored_nonlinear", 2)
    theta = family.theta({"kp_lo": [60, 20], "kp_hi": [150, 50], "kp_w": [0.3, 0.3], "kd_lo": [20, 5],
                          "kd_hi": [40, 5], "kd_w": [0.5, 0.5], "kd_vel": [0.05, 0.05]})
    cert = _certify(paper_nonlinear, theta, family)
    assert cert.certified and cert.scope == "global" and cert.region_invariant


@pytest.mark.parametrize("seed", range(5))
def test_sdp_margin_is_the_smallest_eigenvalue(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    K = A + A.T
    assert psd_margin(K) == pytest.approx(np.linalg.eigvalsh(K)[0], abs=1e-6)


def test_a_failing_condition_is_failed_and_named(paper_linear):
    cert = certify(paper_linear, replace(paper_linear.certificate_spec(), kd_margin=50.0))
    assert cert.verdict == "failed" and [c.key for c in cert.failures] == ["kd_over_delta_C"]


def test_non_finite_bounds_never_certify(paper_linear):
    """A reference with a pole makes k_qd1, k_qd2 and delta_C infinite: the verdict is failed, the
    condition names those bounds, and m1 (finite and positive) is not reported as failing."""
    from gainbench.sim.trajectory import Expression

    pole = Expression(("0.25*pi + 0.5*(1 - cos(0.5*pi*t))", "1/(t - 1)"))
    cert = certify(replace(paper_linear, trajectory=pole))
    assert cert.verdict == "failed" and cert.constants is None
    finite = next(c for c in cert.conditions if c.key == "bounds_finite")
    assert not finite.holds and "k_qd1" in finite.detail and "delta_C" in finite.detail
    assert next(c for c in cert.conditions if c.key == "m1_positive").holds
    assert any("non-finite: " in note for note in cert.notes)


def test_gravity_1e308_is_refused_before_any_arithmetic(paper_linear):
    with pytest.raises(ConfigError) as info:
        replace(paper_linear.robot, gravity=1e308)
    assert info.value.key == "robot.gravity" and "<= 1000.0" in str(info.value)


@pytest.mark.parametrize("kp, kp_cpl, quantity", [
    ([np.inf, 40.0], None, "k_pii^m"),
    ([-np.inf, 40.0], None, "K_p^M"),
    ([np.nan, 40.0], None, "k_p1"),  # numpy's eigvalsh says 0 for a matrix holding NaN
    (None, [np.inf], "K_p^m"),
])
def test_non_finite_gains_fail_with_the_quantity_named_and_no_solver_call(paper_linear, paper_nonlinear, kp, kp_cpl,
                                                                        quantity, monkeypatch):
    """Gains built in Python past the file checks (a file refuses them): never a cvxpy error, never
    a pass on NaN."""
    import gainbench.design.certificate as module

    monkeypatch.setattr(module, "psd_margin", lambda K: pytest.fail("the SDP solver was called"))
    if kp_cpl is None:
        design = replace(paper_linear, theta=np.array([*kp, 70.11, 14.6]))
    else:
        family = get_family("paper_coupled", 2)
        design = replace(paper_nonlinear, family=family, theta=np.concatenate([paper_nonlinear.theta, kp_cpl]))
    cert = certify(design)
    assert cert.verdict == "failed" and not cert.region_invariant
    gains = next(c for c in cert.conditions if c.key == "gains_finite")
    assert not gains.holds and quantity in gains.detail
    assert cert.to_dict()["verdict"] == "failed"


@pytest.mark.parametrize("theta, detail", [
    ([1e308, 1e308, 70.11, 14.6], "no alpha, rho in the search meets them"),
    ([1e200, 1e200, 1e308, 1e308], "overflows: non-finite nu1, gamma2"),
])
def test_gains_that_overflow_the_theorem_fail_and_say_so(paper_linear, theta, detail):
    cert = certify(replace(paper_linear, theta=np.array(theta)))
    assert cert.verdict == "failed" and cert.constants is None
    assert [c.key for c in cert.failures] == ["admissible_alpha_rho"] and detail in cert.failures[0].detail
    assert all(value is None or np.isfinite(value) for value in (cert.to_dict()["mu"], cert.to_dict()["r"]))


def test_a_solver_failure_is_no_margin(paper_nonlinear, monkeypatch):
    import gainbench.design.certificate as module

    def broken(K):
        raise RuntimeError("SDP solver status: infeasible_inaccurate")

    monkeypatch.setattr(module, "psd_margin", broken)
    family = get_family("paper_coupled", 2)
    cert = certify(replace(paper_nonlinear, family=family, theta=np.concatenate([paper_nonlinear.theta, [1.0]])))
    condition = next(c for c in cert.conditions if c.key == "kp_m_pd")
    assert cert.verdict == "failed" and not condition.holds and "solver failed" in condition.detail


def test_population_quality_matches_the_single_certificate(paper_linear):
    """The vectorised screening (grid over alpha, rho) finds r no smaller than the final certificate's
    optimised one, and not much larger."""
    from gainbench.design.gain_bounds import gain_bounds_population
    from gainbench.design.certificate import Requirement, quality_population

    spec = paper_linear.certificate_spec()
    cert = certify(paper_linear, spec)
    e0 = paper_linear.trajectory.evaluate([0.0])[0][0]
    ed0 = paper_linear.trajectory.evaluate([0.0])[1][0]
    gains = gain_bounds_population(paper_linear.family, paper_linear.theta[None, :], spec.region)
    potentials = potentials_population(paper_linear.family, paper_linear.theta[None, :], e0)
    q = quality_population(cert.bounds, gains, potentials, e0, ed0, Requirement(min_mu=cert.mu * 0.9), spec.region)
    assert cert.r <= q["r"][0] <= 1.05 * cert.r
    assert q["violation"][0] == 0.0
    strict = quality_population(cert.bounds, gains, potentials, e0, ed0, Requirement(max_r=cert.r * 0.5), spec.region)
    assert strict["violation"][0] > 0


# the best linear design of a campaign that a robust campaign started from and then judged
# uncertified by 2 %: mu 7.43e-5 < 7.60e-5 before the fix
NEAR_THE_BOUNDARY = (72.69668828928782, 41.894906479467686, 27.708449817688805, 2.2314878400791045)


@pytest.mark.parametrize("design, theta", [("paper_linear", None), ("paper_nonlinear", None),
                                           ("paper_linear", NEAR_THE_BOUNDARY)])
def test_a_design_meets_the_requirement_set_from_its_own_screening(design, theta, request):
    """A baseline's requirement (its own rate and radius, as the screening finds them) is met
    by the baseline itself: the requirement's search also starts where the plain search ended
    (before, the robust campaign's search judged its own baseline uncertified by 2 %)."""
    from gainbench.design.gain_bounds import gain_bounds_population
    from gainbench.design.certificate import Requirement, quality_population

    d = request.getfixturevalue(design)
    if theta is not None:
        d = replace(d, theta=np.asarray(theta))
    spec = d.certificate_spec()
    cert = certify(d, spec)
    (e0, ed0) = (v[0] for v in d.trajectory.evaluate([0.0])[:2])
    e0 = e0 - np.asarray(d.scenario.q0 if d.scenario.q0 is not None else np.zeros(d.robot.n))
    gains = gain_bounds_population(d.family, d.theta[None, :], spec.region)
    potentials = potentials_population(d.family, d.theta[None, :], e0)
    plain = quality_population(cert.bounds, gains, potentials, e0, ed0, Requirement(), spec.region)
    # the screening judges Theorem 1 alone, as the campaign's requirement does (optimize.campaign): a verdict the
    # SDP or the validated transient upgrades is checked on the finalists' full certificates, not here
    screened = certify(d, spec, ultimate=False)
    own = Requirement(screened.verdict, float(plain["mu"][0]), float(plain["r"][0]))
    assert quality_population(cert.bounds, gains, potentials, e0, ed0, own, spec.region)["violation"][0] == 0.0

"""The SDP ultimate bound (design.ultimate): the issue's targets, and soundness against simulation.

Soundness is checked three ways that can each fail: the dissipation inequality V' <= -lambda V +
sum mu, with V' computed from the true closed-loop vector field at seeded random states, times,
payloads of each stage's box; simulated runs from seeded random initial errors inside the
invariant set, over a sweep of payloads, whose exact V never leaves the invariant level and stays
under every stage's proved envelope; and their tail errors against the ultimate set.
"""
from __future__ import annotations

import re

import json
import math
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gainbench.design.certificate import certify
from gainbench.design.files import load_design
from gainbench.design.ultimate import ultimate_bound
from gainbench.sim.closed_loop import ClosedLoop
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.simulator import Simulator


EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TAIL = {"paper_linear": (0.028, 0.128), "paper_nonlinear": (0.006, 0.016)}  # issue 12: max |q~_i|, t >= 5 s


@pytest.fixture(scope="module")
def three_link():
    return load_design(EXAMPLES / "three_link_linear.toml")


@pytest.fixture(scope="module")
def designs(paper_linear, paper_nonlinear, three_link):
    return {"paper_linear": paper_linear, "paper_nonlinear": paper_nonlinear, "three_link_linear": three_link}


@pytest.fixture(scope="module")
def certificates(designs):
    return {name: certify(design) for name, design in designs.items()}


class Potential:
    """U(q~) = sum_i int_0^q~_i s k_pii(s) ds + 1/2 q~^T K_off q~ by 24-point Gauss-Legendre on
    [0, q~_i] (k_pii is analytic there): a reference independent of the certificate's own bound."""

    def __init__(self, family, theta):
        from gainbench.design.families import CASADI_OPS

        n = family.n_joints
        zeros = np.zeros(n)
        K0 = np.asarray(family.gain_matrices(zeros, zeros, theta)[0], float)
        self.off = K0 - np.diag(np.diag(K0))
        self.nodes, self.weights = np.polynomial.legendre.leggauss(24)
        s = ca.SX.sym("s")
        self.k = []
        for i in range(n):
            e = ca.vertcat(*[s if j == i else 0 for j in range(n)])
            Kp, _ = family.gains(e, ca.SX.zeros(n), family.split(ca.DM(theta)), CASADI_OPS)
            self.k.append(ca.Function("k", [s], [ca.SX(Kp)[i, i]]))

    def __call__(self, e: np.ndarray) -> np.ndarray:
        e = np.atleast_2d(e)
        total = 0.5 * np.einsum("ki,ij,kj->k", e, self.off, e)
        for i, k in enumerate(self.k):
            points = e[:, i:i + 1] * (1 + self.nodes[None, :]) / 2
            values = np.array(k.map(points.size)(points.ravel()[None, :])).reshape(points.shape)
            total = total + e[:, i] / 2 * ((points * values) @ self.weights)
        return total


def _values(stage, dyn, potential, e, ed, q, payload) -> np.ndarray:
    """V of a stage at many states (rows), exactly at the actual payload."""
    s = stage.solution
    M = np.array(dyn.M.map(len(q))(q.T, payload)).reshape(dyn.n, len(q), dyn.n).transpose(1, 0, 2)  # [M_1, M_2, ...]
    kinetic = 0.5 * np.einsum("ki,kij,kj->k", ed, M, ed)
    cross = np.einsum("ki,kij,kj->k", e, M, ed)
    return s.kappa * (kinetic + potential(e)) + s.eps * cross + 0.5 * np.einsum("ki,ij,kj->k", e, s.S, e)


def test_the_paper_designs_meet_the_issue_targets(certificates):
    """Per-joint ultimate position bound at most 10 times the simulated tail error, for both paper
    designs; in well under 5 s each (measured here inside certify, after its model bounds)."""
    for name, tail in TAIL.items():
        u = certificates[name].ultimate
        assert u.feasible, u.notes
        ratio = np.asarray(u.position_bound) / np.asarray(tail)
        assert np.all(ratio >= 1.0), (name, ratio)  # a bound below the simulated error would be wrong
        assert np.all(ratio <= 10.0), (name, ratio)
        assert 0 < u.solves <= u.sdp_solves and not u.stopped_by_budget, (u.solves, u.notes)  # within its budget
        # of solves (a count: the 5 s target is the README's, timed there; a timed assertion would flake)
        assert u.state_bound >= max(u.position_bound)
    # Theorem 1's radius is 10^4 to 10^6 times larger than these
    assert certificates["paper_linear"].r > 100 * certificates["paper_linear"].ultimate.state_bound
    assert certificates["paper_nonlinear"].r > 1e4 * certificates["paper_nonlinear"].ultimate.state_bound


def test_the_simulated_tail_error_lies_inside_the_ultimate_set(designs, certificates):
    """From the designs' own initial errors, over a sweep of payloads across the interval."""
    for name, design in designs.items():
        u = certificates[name].ultimate
        spec = design.certificate_spec()
        sim = Simulator(design.closed_loop())
        payloads = np.linspace(spec.uncertainty.payload_min, spec.uncertainty.payload_max, 5)
        tails = np.array([r.tail_max_error for r in sim.run_batch(np.tile(design.theta, (5, 1)), payloads)])
        assert np.all(tails.max(axis=0) <= np.asarray(u.position_bound)), (name, tails.max(axis=0), u.position_bound)


def _sample_initial_states(stage, count: int, rng) -> np.ndarray:
    """Seeded states of {x^T Q_hi x <= level} (inside the invariant set {V <= level}): half on its
    boundary, where invariance is decided, half inside."""
    L_inv = np.linalg.inv(np.linalg.cholesky(stage.solution.Q_hi))
    z = rng.normal(size=(count, L_inv.shape[0]))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    radius = np.where(np.arange(count) % 2 == 0, 1.0, rng.uniform(0.2, 1.0, count))
    return math.sqrt(stage.level) * radius[:, None] * (z @ L_inv)


@pytest.mark.parametrize("name", ["paper_linear", "paper_nonlinear", "three_link_linear"])
def test_simulated_errors_never_leave_the_invariant_set(name, designs, certificates):
    """Random initial errors inside the invariant set, payloads across the interval: the exact V of
    every stage stays under its proved envelope (so the errors never leave the invariant set, and
    enter each later stage's box by the time it starts), and the tail lies in the ultimate set."""
    design, cert = designs[name], certificates[name]
    u = cert.ultimate
    spec = design.certificate_spec()
    dyn = build_dynamics(design.robot)
    potential = Potential(design.family, design.theta)
    rng = np.random.default_rng(12)
    n = design.robot.n
    payloads = [spec.uncertainty.payload_min, spec.uncertainty.payload_max, rng.uniform(spec.uncertainty.payload_min,
                                                                                        spec.uncertainty.payload_max)]
    states = _sample_initial_states(u.invariant, 2 * len(payloads), rng)
    qd0, vd0, _ = design.trajectory.evaluate([0.0])
    for index, x0 in enumerate(states):
        payload = payloads[index // 2]
        e0, ed0 = x0[:n], x0[n:]
        V0 = _values(u.invariant, dyn, potential, e0[None], ed0[None], (qd0[0] - e0)[None], payload)[0]
        assert V0 <= u.invariant_level * (1 + 1e-9)  # the sample is inside the invariant set
        scenario = replace(design.scenario, q0=tuple(qd0[0] - e0), v0=tuple(vd0[0] - ed0))
        ts = Simulator(ClosedLoop(design.robot, design.trajectory, design.family, scenario)).series(
            design.theta, payload=payload, every=10)
        e, ed = ts.error, ts.velocity_error
        for k, stage in enumerate(u.stages):
            after = ts.t >= stage.start
            if not after.any():
                break
            V = _values(stage, dyn, potential, e[after], ed[after], ts.q[after], payload)
            if k == 0:
                assert V.max() <= u.invariant_level * (1 + 1e-6) + 1e-9, (name, index)
                bound = stage.solution.rho + max(V0 - stage.solution.rho, 0) * np.exp(-stage.solution.lam * ts.t)
            else:
                bound = stage.envelope(ts.t[after])
            assert np.all(V <= bound * (1 + 1e-6) + 1e-9), (name, index, k, (V - bound).max())
        inside = np.einsum("ki,ij,kj->k", np.hstack([e, ed]), u.invariant_matrix, np.hstack([e, ed]))
        assert inside.max() <= u.invariant_level * (1 + 1e-6)
        tail = np.abs(e[ts.t >= 5.0]).max(axis=0)
        assert np.all(tail <= np.asarray(u.position_bound)), (name, index, tail, u.position_bound)


def _point(design, dyn, t, e, ed, payload):
    """Everything the derivation speaks of at one time, error and payload, from the model itself."""
    qd, vd, ad = (a[0] for a in design.trajectory.evaluate([t]))
    q, v = qd - e, vd - ed
    nominal = design.scenario.payload_nominal
    Kp, Kd = (np.asarray(K, float) for K in design.family.gain_matrices(e, ed, design.theta))
    M_of, C_of = (lambda m: np.array(dyn.M(q, m))), (lambda y, m: np.array(dyn.C(q, y, m)))
    g_of = lambda m: np.array(dyn.g(q, m)).ravel()  # noqa: E731
    u = M_of(nominal) @ ad + C_of(v, nominal) @ vd + g_of(nominal) + Kp @ e + Kd @ ed  # (9) + (14)
    M = M_of(payload)
    accel = np.linalg.solve(M, u - C_of(v, payload) @ v - g_of(payload))  # model (1)
    w = (M - M_of(nominal)) @ ad + (C_of(v, payload) - C_of(v, nominal)) @ vd + g_of(payload) - g_of(nominal)
    w1 = -(C_of(vd, payload) - C_of(vd, nominal)) @ ed
    return dict(q=q, v=v, vd=vd, M=M, Mdot=_mdot(dyn)(q, v, payload).full(), edd=ad - accel, Kp=Kp, Kd=Kd, w=w,
                w1=w1, w0=w - w1, C=C_of(v, payload), C_ref=C_of(vd, payload), C_err=C_of(ed, payload))


def _mdot(dyn):
    """(q, v, m) -> dM/dt = sum_i dM/dq_i v_i."""
    if not hasattr(dyn, "_test_mdot"):
        q, v, m = ca.SX.sym("q", dyn.n), ca.SX.sym("v", dyn.n), ca.SX.sym("m")
        dot = ca.reshape(ca.jacobian(ca.vec(dyn.M(q, m)), q) @ v, dyn.n, dyn.n)
        object.__setattr__(dyn, "_test_mdot", ca.Function("Mdot", [q, v, m], [dot]))
    return dyn._test_mdot


def _check_stage_at(stage, p, e, ed, V, x, tol=1e-7):
    """Every step of the derivation at one point: the closed loop, V' written with w, each bound
    the LMIs use, V between its quadratic bounds, and the proved inequality V' + lambda V <= sum mu."""
    s, b = stage.solution, stage.bounds
    M, edd = p["M"], p["edd"]
    # the error dynamics M q~'' + C q~' + K_p q~ + K_d q~' = w (signs as in the code)
    residual = M @ edd + p["C"] @ ed + p["Kp"] @ e + p["Kd"] @ ed - p["w"]
    assert np.abs(residual).max() <= tol * (1 + np.abs(p["w"]).max() + np.abs(p["Kp"] @ e).max())
    # V' along the vector field, and as the derivation writes it (Property 1, the potential's gradient)
    Vdot = (s.kappa * (ed @ M @ edd + 0.5 * ed @ p["Mdot"] @ ed + (p["Kp"] @ e) @ ed)
            + s.eps * (ed @ M @ ed + e @ p["Mdot"] @ ed + e @ M @ edd) + e @ s.S @ ed)
    K = p["Kd"]
    written = (s.kappa * (-ed @ K @ ed + ed @ p["w"]) + e @ s.S @ ed
               + s.eps * (ed @ M @ ed + ed @ p["C_ref"] @ e - ed @ p["C_err"] @ e - e @ p["Kp"] @ e - e @ K @ ed
                          + e @ p["w"]))
    assert abs(Vdot - written) <= tol * (1 + abs(Vdot) + abs(s.lam * V))
    # each bound, at the true values
    assert np.all(np.abs(p["w0"]) <= b.omega * (1 + 1e-9))
    assert np.linalg.norm(p["w1"]) <= b.payload_coriolis * np.linalg.norm(ed) * (1 + 1e-9) + 1e-12
    assert np.linalg.norm(p["C_ref"] @ e) <= b.coriolis_ref * np.linalg.norm(e) * (1 + 1e-9) + 1e-12
    assert np.linalg.norm(p["C_err"] @ e) <= b.k_C * np.linalg.norm(ed) * np.linalg.norm(e) * (1 + 1e-9) + 1e-12
    assert np.linalg.eigvalsh(M - b.M_lo)[0] >= -1e-9 and np.linalg.eigvalsh(b.M_hi - M)[0] >= -1e-9
    assert np.all(np.diag(p["Kp"]) >= np.diag(b.Kp_m) - 1e-9) and np.all(np.diag(p["Kp"]) <= np.diag(b.Kp_M) + 1e-9)
    if b.kd_radius == 0:
        assert np.all(np.diag(K) >= b.kd_lo - 1e-9) and np.all(np.diag(K) <= b.kd_hi + 1e-9)
    assert x @ s.Q_lo @ x <= V * (1 + 1e-9) + 1e-12 and V <= x @ s.Q_hi @ x * (1 + 1e-9) + 1e-12
    # and the conclusion
    assert Vdot + s.lam * V <= s.mu.sum() * (1 + 1e-9), (Vdot + s.lam * V, s.mu.sum())
    return abs(p["w0"]) / b.omega


@pytest.mark.parametrize("name", ["paper_linear", "paper_nonlinear"])
def test_the_derivation_holds_at_random_states(name, designs, certificates):
    """At seeded random (t, q~, q~', payload) of each stage's box: the closed loop computed from the
    model (1), (9), (14) obeys the error dynamics, V' along it equals the derivation's expression,
    every bound the LMIs use holds at the true values, and V' + lambda V <= sum mu. A sign, a factor
    or a bound wrong anywhere in the derivation fails here."""
    design, cert = designs[name], certificates[name]
    u = cert.ultimate
    spec = design.certificate_spec()
    dyn = build_dynamics(design.robot)
    potential = Potential(design.family, design.theta)
    rng = np.random.default_rng(7)
    n = design.robot.n
    horizon = design.scenario.steps * design.scenario.plant_dt
    for stage in u.stages:
        widths = np.minimum(stage.bounds.box.widths, 3 * stage.extents(stage.level))
        seen = np.zeros(n)
        for _ in range(60):
            x = rng.uniform(-1, 1, 2 * n) * widths
            edge = rng.uniform(size=2 * n) < 0.3  # some coordinates on the box's faces
            x[edge] = np.sign(x[edge]) * widths[edge]
            e, ed = x[:n], x[n:]
            if np.linalg.norm(e) > stage.bounds.e_norm:
                continue
            payload = rng.choice([spec.uncertainty.payload_min, spec.uncertainty.payload_max,
                                  rng.uniform(spec.uncertainty.payload_min, spec.uncertainty.payload_max)])
            p = _point(design, dyn, rng.uniform(0, horizon), e, ed, payload)
            V = _values(stage, dyn, potential, e[None], ed[None], p["q"][None], payload)[0]
            seen = np.maximum(seen, _check_stage_at(stage, p, e, ed, V, x))
        assert np.all(seen > 0.2), seen  # the mismatch bound is not vacuous: sampled values come near it


def test_a_pendulum_whose_steady_error_is_known_exactly():
    """One link, no gravity or Coriolis, a constant worst-case disturbance d = 2 N m and k_p = 5:
    the steady error is d / k_p = 0.4 rad exactly, and the bound must lie between it and 1 % above
    (a bound below it would be wrong, one far above it loose)."""
    from gainbench.design.bound_types import Region, UncertaintySet
    from gainbench.design.files import CertificateSpec, Design
    from gainbench.design.families import linear_pd
    from gainbench.sim.robot import Link, PayloadMount, RobotSpec
    from gainbench.sim.scenario import Disturbance, Scenario
    from gainbench.sim.trajectory import Sinusoids

    robot = RobotSpec("pendulum", (Link(1.0, 1.0, 0.5, 1.0),), payload=PayloadMount(0, 1.0), gravity=0.0)
    scenario = Scenario(horizon=40.0, payload=0.5, payload_nominal=0.5,
                        disturbance=Disturbance((2.0,), (0.0,), (0.0,), (0.0,)))
    family = linear_pd(1)
    design = Design("pendulum", robot, Sinusoids((0.0,), ((0.0,),), ((1.0,),), ((0.0,),)), scenario, family,
                    family.theta({"kp": [5.0], "kd": [20.0]}))
    cert = certify(design, CertificateSpec(UncertaintySet(0.5, 0.5, 0.5), Region((2.0,), (10.0,)), "paper"))
    u = cert.ultimate
    assert u.contains_initial_error and u.invariant_set_in_region
    assert 0.4 <= u.position_bound[0] <= 0.404
    ts = Simulator(ClosedLoop(robot, design.trajectory, family, scenario)).series(design.theta)
    assert np.abs(ts.error[ts.t >= 35.0]).max() == pytest.approx(0.4, rel=1e-3)


def test_an_initial_error_inside_the_invariant_set_proves_the_regional_certificate(paper_nonlinear):
    """The paper's nonlinear design started 0.05 rad off its reference: the SDP invariant set holds
    that error and lies inside the region, so the regional certificate is proved (Theorem 1 alone
    leaves it conditional)."""
    qd0, vd0, _ = paper_nonlinear.trajectory.evaluate([0.0])
    scenario = replace(paper_nonlinear.scenario, q0=tuple(qd0[0] - 0.05), v0=tuple(vd0[0]))
    cert = certify(replace(paper_nonlinear, scenario=scenario))
    assert not cert.region_invariant  # Theorem 1's confinement ball is far larger than the region
    u = cert.ultimate
    assert u.contains_initial_error and u.invariant_set_inside and u.invariant_set_in_region
    assert cert.verdict == "proved"
    assert any(note.startswith("PROVED by the SDP") for note in cert.notes)
    assert not any(note.startswith("CONDITIONAL") for note in cert.notes)
    assert np.all(np.asarray(u.invariant_position_bound) < 1.6) and np.all(np.asarray(u.invariant_velocity_bound) < 10)


def test_the_paper_nonlinear_initial_error_is_not_claimed(certificates):
    """q~(0) = (pi/4, pi/2) sits 1.8 % inside |q~_2| <= 1.6 with 175 J of potential: no invariant
    set this certificate proves holds it, and the certificate says so rather than claim it."""
    cert = certificates["paper_nonlinear"]
    u = cert.ultimate
    assert not u.contains_initial_error and u.initial_level > 1 and not u.invariant_set_in_region
    # the SDP alone does not claim it; the validated transient (design.transient) carries q~(0) into the set
    assert cert.transient is not None and cert.transient.proved and cert.verdict == "proved"
    assert any("which the validated transient carries into its invariant set" in note for note in cert.notes)


def test_json_carries_the_ultimate_bound_without_nan(certificates):
    for cert in certificates.values():
        d = cert.to_dict()
        ub = d["ultimate_bound"]
        assert {"method", "position_bound", "state_bound", "invariant_set_in_region", "solve_time"} <= set(ub)
        assert len(ub["position_bound"]) == len(cert.gains.kp_min)
        json.dumps(d, allow_nan=False)


def test_infeasible_lmis_are_reported_not_raised(paper_nonlinear):
    """Damping far too weak for the payload's Coriolis mismatch: no stage is feasible, the result
    says why, and JSON holds nulls, not NaN or inf."""
    values = paper_nonlinear.family.as_dict(paper_nonlinear.theta)
    values["kd_num"] = [0.5, 0.05]
    design = replace(paper_nonlinear, theta=paper_nonlinear.family.theta(values))
    cert = certify(design)
    u = cert.ultimate
    assert not u.feasible and u.position_bound is None and u.notes and "infeasible" in u.notes[0]
    d = cert.to_dict()["ultimate_bound"]
    assert d["position_bound"] is None and d["state_bound"] is None
    json.dumps(cert.to_dict(), allow_nan=False)
    assert any(note.startswith("SDP ultimate bound: none") for note in cert.notes)


def _coupled_damping(e, ed, p, ops):
    """K_p = diag(kp), K_d = [[kd_1, c], [c, kd_2]]: a symmetric coupled damping."""
    if ops.abs is np.abs:
        return ops.diag(p["kp"]), np.array([[p["kd"][0], p["c"][0]], [p["c"][0], p["kd"][1]]], dtype=float)
    return ops.diag(p["kp"]), ca.vertcat(ca.horzcat(p["kd"][0], p["c"][0]), ca.horzcat(p["c"][0], p["kd"][1]))


def test_a_coupled_damping_is_norm_bounded_and_still_certified(paper_linear):
    from gainbench.design.families import GainFamily, Parameter

    family = GainFamily("coupled_kd", 2, (Parameter("kp", 1, 2000), Parameter("kd", 0.1, 500),
                                          Parameter("c", -10, 10, per="pair")), _coupled_damping)
    design = replace(paper_linear, family=family, theta=np.array([197.06, 41.94, 70.11, 14.6, 3.0]))
    u = certify(design).ultimate
    assert u.feasible and u.stages[0].bounds.kd_radius == pytest.approx(3.0, rel=1e-9)
    assert "coupled" in u.stages[0].bounds.methods["gains"]
    sim = Simulator(design.closed_loop())
    for payload in (0.0, 1.0):
        assert np.all(np.asarray(sim.run(design.theta, payload=payload).tail_max_error) <= u.position_bound)


def test_a_proportional_gain_of_another_joint_has_no_potential(paper_linear):
    """k_p11 depending on q~_2: K_p(q~) q~ is not a gradient, so V has no potential term to use."""
    from gainbench.design.families import GainFamily, Parameter

    def cross(e, ed, p, ops):
        return ops.diag(p["kp"] * (1 + 0.1 * ops.abs(e[::-1]))), ops.diag(p["kd"])
    family = GainFamily("cross_kp", 2, (Parameter("kp", 1, 2000), Parameter("kd", 0.1, 500)), cross)
    cert = certify(replace(paper_linear, family=family, theta=paper_linear.theta))
    assert not cert.ultimate.feasible and re.search("no potential|structure [(]15[)]", cert.ultimate.notes[0])
    # nor is it Theorem 1's structure (15): the theorem's V needs the same potential
    structure = next(c for c in cert.conditions if c.key == "structure")
    assert not structure.holds and "another error" in structure.detail and cert.verdict == "failed"


def test_a_saturating_controller_is_not_claimed(paper_linear):
    scenario = replace(paper_linear.scenario, saturate=True)
    cert = certify(replace(paper_linear, scenario=scenario))
    assert not cert.ultimate.feasible and "saturate" in cert.ultimate.notes[0]
    assert cert.verdict == "proved"  # Theorem 1's verdict is its own


def test_certify_can_skip_it(paper_linear):
    cert = certify(paper_linear, ultimate=False)
    assert cert.ultimate is None and cert.to_dict()["ultimate_bound"] is None


def test_cli_text_shows_it_beside_theorem_1(capsys):
    from gainbench.cli import main

    assert main(["certify", str(EXAMPLES / "paper_linear.toml")]) == 0
    text = capsys.readouterr().out
    line = next(row for row in text.splitlines() if "SDP ultimate bound" in row)
    assert "rad" in line and "Theorem 1: ||(q~, q~')|| <= r =" in line
    assert "holds the initial error" in text


def test_ultimate_bound_directly_on_given_bounds(paper_linear, certificates):
    """The function certify calls, on the same bounds, gives the same result."""
    cert = certificates["paper_linear"]
    again = ultimate_bound(paper_linear, paper_linear.certificate_spec(), cert.bounds, cert.gains)
    assert again.position_bound == pytest.approx(cert.ultimate.position_bound, rel=1e-6)


def test_one_process_solves_a_certificate_once(paper_linear, certificates):
    """certify, compare and a report of the same design in one process share one SDP solve (and
    so cannot disagree where the time budget ran out); forget_solved makes the next one fresh."""
    from gainbench.design.ultimate import forget_solved

    first = certificates["paper_linear"].ultimate
    again = certify(paper_linear).ultimate
    assert again is first
    forget_solved()
    fresh = certify(paper_linear).ultimate
    assert fresh is not first
    assert fresh.position_bound == pytest.approx(first.position_bound, rel=1e-6)


def test_a_width_too_small_to_square_is_no_solve():
    """A containment width below 1e-150 (1 / w^2 overflows) makes no SDP call and proves nothing
    (the design files refuse such regions; this is the SDP's own guard)."""
    from gainbench.design.ultimate import _margin_width

    assert _margin_width(math.inf) == 0.0
    assert _margin_width(1e-200) == math.inf
    assert _margin_width(2.0) == pytest.approx(0.25, rel=1e-5)

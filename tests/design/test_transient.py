"""The validated transient (design.transient) and its helpers: the paper nonlinear design enters
the SDP's invariant set, its enclosure holds simulated runs across the payload interval and
initial states across a box, and what leaves the region, runs out of budget or is not smooth is
not proved. The helpers (the one closed-loop field, verified linear algebra, the potential's
bound) are checked against the simulator's rhs, exact rational arithmetic and the closed form."""
from __future__ import annotations

import itertools
from dataclasses import replace
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from gainbench.design.certificate import certify
from gainbench.design.enclosures import potential_bound
from gainbench.design.interval import mr_matmul, verified_inverse
from gainbench.design.transient import METHOD, entry_time_at, transient_field, validated_transient
from gainbench.sim.simulator import Simulator
from gainbench.sim.trajectory import Quintic

PAYLOADS = (0.0, 0.25, 0.5, 0.75, 1.0)


@pytest.fixture(scope="module")
def stage(paper_nonlinear):
    return certify(paper_nonlinear).ultimate.invariant


@pytest.fixture(scope="module")
def transient(paper_nonlinear, stage):
    return validated_transient(paper_nonlinear, stage, watch=PAYLOADS)


def _inverse(rows):
    n = len(rows)
    a = [[Fraction(v) for v in row] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(rows)]
    for c in range(n):
        p = next(r for r in range(c, n) if a[r][c] != 0)
        a[c], a[p] = a[p], a[c]
        a[c] = [v / a[c][c] for v in a[c]]
        for r in range(n):
            if r != c:
                a[r] = [x - a[r][c] * y for x, y in zip(a[r], a[c])]
    return [row[n:] for row in a]


def test_verified_inverse_and_products_hold_the_exact_values():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 4, 4))
    a[5] = [[1, 1, 0, 0], [1, 1 + 1e-9, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]  # ill-conditioned
    x, rad = verified_inverse(a)
    for k in range(len(a)):
        exact = _inverse(a[k].tolist())
        error = np.array([[abs(float(exact[i][j] - Fraction(x[k, i, j]))) for j in range(4)] for i in range(4)])
        assert np.all(error <= rad[k])
    assert verified_inverse(np.array([[[1.0, 2.0], [2.0, 4.0]]])) is None  # singular: nothing proved
    b, c = rng.normal(size=(3, 4, 4)), rng.normal(size=(3, 4, 4))
    mid, r = mr_matmul(b, None, c, None)
    exact = np.array([[[float(sum(Fraction(b[k, i, m]) * Fraction(c[k, m, j]) for m in range(4))
                              - Fraction(mid[k, i, j])) for j in range(4)] for i in range(4)] for k in range(3)])
    assert np.all(np.abs(exact) <= r)
    br = np.full_like(b, 1e-3)
    mid, r = mr_matmul(b, br, c, None)
    for sign in itertools.product((-1.0, 1.0), repeat=2):
        corner = (b + sign[0] * br) @ c
        assert np.all(np.abs(corner - mid) <= r)


def test_the_field_is_the_simulators_rhs(paper_nonlinear):
    loop = paper_nonlinear.closed_loop()
    field = loop.field(paper_nonlinear.theta)
    f = ca.Function("f", [ca.vertcat(field.t, field.x, field.m)], [field.f])
    r_of = ca.Function("r", [field.t], [field.r])
    rng = np.random.default_rng(0)
    for _ in range(5):
        t, x, m = rng.uniform(0, 2), rng.uniform(-1, 1, 4), rng.uniform(0, 1)
        p = loop.parameters(paper_nonlinear.theta, m, paper_nonlinear.scenario.payload_nominal)
        y = np.r_[x, np.zeros(loop.layout.y_size - 4)]
        expected = np.array(loop.rhs(y, t, r_of(t), p)[0]).ravel()[:4]
        assert np.array_equal(np.array(f(np.r_[t, x, m])).ravel(), expected)
    lifted = transient_field(paper_nonlinear)
    z = np.r_[0.3, rng.uniform(-1, 1, 4), 0.4]
    assert np.array_equal(np.array(lifted.f(z)).ravel(), np.array(f(z)).ravel())


def test_potential_bound_is_above_the_closed_form(paper_nonlinear):
    p = paper_nonlinear.family.split(np.asarray(paper_nonlinear.theta, float))
    bound = potential_bound(paper_nonlinear.family, paper_nonlinear.theta, [0.4, 0.4])

    def exact(a):
        return sum(p["kp_num"][i] * (a[i] - p["kp_off"][i] * np.log1p(a[i] / p["kp_off"][i])) for i in range(2))
    rng = np.random.default_rng(1)
    lo = rng.uniform(-0.39, 0.3, (200, 2))
    hi = lo + rng.uniform(0, 0.09, (200, 2))
    upper = bound.upper(lo, hi)
    sup = np.array([exact(np.maximum(np.abs(a), np.abs(b))) for a, b in zip(lo, hi)])
    assert np.all(upper >= sup) and np.all(upper <= sup * (1 + 1e-3) + 1e-12)
    assert np.isinf(bound.upper(np.array([[0.0, 0.0]]), np.array([[0.41, 0.0]])))[0]


def test_paper_nonlinear_enters_the_invariant_set(transient, stage):
    tr = transient
    assert tr.proved, tr.reason
    assert tr.method == METHOD and tr.covered == 1.0
    assert 0.4 < tr.entry_time < 0.55 and tr.first_entry < tr.entry_time
    assert 0 < tr.max_v <= stage.level and tr.region_exit is None
    assert np.all(np.array(tr.widths[:2]) < 0.01) and np.all(np.array(tr.widths[2:]) < 0.1)
    assert tr.steps == round(tr.entry_time / tr.h) and 0 < tr.work <= 256 * tr.steps
    assert len(tr.tube_times) == tr.steps + 1 and tr.tube_lo.shape == (tr.steps + 1, 4)
    assert np.all(tr.tube_lo <= tr.tube_hi)
    block = tr.to_dict()
    assert block["entry_time"] == tr.entry_time and block["work"] == tr.work


def test_a_design_inside_its_set_enters_at_once(paper_linear):
    stage = certify(paper_linear).ultimate.invariant
    tr = validated_transient(paper_linear, stage)
    assert tr.proved and tr.entry_time == 0.0 and tr.work == 0
    # sup V at the initial state is above V there (the potential 1/2 q~^T K_p q~ of the linear law)
    loop = paper_linear.closed_loop()
    x0 = loop.initial_state()
    r = np.array(loop.reference(0.0)).ravel()
    e, ed = r[0:2] - x0[0:2], r[2:4] - x0[2:4]
    M = np.array(loop.dynamics.M(x0[0:2], paper_linear.certificate_spec().uncertainty.payload_max))
    kp = np.asarray(paper_linear.family.split(np.asarray(paper_linear.theta, float))["kp"])
    V = stage.lyapunov(e, ed, M, 0.5 * float(e @ (kp * e)))
    assert 0 < V <= tr.max_v <= stage.level


def test_the_enclosure_holds_simulated_runs_across_the_payload_interval(paper_nonlinear, transient):
    sim = Simulator(paper_nonlinear.closed_loop())
    dt = paper_nonlinear.scenario.dt
    for run in transient.watched:
        s = sim.series(paper_nonlinear.theta, payload=run.payload)
        k = np.rint(run.times / dt).astype(int)
        assert np.allclose(s.t[k], run.times)
        x = np.column_stack([s.q[k], s.v[k]])
        assert len(k) > 300
        assert np.all((run.lo <= x) & (x <= run.hi)), run.payload
        for state, (centre, frame, radius) in zip(x, run.sets):  # the parallelepiped, tighter than the hull
            r = np.linalg.solve(frame, state - centre)
            assert np.all(np.abs(r) <= radius * (1 + 1e-9) + 1e-12), run.payload
    # the tube of the errors holds them too, while the piece of the run is outside the set
    s = sim.series(paper_nonlinear.theta, payload=0.0)
    k = np.rint(transient.watched[0].times / dt).astype(int)
    err = np.column_stack([s.q_d[k] - s.q[k], s.v_d[k] - s.v[k]])
    assert np.all((transient.tube_lo[k] <= err) & (err <= transient.tube_hi[k]))


def test_same_input_same_numbers(paper_nonlinear, stage):
    a = validated_transient(paper_nonlinear, stage, pieces=64, t_max=0.02)
    b = validated_transient(paper_nonlinear, stage, pieces=64, t_max=0.02)
    assert a.to_dict() == b.to_dict() and np.array_equal(a.tube_hi, b.tube_hi)
    assert not a.proved and a.work == 64 * 20 and "64 still outside" in a.reason and a.bisected == 0


def test_the_budget_stops_it(paper_nonlinear, stage):
    tr = validated_transient(paper_nonlinear, stage, budget=5_000)
    assert not tr.proved and "budget" in tr.reason
    assert tr.work <= 5_000 and tr.work == 256 * tr.steps


def test_a_design_that_leaves_the_region_is_not_proved(paper_nonlinear, stage):
    theta = np.asarray(paper_nonlinear.theta, float).copy()
    k = paper_nonlinear.family.keys.index("kd_num")
    assert k == 2
    theta[4:6] *= 0.3  # kd_num scaled down
    weak = replace(paper_nonlinear, theta=theta)
    own = certify(weak).ultimate.invariant
    tr = validated_transient(weak, own)
    assert not tr.proved
    # with the strong design's set as a target, the enclosure itself leaves the region
    tr = validated_transient(weak, stage)
    assert not tr.proved and tr.region_exit is not None and 0 < tr.region_exit < 0.2
    far = replace(paper_nonlinear, scenario=replace(paper_nonlinear.scenario, q0=(-1.2, -1.2)))
    tr = validated_transient(far, stage)
    assert not tr.proved and tr.region_exit == 0.0 and "region" in tr.reason


def test_a_field_with_other_kinks_is_refused(paper_nonlinear, stage):
    clipped = replace(paper_nonlinear, scenario=replace(paper_nonlinear.scenario, saturate=True))
    tr = validated_transient(clipped, stage)
    assert not tr.proved and "fmin" in tr.reason and tr.work == 0
    move = replace(paper_nonlinear, trajectory=Quintic((0.0, 0.0), (0.5, 0.5), 1.0))  # held at its ends: kinks
    tr = validated_transient(move, stage)
    assert not tr.proved and "fmax" in tr.reason and tr.work == 0


@pytest.mark.slow
def test_failing_pieces_are_bisected(paper_nonlinear, stage):
    tr = validated_transient(paper_nonlinear, stage, pieces=128)  # pieces of 1/128 kg: some fail near 0.2 s
    assert tr.proved and tr.bisected > 0 and tr.covered == 1.0
    tr = validated_transient(paper_nonlinear, stage, pieces=64, max_depth=1)
    assert not tr.proved and "failed after 1 bisection" in tr.reason and 0 < tr.covered < 1


@pytest.mark.slow
def test_the_enclosure_of_an_initial_box_holds_its_corners(paper_nonlinear, stage):
    radius = np.array([1e-3, 1e-3, 5e-3, 5e-3])
    tr = validated_transient(paper_nonlinear, stage, x0_radius=radius, watch=(0.0, 1.0))
    assert tr.proved, tr.reason
    dt = paper_nonlinear.scenario.dt
    x0 = paper_nonlinear.closed_loop().initial_state()
    for signs in itertools.product((-1.0, 1.0), repeat=4):
        start = x0 + np.array(signs) * radius
        sc = replace(paper_nonlinear.scenario, q0=tuple(start[:2]), v0=tuple(start[2:]))
        sim = Simulator(paper_nonlinear.closed_loop(sc))
        for run in tr.watched:
            s = sim.series(paper_nonlinear.theta, payload=run.payload)
            k = np.rint(run.times / dt).astype(int)
            x = np.column_stack([s.q[k], s.v[k]])
            assert np.all((run.lo <= x) & (x <= run.hi)), (signs, run.payload)
            for state, (centre, frame, half) in zip(x, run.sets):
                r = np.linalg.solve(frame, state - centre)
                assert np.all(np.abs(r) <= half * (1 + 1e-9) + 1e-12), (signs, run.payload)


def test_the_stored_tube_holds_every_step_and_the_entries_cover_the_interval(transient):
    tube = transient.tube_dict(points=50)
    assert len(tube["start"]) == 50 and tube["start"][0] == 0.0 and tube["end"][-1] == transient.tube_times[-1]
    lo, hi = np.asarray(tube["lo"]), np.asarray(tube["hi"])
    for start, end, low, high in zip(tube["start"], tube["end"], lo, hi):
        inside = (transient.tube_times >= start) & (transient.tube_times <= end)
        assert inside.any()
        assert np.all(low <= transient.tube_lo[inside]) and np.all(transient.tube_hi[inside] <= high)
    entries = sorted(tube["entries"])
    assert entries[0][0] == 0.0 and entries[-1][1] == 1.0
    assert all(a[1] == b[0] for a, b in zip(entries, entries[1:]))  # the pieces tile the payload interval
    assert max(t for *_, t in entries) == transient.entry_time and min(t for *_, t in entries) == transient.first_entry
    for payload in PAYLOADS:
        assert transient.first_entry <= entry_time_at(tube, payload) <= transient.entry_time
    assert entry_time_at(tube, 1.5) is None
    assert transient.to_dict()["tube"] == transient.tube_dict()

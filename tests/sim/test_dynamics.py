"""The CasADi model against the independent numpy reference, and Property 1 (M' = C + C^T).
URDF arms are checked against Pinocchio in test_urdf.py."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from gainbench.sim import reference
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.robot import Friction, Link, PayloadMount, PointMass, RobotSpec, paper_two_link
from gainbench.sim.errors import ConfigError


def three_link() -> RobotSpec:
    return RobotSpec(
        name="three",
        links=(Link(0.8, 2.0, 0.35, 0.12), Link(0.6, 1.5, 0.3, 0.05), Link(0.4, 0.7, 0.15, 0.01)),
        point_masses=(PointMass(0, 0.8, 0.6), PointMass(1, 0.6, 0.4)),
        payload=PayloadMount(2, 0.4),
        gravity=9.81,
    )


ROBOTS = {"paper": build_dynamics(paper_two_link()), "three": build_dynamics(three_link())}
angles = st.floats(-np.pi, np.pi)
speeds = st.floats(-5.0, 5.0)


def _draw_state(data, n):
    q = np.array(data.draw(st.lists(angles, min_size=n, max_size=n)))
    v = np.array(data.draw(st.lists(speeds, min_size=n, max_size=n)))
    return q, v, data.draw(st.floats(0.0, 2.0))


def _arrays(dyn, q, v, m):
    n = dyn.n
    M = np.array(dyn.M(q, m))
    C = np.array(dyn.C(q, v, m))
    g = np.array(dyn.g(q, m)).ravel()
    c = np.array(dyn.christoffel(q, m)).reshape(n, n, n)
    return M, C, g, c


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_property1_mdot_is_c_plus_ct(name, data):
    dyn = ROBOTS[name]
    q, v, m = _draw_state(data, dyn.n)
    eps = 1e-6
    Mdot = (np.array(dyn.M(q + eps * v, m)) - np.array(dyn.M(q - eps * v, m))) / (2 * eps)
    C = np.array(dyn.C(q, v, m))
    np.testing.assert_allclose(Mdot, C + C.T, atol=1e-6)


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_casadi_model_matches_numpy_reference(name, data):
    dyn = ROBOTS[name]
    q, v, m = _draw_state(data, dyn.n)
    M, C, g, c = _arrays(dyn, q, v, m)
    Mr, dMr, gr = reference.model(dyn.robot, q, m)
    np.testing.assert_allclose(M, Mr, atol=1e-12)
    np.testing.assert_allclose(g, gr, atol=1e-12)
    np.testing.assert_allclose(C, reference.coriolis(dMr, v), atol=1e-11)
    w = v[::-1] - 1.0
    np.testing.assert_allclose(np.array(dyn.h(q, v, m)).ravel(), reference.coriolis(dMr, v) @ v, atol=1e-10)
    np.testing.assert_allclose(np.array(dyn.Cw(q, v, w, m)).ravel(), reference.coriolis(dMr, v) @ w, atol=1e-10)
    np.testing.assert_allclose(c, reference.christoffel(dMr), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    np.testing.assert_allclose(c, np.swapaxes(c, 0, 1), atol=1e-12)  # c_ijk = c_jik


def test_model_is_affine_in_payload():
    dyn = ROBOTS["paper"]
    q = np.array([0.3, -1.1])
    M0, M1, M2 = (np.array(dyn.M(q, m)) for m in (0.0, 1.0, 2.0))
    np.testing.assert_allclose(M2 - M1, M1 - M0, atol=1e-12)
    assert not np.allclose(M1, M0)


def test_passive_motion_conserves_energy():
    """Without friction, M a = -C v - g conserves kinetic + potential energy: a physics check
    of C from the Christoffel symbols, independent of any controller."""
    dyn = ROBOTS["three"]
    robot, n, m = dyn.robot, dyn.n, 0.5

    def energy(y):
        q, v = y[:n], y[n:]
        M, _, _ = reference.model(robot, q, m)
        height = 0.0
        for mass, link, dist, _ in robot.bodies(m):
            height += mass * robot.gravity * reference._jacobians(robot, q, link, dist)[0][1]
        return 0.5 * v @ M @ v + height

    def rhs(_, y):
        q, v = y[:n], y[n:]
        M, C, g, _ = _arrays(dyn, q, v, m)
        return np.concatenate([v, np.linalg.solve(M, -C @ v - g)])

    y0 = np.array([0.4, -0.3, 0.9, 1.0, -2.0, 0.5])
    sol = solve_ivp(rhs, (0, 2.0), y0, method="DOP853", rtol=1e-11, atol=1e-12)
    assert abs(energy(sol.y[:, -1]) - energy(y0)) < 1e-7 * max(1.0, abs(energy(y0)))
    assert np.ptp(sol.y[0]) > 0.5  # it really moved


@pytest.mark.parametrize("change, key", [
    (dict(links=(Link(1.0, -1.0, 0.5, 0.1),)), "robot.links[1].mass"),
    (dict(links=(Link(0.0, 1.0, 0.0, 0.1),)), "robot.links[1].length"),
    (dict(links=(Link(1.0, 1.0, 1.5, 0.1),)), "robot.links[1].com"),
    (dict(links=(Link(1.0, 1.0, 0.5, 0.1),), point_masses=(PointMass(3, 0.5, 1.0),)), "robot.point_masses[1].link"),
    (dict(links=(Link(1.0, 1.0, 0.5, 0.1),), friction=Friction((0.1, 0.2), (0.0,))), "robot.friction.viscous"),
])
def test_bad_robot_data_names_the_key(change, key):
    with pytest.raises(ConfigError) as info:
        RobotSpec(name="bad", **change)
    assert info.value.key == key

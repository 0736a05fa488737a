"""A plain numpy reference of the closed loop, written independently of the CasADi model.

M, its partial derivatives and g come from hand-derived planar-chain Jacobians (no automatic
differentiation), C from the Christoffel symbols of those derivatives. The tests check the
compiled simulator against this, integrated by scipy's solve_ivp. It is generic (any planar
chain) and so about 10x slower per call than a closed-form model of one arm: the speed
benchmark's baseline is that closed-form model (benchmarks/plain_numpy/paper_loop.py), and this
one is its second row.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from .robot import RobotSpec
from .scenario import Scenario, starting_state

__all__ = ["model", "christoffel", "coriolis", "closed_loop_rhs", "simulate"]


def _jacobians(robot: RobotSpec, q: np.ndarray, link: int, dist: float):
    """Position p, Jacobian J (2 x n) and dJ/dq_m (n x 2 x n) of a point on ``link``."""
    n = robot.n
    phi = np.cumsum(q)
    reach = np.array([robot.links[j].length for j in range(link)] + [dist])
    cos, sin = np.cos(phi[: link + 1]), np.sin(phi[: link + 1])
    p = np.array([reach @ cos, reach @ sin])
    J = np.zeros((2, n))
    H = np.zeros((n, 2, n))
    for k in range(link + 1):
        J[0, k] = -(reach[k:] @ sin[k:])
        J[1, k] = reach[k:] @ cos[k:]
        for m in range(link + 1):
            lo = max(k, m)
            H[m, 0, k] = -(reach[lo:] @ cos[lo:])
            H[m, 1, k] = -(reach[lo:] @ sin[lo:])
    return p, J, H


def model(robot: RobotSpec, q: np.ndarray, payload: float):
    """(M, dM/dq as n x n x n with dM[m] = dM/dq_m, g) at configuration q.

    Parameters
    ----------
    robot : RobotSpec
        A planar chain.
    q : numpy.ndarray
        Joint angles, rad (length n).
    payload : float
        Payload mass at the tip, kg.

    Returns
    -------
    tuple of numpy.ndarray
        The inertia matrix M (n x n, kg m^2), its partial derivatives dM (n x n x n, dM[m] =
        dM/dq_m, kg m^2/rad) and the gravity torque g (n, N m).
    """
    n = robot.n
    M = np.zeros((n, n))
    dM = np.zeros((n, n, n))
    g = np.zeros(n)
    for mass, link, dist, inertia in robot.bodies(payload):
        _, J, H = _jacobians(robot, q, link, dist)
        M += mass * J.T @ J
        for m in range(n):
            dM[m] += mass * (H[m].T @ J + J.T @ H[m])
        g += mass * robot.gravity * J[1]
        if inertia:
            w = np.array([1.0 if j <= link else 0.0 for j in range(n)])
            M += inertia * np.outer(w, w)
    if robot.armature is not None:  # the rotor inertias on the diagonal, constant: dM is unchanged
        M += np.diag(robot.armature)
    return M, dM, g


def christoffel(dM: np.ndarray) -> np.ndarray:
    """c[i, j, k] = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k).

    Parameters
    ----------
    dM : numpy.ndarray
        The partial derivatives of M, n x n x n with dM[m] = dM/dq_m (``model``).

    Returns
    -------
    numpy.ndarray
        The Christoffel symbols of the first kind, n x n x n.
    """
    return 0.5 * (np.einsum("ikj->ijk", dM) + np.einsum("jki->ijk", dM) - np.einsum("kij->ijk", dM))


def coriolis(dM: np.ndarray, v: np.ndarray) -> np.ndarray:
    """C(q, v) with C_kj = sum_i c_ijk v_i.

    Parameters
    ----------
    dM : numpy.ndarray
        The partial derivatives of M at q, n x n x n (``model``).
    v : numpy.ndarray
        Joint velocities, rad/s (length n).

    Returns
    -------
    numpy.ndarray
        The Coriolis/centrifugal matrix C (n x n), so that C v is a torque in N m.
    """
    return np.einsum("ijk,i->kj", christoffel(dM), v)


def closed_loop_rhs(robot: RobotSpec, trajectory: Callable, feedback: Callable, scenario: Scenario,
                    payload: float, payload_nominal: float) -> Callable:
    """f(t, y) for y = [q, v, ISE_i, IAE_i, ITAE_i]; ``trajectory(t) -> (q_d, v_d, a_d)``,
    ``feedback(e, ed) -> u_fb`` in numpy.

    Parameters
    ----------
    robot : RobotSpec
        The planar chain (its friction, if any, acts on the plant).
    trajectory : callable
        ``trajectory(t) -> (q_d, v_d, a_d)`` in rad, rad/s, rad/s^2.
    feedback : callable
        ``feedback(e, ed) -> u_fb`` (N m) from the errors q_d - q (rad) and v_d - v (rad/s).
    scenario : Scenario
        Torque limits and saturation, the disturbance.
    payload : float
        The plant's actual payload, kg.
    payload_nominal : float
        The payload the controller's feed-forward model assumes, kg.

    Returns
    -------
    callable
        ``rhs(t, y)`` for ``solve_ivp``: dy/dt of y = [q, v, ISE_i, IAE_i, ITAE_i] (length 5n).
    """
    n = robot.n
    fr = robot.friction
    dist = scenario.disturbance
    limits = None if scenario.torque_limits is None else np.asarray(scenario.torque_limits, float)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        q, v = y[:n], y[n:2 * n]
        qd, vd, ad = trajectory(t)
        e, ed = qd - q, vd - v
        Mn, dMn, gn = model(robot, q, payload_nominal)
        u = Mn @ ad + coriolis(dMn, v) @ vd + gn + feedback(e, ed)
        if scenario.saturate:
            u = np.clip(u, -limits, limits)
        M, dM, g = model(robot, q, payload)
        rest = u - coriolis(dM, v) @ v - g
        if fr is not None:
            coulomb = np.tanh(v / fr.smooth_velocity) if fr.smooth_velocity > 0 else np.sign(v)
            rest -= np.asarray(fr.viscous) * v + np.asarray(fr.coulomb) * coulomb
        if dist is not None:
            rest -= np.asarray(dist.bias) + np.asarray(dist.amplitude) * np.sin(np.asarray(dist.frequency) * t + np.asarray(dist.phase))
        accel = np.linalg.solve(M, rest)
        return np.concatenate([v, accel, e**2, np.abs(e), t * np.abs(e)])

    return rhs


def simulate(robot: RobotSpec, trajectory: Callable, feedback: Callable, scenario: Scenario,
             payload: float, payload_nominal: float, method: str = "DOP853", rtol: float = 1e-10,
             atol: float = 1e-12, max_step: float = np.inf):
    """Integrate the reference closed loop with solve_ivp from the scenario's starting state.

    Parameters
    ----------
    robot : RobotSpec
        The planar chain.
    trajectory : callable
        ``trajectory(t) -> (q_d, v_d, a_d)`` in rad, rad/s, rad/s^2.
    feedback : callable
        ``feedback(e, ed) -> u_fb`` (N m), in numpy.
    scenario : Scenario
        Starting state, horizon (steps x dt, s), limits and disturbance.
    payload : float
        The plant's actual payload, kg.
    payload_nominal : float
        The payload the controller's model assumes, kg.
    method : str
        The ``solve_ivp`` method.
    rtol, atol : float
        The ``solve_ivp`` tolerances.
    max_step : float
        The largest integration step, s.

    Returns
    -------
    tuple
        (final y = [q, v, ISE_i, IAE_i, ITAE_i], the ``solve_ivp`` result).
    """
    n = robot.n
    q0, v0 = starting_state(scenario, n)
    y0 = np.concatenate([q0, v0, np.zeros(3 * n)])
    rhs = closed_loop_rhs(robot, trajectory, feedback, scenario, payload, payload_nominal)
    horizon = scenario.steps * scenario.dt
    sol = solve_ivp(rhs, (0.0, horizon), y0, method=method, rtol=rtol, atol=atol, max_step=max_step)
    return sol.y[:, -1], sol

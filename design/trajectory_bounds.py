"""Guaranteed bounds of the reference: sup |q_d,i'|, ||q_d'||, |q_d,i''|, ||q_d''|| over the horizon.

Bounds (k_qd1, k_qd2 of Theorem 1): for waypoints in closed form, for any other reference by
interval and affine enclosures over time cells of the position's derivatives, its kinks (fmin,
fmax) written with abs first (``kinks_as_abs``) so that a clamped reference is bounded tightly.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..sim.trajectory import Trajectory, Waypoints

from .affine import affine_enclose
from .interval import cells, enclose, upper_abs


def kinks_as_abs(expr: ca.SX, t: ca.SX) -> ca.SX:
    """``expr`` (SX of the scalar ``t``) rebuilt with every fmin(a, b) as (a + b - |a - b|) / 2
    and fmax as (a + b + |a - b|) / 2: the same function, whose derivative CasADi forms with
    sign(a - b) (the interval [-1, 1] on a cell holding the kink) instead of the ratio
    (a <= b) / ((a <= b) + (b <= a)) (0 / 0 in interval arithmetic there, so a clamped
    quintic's velocity bound came out 8 times too large, or infinite).

    Parameters
    ----------
    expr : casadi.SX
        A function of ``t``.
    t : casadi.SX
        The scalar symbol.

    Returns
    -------
    casadi.SX
        The same function as a column, its kinks written with abs.
    """
    fn = ca.Function("q", [t], [expr])
    work: list = [None] * fn.sz_w()
    out = [ca.SX(0)] * fn.numel_out(0)
    for k in range(fn.n_instructions()):
        op, i, o = fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_INPUT:
            work[o[0]] = t
        elif op == ca.OP_OUTPUT:
            out[fn.sparsity_out(0).find()[o[1]]] = work[i[0]]
        elif op == ca.OP_CONST:
            work[o[0]] = ca.SX(fn.instruction_constant(k))
        elif op in (ca.OP_FMIN, ca.OP_FMAX):
            a, b = work[i[0]], work[i[1]]
            work[o[0]] = 0.5 * (a + b + (1 if op == ca.OP_FMAX else -1) * ca.fabs(a - b))
        elif len(i) > 1:
            work[o[0]] = ca.SX.binary(op, work[i[0]], work[i[1]])
        else:
            work[o[0]] = ca.SX.unary(op, work[i[0]])
    return ca.vertcat(*out)


def _time_cells(horizon: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    return cells([0.0], [horizon], count)


WAYPOINT_VELOCITY = 15.0 / 8.0  # max over s of d/ds s^3 (10 - 15 s + 6 s^2), at s = 1/2
WAYPOINT_ACCELERATION = 10.0 / math.sqrt(3.0)  # max of |d^2/ds^2|, at s = 1/2 -+ sqrt(3)/6
_ROUNDING = 1.0 + 1e-12  # the closed forms below in floating point, padded for their rounding


def trajectory_bounds(trajectory: Trajectory, horizon: float, cells: int = 20000) -> dict[str, float]:
    """Guaranteed sup over [0, horizon] of |q_d,i'|, ||q_d'||, |q_d,i''|, ||q_d''||, from the
    derivatives of the position with its kinks written with abs (``kinks_as_abs``); for
    waypoints, in closed form (``_waypoint_bounds``).

    Parameters
    ----------
    trajectory : Trajectory
        The reference.
    horizon : float
        The end of the time interval, s.
    cells : int
        Time cells of the enclosures (not used for waypoints).

    Returns
    -------
    dict of str to float
        ``velocity_componentwise`` (the norm of the vector of sups |q_d,i'|), ``velocity_norm``
        (sup ||q_d'||), and the same two of the acceleration.
    """
    if isinstance(trajectory, Waypoints):
        return _waypoint_bounds(trajectory, horizon)
    return _enclosed_trajectory_bounds(trajectory, horizon, cells)


def _enclosed_trajectory_bounds(trajectory: Trajectory, horizon: float, cells: int) -> dict[str, float]:
    """trajectory_bounds of any trajectory, by interval and affine enclosures over time cells."""
    t = ca.SX.sym("t")
    q = kinks_as_abs(ca.cse(ca.densify(ca.vertcat(trajectory.position(t)))), t)
    v = ca.jacobian(q, t)
    a = ca.jacobian(v, t)
    fn = ca.Function("va", [t], [ca.densify(ca.vertcat(v, a))])
    lo, hi = enclose(fn, [0.0], [horizon], cells)
    # and in affine arithmetic: both are guaranteed, the smaller counts (affine keeps the
    # cancellation of the product rule's terms at a kink, where intervals lose it)
    t_lo, t_hi = _time_cells(horizon, cells)
    parts = [affine_enclose(fn, t_lo[i:i + 1000], t_hi[i:i + 1000]).interval() for i in range(0, len(t_lo), 1000)]
    a_lo, a_hi = np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])
    n = trajectory.n
    absmax = np.minimum(upper_abs(lo, hi), upper_abs(a_lo, a_hi))
    v_abs, a_abs = absmax[:, :n], absmax[:, n:]
    return {
        "velocity_componentwise": float(np.linalg.norm(v_abs.max(axis=0))),
        "velocity_norm": float(np.linalg.norm(v_abs, axis=1).max()),
        "acceleration_componentwise": float(np.linalg.norm(a_abs.max(axis=0))),
        "acceleration_norm": float(np.linalg.norm(a_abs, axis=1).max()),
    }


def _waypoint_bounds(trajectory: Waypoints, horizon: float) -> dict[str, float]:
    """trajectory_bounds of waypoints, exact: one move runs at a time, every joint on the same
    blend b(s), s = (t - t_k) / T_k, so over move k q_d' = D_k b'(s) / T_k and q_d'' =
    D_k b''(s) / T_k^2 (D_k the step), whose sups are WAYPOINT_VELOCITY |D_k| / T_k and
    WAYPOINT_ACCELERATION |D_k| / T_k^2, attained. Moves that start at or after the horizon do not
    count; one that the horizon cuts counts whole (a bound, no longer exact). Before the first
    waypoint's time and after the last the arm rests."""
    points, times = np.asarray(trajectory.points, float), np.asarray(trajectory.times, float)
    steps, durations = np.diff(points, axis=0), np.diff(times)
    active = times[:-1] < horizon
    if not np.any(active):
        return dict.fromkeys(("velocity_componentwise", "velocity_norm", "acceleration_componentwise",
                              "acceleration_norm"), 0.0)
    steps, durations = steps[active], durations[active]
    v = WAYPOINT_VELOCITY * np.abs(steps) / durations[:, None] * _ROUNDING
    a = WAYPOINT_ACCELERATION * np.abs(steps) / durations[:, None] ** 2 * _ROUNDING
    return {
        "velocity_componentwise": float(np.linalg.norm(v.max(axis=0)) * _ROUNDING),
        "velocity_norm": float(np.linalg.norm(v, axis=1).max() * _ROUNDING),
        "acceleration_componentwise": float(np.linalg.norm(a.max(axis=0)) * _ROUNDING),
        "acceleration_norm": float(np.linalg.norm(a, axis=1).max() * _ROUNDING),
    }



__all__ = ["WAYPOINT_ACCELERATION", "WAYPOINT_VELOCITY", "kinks_as_abs", "trajectory_bounds"]

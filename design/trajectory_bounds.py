"""Guaranteed bounds of the reference: sup |q_d,i'|, ||q_d'||, |q_d,i''|, ||q_d''|| over the times a certificate covers.

Bounds (k_qd1, k_qd2 of Theorem 1): for waypoints in closed form, for any other reference by
interval and affine enclosures over time cells of the position's derivatives, its kinks (fmin,
fmax) written with abs first (``kinks_as_abs``) so that a clamped reference is bounded tightly.

The times covered (``time_scope``): all t >= 0 for a reference known to be bounded for all time
(sinusoids and the paper's (58), quintic moves and waypoints held after their last point), from
bounds over [0, max(T, tau)] with tau its ``covering_time`` (one common period, the end of the
moves), or, for sinusoids whose frequencies are not commensurate, from the sums
sum_k |a_ik| w_ik^j over every phase at once (``sinusoid_envelope``); 0 <= t <= T for user
formulas, whose bounds hold on the horizon T only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..sim.trajectory import Sinusoids, Trajectory, Waypoints

from .affine import affine_enclose
from .bounds_store import code_digest, stored_record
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


MAX_SPAN = 20.0
"""The longest covering interval enclosed, in horizons: a reference whose covering time is longer
(sinusoids of a long common period) is bounded by ``sinusoid_envelope`` instead."""
ALL_TIME = "all t >= 0"
"""The time scope of a certificate whose reference is bounded for all time."""


@dataclass(frozen=True)
class TimeScope:
    """The times a certificate's bounds of the reference cover.

    ``all_time``: for every t >= 0 (else on [0, horizon] only); ``span``: the bounds are taken
    over [0, span] (inf: over every phase of sinusoids at once, no time interval).
    """

    all_time: bool
    horizon: float
    span: float

    @property
    def text(self) -> str:
        """``"all t >= 0"`` or ``"0 <= t <= T"`` with T the horizon in seconds."""
        return ALL_TIME if self.all_time else f"0 <= t <= {self.horizon:g} s"


def time_scope(trajectory: Trajectory, horizon: float) -> TimeScope:
    """The times the bounds of ``trajectory`` cover: all t >= 0 when it is known to be bounded for
    all time, over [0, max(horizon, its covering time)] (or every phase of its sinusoids when
    that time is unknown or longer than MAX_SPAN horizons); else [0, horizon].

    Parameters
    ----------
    trajectory : Trajectory
        The reference.
    horizon : float
        The simulated horizon T, s.

    Returns
    -------
    TimeScope
        Whether the claim is for all time, and the interval the bounds are taken over.
    """
    if not trajectory.bounded_for_all_time:
        return TimeScope(False, horizon, horizon)
    tau = trajectory.covering_time
    span = math.inf if tau is None else max(horizon, tau)
    if isinstance(trajectory, Sinusoids) and span > MAX_SPAN * horizon:
        span = math.inf
    return TimeScope(True, horizon, span)


def sinusoid_envelope(trajectory: Sinusoids) -> dict[str, np.ndarray]:
    """Per joint, guaranteed bounds of sinusoids over all t, every phase at once:
    offset_i -+ sum_k |a_ik| for q_d,i, and sum_k |a_ik| |w_ik|^j for |q_d,i^(j)|.

    Parameters
    ----------
    trajectory : Sinusoids
        The reference.

    Returns
    -------
    dict of str to numpy.ndarray
        ``lower`` and ``upper`` of q_d, ``velocity`` and ``acceleration`` (sups of the absolute values).
    """
    def total(power: int) -> np.ndarray:
        return np.array([math.fsum(abs(a) * abs(w) ** power for a, w in zip(amp, freq))
                         for amp, freq in zip(trajectory.amplitude, trajectory.frequency)]) * _ROUNDING

    offset = np.asarray(trajectory.offset, float)
    reach = total(0)
    return {"lower": (offset - reach) - 1e-12 * np.abs(offset), "upper": (offset + reach) + 1e-12 * np.abs(offset),
            "velocity": total(1), "acceleration": total(2)}


WAYPOINT_VELOCITY = 15.0 / 8.0  # max over s of d/ds s^3 (10 - 15 s + 6 s^2), at s = 1/2
WAYPOINT_ACCELERATION = 10.0 / math.sqrt(3.0)  # max of |d^2/ds^2|, at s = 1/2 -+ sqrt(3)/6
_ROUNDING = 1.0 + 1e-12  # the closed forms below in floating point, padded for their rounding


def trajectory_bounds(trajectory: Trajectory, horizon: float, cells: int = 20000) -> dict[str, float]:
    """Guaranteed sup over the times of ``time_scope`` (all t >= 0, or [0, horizon] for user
    formulas) of |q_d,i'|, ||q_d'||, |q_d,i''|, ||q_d''||, from the derivatives of the position
    with its kinks written with abs (``kinks_as_abs``) over [0, span]; for waypoints, in closed
    form (``_waypoint_bounds``); for sinusoids without a short common period, from
    ``sinusoid_envelope``.

    Parameters
    ----------
    trajectory : Trajectory
        The reference.
    horizon : float
        The simulated horizon T, s.
    cells : int
        Time cells of the enclosures per horizon (not used for waypoints), at most MAX_SPAN times
        as many over a longer span.

    Returns
    -------
    dict of str to float
        ``velocity_componentwise`` (the norm of the vector of sups |q_d,i'|), ``velocity_norm``
        (sup ||q_d'||), and the same two of the acceleration.
    """
    # kept in the bounds store: a slow cycle's common period spans many horizons (the Panda's
    # slow sinusoids: 126 s, 3 s of enclosures), the same numbers every time
    return stored_record("trajectory", (trajectory, float(horizon), int(cells)),
                         lambda: _computed_trajectory_bounds(trajectory, horizon, cells), dict,
                         lambda data: {key: float(value) for key, value in data.items()}, code_digest())


def _computed_trajectory_bounds(trajectory: Trajectory, horizon: float, cells: int) -> dict[str, float]:
    """``trajectory_bounds``, computed."""
    span = time_scope(trajectory, horizon).span
    if isinstance(trajectory, Waypoints):
        return _waypoint_bounds(trajectory, span)
    if not math.isfinite(span):
        return _envelope_bounds(sinusoid_envelope(trajectory))
    # as many cells per second as over the horizon alone: the same bounds where it already covers the span
    count = min(int(math.ceil(cells * span / horizon)), int(MAX_SPAN * cells)) if horizon > 0 else cells
    return _enclosed_trajectory_bounds(trajectory, span, count)


def _envelope_bounds(envelope: dict[str, np.ndarray]) -> dict[str, float]:
    """trajectory_bounds from per-joint sups of |q_d,i'| and |q_d,i''| (every phase at once)."""
    v, a = envelope["velocity"], envelope["acceleration"]
    return {"velocity_componentwise": float(np.linalg.norm(v) * _ROUNDING),
            "velocity_norm": float(np.linalg.norm(v) * _ROUNDING),
            "acceleration_componentwise": float(np.linalg.norm(a) * _ROUNDING),
            "acceleration_norm": float(np.linalg.norm(a) * _ROUNDING)}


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



__all__ = ["ALL_TIME", "MAX_SPAN", "TimeScope", "WAYPOINT_ACCELERATION", "WAYPOINT_VELOCITY", "kinks_as_abs",
           "sinusoid_envelope", "time_scope", "trajectory_bounds"]

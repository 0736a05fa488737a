"""Guaranteed bounds of Sections II-III: model uncertainty (2)-(7), (10)-(12) and gains (16)-(18).

Every number is an upper (or, for m1 and the gain minima, a lower) bound obtained by affine and
interval evaluation of the CasADi model over cells (``design.refine``), never a sampled extreme.
Two modes:

- ``paper``: the paper's recipe: k_C and k_C_delta by the Christoffel bound (3),
  k_C >= n^2 max |c_ijk|, and the componentwise velocity bound ||(sup |q_d,i'|)_i||; for
  Section V this gives k_C_delta = 2 and delta_C = 2 * 1.11 = 2.22 (the paper prints 2.2);
- ``tight``: the same quantities as close to the true suprema as a guaranteed bound allows:
  sup over q and unit y of ||C(q, y) y|| itself when that is a search over at most
  FACES_MAX_DIMS dimensions (planar arms), else the Gram bound over q alone (``_gram``); and
  sup_t ||q_d'(t)|| itself.

Every angle a function provably does not depend on is dropped before refining: structurally
(CasADi's ``depends_on``: M never depends on the first joint), and for a URDF arm whose last
body spins about its own axis by bounding models that do not depend on the last joint either
(``_bounding_model``, ``_split_last_body``): a 6-joint arm's M is refined over 4 angles, not 6.

m1, m2, delta_M, delta_g and the friction and disturbance bounds do not depend on the mode.
The ``methods`` field says how each number was obtained, ``refinement`` how close it came to
its sampled value.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Annotated, Literal, get_args

import casadi as ca
import numpy as np
from pydantic import Field

from ..sim.dynamics import build_dynamics
from ..sim.errors import ConfigError
from ..sim.robot import RobotSpec
from ..sim.scenario import Scenario, plant_friction
from ..sim.schema import NonNegative, Positive, require
from ..sim.trajectory import Trajectory, Waypoints

from .families import GainFamily
from .affine import affine_enclose
from .interval import cells, enclose, evaluate

BoundsMode = Literal["paper", "tight"]
MODES = get_args(BoundsMode)
HalfWidths = Annotated[list[Positive], Field(min_length=1)]
"""The operating region's positive half-widths, one per joint."""
CONSTANTS = ("m1", "m2", "k_C", "k_C_delta", "delta_M", "delta_C", "delta_g", "k_qd1", "k_qd2", "k_fd1", "k_fd2",
             "k_fs", "k_ud")


@dataclass(frozen=True)
class UncertaintySet:
    """The payload lies in [payload_min, payload_max]; the feedforward uses payload_nominal."""

    payload_min: float
    payload_max: float
    payload_nominal: float

    def __post_init__(self) -> None:
        for key in ("payload_min", "payload_max", "payload_nominal"):
            require(f"certificate.{key}", NonNegative, getattr(self, key))
        if self.payload_min > self.payload_max:
            raise ConfigError("certificate.payload_min", f"at most payload_max = {self.payload_max}", self.payload_min)

    @property
    def max_deviation(self) -> float:
        """max |m - m_n| over the set."""
        return max(abs(self.payload_max - self.payload_nominal), abs(self.payload_min - self.payload_nominal))


@dataclass(frozen=True)
class Region:
    """The operating region |q~_i| <= error_i rad, |q~'_i| <= velocity_error_i rad/s."""

    error: tuple[float, ...]
    velocity_error: tuple[float, ...]

    def __post_init__(self) -> None:
        for key in ("error", "velocity_error"):
            require(f"certificate.{key}_bound", HalfWidths, list(getattr(self, key)),
                    expected="positive half-widths, one per joint")

    @property
    def smallest_half_width(self) -> float:
        return min(min(self.error), min(self.velocity_error))


@dataclass(frozen=True)
class ModelBounds:
    """Constants of Properties 2-3 and bounds (5)-(7), (10)-(12)."""

    mode: str
    m1: float
    m2: float
    k_C: float
    k_C_delta: float
    delta_M: float
    delta_C: float
    delta_g: float
    k_qd1: float
    k_qd2: float
    k_fd1: float
    k_fd2: float
    k_fs: float
    k_ud: float
    methods: dict = field(default_factory=dict)
    refinement: dict = field(default_factory=dict)  # name -> design.refine.RefinedBound (bound vs sampled)

    @property
    def finite(self) -> bool:
        """Every constant is a finite number (a certificate built on a non-finite one proves nothing)."""
        return all(math.isfinite(getattr(self, key)) for key in CONSTANTS)


def _cells_per_dim(dims: int, budget: int = 200_000, most: int = 512) -> int:
    return max(4, min(most, int(budget ** (1.0 / max(dims, 1)))))


def _enclose_over_q(fn_of_q, n: int, budget: int = 200_000):
    """Enclose an SX function of q over [-pi, pi]^n, gridding only the angles it depends on."""
    q = ca.SX.sym("q", n)
    out = ca.densify(ca.vec(fn_of_q(q)))
    depends = [bool(ca.depends_on(out, q[i])) for i in range(n)]
    per = _cells_per_dim(sum(depends), budget)
    counts = [per if d else 1 for d in depends]
    return enclose(ca.Function("f", [q], [out]), [-math.pi] * n, [math.pi] * n, counts)


def _upper_abs(lo, hi):
    return np.maximum(np.abs(lo), np.abs(hi))


def _kinks_as_abs(expr, t):
    """``expr`` (SX of the scalar ``t``) rebuilt with every fmin(a, b) as (a + b - |a - b|) / 2
    and fmax as (a + b + |a - b|) / 2: the same function, whose derivative CasADi forms with
    sign(a - b) (the interval [-1, 1] on a cell holding the kink) instead of the ratio
    (a <= b) / ((a <= b) + (b <= a)) (0 / 0 in interval arithmetic there, so a clamped
    quintic's velocity bound came out 8 times too large, or infinite)."""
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
    derivatives of the position with its kinks written with abs (``_kinks_as_abs``); for
    waypoints, in closed form (``_waypoint_bounds``)."""
    if isinstance(trajectory, Waypoints):
        return _waypoint_bounds(trajectory, horizon)
    return _enclosed_trajectory_bounds(trajectory, horizon, cells)


def _enclosed_trajectory_bounds(trajectory: Trajectory, horizon: float, cells: int) -> dict[str, float]:
    """trajectory_bounds of any trajectory, by interval and affine enclosures over time cells."""
    t = ca.SX.sym("t")
    q = _kinks_as_abs(ca.cse(ca.densify(ca.vertcat(trajectory.position(t)))), t)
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
    absmax = np.minimum(_upper_abs(lo, hi), _upper_abs(a_lo, a_hi))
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


def _faces(n: int, angles: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Boxes covering (q, y) with q in [-pi, pi]^angles and y on the unit sphere up to sign.

    y = x / |x| with x on the face x_i = 1 of the cube [-1, 1]^n; every unit vector or its
    negative lies on one of the n positive faces, and the quantities bounded here are even in y.
    """
    boxes = []
    for face in range(n):
        lo = np.r_[np.full(angles, -math.pi), np.full(n, -1.0)]
        hi = np.r_[np.full(angles, math.pi), np.full(n, 1.0)]
        lo[angles + face] = hi[angles + face] = 1.0
        boxes.append((lo, hi))
    return boxes


def _over_q(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.full(n, -math.pi), np.full(n, math.pi))]


def _coriolis_square(C_of):
    """(q, x) -> ||C(q, x) x||^2 / |x|^4 (a 1 x 1 matrix): its sup over the unit sphere of
    y = x/|x| is sup_{|y| = |z| = 1} ||C(q, y) z||^2, the square of the best constant of Property 2.

    Why one vector suffices: (y, z) -> C(q, y) z = sum_ij c_ijk y_i z_j is a symmetric bilinear
    map (c_ijk = c_jik), and for each unit w the symmetric form <w, C(q, y) z> attains its norm
    on the diagonal y = z (the spectral radius of a symmetric matrix), so the sup over (y, z)
    equals the sup over y of ||C(q, y) y||. A scalar is bounded to second order near its
    maximum, where a matrix with a double singular value is not.
    """
    def build(z):
        n = z.shape[0] // 2
        q, x = z[:n], z[n:]
        v = C_of(q, x) @ x
        r = ca.dot(x, x)
        return ca.dot(v, v) / (r * r)
    return build


def model_bounds(robot: RobotSpec, trajectory: Trajectory, scenario: Scenario, uncertainty: UncertaintySet,
                 mode: str = "paper", tolerance: float = 0.01, budget: float = 3.0) -> ModelBounds:
    """All model-side constants of Theorem 1 for a robot, reference and uncertainty set.

    ``tolerance`` (relative) and ``budget`` (seconds per bound) steer the adaptive refinement
    of the eigenvalue and norm bounds (``design.refine``); whatever they are, every number is
    guaranteed, and ``refinement`` says how close each came to its sampled value.
    """
    if mode not in MODES:
        raise ConfigError("certificate.bounds", f"one of {list(MODES)}", mode)
    return _model_bounds(robot, trajectory, _bounds_scenario(scenario), uncertainty, mode, float(tolerance), float(budget))


def _bounds_scenario(scenario: Scenario) -> Scenario:
    """Only the horizon, friction and disturbance enter the model bounds: one cache entry for
    scenarios that differ elsewhere (torque limits, payload, sampling)."""
    from dataclasses import replace

    return replace(scenario, torque_limits=None, torque_tolerance=0.0, saturate=False, tail_start=None,
                   sampling=None, noise=None, payload=scenario.payload_nominal, q0=None, v0=None,
                   horizon=scenario.steps * scenario.plant_dt, dt=scenario.plant_dt)


@dataclass(frozen=True)
class _BoundingModel:
    """Dynamics whose M(q, m) bounds the robot's from one side (or equals it), and the last joint
    that none of its terms depends on: M_robot(q, m) - M(q, m) lies in [-eps(m) I, eps(m) I]
    shifted by the side's positive semidefinite gap, eps(m) = eps_fixed + m eps_per_kg."""

    dynamics: object
    pinned: tuple[int, ...]  # joints set to 0: the model provably does not depend on them
    eps_fixed: float = 0.0
    eps_per_kg: float = 0.0
    note: str = ""

    def q(self, q):
        """q with the pinned joints set to 0."""
        return ca.vertcat(*[0.0 if i in self.pinned else q[i] for i in range(q.shape[0])])

    def eps(self, mass: float) -> float:
        return self.eps_fixed + mass * self.eps_per_kg


def _plain_model(robot) -> _BoundingModel:
    return _BoundingModel(build_dynamics(robot), ())


@lru_cache(maxsize=32)
def _bounding_model(robot, side: int) -> _BoundingModel:
    """The model used for a bound: ``side`` -1 for lower bounds of M, +1 for upper bounds, 0 for
    the payload's terms only (which see no body inertia). For a URDF arm whose last body spins
    about its own axis (centre of mass and payload on the axis, to 1e-9 m), that body's inertia
    is replaced by the nearest one below (side -1) or above (+1) it that is symmetric about the
    axis: M then does not depend on the last joint (the body looks the same at every angle), so
    the refinement has one dimension fewer, and M_low <= M <= M_high (M is linear in each body's
    inertia, the gap is J^T (I - I_low) J >= 0). A payload a round-off off the axis is moved
    onto it and the change of M (at most eps_per_kg per kg) is added to the bound."""
    from ..sim.urdf import UrdfArm

    if not isinstance(robot, UrdfArm):
        return _plain_model(robot)
    axisymmetric = _axisymmetric_last_body(robot, side)
    if axisymmetric is None:
        return _plain_model(robot)
    arm, eps_fixed, eps_per_kg = axisymmetric
    return _BoundingModel(build_dynamics(arm), (robot.n - 1,), eps_fixed, eps_per_kg,
                          f"joint {robot.n} dropped: the last body is taken symmetric about its axis "
                          f"({'from below' if side < 0 else 'from above' if side > 0 else 'payload only'}), "
                          f"perturbation bound {eps_fixed:.1e} + {eps_per_kg:.1e} per kg")


OFF_AXIS = 1e-9
"""m (or kg m for a first moment): a centre of mass or payload this close to the last joint's axis
is moved onto it, and the change bounded (the round-off of a URDF's rpy is about 1e-13)."""


def _axis_frame(axis) -> tuple[np.ndarray, np.ndarray]:
    """The unit axis u and an orthonormal basis Q (3 x 2) of the plane normal to it."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    Q = np.linalg.svd(np.eye(3) - np.outer(u, u))[0][:, :2]
    return u, Q


def _symmetric_inertia(I: np.ndarray, axis, side: int) -> np.ndarray:
    """The inertia beta u u^T + alpha Q Q^T just below (side -1) or above (+1) I: in the basis
    (u, Q), I = [[a, b^T], [b, C]], and with t = |b| the difference is [[t, +-b^T], [+-b, C - lambda I
    + t I]] >= 0. Side 0: I itself (only the payload's terms are wanted)."""
    if side == 0:
        return I
    u, Q = _axis_frame(axis)
    a, b, C = float(u @ I @ u), Q.T @ I @ u, Q.T @ I @ Q
    t = float(np.linalg.norm(b)) + 1e-12 * float(np.abs(I).max())  # and a margin for rounding
    lam = np.linalg.eigvalsh(C)
    alpha, beta = (lam[0] - t, a - t) if side < 0 else (lam[-1] + t, a + t)
    return beta * np.outer(u, u) + alpha * (Q @ Q.T)


def _reach(robot) -> float:
    """An upper bound on the distance from any joint origin to the last body's origin or payload."""
    chain = robot.chain
    total = sum(float(np.linalg.norm(b.translation)) for b in chain[1:])
    point = robot.payload.load.point if robot.payload is not None else (0.0, 0.0, 0.0)
    return total + float(np.linalg.norm(point))


def _axisymmetric_last_body(robot, side: int):
    """(arm, eps_fixed, eps_per_kg) for ``_bounding_model``, or None when the last body's centre
    of mass or the payload is off its axis (then M depends on the last joint)."""
    from dataclasses import replace as swap

    from ..sim.chain import PointLoad

    n, last = robot.n, robot.chain[-1]
    u, _ = _axis_frame(last.axis)
    h = np.asarray(last.first_moment, float)
    h_off = h - (h @ u) * u
    load = robot.payload.load if robot.payload is not None else None
    p = np.asarray(load.point, float) if load is not None else np.zeros(3)
    p_off = p - (p @ u) * u if load is not None and load.body == n - 1 else np.zeros(3)
    if load is not None and load.body != n - 1:
        return None
    if side == 0:
        h_off = np.zeros(3)  # the payload's terms see no body: only the payload must be on the axis
    if np.linalg.norm(h_off) > OFF_AXIS or np.linalg.norm(p_off) > OFF_AXIS:
        return None
    R = _reach(robot)
    # M is linear in the spatial inertias: moving h onto the axis changes M by J^T [[0, H], [H^T, 0]] J,
    # ||J||^2 <= n (1 + R^2); moving the payload by d changes m J_p^T J_p by at most m (2 n R d + n d^2)
    eps_fixed = float(np.linalg.norm(h_off)) * n * (1 + R * R) * (1 + 1e-9)
    d = float(np.linalg.norm(p_off))
    eps_per_kg = (2 * n * R * d + n * d * d) * (1 + 1e-9)
    I = _symmetric_inertia(np.asarray(last.inertia, float), last.axis, side)
    body = swap(last, first_moment=tuple(float(v) for v in h - h_off),
                inertia=tuple(tuple(float(v) for v in row) for row in 0.5 * (I + I.T)))
    arm = swap(robot, chain=robot.chain[:-1] + (body,))
    if load is not None:
        arm = swap(arm, payload=swap(robot.payload, load=PointLoad(load.body, tuple(float(v) for v in p - p_off))))
    return arm, eps_fixed, eps_per_kg


def _payload_matrix(dyn, q):
    """B(q) = dM/dm: the payload's own inertia matrix (M is affine in the payload's mass), built
    from the payload's terms alone, not as a difference of two inertia matrices."""
    m = ca.SX.sym("m")
    return ca.reshape(ca.jacobian(ca.vec(dyn.M(q, m)), m), q.shape[0], q.shape[0])


def _gravity_norm(robot) -> float:
    """|gravity| in m/s^2, for either robot type."""
    return float(np.linalg.norm(np.atleast_1d(np.asarray(robot.gravity, float))))


DIRECT_G_MAX_DIMS = 3
"""sup ||g_B|| is refined directly over at most this many angles; beyond, the point-mass bound
through B is as good and costs nothing (a 4-angle refinement of ||g_B||^2 did not converge in 20 s)."""
FACES_MAX_DIMS = 5
"""The most dimensions (angles the matrix depends on plus n - 1 on a face of the sphere) for which
k_C is refined as the operator norm itself; beyond, by the Gram bound (``_gram``) over q alone."""


def _gram(M_of, n: int):
    """q -> W W^T, the rows of W (n x n^2) the Christoffel matrices (Gamma_k)_ij = c_ijk of
    M_of(q) flattened. C(q, y) z = W (y kron z) and |y kron z| = |y| |z|, so
    sup_{|y| = |z| = 1} ||C(q, y) z||^2 <= lambda_max(W W^T): a bound on k_C^2 by an n x n
    eigenvalue over q alone, where the operator norm needs q and y (2n - 1 dimensions)."""
    from ..sim.dynamics import christoffel

    def build(q):
        c = christoffel(M_of(q), q)
        W = ca.vertcat(*[ca.horzcat(*[c[i][j][k] for i in range(n) for j in range(n)]) for k in range(n)])
        return W @ W.T
    return build


def _dependent_angles(M_of, n: int) -> int:
    q = ca.SX.sym("q", n)
    M = ca.vec(M_of(q))
    return sum(bool(ca.depends_on(M, q[i])) for i in range(n))


def _orbit_average(I: np.ndarray, axis) -> np.ndarray:
    """The average of R I R^T over the rotations R about the axis: symmetric about it."""
    u, Q = _axis_frame(axis)
    a = float(u @ I @ u)
    return a * np.outer(u, u) + 0.5 * (float(np.trace(I)) - a) * (Q @ Q.T)


def _split_last_body(robot):
    """(arm_sym, arm_delta) with M0 = M_sym + M_delta exactly (M is linear in each body's
    inertia): the last body's inertia averaged about its axis and its centre of mass moved onto
    it in arm_sym (whose M0 does not depend on the last joint), the difference alone in
    arm_delta (every other body massless); None for other robots, or a centre of mass off the
    axis by more than OFF_AXIS."""
    from dataclasses import replace as swap

    from ..sim.urdf import UrdfArm

    if not isinstance(robot, UrdfArm):
        return None
    last = robot.chain[-1]
    u, _ = _axis_frame(last.axis)
    h = np.asarray(last.first_moment, float)
    h_off = h - (h @ u) * u
    if np.linalg.norm(h_off) > OFF_AXIS:
        return None
    I = np.asarray(last.inertia, float)
    I_avg = _orbit_average(I, last.axis)
    as_tuple = lambda A: tuple(tuple(float(v) for v in row) for row in A)  # noqa: E731
    sym = swap(last, first_moment=tuple(float(v) for v in h - h_off), inertia=as_tuple(I_avg))
    delta = swap(last, mass=0.0, first_moment=tuple(float(v) for v in h_off), inertia=as_tuple(I - I_avg))
    zero = [swap(b, mass=0.0, first_moment=(0.0, 0.0, 0.0), inertia=((0.0,) * 3,) * 3) for b in robot.chain[:-1]]
    return (swap(robot, chain=robot.chain[:-1] + (sym,)),
            swap(robot, chain=tuple(zero) + (delta,), payload=None))


def _asymmetry_coriolis_bound(robot, delta_arm) -> float:
    """A bound on sup ||C(q, y) z|| for M_delta = J^T dI J, the last body's inertia minus its
    average about the axis (plus a first moment off the axis by at most OFF_AXIS). In the last
    body's frame its joint axes J_a are unit vectors, |d J_a / d q_i| = |u_i x J_a| <= 1, and dI is
    constant, so |dM_kj / dq_i| <= 2 ||dI|| and every Christoffel symbol |c_ijk| <= 3 ||dI||;
    then ||C(q, y) z|| <= ||W||_F <= 3 ||dI|| n^1.5. A first moment h adds
    J^T [[0, H], [H^T, 0]] J with linear velocities up to R: 3 (2 |h| (1 + R)^2) n^1.5 more."""
    n, last = robot.n, delta_arm.chain[-1]
    dI = float(np.linalg.norm(np.asarray(last.inertia, float), 2))
    h = float(np.linalg.norm(last.first_moment))
    R = _reach(robot)
    return 3.0 * (dI + 2 * h * (1 + R) ** 2) * n**1.5 * (1 + 1e-9)


def _payload_coriolis_eps(robot, model: _BoundingModel) -> float:
    """A bound on how much moving the payload onto the last axis (by d) changes
    sup ||C_B(q, y) z|| per kg: C_B(q, y) z = J^T P(y, z), P = sum p_ij y_i z_j (p_ij the
    second derivatives of the payload's position, at most R), so the change is at most
    n^1.5 d (2 R + 2 d)."""
    if model.eps_per_kg == 0 or robot.payload is None:
        return 0.0
    n, R = robot.n, _reach(robot)
    p = np.asarray(robot.payload.load.point, float)
    u, _ = _axis_frame(robot.chain[-1].axis)
    d = float(np.linalg.norm(p - (p @ u) * u))
    return n**1.5 * d * (2 * R + 2 * d) * (1 + 1e-9)


def _sampled_coriolis(dyn, n: int, mass: float | None, count: int = 8192, seed: int = 0) -> float:
    """The largest ||C(q, y) y|| over ``count`` seeded random q and unit y (C of M(q, mass), or of
    B = dM/dm when ``mass`` is None): the sampled value a k_C bound is compared with."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-math.pi, math.pi, (count, n))
    y = rng.normal(size=(count, n))
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    h = dyn.h.map(count)
    if mass is None:
        out = np.array(h(q.T, y.T, 1.0)) - np.array(h(q.T, y.T, 0.0))
    else:
        out = np.array(h(q.T, y.T, mass))
    return float(np.linalg.norm(out, axis=0).max())


def _record_operator_norms(robot, dyn, refinement: dict, k_C: float, k_C_delta: float, mass: float,
                           dev: float) -> None:
    """Record k_C and k_C_delta (sums of Gram bounds) against sampled operator norms, so their
    tightness is the honest one (the parts are only compared with sampled Gram values)."""
    from .refine import RefinedBound

    start = time.perf_counter()
    refinement["k_C"] = RefinedBound(k_C, _sampled_coriolis(dyn, robot.n, mass), 0, time.perf_counter() - start, False)
    if robot.payload:
        start = time.perf_counter()
        refinement["k_C_delta"] = RefinedBound(k_C_delta, dev * _sampled_coriolis(dyn, robot.n, None), 0,
                                               time.perf_counter() - start, False)


def _tight_coriolis_bounds(robot, dyn, lo_m: float, hi_m: float, dev: float, refined, refinement: dict,
                           how: str):
    """(k_C, k_C_delta, and how each was obtained) in tight mode.

    Few dimensions: sup over q and unit y of ||C(q, y) y|| itself (``_coriolis_square``) at
    each payload extreme. More: C is linear in M, M(q, m) = M_sym(q) + M_delta(q) + m B(q), so
    k_C(m) <= k(M_sym) + k(M_delta) + m k(B), each by the Gram bound (``_gram``) over q alone,
    M_sym and B without their last joint when the arm allows it (``_split_last_body``,
    ``_bounding_model``)."""
    n = robot.n
    if _dependent_angles(lambda q: dyn.M(q, 1.0), n) + n - 1 <= FACES_MAX_DIMS:
        faces = _faces(n, n)
        k_C = max(refined(f"k_C (payload {m:g})", _coriolis_square(lambda q, x, m=m: dyn.C(q, x, m)),
                          faces, "max", 2 * n, True) for m in dict.fromkeys((lo_m, hi_m)))
        k_C_delta = refined("k_C_delta", _coriolis_square(lambda q, x: dyn.C(q, x, 1.0) - dyn.C(q, x, 0.0)),
                            faces, "max", 2 * n, True, dev) if robot.payload else 0.0
        note = ("tight: sup over q and unit y of ||C(q, y)||_2 (the operator norm of the Christoffel form), "
                f"y on a cube-face cover of the sphere: {how}")
        return k_C, k_C_delta, note, note
    split = _split_last_body(robot)
    if split is None:
        k_arm = refined("k_C (no payload)", _gram(lambda q: dyn.M(q, 0.0), n), _over_q(n), "max", n, True)
        k_delta, parts = 0.0, "k(M(q, 0))"
    else:
        sym = build_dynamics(split[0])
        pin = lambda q: ca.vertcat(q[:n - 1], 0.0)  # noqa: E731 - M_sym does not depend on the last joint
        k_arm = refined("k_C (no payload, last body symmetric)", _gram(lambda q: sym.M(pin(q), 0.0), n),
                        _over_q(n), "max", n, True)
        k_delta = _asymmetry_coriolis_bound(robot, split[1])
        parts = (f"k(M_sym) + k(M_delta) (joint {n} dropped from M_sym: last body averaged about its axis; "
                 f"k(M_delta) = {k_delta:.3g} analytic, see _asymmetry_coriolis_bound)")
    if robot.payload:
        model = _bounding_model(robot, 0)
        k_B = refined("k_C per kg of payload", _gram(lambda q: _payload_matrix(model.dynamics, model.q(q)), n),
                      _over_q(n), "max", n, True) + _payload_coriolis_eps(robot, model)
    else:
        k_B = 0.0
    k_C = k_arm + k_delta + max(lo_m, hi_m) * k_B
    _record_operator_norms(robot, dyn, refinement, k_C, dev * k_B, max(lo_m, hi_m), dev)
    gram = "sup_q sqrt(lambda_max(W W^T)), W the Christoffel matrices flattened (>= ||C(q, y) z|| for unit y, z)"
    return (k_C, dev * k_B, f"tight (Gram bound): {parts} + m_max k(B), each {gram}: {how}",
            f"tight (Gram bound): max|m - m_n| k(B), B = dM/dm, {gram}: {how}")


@dataclass(frozen=True)
class _Part:
    """Some of the model bounds: values, how each was obtained, and their refinement records."""

    values: dict
    methods: dict
    refinement: dict

    def to_json(self) -> dict:
        return {"values": self.values, "methods": self.methods,
                "refinement": {k: [r.bound, r.sampled, r.cells, r.seconds, r.converged] for k, r in self.refinement.items()}}

    @classmethod
    def from_json(cls, data: dict) -> "_Part":
        from .refine import RefinedBound

        values = {str(k): float(v) for k, v in data["values"].items()}
        methods = {str(k): str(v) for k, v in data["methods"].items()}
        refinement = {str(k): RefinedBound(float(b), float(s), int(c), float(t), bool(ok))
                      for k, (b, s, c, t, ok) in data["refinement"].items()}
        return cls(values, methods, refinement)


def _refiner(tolerance: float, budget: float, refinement: dict):
    """``refined(name, build, boxes, which, dims, ...)``: a refined bound recorded in ``refinement``."""
    from .refine import SymmetricMatrixFunction, extreme_eigenvalue

    def refined(name: str, build, boxes, which: str, dims: int, squared: bool = False, factor: float = 1.0,
                shift: float = 0.0, time_budget: float | None = None) -> float:
        """The refined bound of ``factor * extreme`` (``factor * sqrt(extreme)`` when ``squared``),
        widened by ``shift`` (a perturbation bound, on the extreme itself), recorded with its
        sampled value under ``name``."""
        # a bound on a square (|g|^2, ||C||^2) within 2 t of its sampled value gives its root within ~t
        raw = extreme_eigenvalue(SymmetricMatrixFunction(build, dims), boxes, which,
                                 2 * tolerance if squared else tolerance, budget if time_budget is None else time_budget)
        sign = -1.0 if which == "min" else 1.0
        root = (lambda v: math.sqrt(max(v, 0.0))) if squared else (lambda v: v)
        result = replace(raw, bound=factor * root(raw.bound + sign * shift), sampled=factor * root(raw.sampled))
        refinement[name] = result
        return result.bound
    return refined


HOW = "branch and bound proving S - mu I definite on every cell (design.refine)"


@lru_cache(maxsize=32)
def _inertia_part(robot, uncertainty: UncertaintySet, tolerance: float, budget: float) -> _Part:
    """m1, m2, delta_M, delta_g: the same in both modes (stored on disk, see ``_stored``)."""
    return _stored("inertia", (robot, uncertainty, tolerance, budget),
                   lambda: _inertia_bounds(robot, uncertainty, tolerance, budget))


def _inertia_bounds(robot, uncertainty: UncertaintySet, tolerance: float, budget: float) -> _Part:
    n = robot.n
    dyn = build_dynamics(robot)
    lo_m, hi_m, dev = uncertainty.payload_min, uncertainty.payload_max, uncertainty.max_deviation
    methods, refinement = {}, {}
    refined = _refiner(tolerance, budget, refinement)
    low, high, payload = _bounding_model(robot, -1), _bounding_model(robot, 1), _bounding_model(robot, 0)
    # Property 3: the payload adds m * J^T J (positive semidefinite), so M(q, m) grows with m.
    m1 = refined("m1", lambda q: low.dynamics.M(low.q(q), lo_m), _over_q(n), "min", n, shift=low.eps(lo_m))
    m2 = refined("m2", lambda q: high.dynamics.M(high.q(q), hi_m), _over_q(n), "max", n, shift=high.eps(hi_m))
    methods["m1"] = f"lambda_min of M(q) at the lightest payload: {HOW}" + (f"; {low.note}" if low.note else "")
    methods["m2"] = f"lambda_max of M(q) at the heaviest payload: {HOW}" + (f"; {high.note}" if high.note else "")

    # (10), (12): M - M_n = (m - m_n) B(q), g - g_n = (m - m_n) g_B(q)
    delta_M = delta_g = 0.0
    if robot.payload:
        delta_M = refined("delta_M", lambda q: _payload_matrix(payload.dynamics, payload.q(q)), _over_q(n), "max",
                          n, factor=dev, shift=payload.eps_per_kg)
        # a point mass: B = J^T J and g_B = -J^T a, so |g_B| <= |a| sqrt(lambda_max(B)) (free, and
        # within a few % for a spatial arm); the direct refinement is tighter where it converges
        via_B = _gravity_norm(robot) * math.sqrt(max(delta_M / dev, 0.0)) * dev if dev > 0 else 0.0
        g_B = lambda q: dyn.g(q, 1.0) - dyn.g(q, 0.0)  # noqa: E731
        square = lambda q: ca.dot(g_B(q), g_B(q))  # noqa: E731
        direct = _dependent_angles(g_B, n) <= DIRECT_G_MAX_DIMS
        # beyond DIRECT_G_MAX_DIMS angles only the first cells are evaluated (for a sampled value)
        delta_g = refined("delta_g", square, _over_q(n), "max", n, True, dev, time_budget=None if direct else 0.0)
        if via_B < delta_g:
            refinement["delta_g"] = replace(refinement["delta_g"], bound=via_B)
            delta_g = via_B
    methods["delta_M"] = f"max|m - m_n| * sup_q lambda_max(B(q)), B = dM/dm: {HOW}" + (
        f"; {payload.note}" if payload.note else "")
    methods["delta_g"] = (f"max|m - m_n| * sup_q ||g_B(q)||: {HOW}, or |gravity| sqrt(sup lambda_max(B)) "
                          "(a point-mass payload: g_B = -J^T a, B = J^T J), whichever is smaller")
    return _Part({"m1": m1, "m2": m2, "delta_M": delta_M, "delta_g": delta_g}, methods, refinement)


@lru_cache(maxsize=32)
def _coriolis_part(robot, uncertainty: UncertaintySet, mode: str, tolerance: float, budget: float) -> _Part:
    """k_C and k_C_delta of one mode (stored on disk, see ``_stored``)."""
    return _stored(f"coriolis-{mode}", (robot, uncertainty, tolerance, budget),
                   lambda: _coriolis_bounds(robot, uncertainty, mode, tolerance, budget))


def _coriolis_bounds(robot, uncertainty: UncertaintySet, mode: str, tolerance: float, budget: float) -> _Part:
    n, dyn = robot.n, build_dynamics(robot)
    lo_m, hi_m, dev = uncertainty.payload_min, uncertainty.payload_max, uncertainty.max_deviation
    methods, refinement = {}, {}
    if mode == "paper":
        k_C, k_C_delta = _christoffel_paper_bounds(dyn, n, lo_m, hi_m, dev, bool(robot.payload))
        methods["k_C"] = methods["k_C_delta"] = "paper: eq. (3), n^2 max |c_ijk| (interval), payload extremes"
    else:
        k_C, k_C_delta, methods["k_C"], methods["k_C_delta"] = _tight_coriolis_bounds(
            robot, dyn, lo_m, hi_m, dev, _refiner(tolerance, budget, refinement), refinement, HOW)
    return _Part({"k_C": k_C, "k_C_delta": k_C_delta}, methods, refinement)


@lru_cache(maxsize=32)
def _model_bounds(robot: RobotSpec, trajectory: Trajectory, scenario: Scenario, uncertainty: UncertaintySet,
                  mode: str, tolerance: float, budget: float) -> ModelBounds:
    n = robot.n
    inertia = _inertia_part(robot, uncertainty, tolerance, budget)
    coriolis = _coriolis_part(robot, uncertainty, mode, tolerance, budget)
    methods = {**inertia.methods, **coriolis.methods}
    refinement = {**inertia.refinement, **coriolis.refinement}
    traj = trajectory_bounds(trajectory, scenario.steps * scenario.dt)
    if mode == "paper":
        k_qd1, k_qd2 = traj["velocity_componentwise"], traj["acceleration_componentwise"]
        methods["k_qd1"] = methods["k_qd2"] = "paper: componentwise sup over [0, T], norm of the vector of sups"
    else:
        k_qd1, k_qd2 = traj["velocity_norm"], traj["acceleration_norm"]
        methods["k_qd1"] = methods["k_qd2"] = "tight: sup over [0, T] of the norm (interval over time cells)"
    k_C, k_C_delta = coriolis.values["k_C"], coriolis.values["k_C_delta"]
    delta_C = k_C_delta * k_qd1
    methods["delta_C"] = f"{mode}: k_C_delta * k_qd1 (eq. 11 via Property 2)"

    f = plant_friction(robot, scenario)
    viscous = np.asarray(f.viscous) if f else np.zeros(n)
    coulomb = np.asarray(f.coulomb) if f else np.zeros(n)
    d = scenario.disturbance
    k_ud = float(np.linalg.norm(np.abs(d.bias) + np.abs(d.amplitude))) if d else 0.0
    methods.update(k_fd1="min F_d", k_fd2="max F_d", k_fs="||f_s amplitudes||", k_ud="||(|bias| + |amplitude|)_i||")
    v = inertia.values
    return ModelBounds(mode, v["m1"], v["m2"], k_C, k_C_delta, v["delta_M"], delta_C, v["delta_g"], k_qd1, k_qd2,
                       float(viscous.min()), float(viscous.max()), float(np.linalg.norm(coulomb)), k_ud, methods,
                       refinement)


# -- the bounds of a robot, kept on disk ------------------------------------------------------

STORE_FORMAT = 1
STORE_ENV = "GAINBENCH_BOUNDS_STORE"
"""Set to 0 to compute every bound afresh (the store is on by default)."""
STORE_MAX_BYTES = 1 << 20
_SOURCES = ("design/affine.py", "design/interval.py", "design/refine.py", "design/bounds.py", "sim/chain.py",
            "sim/dynamics.py", "sim/robot.py", "sim/urdf.py")


@lru_cache(maxsize=1)
def _code_digest() -> str:
    """The SHA-256 of the code the bounds come from: a stored bound is never reused by other code."""
    import hashlib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for name in _SOURCES:
        path = root / name
        digest.update(name.encode() + b"\0" + (path.read_bytes() if path.exists() else b"") + b"\0")
    return digest.hexdigest()


def _stored(kind: str, key: tuple, compute) -> _Part:
    """``compute()``, kept in the compile cache folder as JSON (numbers and text only) under the
    SHA-256 of its inputs and of the code: a 6-joint arm's bounds take a minute, and a campaign
    needs them in every worker and again for the final certificates and the report. One
    process computes while the others wait on a lock, then read. The files are checked as the
    compile cache checks its own (the user's own, not writable by others, no link): a file that
    fails is a fault of the machine (EnvironmentFault); a folder that cannot be written only
    means the bounds are computed again next time."""
    import contextlib
    import hashlib
    import json
    import os
    import tempfile

    from ..sim.compile import _locked, _read, cache_dir, checked_cache_dir
    from ..sim.errors import EnvironmentFault

    if os.environ.get(STORE_ENV, "1") == "0":
        return compute()
    text = repr((kind, STORE_FORMAT, _code_digest(), key))
    name = f"bounds-{hashlib.sha256(text.encode()).hexdigest()[:40]}"
    try:
        folder = checked_cache_dir(cache_dir())
    except EnvironmentFault:
        return compute()  # no usable folder: nothing to reuse, nothing unsafe read
    path = folder / f"{name}.json"
    with _locked(folder / f"{name}.lock", exclusive=True):
        raw = _read(path, STORE_MAX_BYTES + 1)
        if raw is not None and len(raw) <= STORE_MAX_BYTES:
            try:
                data = json.loads(raw)
                if data.get("key") == text:
                    return _Part.from_json(data["part"])
            except (ValueError, KeyError, TypeError, AttributeError):
                pass  # a damaged file: computed again and replaced
        part = compute()
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=folder)
            with os.fdopen(fd, "w") as f:
                json.dump({"key": text, "part": part.to_json()}, f)
            os.chmod(tmp, 0o444)
            os.replace(tmp, path)
            tmp = None
        except OSError:
            pass  # a read-only or full folder: the bounds are right, only not kept
        finally:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
        return part


def clear_caches() -> None:
    """Forget the bounds computed in this process (the disk store stays: set
    GAINBENCH_BOUNDS_STORE=0 to bypass it, e.g. to time the computation)."""
    for cached in (_model_bounds, _inertia_part, _coriolis_part, _bounding_model):
        cached.cache_clear()


def _christoffel_paper_bounds(dyn, n: int, lo_m: float, hi_m: float, dev: float, payload: bool) -> tuple[float, float]:
    """Eq. (3): k >= n^2 max |c_ijk| over q (interval enclosure), for C at the payload extremes and for C - C_n."""
    def paper(payload_fn) -> float:
        lo, hi = _enclose_over_q(payload_fn, n, budget=40_000)
        return n**2 * float(_upper_abs(lo, hi).max())

    k_C = max(paper(lambda q, m=m: dyn.christoffel(q, m)) for m in dict.fromkeys((lo_m, hi_m)))
    k_C_delta = dev * paper(lambda q: dyn.christoffel(q, 1.0) - dyn.christoffel(q, 0.0)) if payload else 0.0
    return k_C, k_C_delta


@dataclass(frozen=True)
class GainBounds:
    """Bounds (16)-(18) and Properties 4-5 for one family and parameter vector."""

    scope: str  # "global" or "regional"
    kp_min: tuple[float, ...]  # k_pii^m
    kp_max: tuple[float, ...]  # k_pii^M
    kd_max: tuple[float, ...]  # largest k_dii (what an actuator's damping cap limits)
    Kp_m: np.ndarray
    Kp_M: np.ndarray
    couplings: np.ndarray  # constant off-diagonal part of K_p
    k_p1: float
    k_p2: float
    k_d1: float
    k_d2: float
    structure_ok: bool  # off-diagonal K_p constant and symmetric, K_d symmetric
    structure_note: str
    scope_note: str

    @property
    def has_couplings(self) -> bool:
        return bool(np.any(self.couplings != 0.0))


@lru_cache(maxsize=64)
def _gain_enclosure_function(family: GainFamily) -> tuple[ca.Function, tuple[bool, ...]]:
    """SX function [e; ed; theta] -> [vec K_p; vec K_d; vec(K_d - K_d^T)], and which of e, ed it uses."""
    from .families import CASADI_OPS

    n = family.n_joints
    e, ed, th = ca.SX.sym("e", n), ca.SX.sym("ed", n), ca.SX.sym("theta", family.n_params)
    Kp, Kd = family.gains(e, ed, family.split(th), CASADI_OPS)
    Kp, Kd = ca.densify(ca.SX(Kp)), ca.densify(ca.SX(Kd))
    x = ca.vertcat(e, ed, th)
    out = ca.vertcat(ca.vec(Kp), ca.vec(Kd), ca.vec(Kd - Kd.T))
    depends = tuple(bool(ca.depends_on(out, x[i])) for i in range(2 * n))
    return ca.Function("gains", [x], [out]), depends


@lru_cache(maxsize=64)
def _gain_groups(family: GainFamily) -> tuple[tuple[tuple[int, ...], ca.Function, np.ndarray], ...]:
    """The outputs of ``_gain_enclosure_function`` grouped by the errors they depend on, each
    group with a function of its outputs alone: (dimensions of (e, ed), function, output
    indices). A diagonal family's k_pii depends on e_i only and k_dii on (e_i, ed_i), so each is
    gridded over one or two dimensions instead of all 2n (4^12 cells for a 6-joint arm)."""
    fn, _ = _gain_enclosure_function(family)
    n = family.n_joints
    x = ca.SX.sym("x", fn.size1_in(0))
    out = fn(x)
    pattern = ca.jacobian(out, x[:2 * n]).sparsity()
    rows, cols = pattern.get_triplet()
    uses: dict[int, set[int]] = {}
    for r, c in zip(rows, cols):
        uses.setdefault(r, set()).add(c)
    groups: dict[tuple[int, ...], list[int]] = {}
    for index in range(out.shape[0]):
        groups.setdefault(tuple(sorted(uses.get(index, ()))), []).append(index)
    return tuple((dims, ca.Function("g", [x], [out[idx]]), np.array(idx)) for dims, idx in groups.items())


@lru_cache(maxsize=64)
def kp_separable(family: GainFamily) -> bool:
    """Whether every k_pii is a function of q~_i alone, as (14)-(15) have it: then K_p(q~) q~ is
    a gradient (the potential of Theorem 1's V and of the SDP's exists). A k_p11 that depends on
    q~_2 or on a velocity error is not structure (15), whatever its bounds."""
    n = family.n_joints
    for dims, _, index in _gain_groups(family):
        for out in index:
            if out < n * n and out % (n + 1) == 0 and not set(dims) <= {out // (n + 1)}:
                return False
    return True


def gain_bounds_population(family: GainFamily, thetas, region: Region, budget: int = 256) -> list[GainBounds]:
    """Gain bounds of many parameter vectors in vectorised interval evaluations.

    ``budget`` is the number of cells of each group's grid per candidate (``_gain_groups``):
    every bound is guaranteed whatever the budget; more cells only make it tighter. The
    enclosures of a group's cells are joined into one hull per output, which Gershgorin's bound
    for k_d1 (``_reduce``) then combines: valid, as every output's hull holds on the whole region.
    """
    n = family.n_joints
    if len(region.error) != n or len(region.velocity_error) != n:
        raise ConfigError("certificate.error_bound", f"{n} half-widths (one per joint)", list(region.error))
    thetas = np.atleast_2d(np.asarray(thetas, float))
    P = thetas.shape[0]
    box = np.concatenate([region.error, region.velocity_error])
    size = _gain_enclosure_function(family)[0].numel_out(0)
    hull_lo, hull_hi = np.full((P, size), np.inf), np.full((P, size), -np.inf)
    for dims, fn, index in _gain_groups(family):
        per = _cells_per_dim(len(dims), budget, most=256) if dims else 1
        counts = [per if d in dims else 1 for d in range(2 * n)]
        cell_lo, cell_hi = cells(-box, box, counts)
        count = cell_lo.shape[0]
        lo = np.hstack([np.tile(cell_lo, (P, 1)), np.repeat(thetas, count, axis=0)])
        hi = np.hstack([np.tile(cell_hi, (P, 1)), np.repeat(thetas, count, axis=0)])
        out_lo, out_hi = evaluate(fn, lo, hi)
        hull_lo[:, index] = out_lo.reshape(P, count, -1).min(axis=1)
        hull_hi[:, index] = out_hi.reshape(P, count, -1).max(axis=1)
    return _reduce(family, thetas, hull_lo[:, None, :], hull_hi[:, None, :])


def gain_bounds(family: GainFamily, theta, region: Region, budget: int = 120_000) -> GainBounds:
    """k_pii^m, k_pii^M, K_p^m, K_p^M, k_p1, k_p2, k_d1, k_d2 over the region (or globally)."""
    return gain_bounds_population(family, [theta], region, budget)[0]


def _eigenvalue(K: np.ndarray, which: int) -> float:
    """The smallest (``which`` = 0) or largest (-1) eigenvalue of a symmetric K; NaN when K has a
    non-finite entry (numpy returns garbage, even 0, for a matrix holding NaN)."""
    if not np.all(np.isfinite(K)):
        return math.nan
    return float(np.linalg.eigvalsh(K)[which]) if K.shape[0] > 1 else float(K[0, 0])


def _reduce(family: GainFamily, thetas: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[GainBounds]:
    """Reduce per-cell enclosures (candidates x cells x outputs) to each candidate's GainBounds."""
    n = family.n_joints
    nn, P = n * n, thetas.shape[0]
    kp_lo, kp_hi = lo[:, :, :nn].reshape(P, -1, n, n), hi[:, :, :nn].reshape(P, -1, n, n)
    kd_lo, kd_hi = lo[:, :, nn:2 * nn].reshape(P, -1, n, n), hi[:, :, nn:2 * nn].reshape(P, -1, n, n)
    asym = _upper_abs(lo[:, :, 2 * nn:], hi[:, :, 2 * nn:]).reshape(P, -1).max(axis=1, initial=0.0)
    off = ~np.eye(n, dtype=bool)
    kp_top, kp_bottom = kp_hi.max(axis=1), kp_lo.min(axis=1)  # P x n x n
    with np.errstate(invalid="ignore", over="ignore"):  # infinite gains stay non-finite, checked later
        couplings = np.where(off, 0.5 * (kp_top + kp_bottom), 0.0)
        spread = np.where(off, kp_top - kp_bottom, 0.0)
    kp_constant = np.all(spread <= 1e-9 * (1 + np.abs(couplings)), axis=(1, 2))
    kp_symmetric = np.all(np.abs(couplings - np.swapaxes(couplings, 1, 2)) <= 1e-12, axis=(1, 2))
    diag = np.arange(n)
    kp_min = kp_lo[:, :, diag, diag].min(axis=1)  # P x n
    kp_max = kp_hi[:, :, diag, diag].max(axis=1)
    kd_max = kd_hi[:, :, diag, diag].max(axis=1)
    kd_absmax = np.where(off, np.maximum(np.abs(kd_lo), np.abs(kd_hi)), 0.0)
    kd_offdiag = kd_absmax.sum(axis=3)  # P x cells x n
    k_d1 = (kd_lo[:, :, diag, diag] - kd_offdiag).min(axis=(1, 2))
    k_d2 = (kd_hi[:, :, diag, diag] + kd_offdiag).max(axis=(1, 2))
    kd_coupled = kd_absmax.reshape(P, -1).max(axis=1) > 1e-9
    separable = kp_separable(family)
    out = []
    for i in range(P):
        notes = [] if separable else ["a k_pii depends on another error than q~_i: not structure (15)"]
        if not kp_constant[i]:
            notes.append("off-diagonal entries of K_p vary with the error: not structure (15)")
        if not kp_symmetric[i]:
            notes.append("K_p is not symmetric")
        if asym[i] > 1e-9:
            notes.append("K_d is not symmetric")
        p_min, p_max, d_max, d1, d2 = kp_min[i], kp_max[i], kd_max[i], float(k_d1[i]), float(k_d2[i])
        scope, scope_note = "regional", "bounds (16) and k_d1 hold on the operating region only"
        if family.global_bounds is not None:
            g = [np.asarray(v, float) for v in family.global_bounds(family.split(thetas[i]))]
            if np.all(g[0] > 0) and np.all(g[2] > 0) and not kd_coupled[i]:
                scope = "global"
                scope_note = "bounds (16) and Property 5 hold for all errors (family's analytic bounds)"
                p_min, p_max, d_max = g[0], g[1], g[3]
                d1, d2 = float(g[2].min()), float(g[3].max())
            else:
                scope_note = "the family's global bounds are not positive for these parameters: regional only"
        Kp_m = couplings[i] + np.diag(p_min)
        Kp_M = couplings[i] + np.diag(p_max)
        out.append(GainBounds(
            scope=scope, kp_min=tuple(p_min.tolist()), kp_max=tuple(p_max.tolist()), kd_max=tuple(d_max.tolist()),
            Kp_m=Kp_m, Kp_M=Kp_M, couplings=couplings[i],
            k_p1=_eigenvalue(Kp_m, 0), k_p2=_eigenvalue(Kp_M, -1),
            k_d1=d1, k_d2=d2,
            structure_ok=bool(separable and kp_constant[i] and kp_symmetric[i] and asym[i] <= 1e-9),
            structure_note="; ".join(notes) or "structure (15) holds", scope_note=scope_note,
        ))
    return out

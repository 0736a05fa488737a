"""An SDP ultimate bound beside Theorem 1's: invariant and ultimate sets of the tracking error.

The error x = (q~, q~') of model (1) under the feedforward (9) and a gain family (14)-(18)
obeys the differential inclusion

    M(q) q~'' + C(q, q') q~' + K_p(q~) q~ + (K_d + F_d) q~' = w0 + w1,

with w0 the payload mismatch (M - M_n) q_d'' + (C - C_n)(q, q_d') q_d' + (g - g_n) plus friction
and disturbance, bounded joint by joint, and w1 = -(C - C_n)(q, q_d') q~' a sector term. For

    V = kappa (1/2 q~'^T M q~' + U(q~)) + eps q~^T M q~' + 1/2 q~^T S q~,

U the gains' potential, the LMIs of ``_sdp`` (S-procedure over the norm-bounded Coriolis and
payload terms, the vertices of the damping's box, a matrix sandwich M_lo <= M(q) <= M_hi)
prove V' <= -lambda V + sum_i mu_i on a box of errors; kappa, eps, S and the multipliers are
cvxpy variables, lambda is searched by a line search. A first stage proves a sublevel set of V
inside the box invariant (containing the initial error when it can); later stages re-bound
everything on the box the previous stage's ultimate set lies in, where the nonlinear gains are
stiffer and the payload mismatch smaller, until the bound stops shrinking.

Every number that enters is guaranteed (``design.model_bounds``, ``design.enclosures``, ``design.refine``, interval
arithmetic), and every SDP solution is checked afterwards in floating point before it counts:
an LMI the solver claims but the check refutes is treated as infeasible. The derivation, its
assumptions and why each LMI implies the claim are in docs/ultimate_bound.md.
"""
from __future__ import annotations

import collections
import dataclasses
import hashlib
import itertools
import json
import math
import pickle
import threading
import time
from importlib import metadata
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import casadi as ca
import cvxpy as cp
import numpy as np

from ..sim.dynamics import build_dynamics
from ..sim.scenario import initial_error, plant_friction, starting_state

from .bound_types import GainBounds, ModelBounds, Region
from .bounds_store import stored_record
from .enclosures import (GainMatrices, diagonal_damping, gain_hulls, kd_coupling_row_sums, kp_structure,
                         potentials_population)
from .interval import cells as grid_cells, evaluate
from .model_bounds import payload_matrix
from .refine import SymmetricMatrixFunction, extreme_eigenvalue
from .sdp_direct import DirectProblem, assign
from .trajectory_bounds import MAX_SPAN, kinks_as_abs, sinusoid_envelope, time_scope

METHOD = ("SDP: V = kappa (1/2 q~'^T M q~' + U(q~)) + eps q~^T M q~' + 1/2 q~^T S q~, invariant and ultimate "
          "sublevel sets (S-procedure, vertices of the damping box), re-bounded on nested boxes")
SETTLE_MARGIN = 0.05
"""The settled set is {V <= (1 + SETTLE_MARGIN) rho}: it is reached in finite time (``settling_time``),
the ultimate set {V <= rho} only as t -> infinity (as Lemma 2's ball B(r))."""
MAX_STAGES = 8
SHRINK_STOP = 0.03  # stop re-bounding when no position bound shrinks by more than this fraction
REFINE_TOLERANCE = 0.01
REFINE_CELLS = 60_000  # cells per refined bound (guaranteed whatever the budget, only looser); a count,
# not seconds, so a bound is the same on a loaded machine (the paper's arms converge within 18 000)
MAX_REFINED_DIMS = 4  # guaranteed refinement over at most this many dimensions, else the model bounds
MAX_DAMPING_VERTEX_JOINTS = 4  # 2^4 vertex LMIs at most; wider damping boxes are partly norm-bounded
LMI_MARGIN = 1e-8  # the LMIs are solved as <= -LMI_MARGIN I, then checked as <= 0
VELOCITY_WEIGHT = 0.1  # weight of the velocity bounds in the ultimate stages' objective
_LAMBDA_GRID = np.arange(-2.0, 2.51, 0.5)  # log10 lambda; every other point beyond 3 joints


class SolveBudget:
    """The SDP solves a certificate may still spend (a count, never seconds, so the result is the
    same on every machine): past them no new lambda, box or stage is tried, and what was proved
    so far is the result (each stage is proved on its own)."""

    def __init__(self, solves: int):
        self.limit, self.spent, self.refused = int(solves), 0, False

    def take(self) -> bool:
        """Spend one solve; False (and nothing spent) when none is left.

        Returns
        -------
        bool
            Whether a solve may be made.
        """
        if self.spent >= self.limit:
            self.refused = True  # a solve was wanted and not made: a larger budget may prove more
            return False
        self.spent += 1
        return True

    @property
    def exhausted(self) -> bool:
        """Whether every solve is spent."""
        return self.spent >= self.limit

    def left(self) -> bool:
        """Whether a solve is left for new work (a new box or stage); when none is, the work was
        wanted and not done, which ``refused`` records.

        Returns
        -------
        bool
            Whether a solve is left.
        """
        if self.exhausted:
            self.refused = True
        return not self.exhausted


# -- boxes and what is guaranteed on them ---------------------------------------------------

@dataclass(frozen=True)
class Box:
    """|q~_i| <= error_i, |q~'_i| <= velocity_i (inf: unbounded)."""

    error: tuple[float, ...]
    velocity: tuple[float, ...]

    @property
    def finite(self) -> bool:
        return all(math.isfinite(v) for v in self.error + self.velocity)

    @property
    def widths(self) -> np.ndarray:
        return np.array(self.error + self.velocity, float)

    def meet(self, other: "Box") -> "Box":
        """The intersection (both hold)."""
        return Box(tuple(np.minimum(self.error, other.error).tolist()),
                   tuple(np.minimum(self.velocity, other.velocity).tolist()))


@dataclass(frozen=True)
class StageBounds:
    """What one stage's LMIs use, every number guaranteed on ``box`` (``methods`` says how).

    M_lo <= M(q, m) <= M_hi (Loewner) for every q the box allows and every payload; K_p^m,
    K_p^M as (17)-(18); damping K_d + F_d = D + O, D diagonal between diag(kd_lo) and
    diag(kd_hi), ||O|| <= kd_radius (0 when K_d is structurally diagonal); ||C(q, y) z|| <= k_C |y| |z|;
    ||C(q, q_d') z|| <= coriolis_ref |z|; ||(C - C_n)(q, q_d') z|| <= payload_coriolis |z|;
    |w0_i| <= omega_i; ||q~|| <= e_norm on the set the stage holds on.
    """

    box: Box
    e_norm: float
    M_lo: np.ndarray
    M_hi: np.ndarray
    Kp_m: np.ndarray
    Kp_M: np.ndarray
    kd_lo: np.ndarray
    kd_hi: np.ndarray
    kd_radius: float
    k_C: float
    coriolis_ref: float
    payload_coriolis: float
    omega: np.ndarray
    methods: dict = field(default_factory=dict)

    def _enumerated(self) -> list[int]:
        """The joints whose damping interval is enumerated by vertices: the widest
        MAX_DAMPING_VERTEX_JOINTS with a positive width (the others go into damping_radius)."""
        widths = 0.5 * self.kd_hi - 0.5 * self.kd_lo
        order = [int(i) for i in np.argsort(-widths) if widths[i] > 0]
        return sorted(order[:MAX_DAMPING_VERTEX_JOINTS])

    @property
    def damping_vertices(self) -> list[np.ndarray]:
        """The vertices of the damping's box over the enumerated joints, the others at their
        midpoints: -kappa q~'^T K q~' - eps q~^T K q~' is affine in K, so a bound at every vertex
        bounds it on the whole box."""
        mid = 0.5 * self.kd_lo + 0.5 * self.kd_hi  # no overflow for huge finite gains
        enumerated = self._enumerated()
        out = []
        for corner in itertools.product(*[(self.kd_lo[i], self.kd_hi[i]) for i in enumerated]):
            k = mid.copy()
            k[enumerated] = corner
            out.append(np.diag(k))
        return out

    @property
    def damping_radius(self) -> float:
        """||Delta|| bound of the damping's norm-bounded part: K_d's coupling, and the half-widths
        of the joints not enumerated (a diagonal of entries in [-r_i, r_i] has norm max r_i)."""
        rest = [i for i in range(len(self.kd_lo)) if i not in self._enumerated()]
        half = max((0.5 * self.kd_hi[i] - 0.5 * self.kd_lo[i] for i in rest), default=0.0)
        return self.kd_radius + half

    @property
    def finite_gains(self) -> bool:
        return bool(np.all(np.isfinite(self.Kp_m)) and np.all(np.isfinite(self.omega)))

    @property
    def finite(self) -> bool:
        arrays = (self.M_lo, self.M_hi, self.Kp_m, self.Kp_M, self.kd_lo, self.kd_hi, self.omega)
        scalars = (self.e_norm, self.kd_radius, self.k_C, self.coriolis_ref, self.payload_coriolis)
        return all(np.all(np.isfinite(a)) for a in arrays) and all(math.isfinite(s) for s in scalars)


@dataclass(frozen=True)
class _Context:
    """The design data every stage's bounds are computed from."""

    robot: object
    trajectory: object
    horizon: float
    family: object
    theta: np.ndarray
    payloads: tuple[float, float]  # the uncertainty interval
    nominal: float
    model: ModelBounds
    gains: GainBounds
    region: Region
    viscous: np.ndarray
    coulomb: np.ndarray
    disturbance: np.ndarray  # |bias_i| + |amplitude_i|
    e0: np.ndarray
    ed0: np.ndarray
    q0: np.ndarray
    potential0: float  # a guaranteed upper bound of U(e0)

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def deviation(self) -> float:
        return max(abs(self.payloads[1] - self.nominal), abs(self.payloads[0] - self.nominal))

    @property
    def is_global(self) -> bool:
        return self.gains.scope == "global"


@lru_cache(maxsize=16)
def _reference(trajectory) -> ca.Function:
    """t -> (q_d, q_d', q_d'') with the position's kinks written with abs (as trajectory_bounds)."""
    t = ca.SX.sym("t")
    q = kinks_as_abs(ca.cse(ca.densify(ca.vertcat(trajectory.position(t)))), t)
    v = ca.jacobian(q, t)
    return ca.Function("reference", [t], [q, v, ca.jacobian(v, t)])


def _reference_hull(trajectory, horizon: float, count: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Guaranteed (lo, hi) of q_d(t) and of |q_d'(t)| over the times of ``time_scope`` (all t >= 0
    for a reference bounded for all time, else [0, horizon]), per joint: interval arithmetic on
    ``count`` time cells per horizon over [0, span], or every phase of sinusoids at once
    (``sinusoid_envelope``) when no span covers them."""
    span = time_scope(trajectory, horizon).span
    if not math.isfinite(span):
        envelope = sinusoid_envelope(trajectory)
        return np.vstack([envelope["lower"], envelope["upper"]]), envelope["velocity"]
    fn = _reference(trajectory)
    t = ca.SX.sym("t")
    q, v, _ = fn(t)
    cells_ = min(int(math.ceil(count * span / horizon)), int(MAX_SPAN * count)) if horizon > 0 else count
    lo, hi = evaluate(ca.Function("qv", [t], [ca.vertcat(q, v)]), *grid_cells([0.0], [span], cells_))
    n = trajectory.n
    speed = np.maximum(np.abs(lo[:, n:]), np.abs(hi[:, n:])).max(axis=0)
    return np.vstack([lo[:, :n].min(axis=0), hi[:, :n].max(axis=0)]), speed


def _q_box(ctx: _Context, box: Box) -> tuple[np.ndarray, np.ndarray]:
    """Where q = q_d(t) - q~ can be on the box (a full turn where it is wider than one)."""
    hull, _ = _reference_hull(ctx.trajectory, ctx.horizon)
    E = np.asarray(box.error, float)
    lo, hi = hull[0] - E, hull[1] + E
    wide = ~np.isfinite(lo) | ~np.isfinite(hi) | (hi - lo >= 2 * math.pi)
    return np.where(wide, -math.pi, lo), np.where(wide, math.pi, hi)


def _time_error_box(ctx: _Context, box: Box) -> tuple[list[tuple[np.ndarray, np.ndarray]], bool]:
    """The boxes of x = (t, q~) (finite error box) or x = (t, q) (else) a bound is refined over."""
    n = ctx.n
    E = np.asarray(box.error, float)
    span = time_scope(ctx.trajectory, ctx.horizon).span  # the times the certificate covers
    if np.all(np.isfinite(E)):
        return [(np.r_[0.0, -E], np.r_[span, E])], True
    return [(np.r_[0.0, np.full(n, -math.pi)], np.r_[span, np.full(n, math.pi)])], False


def _configuration(trajectory, x, relative: bool):
    """(q, q_d', q_d'') at x = (t, q~) (relative) or x = (t, q)."""
    q_d, v_d, a_d = _reference(trajectory)(x[0])
    q = q_d - x[1:] if relative else x[1:]
    return q, v_d, a_d


@lru_cache(maxsize=64)
def _mismatch_function(robot, trajectory, joint: int, relative: bool) -> SymmetricMatrixFunction:
    """x -> h_i(x)^2 (1 x 1), h = B(q) q_d'' + C_B(q, q_d') q_d' + g_B(q) per kilogram of payload."""
    dyn = build_dynamics(robot)

    def build(x):
        q, v_d, a_d = _configuration(trajectory, x, relative)
        h = payload_matrix(dyn, q) @ a_d + dyn.h(q, v_d, 1.0) - dyn.h(q, v_d, 0.0) + dyn.g(q, 1.0) - dyn.g(q, 0.0)
        return ca.reshape(h[joint] * h[joint], 1, 1)
    return SymmetricMatrixFunction(build, 1 + robot.n)


@lru_cache(maxsize=64)
def _coriolis_function(robot, trajectory, mass: float | None, relative: bool) -> SymmetricMatrixFunction:
    """x -> C^T C with C = C(q, q_d', mass) (or C_B = C(., 1) - C(., 0) when ``mass`` is None)."""
    dyn = build_dynamics(robot)

    def build(x):
        q, v_d, _ = _configuration(trajectory, x, relative)
        C = dyn.C(q, v_d, 1.0) - dyn.C(q, v_d, 0.0) if mass is None else dyn.C(q, v_d, mass)
        return C.T @ C
    return SymmetricMatrixFunction(build, 1 + robot.n)


def _refined(fn: SymmetricMatrixFunction, boxes, which: str, ctx: _Context) -> float:
    """A guaranteed extreme eigenvalue of fn over ``boxes``: budgeted in cells (REFINE_CELLS, the
    same on every machine)."""
    return extreme_eigenvalue(fn, boxes, which, REFINE_TOLERANCE, REFINE_CELLS, search=False).bound


def _refined_root(fn: SymmetricMatrixFunction, boxes, ctx: _Context) -> float:
    """A guaranteed sup over ``boxes`` of the root of fn's largest eigenvalue."""
    return math.sqrt(max(_refined(fn, boxes, "max", ctx), 0.0))


def _refinable(ctx: _Context) -> bool:
    """Whether a refinement over (t, q~) or (t, q) is affordable (1 + n dimensions) and its times
    an interval (not sinusoids bounded over every phase at once)."""
    return 1 + ctx.n <= MAX_REFINED_DIMS and math.isfinite(time_scope(ctx.trajectory, ctx.horizon).span)


def _mismatch_bounds(ctx: _Context, box: Box) -> tuple[np.ndarray, str]:
    """|w0_i| <= omega_i on the box: the payload mismatch max|m - m_n| sup |h_i| with
    h = B(q) q_d'' + C_B(q, q_d') q_d' + g_B(q) (the terms of one kilogram of payload), plus
    viscous friction on q_d', Coulomb friction and the disturbance."""
    n = ctx.n
    _, speed = _reference_hull(ctx.trajectory, ctx.horizon)
    rest = ctx.viscous * speed + ctx.coulomb + ctx.disturbance
    if ctx.deviation == 0 or not ctx.robot.payload:
        return rest, "no payload mismatch: friction and disturbance only"
    boxes, relative = _time_error_box(ctx, box)
    if not _refinable(ctx):
        b = ctx.model
        bound = b.delta_M * b.k_qd2 + b.k_C_delta * b.k_qd1**2 + b.delta_g  # Theorem 1's eta1 terms
        return np.full(n, bound) + rest, "model bounds: delta_M k_qd2 + k_C_delta k_qd1^2 + delta_g on every joint"
    out = np.array([ctx.deviation * _refined_root(_mismatch_function(ctx.robot, ctx.trajectory, i, relative), boxes, ctx)
                    for i in range(n)])
    return out + rest, "max|m - m_n| sup |h_i| over (t, q~) on the box, refined (design.refine)"


def _coriolis_bounds(ctx: _Context, box: Box) -> tuple[float, float, str]:
    """(sup ||C(q, q_d')||, sup ||(C - C_n)(q, q_d')||) over the box: refined where affordable,
    never above the model bounds k_C k_qd1 and delta_C."""
    b, n = ctx.model, ctx.n
    ref, payload = b.k_C * b.k_qd1, b.delta_C
    boxes, relative = _time_error_box(ctx, box)
    if not _refinable(ctx):
        return ref, payload, "model bounds: k_C k_qd1 and delta_C"
    def operator(mass):
        return _coriolis_function(ctx.robot, ctx.trajectory, mass, relative)
    # ||C|| is convex in the payload (C is affine in it): its sup is at an end of the interval
    refined_ref = max(_refined_root(operator(m), boxes, ctx) for m in sorted(set(ctx.payloads)))
    refined_payload = ctx.deviation * _refined_root(operator(None), boxes, ctx) if ctx.robot.payload else 0.0
    return (min(ref, refined_ref), min(payload, refined_payload),
            "sup of the operator norms over (t, q~) on the box, refined, at most k_C k_qd1 and delta_C")


def _inertia_sandwich(ctx: _Context, box: Box) -> tuple[np.ndarray, np.ndarray, str]:
    """M_lo <= M(q, m) <= M_hi for q on the box and m in the interval: alpha M_c and beta M_c with
    alpha, beta the guaranteed extreme eigenvalues of L^-1 M(q, m) L^-T (M_c = L L^T the mean of M
    over a few configurations of the box, a choice of shape only), at the payload's two ends
    (the extreme eigenvalues of a matrix affine in m are concave/convex in m)."""
    n, b = ctx.n, ctx.model
    scalar = b.m1 * np.eye(n), b.m2 * np.eye(n), "model bounds: m1 I <= M <= m2 I"
    dyn = build_dynamics(ctx.robot)
    q = ca.SX.sym("q", n)
    depends = [i for i in range(n) if ca.depends_on(ca.vec(dyn.M(q, 1.0)), q[i])]
    if len(depends) > MAX_REFINED_DIMS - 1:
        return scalar
    lo, hi = _q_box(ctx, box)
    grid = [np.linspace(lo[i], hi[i], 3) if i in depends else [0.5 * (lo[i] + hi[i])] for i in range(n)]
    M_c = np.mean([np.array(dyn.M(np.array(point), m)) for point in itertools.product(*grid) for m in ctx.payloads],
                  axis=0)
    L_inv = np.linalg.inv(np.linalg.cholesky(0.5 * (M_c + M_c.T)))
    alpha, beta = math.inf, -math.inf
    for m in set(ctx.payloads):
        fn = SymmetricMatrixFunction(lambda x, m=m: L_inv @ dyn.M(x, m) @ L_inv.T, n)
        alpha = min(alpha, _refined(fn, [(lo, hi)], "min", ctx))
        beta = max(beta, _refined(fn, [(lo, hi)], "max", ctx))
    if not (alpha > 0 and math.isfinite(beta)):
        return scalar
    return alpha * M_c, beta * M_c, "alpha M_c <= M <= beta M_c, extreme eigenvalues refined on the box"


@dataclass(frozen=True)
class _BoxGains:
    """K_p^m, K_p^M, the damping's hulls (friction included) and K_d's coupling radius on a box."""

    Kp_m: np.ndarray
    Kp_M: np.ndarray
    kd_lo: np.ndarray
    kd_hi: np.ndarray
    coupling: float
    how: str


def _gain_box_bounds(ctx: _Context, box: Box) -> _BoxGains:
    """The gains on the box, friction included: interval hulls of the family's gains on a finite
    box, intersected with the family's global bounds when it has them (an unbounded box has only
    those)."""
    n, g = ctx.n, ctx.gains
    if box.finite:
        with np.errstate(over="ignore", invalid="ignore"):  # overflowing gains stay non-finite: refused later
            found = _finite_box_gains(ctx, box)
        Kp_m, Kp_M, kd_lo, kd_hi, coupling, how = (found.Kp_m, found.Kp_M, found.kd_lo, found.kd_hi, found.coupling,
                                                   found.how)
    else:
        inf = np.full(n, np.inf)
        Kp_m, Kp_M, kd_lo, kd_hi = g.couplings - np.diag(inf), g.couplings + np.diag(inf), -inf, inf
        coupling, how = 0.0, "the family's global bounds"
    if ctx.is_global and coupling == 0:
        bounds = [np.asarray(v, float) for v in ctx.family.global_bounds(ctx.family.split(ctx.theta))]
        diag = np.arange(n)
        Kp_m[diag, diag] = np.maximum(Kp_m[diag, diag], bounds[0])
        Kp_M[diag, diag] = np.minimum(Kp_M[diag, diag], bounds[1])
        kd_lo, kd_hi = np.maximum(kd_lo, bounds[2] + ctx.viscous), np.minimum(kd_hi, bounds[3] + ctx.viscous)
        how += ", within the family's global bounds" if box.finite else ""
    return _BoxGains(Kp_m, Kp_M, kd_lo, kd_hi, coupling, how)


def _finite_box_gains(ctx: _Context, box: Box) -> _BoxGains:
    """``_gain_box_bounds`` on a finite box: from the gains' interval hulls (``design.enclosures``)."""
    n = ctx.n
    lo, hi = gain_hulls(ctx.family, ctx.theta[None, :], np.concatenate([box.error, box.velocity]))
    hulls = GainMatrices.of(lo, hi, n)
    structure = kp_structure(hulls.kp_lo, hulls.kp_hi)
    if not structure.holds[0]:
        nan = np.full((n, n), np.nan)  # not structure (15) on this box: no potential U, no bound
        return _BoxGains(nan, nan, np.full(n, np.nan), np.full(n, np.nan), math.nan,
                         "K_p is not of structure (15) on the box")
    diag = np.arange(n)
    couplings = structure.couplings[0]
    kp_lo, kp_hi, kd_lo, kd_hi = hulls.kp_lo[0], hulls.kp_hi[0], hulls.kd_lo[0], hulls.kd_hi[0]
    Kp_m, Kp_M = couplings + np.diag(kp_lo[diag, diag]), couplings + np.diag(kp_hi[diag, diag])
    how = "interval enclosures of the family's gains on the box"
    damping_lo, damping_hi = kd_lo[diag, diag] + ctx.viscous, kd_hi[diag, diag] + ctx.viscous
    if diagonal_damping(ctx.family):
        return _BoxGains(Kp_m, Kp_M, damping_lo, damping_hi, 0.0, how)
    # coupled: K_d = D + O with D between its diagonal hulls and ||O|| <= the largest row sum of |O|
    return _BoxGains(Kp_m, Kp_M, damping_lo, damping_hi, float(kd_coupling_row_sums(kd_lo, kd_hi).max()),
                     how + " (K_d coupled: its off-diagonal part norm-bounded)")


def stage_bounds(ctx: _Context, box: Box, e_norm: float) -> StageBounds:
    """Every bound a stage's LMIs use, guaranteed on ``box`` (where ||q~|| <= ``e_norm`` too).

    Parameters
    ----------
    ctx : _Context
        The design data (``_context``).
    box : Box
        Where the errors are.
    e_norm : float
        A bound on ||q~|| there (inf: the box's own).

    Returns
    -------
    StageBounds
        The bounds, with how each was obtained.
    """
    gains = _gain_box_bounds(ctx, box)
    M_lo, M_hi, inertia_how = _inertia_sandwich(ctx, box)
    omega, omega_how = _mismatch_bounds(ctx, box)
    ref, payload, coriolis_how = _coriolis_bounds(ctx, box)
    e_norm = min(e_norm, float(np.linalg.norm(box.error)))
    methods = {"gains": gains.how, "inertia": inertia_how, "mismatch": omega_how, "coriolis": coriolis_how,
               "k_C": f"model bound ({ctx.model.mode} mode)"}
    return StageBounds(box, e_norm, M_lo, M_hi, gains.Kp_m, gains.Kp_M, gains.kd_lo, gains.kd_hi, gains.coupling,
                       ctx.model.k_C, ref, payload, omega, methods)


# -- the LMIs -----------------------------------------------------------------------------------

_CVX = {"bmat": cp.bmat, "diag": cp.diag}
_NUM = {"bmat": np.block, "diag": np.diag}


def _lyapunov_bounds(v: dict, d: dict, ops: dict) -> tuple:
    """(Q_lo, Q_hi): x^T Q_lo x <= V(x) <= x^T Q_hi x on the box, for either backend.

    V = 1/2 x^T ([[0, eps], [eps, kappa]] (x) M) x + kappa U + 1/2 q~^T S q~, and
    [[0, eps], [eps, kappa]] = G - a E_11 with G = [[a, eps], [eps, kappa]] >= 0, so with
    M_lo <= M <= M_hi: G (x) M >= G (x) M_lo and -a M >= -a M_hi (and the other way round for Q_hi);
    U is between 1/2 q~^T K_p^m q~ and 1/2 q~^T K_p^M q~ on the box."""
    kap, eps, S = v["kappa"], v["eps"], v["S"]
    lo, hi = d["M_lo"], d["M_hi"]
    Q_lo = 0.5 * ops["bmat"]([[v["a_lo"] * (lo - hi) + kap * d["Kp_m"] + S, eps * lo], [eps * lo, kap * lo]])
    Q_hi = 0.5 * ops["bmat"]([[v["a_hi"] * (hi - lo) + kap * d["Kp_M"] + S, eps * hi], [eps * hi, kap * hi]])
    return Q_lo, Q_hi


def _dissipation(v: dict, d: dict, K, lam, Z, ops: dict, norm_bounded: bool):
    """The quadratic form in xi = (q~, q~', p, w1, w0_hat[, r]) whose negativity proves
    V' + lambda V <= sum_i mu_i w0_hat_i^2 at one vertex K of the damping (``_sdp``'s docstring).

    V' = kappa (-q~'^T K q~' + q~'^T w) + eps (q~'^T M q~' + q~'^T C(q, q')^T q~' ... ) + q~^T S q~'
    with the bounds: eps q~'^T M q~' <= eps q~'^T M_hi q~'; -eps q~'^T C(q, q~') q~ <= eps k_C e_norm
    |q~'|^2; -eps q~^T K_p q~ <= -eps q~^T K_p^m q~; p = C(q, q_d') q~ with |p| <= coriolis_ref |q~|;
    w1 = -(C - C_n)(q, q_d') q~' with |w1| <= payload_coriolis |q~'|; w0 = Omega w0_hat, |w0_hat_i| <= 1;
    r = Delta q~' with |r| <= damping_radius |q~'| for the damping's norm-bounded part."""
    kap, eps, S, mu = v["kappa"], v["eps"], v["S"], v["mu"]
    tp, t1 = v["tau_p"], v["tau_1"]
    n = d["n"]
    I, O, Om = np.eye(n), np.zeros((n, n)), d["Omega"]
    ee = -eps * d["Kp_m"] + lam * Z[:n, :n] + tp * d["ref2"] * I
    ed = 0.5 * (S - eps * K) + lam * Z[:n, n:]
    dd = -kap * K + eps * (d["M_hi"] + d["kCe"] * I) + lam * Z[n:, n:] + t1 * d["pay2"] * I
    if norm_bounded:
        dd = dd + v["tau_d"] * d["rad2"] * I
    rows = [[ee, ed, O, 0.5 * eps * I, 0.5 * eps * Om],
            [ed.T, dd, 0.5 * eps * I, 0.5 * kap * I, 0.5 * kap * Om],
            [O, 0.5 * eps * I, -tp * I, O, O],
            [0.5 * eps * I, 0.5 * kap * I, O, -t1 * I, O],
            [0.5 * eps * Om, 0.5 * kap * Om, O, O, -ops["diag"](mu)]]
    if norm_bounded:
        for row, entry in zip(rows, [-0.5 * eps * I, -0.5 * kap * I, O, O, O]):
            row.append(entry)
        rows.append([-0.5 * eps * I, -0.5 * kap * I, O, O, O, -v["tau_d"] * I])
    T = ops["bmat"](rows)
    return 0.5 * (T + T.T)


@dataclass
class _Problem:
    """A compiled parametrised SDP (DPP: re-solved with new numbers without recompiling, straight
    through Clarabel by ``design.sdp_direct``); one solve at a time (its parameters are shared state)."""

    direct: DirectProblem
    params: dict

    @property
    def problem(self) -> cp.Problem:
        return self.direct.problem

    @property
    def lock(self) -> threading.Lock:
        return self.direct.lock


def _gram2(a, b, c):
    """[[a, b], [b, c]] as a cvxpy 2 x 2 matrix."""
    return cp.bmat([[cp.reshape(a, (1, 1), order="C"), cp.reshape(b, (1, 1), order="C")],
                    [cp.reshape(b, (1, 1), order="C"), cp.reshape(c, (1, 1), order="C")]])


@lru_cache(maxsize=32)
def _sdp(n: int, vertices: int, norm_bounded: bool, kind: str) -> _Problem:
    """The SDP of one stage: find kappa, eps >= 0, S, the multipliers tau >= 0, mu >= 0 with

        Theta_v <= -LMI_MARGIN I for every damping vertex v      (V' + lambda V <= sum mu_i w0_hat_i^2)
        [[a_lo, eps], [eps, kappa]] >= 0, [[a_hi, eps], [eps, kappa]] >= 0, Z = Q_hi

    kind "invariant": the level 1 set is invariant (sum mu <= lambda) and lies in the box
    (Q_lo >= b_j E_jj, b_j = 1 / width_j^2, and Q_lo >= be diag(I, 0) for ||q~|| <= e_norm);
    minimise V's upper bound at the initial error (or sum mu when it is zero).
    kind "ultimate": sum mu = lambda (the ultimate set is {V <= 1}); maximise the log-volume of its
    bounding box, Q_lo >= s_j E_jj (|x_j| <= 1/sqrt(s_j) on it)."""
    par = {}

    def p(name, shape=(), **kw):
        par[name] = cp.Parameter(shape, name=name, **kw)
        return par[name]

    d = {"n": n, "M_lo": p("M_lo", (n, n)), "M_hi": p("M_hi", (n, n)), "Kp_m": p("Kp_m", (n, n)),
         "Kp_M": p("Kp_M", (n, n)), "Omega": p("Omega", (n, n)), "ref2": p("ref2", nonneg=True),
         "pay2": p("pay2", nonneg=True), "kCe": p("kCe", nonneg=True)}
    if norm_bounded:
        d["rad2"] = p("rad2", nonneg=True)
    lam = p("lam", nonneg=True)
    Ks = [p(f"K{i}", (n, n)) for i in range(vertices)]
    v = {"kappa": cp.Variable(nonneg=True, name="kappa"), "eps": cp.Variable(nonneg=True, name="eps"),
         "a_lo": cp.Variable(name="a_lo"), "a_hi": cp.Variable(name="a_hi"),
         "S": cp.Variable((n, n), symmetric=True, name="S"), "tau_p": cp.Variable(nonneg=True, name="tau_p"),
         "tau_1": cp.Variable(nonneg=True, name="tau_1"), "mu": cp.Variable(n, nonneg=True, name="mu")}
    if norm_bounded:
        v["tau_d"] = cp.Variable(nonneg=True, name="tau_d")
    Z = cp.Variable((2 * n, 2 * n), symmetric=True, name="Z")
    Q_lo, Q_hi = _lyapunov_bounds(v, d, _CVX)
    size = (6 if norm_bounded else 5) * n
    cons = [_gram2(v["a_lo"], v["eps"], v["kappa"]) >> 0, _gram2(v["a_hi"], v["eps"], v["kappa"]) >> 0, Z == Q_hi]
    cons += [_dissipation(v, d, K, lam, Z, _CVX, norm_bounded) << -LMI_MARGIN * np.eye(size) for K in Ks]
    unit = [np.diag(np.eye(2 * n)[j]) for j in range(2 * n)]
    if kind == "invariant":
        b, be = p("b", (2 * n,), nonneg=True), p("be", nonneg=True)
        U0, E0 = p("U0", nonneg=True), p("E0", (n, n), symmetric=True)
        kin, cross = p("kin", (2,)), p("cross", (2,))
        w_v, w_mu = p("w_v", nonneg=True), p("w_mu", nonneg=True)
        level0 = cp.Variable(name="level0")
        cons += [cp.sum(v["mu"]) <= lam, Q_lo - be * np.diag(np.r_[np.ones(n), np.zeros(n)]) >> 0]
        cons += [Q_lo - b[j] * unit[j] >> 0 for j in range(2 * n)]
        base = v["kappa"] * U0 + 0.5 * cp.trace(v["S"] @ E0)
        cons += [level0 >= base + v["kappa"] * kin[j] + v["eps"] * cross[j] for j in range(2)]
        problem = cp.Problem(cp.Minimize(w_v * level0 + w_mu * cp.sum(v["mu"])), cons)
    else:
        s = cp.Variable(2 * n, nonneg=True, name="s")
        cons += [cp.sum(v["mu"]) == lam]
        cons += [Q_lo - s[j] * unit[j] >> 0 for j in range(2 * n)]
        problem = cp.Problem(cp.Maximize(cp.sum(cp.log(s[:n])) + VELOCITY_WEIGHT * cp.sum(cp.log(s[n:]))), cons)
    return _Problem(DirectProblem(problem, v), par)


def _data(bounds: StageBounds) -> dict:
    """The numbers of ``_dissipation`` and ``_lyapunov_bounds`` for one stage."""
    n = len(bounds.omega)
    return {"n": n, "M_lo": bounds.M_lo, "M_hi": bounds.M_hi, "Kp_m": bounds.Kp_m, "Kp_M": bounds.Kp_M,
            "Omega": np.diag(bounds.omega), "ref2": bounds.coriolis_ref**2, "pay2": bounds.payload_coriolis**2,
            "kCe": bounds.k_C * bounds.e_norm, "rad2": bounds.damping_radius**2}


@dataclass(frozen=True)
class _Initial:
    """V's upper bound at the initial error: kappa U0 + 1/2 q~0^T S q~0 + max over the payload's
    ends of kappa 1/2 q~0'^T M q~0' + eps q~0^T M q~0' (V is affine in the payload)."""

    U0: float
    E0: np.ndarray
    kin: np.ndarray
    cross: np.ndarray

    @property
    def zero(self) -> bool:
        return self.U0 == 0 and not np.any(self.E0) and not np.any(self.kin) and not np.any(self.cross)

    def level(self, v: dict) -> float:
        base = v["kappa"] * self.U0 + 0.5 * float(np.sum(v["S"] * self.E0))
        return float(base + max(v["kappa"] * k + v["eps"] * c for k, c in zip(self.kin, self.cross)))


@dataclass(frozen=True)
class Solution:
    """One checked SDP solution: V's parameters, its bounds Q_lo <= V <= Q_hi, and the rate."""

    lam: float
    kappa: float
    eps: float
    S: np.ndarray
    mu: np.ndarray
    Q_lo: np.ndarray
    Q_hi: np.ndarray
    rho: float  # sum mu / lambda: V' <= -lambda (V - rho) on the box
    max_eigenvalue: float  # the largest eigenvalue of the dissipation forms (checked <= 0)

    def extents(self, level: float) -> np.ndarray:
        """max |x_j| over {x^T Q_lo x <= level} (contains {V <= level} on the box)."""
        return np.sqrt(level * np.diag(np.linalg.inv(self.Q_lo))) * (1 + 1e-9)

    def e_norm(self, level: float) -> float:
        """max ||q~|| over {x^T Q_lo x <= level}."""
        n = len(self.mu)
        return math.sqrt(level * np.linalg.eigvalsh(np.linalg.inv(self.Q_lo)[:n, :n])[-1]) * (1 + 1e-9)

    def state_norm(self, level: float) -> float:
        return math.sqrt(level / np.linalg.eigvalsh(self.Q_lo)[0]) * (1 + 1e-9)


def _checked(values: dict, bounds: StageBounds, lam: float) -> Solution | None:
    """The solver's values made exactly admissible (multipliers clipped to >= 0, a >= eps^2 /
    kappa) and the LMIs checked in floating point: None if any fails."""
    v = {k: (np.asarray(x, float) if np.ndim(x) else float(x)) for k, x in values.items()}
    for key in ("kappa", "eps", "tau_p", "tau_1", "tau_d"):
        if key in v:
            v[key] = max(v[key], 0.0)
    v["mu"] = np.maximum(v["mu"], 0.0)
    v["S"] = 0.5 * (v["S"] + v["S"].T)
    if v["kappa"] <= 0:
        return None
    need = v["eps"] ** 2 / v["kappa"] * (1 + 1e-12)  # G = [[a, eps], [eps, kappa]] >= 0, and a >= 0
    v["a_lo"], v["a_hi"] = max(v["a_lo"], need, 0.0), max(v["a_hi"], need, 0.0)
    d = _data(bounds)
    Q_lo, Q_hi = _lyapunov_bounds(v, d, _NUM)
    worst = -math.inf
    for K in bounds.damping_vertices:
        T = _dissipation(v, d, K, lam, Q_hi, _NUM, bounds.damping_radius > 0)
        # the computed largest eigenvalue is within about size * u * ||T||_F of the true one
        rounding = 8 * T.shape[0] * np.finfo(float).eps * float(np.linalg.norm(T))
        worst = max(worst, float(np.linalg.eigvalsh(T)[-1]) + rounding)
    if not (worst <= 0 and np.all(np.isfinite(Q_lo)) and np.linalg.eigvalsh(0.5 * (Q_lo + Q_lo.T))[0] > 0):
        return None
    return Solution(lam, v["kappa"], v["eps"], v["S"], v["mu"], 0.5 * (Q_lo + Q_lo.T), 0.5 * (Q_hi + Q_hi.T),
                    float(v["mu"].sum()) / lam, worst)


def _solve(kind: str, bounds: StageBounds, lam: float, extra: dict) -> Solution | None:
    """Solve one stage's SDP at a given lambda; None when infeasible or refuted by the check."""
    vertices = bounds.damping_vertices
    norm_bounded = bounds.damping_radius > 0
    sdp = _sdp(len(bounds.omega), len(vertices), norm_bounded, kind)
    with sdp.lock:
        return _solve_locked(sdp, bounds, vertices, lam, extra)


def _solve_locked(sdp: _Problem, bounds: StageBounds, vertices, lam: float, extra: dict) -> Solution | None:
    if not all(np.all(np.isfinite(value)) for value in extra.values()):
        return None  # a containment that cannot be written in floating point: nothing is proved
    d = _data(bounds)
    for key, par in sdp.params.items():
        if key in d:
            assign(par, d[key])
    for i, K in enumerate(vertices):
        assign(sdp.params[f"K{i}"], K)
    assign(sdp.params["lam"], lam)
    for key, value in extra.items():
        assign(sdp.params[key], value)
    try:
        result = sdp.direct.solve()  # what sdp.problem.solve(solver=cp.CLARABEL) would find
    except (cp.error.SolverError, ValueError, ArithmeticError):
        return None
    if not result.accepted:
        return None
    values = result.values
    if any(x is None for x in values.values()):
        return None
    return _checked(values, bounds, lam)


def _line_search(score, budget: SolveBudget, centre: float | None = None, rounds: int = 6,
                 coarse: bool = False):
    """min over lambda of score(lambda) (inf: infeasible), searched on log10 lambda: from a
    previous stage's lambda (``centre``) by steps of 10^0.5 while the value improves, else on
    the grid _LAMBDA_GRID (every other point when ``coarse``); then golden sections of the
    bracket around the best point. Each new lambda spends one solve of ``budget``; when none is
    left nothing new is tried.
    Returns (lambda, solution, value) or None."""
    results = {}

    def at(x: float) -> float:
        x = round(float(x), 9)
        if x not in results:
            if not budget.take():
                return math.inf
            results[x] = score(10.0**x)
        return results[x][1]

    step = 0.5
    if centre is not None and math.isfinite(at(math.log10(centre))):
        x = math.log10(centre)
        for direction in (1.0, -1.0):
            while at(x + direction * step) < at(x) and abs(x - math.log10(centre)) < 4:
                x += direction * step
        lo, hi = x - step, x + step
    else:
        logs = _LAMBDA_GRID[::2] if coarse else _LAMBDA_GRID
        values = [at(x) for x in logs]
        best = int(np.argmin(values))
        if not math.isfinite(values[best]):
            return None
        lo, hi = logs[max(best - 1, 0)], logs[min(best + 1, len(logs) - 1)]
    ratio = (math.sqrt(5) - 1) / 2
    a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    for _ in range(rounds):
        if at(a) <= at(b):
            hi, b = b, a
            a = hi - ratio * (hi - lo)
        else:
            lo, a = a, b
            b = lo + ratio * (hi - lo)
    if not results:
        return None
    key = min(results, key=lambda k: results[k][1])
    if not math.isfinite(results[key][1]):
        return None
    return 10.0**key, results[key][0], results[key][1]


# -- stages -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Stage:
    """One proved dissipation inequality V' <= -lambda (V - rho), valid on ``bounds.box`` from
    time ``start`` on along every trajectory the certificate covers, where V <= ``start_level``.

    ``kind`` "invariant": {V <= level} lies in the box and is invariant (the first stage);
    "ultimate": the box holds the previous stage's settled set, so the inequality holds from the
    time that set is reached. V(t) <= rho + (start_level - rho)^+ exp(-lambda (t - start))."""

    kind: str
    bounds: StageBounds
    solution: Solution
    level: float
    start: float
    start_level: float

    @property
    def rho(self) -> float:
        return self.solution.rho

    def envelope(self, t) -> np.ndarray:
        """The proved upper bound of V at times t >= start."""
        s = self.solution
        decay = np.exp(-s.lam * (np.asarray(t, float) - self.start))
        return s.rho + max(self.start_level - s.rho, 0.0) * decay

    def settled(self, margin: float = SETTLE_MARGIN) -> float:
        """The time from which V <= (1 + margin) rho."""
        excess = self.start_level - self.solution.rho
        if excess <= margin * self.solution.rho:
            return self.start
        return self.start + math.log(excess / (margin * self.solution.rho)) / self.solution.lam

    def extents(self, level: float | None = None) -> np.ndarray:
        """Per-coordinate bounds (|q~_i|, then |q~'_i|) on {V <= level} (default: rho)."""
        return self.solution.extents(self.rho if level is None else level)

    def lyapunov(self, e, ed, M, U):
        """The stage's V at errors (e, ed): kappa (1/2 ed^T M ed + U) + eps e^T M ed + 1/2 e^T S e,
        the function whose sublevel set {V <= level} the SDP proved (``_lyapunov_bounds``).

        Parameters
        ----------
        e, ed : casadi.SX or numpy.ndarray
            The position and velocity errors q~, q~' (n entries each).
        M : casadi.SX or numpy.ndarray
            The inertia matrix M(q, m) of the actual payload (n x n).
        U : casadi.SX or float
            The potential int_0^e z^T K_p(z) dz (or a part of it: V is affine in U, kappa >= 0).

        Returns
        -------
        casadi.SX or float
            V, of the backend of the arguments.
        """
        s = self.solution
        S = ca.DM(s.S) if isinstance(e, (ca.SX, ca.MX)) else s.S
        return s.kappa * (0.5 * (ed.T @ M @ ed) + U) + s.eps * (e.T @ M @ ed) + 0.5 * (e.T @ S @ e)


def _margin_width(w: float) -> float:
    """1 / width^2 of a containment constraint, a little inside the width (0: unbounded; inf for a
    width too small to square, which no solve accepts)."""
    if not math.isfinite(w):
        return 0.0
    inside = w * (1 - 1e-6)
    return 1.0 / inside**2 if inside > 1e-150 else math.inf


def _invariant_score(bounds: StageBounds, initial: _Initial):
    """score(lambda) for the first stage: V's level at the initial error relative to the
    invariant level (<= 1: the initial error lies in the invariant set), or rho when it is 0."""
    widths = bounds.box.widths
    extra = {"b": np.array([_margin_width(w) for w in widths]), "be": _margin_width(bounds.e_norm),
             "U0": initial.U0, "E0": initial.E0, "kin": initial.kin, "cross": initial.cross,
             "w_v": 0.0 if initial.zero else 1.0, "w_mu": 1.0 if initial.zero else 0.0}

    def score(lam: float):
        sol = _solve("invariant", bounds, lam, extra)
        if sol is None:
            return None, math.inf
        level = max(1.0, sol.rho)
        inside = np.all(sol.extents(level) < widths) and sol.e_norm(level) < bounds.e_norm
        if not inside:
            return None, math.inf
        return sol, (sol.rho if initial.zero else initial.level(_as_values(sol)) / level)
    return score


def _as_values(sol: Solution) -> dict:
    return {"kappa": sol.kappa, "eps": sol.eps, "S": sol.S}


def _ultimate_score(bounds: StageBounds):
    """score(lambda) for a later stage: the log-volume of the ultimate set's bounding box
    (positions, and velocities weighted by VELOCITY_WEIGHT)."""
    def score(lam: float):
        sol = _solve("ultimate", bounds, lam, {})
        if sol is None:
            return None, math.inf
        ext = np.log(sol.extents(sol.rho))
        n = len(sol.mu)
        return sol, float(ext[:n].sum() + VELOCITY_WEIGHT * ext[n:].sum())
    return score


@dataclass(frozen=True)
class UltimateBound:
    """The SDP certificate: an invariant set, an ultimate set, and how they were proved.

    ``position_bound`` (rad, per joint) and ``velocity_bound`` (rad/s) bound the ultimate set,
    which every trajectory starting in the invariant set approaches (limsup of |q~_i|), and which
    inflated by SETTLE_MARGIN in V it enters by ``settling_time`` s and never leaves (within the
    horizon the reference is bounded on); ``state_bound`` bounds ||(q~, q~')|| there. The invariant
    set is {V_0 <= invariant_level} of the first stage, inside the ellipsoid
    x^T invariant_matrix x <= invariant_level; ``contains_initial_error`` says whether the
    design's own initial error lies in it (``initial_level`` is V_0's upper bound there, relative
    to the invariant level), ``invariant_set_in_region`` whether it does and the set lies in the
    operating region (then the regional certificate is proved). ``feasible`` is False with the
    reason in ``notes`` when no stage could be proved."""

    method: str
    feasible: bool
    position_bound: tuple[float, ...] | None
    velocity_bound: tuple[float, ...] | None
    state_bound: float
    invariant_position_bound: tuple[float, ...] | None
    invariant_velocity_bound: tuple[float, ...] | None
    contains_initial_error: bool
    initial_level: float
    invariant_set_in_region: bool
    invariant_set_inside: bool  # the invariant set lies in the operating region (holding x0 or not)
    settling_time: float
    solve_time: float  # seconds, information only: no result depends on it
    stages: tuple[Stage, ...] = ()
    notes: tuple[str, ...] = ()
    solves: int = 0  # SDP solves spent (the work)
    sdp_solves: int = 0  # the budget of solves it had
    stopped_by_budget: bool = False  # it stopped because the solves ran out (a larger budget may do better)
    from_cache: bool = False  # read from the bounds' disk store (design.bounds_store), not solved now

    @property
    def invariant(self) -> Stage | None:
        return self.stages[0] if self.stages else None

    @property
    def invariant_matrix(self) -> np.ndarray | None:
        return self.stages[0].solution.Q_lo if self.stages else None

    @property
    def invariant_level(self) -> float:
        return self.stages[0].level if self.stages else math.nan

    @property
    def ultimate_matrix(self) -> np.ndarray | None:
        """Q_lo of the last stage: the ultimate set lies in x^T Q x <= ultimate_level."""
        return self.stages[-1].solution.Q_lo if self.stages else None

    @property
    def ultimate_level(self) -> float:
        return self.stages[-1].rho if self.stages else math.nan

    def to_dict(self) -> dict:
        """What ``certify --json`` shows (non-finite numbers as None)."""
        def vec(x):
            return None if x is None else [float(v) if math.isfinite(v) else None for v in x]

        def num(x):
            return float(x) if math.isfinite(x) else None

        return {"method": self.method, "feasible": self.feasible, "position_bound": vec(self.position_bound),
                "velocity_bound": vec(self.velocity_bound), "state_bound": num(self.state_bound),
                "invariant_set_in_region": self.invariant_set_in_region,
                "contains_initial_error": self.contains_initial_error,
                "invariant_set_inside": self.invariant_set_inside,
                "initial_level": num(self.initial_level),
                "invariant_position_bound": vec(self.invariant_position_bound),
                "invariant_velocity_bound": vec(self.invariant_velocity_bound),
                "settling_time": num(self.settling_time), "solve_time": num(self.solve_time),
                "stages": len(self.stages), "rates": [num(s.solution.lam) for s in self.stages],
                "solves": self.solves, "sdp_solves": self.sdp_solves, "stopped_by_budget": self.stopped_by_budget,
                "from_cache": self.from_cache, "notes": list(self.notes)}

    def to_record(self) -> dict:
        """Everything the bound holds, stages included, as JSON data (exact: floats by repr,
        inf and nan as JSON's Infinity and NaN), for the disk store.

        Returns
        -------
        dict
            The fields, each stage's bounds and solution with its matrices as nested lists.
        """
        fields = {k: getattr(self, k) for k in _RECORD_FIELDS}
        return {**fields, "stages": [_stage_record(s) for s in self.stages], "notes": list(self.notes)}

    @classmethod
    def from_record(cls, data: dict) -> "UltimateBound":
        """The bound ``to_record`` wrote, marked ``from_cache``.

        Parameters
        ----------
        data : dict
            What ``to_record`` returned.

        Returns
        -------
        UltimateBound
            The same bound, number for number.
        """
        def vec(x):
            return None if x is None else tuple(float(v) for v in x)

        values = {k: data[k] for k in _RECORD_FIELDS}
        for k in ("position_bound", "velocity_bound", "invariant_position_bound", "invariant_velocity_bound"):
            values[k] = vec(values[k])
        for k in ("state_bound", "initial_level", "settling_time", "solve_time"):
            values[k] = float(values[k])
        stages = tuple(_stage_from_record(s) for s in data["stages"])
        return cls(**values, stages=stages, notes=tuple(str(n) for n in data["notes"]), from_cache=True)


_RECORD_FIELDS = ("method", "feasible", "position_bound", "velocity_bound", "state_bound", "invariant_position_bound",
                  "invariant_velocity_bound", "contains_initial_error", "initial_level", "invariant_set_in_region",
                  "invariant_set_inside", "settling_time", "solve_time", "solves", "sdp_solves", "stopped_by_budget")
_ARRAYS = {"bounds": ("M_lo", "M_hi", "Kp_m", "Kp_M", "kd_lo", "kd_hi", "omega"),
           "solution": ("S", "mu", "Q_lo", "Q_hi")}


def _stage_record(stage: Stage) -> dict:
    b, sol = stage.bounds, stage.solution
    bounds = {k: np.asarray(getattr(b, k), float).tolist() for k in _ARRAYS["bounds"]}
    bounds.update(box=[list(b.box.error), list(b.box.velocity)], e_norm=b.e_norm, kd_radius=b.kd_radius, k_C=b.k_C,
                  coriolis_ref=b.coriolis_ref, payload_coriolis=b.payload_coriolis, methods=dict(b.methods))
    solution = {k: np.asarray(getattr(sol, k), float).tolist() for k in _ARRAYS["solution"]}
    solution.update(lam=sol.lam, kappa=sol.kappa, eps=sol.eps, rho=sol.rho, max_eigenvalue=sol.max_eigenvalue)
    return {"kind": stage.kind, "level": stage.level, "start": stage.start, "start_level": stage.start_level,
            "bounds": bounds, "solution": solution}


def _stage_from_record(data: dict) -> Stage:
    b, sol = data["bounds"], data["solution"]
    arrays = {k: np.array(b[k], float) for k in _ARRAYS["bounds"]}
    box = Box(tuple(float(v) for v in b["box"][0]), tuple(float(v) for v in b["box"][1]))
    bounds = StageBounds(box, float(b["e_norm"]), kd_radius=float(b["kd_radius"]), k_C=float(b["k_C"]),
                         coriolis_ref=float(b["coriolis_ref"]), payload_coriolis=float(b["payload_coriolis"]),
                         methods={str(k): str(v) for k, v in b["methods"].items()}, **arrays)
    solution = Solution(float(sol["lam"]), float(sol["kappa"]), float(sol["eps"]), np.array(sol["S"], float),
                        np.array(sol["mu"], float), np.array(sol["Q_lo"], float), np.array(sol["Q_hi"], float),
                        float(sol["rho"]), float(sol["max_eigenvalue"]))
    return Stage(str(data["kind"]), bounds, solution, float(data["level"]), float(data["start"]),
                 float(data["start_level"]))


def _not_applicable(reason: str, started: float, budget: SolveBudget) -> UltimateBound:
    return UltimateBound(METHOD, False, None, None, math.inf, None, None, False, math.inf, False, False, math.inf,
                         time.perf_counter() - started, (), (reason,), budget.spent, budget.limit, budget.refused)


def _context(design, spec, b: ModelBounds, g: GainBounds, potential0: float | None) -> _Context | str:
    """The design data of the certificate, or the reason it does not apply."""
    sc, robot = design.scenario, design.robot
    if sc.saturate:
        return "not applicable: the torques saturate (the certificate models the unsaturated controller)"
    if sc.sampling is not None:
        return "not applicable: a sampled controller (the certificate models the continuous one)"
    if not b.finite or not b.m1 > 0:
        return "not applicable: the model bounds are not finite or m1 is not positive"
    gains = (g.k_p1, g.k_p2, g.k_d1, g.k_d2) + tuple(g.kp_min) + tuple(g.kp_max)
    # structure (15) includes each k_pii depending on q~_i alone (enclosures.kp_separable): K_p(q~) q~
    # is then the gradient of the potential U that V uses
    if not g.structure_ok or not all(math.isfinite(v) for v in gains) or min(g.kp_min) <= 0:
        return "not applicable: the gains are not of structure (15) with finite, positive k_pii^m on the region"
    n = robot.n
    e0, ed0 = initial_error(design.trajectory, sc, n)
    q0, _ = starting_state(sc, n)
    if potential0 is None:
        potential0 = float(potentials_population(design.family, np.asarray(design.theta, float)[None, :], e0,
                                                 cells_per_joint=2048)[0])
    f = plant_friction(robot, sc)
    d = sc.disturbance
    u = spec.uncertainty
    return _Context(robot, design.trajectory, sc.steps * sc.plant_dt, design.family, np.asarray(design.theta, float),
                    (u.payload_min, u.payload_max), u.payload_nominal, b, g, spec.region,
                    np.asarray(f.viscous, float) if f else np.zeros(n),
                    np.asarray(f.coulomb, float) if f else np.zeros(n),
                    np.abs(d.bias) + np.abs(d.amplitude) if d else np.zeros(n), e0, ed0, q0, float(potential0))


def _initial(ctx: _Context) -> _Initial:
    dyn = build_dynamics(ctx.robot)
    Ms = [np.array(dyn.M(ctx.q0, m)) for m in ctx.payloads]
    return _Initial(ctx.potential0, np.outer(ctx.e0, ctx.e0), np.array([0.5 * ctx.ed0 @ M @ ctx.ed0 for M in Ms]),
                    np.array([ctx.e0 @ M @ ctx.ed0 for M in Ms]))


def _first_boxes(ctx: _Context):
    """The boxes the invariant stage is tried on, in order: the operating region; then, for a
    global family, no box but a bound on ||q~|| (the cubic Coriolis term needs one), a few of
    them; for a regional one, the region shrunk by halves (a smaller invariant set on which the
    gains are stiffer, when the region holds none; the velocities keep the region's bounds, as a
    sublevel set of V is some sqrt(k_p / m) times wider in velocity than in position)."""
    region = Box(tuple(ctx.region.error), tuple(ctx.region.velocity_error))
    yield stage_bounds(ctx, region, math.inf)
    if ctx.is_global:
        unbounded = stage_bounds(ctx, Box((math.inf,) * ctx.n, (math.inf,) * ctx.n), math.inf)
        # around the initial error, or around the static deflection K_p^m^-1 omega when it is zero
        scale = float(np.linalg.norm(ctx.e0))
        factors = (1.05, 1.25, 1.6, 2.2, 3.2, 5.0)
        if scale == 0 and unbounded.finite_gains:
            scale = float(np.linalg.norm(np.linalg.solve(unbounded.Kp_m, unbounded.omega)))
            factors = (1.5, 3.0, 6.0, 12.0)
        for k in factors:
            yield _with_norm(unbounded, scale * k)
    else:
        for k in (0.5, 0.25, 0.125, 0.0625, 0.03125):
            yield _shrunk(ctx, region, k)


def _shrunk(ctx: _Context, region: Box, factor: float) -> StageBounds:
    """Stage bounds on the region with its error widths times ``factor``."""
    return stage_bounds(ctx, Box(tuple(factor * np.asarray(region.error)), region.velocity), math.inf)


def _first_stage(ctx: _Context, initial: _Initial, budget: SolveBudget) -> tuple[StageBounds, Solution, float] | None:
    """The invariant stage on the first box of ``_first_boxes`` whose set contains the initial
    error (or, failing that, the best of them; for a regional family the largest feasible one).
    Returns (bounds, solution, V_0's level at the initial error) or None."""
    best = None
    for bounds in _first_boxes(ctx):
        if not budget.left():
            break
        if not bounds.finite:
            continue
        found = _line_search(_invariant_score(bounds, initial), budget, coarse=ctx.n > 3)
        if found is None:
            continue
        _, sol, value = found
        if best is None or value < best[2]:
            best = (bounds, sol, value)
        if value <= 1.0 or not ctx.is_global:
            break
    return best


def _with_norm(bounds: StageBounds, e_norm: float) -> StageBounds:
    return replace(bounds, e_norm=e_norm)


def _start_level(previous: Stage, solution: Solution, margin: float) -> float:
    """sup of the new stage's V (<= x^T Q_hi x on its box) over the previous stage's settled set
    {x^T Q_lo' x <= (1 + margin) rho'}: (1 + margin) rho' lambda_max(Q_lo'^-1 Q_hi)."""
    L = np.linalg.cholesky(previous.solution.Q_lo)
    L_inv = np.linalg.inv(L)
    top = float(np.linalg.eigvalsh(L_inv @ solution.Q_hi @ L_inv.T)[-1])
    return (1 + margin) * previous.rho * max(top, 0.0) * (1 + 1e-9)


def _chain(stages: list[Stage], level0: float, margin: float = SETTLE_MARGIN) -> list[Stage]:
    """The stages with their start times and levels for trajectories whose first V is at most
    ``level0`` at t = 0: each stage starts when the previous one's settled set is reached."""
    out = [replace(stages[0], start=0.0, start_level=level0)]
    for stage in stages[1:]:
        prev = out[-1]
        out.append(replace(stage, start=prev.settled(margin), start_level=_start_level(prev, stage.solution, margin)))
    return out


def _settled_box(stage: Stage, box: Box, margin: float = SETTLE_MARGIN) -> Box:
    """The box the stage's settled set lies in, intersected with the box it holds on."""
    ext = stage.extents((1 + margin) * stage.rho)
    n = len(ext) // 2
    return Box(tuple(ext[:n].tolist()), tuple(ext[n:].tolist())).meet(box)


_SOLVED: collections.OrderedDict[str, UltimateBound] = collections.OrderedDict()
_SOLVED_LOCK = threading.Lock()
_SOLVED_MOST = 64


def _canonical(x):
    """x as plain data (numbers as Python floats and ints, arrays as shape and values, records
    by their fields) so that equal inputs give equal digests whether a number came out of a
    computation (a numpy float) or out of the disk store (a Python float); anything else by its
    pickle."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return [type(x).__qualname__, [[f.name, _canonical(getattr(x, f.name))] for f in dataclasses.fields(x)]]
    if isinstance(x, np.ndarray):
        return ["array", list(x.shape), _canonical(x.tolist())]
    if isinstance(x, np.generic):
        return _canonical(x.item())
    if isinstance(x, (bool, int, str)) or x is None:
        return x
    if isinstance(x, float):
        return repr(x)  # exact, and nan and inf too
    if isinstance(x, dict):
        return ["dict", sorted([[repr(k), _canonical(v)] for k, v in x.items()])]
    if isinstance(x, (list, tuple)):
        return [type(x).__name__, [_canonical(v) for v in x]]
    return ["pickle", hashlib.sha256(pickle.dumps(x, protocol=5)).hexdigest()]


def inputs_digest(*inputs) -> str | None:
    """The SHA-256 of a certificate's inputs as plain data (records by their fields, numbers
    exactly), so equal inputs give one digest whether a number was computed or read back from
    the disk store; None when an input cannot be pickled (it is then only not remembered).

    Parameters
    ----------
    *inputs
        What the result is a function of (designs, specs, bounds, stages, budgets...).

    Returns
    -------
    str or None
        64 hexadecimal digits, or None.
    """
    try:
        data = _canonical(inputs)
    except Exception:  # noqa: BLE001 - an unpicklable input is only not remembered
        return None
    return hashlib.sha256(json.dumps(data).encode()).hexdigest()


def _inputs_digest(design, spec, bounds, gains, potential0, solves) -> str | None:
    """SHA-256 of everything the SDP certificate is a function of (None if it cannot be pickled);
    whether a model bound was read from the disk store is not among them (the same numbers)."""
    fresh = replace(bounds, refinement={k: replace(r, from_cache=False) for k, r in bounds.refinement.items()})
    return inputs_digest(design.robot, design.trajectory, design.scenario, design.family,
                         np.asarray(design.theta, float), spec, fresh, gains, potential0, solves)


@lru_cache(maxsize=1)
def certificate_code_digest() -> str:
    """The SHA-256 of the code and solvers a stored certificate record comes from: every module
    of design/ and sim/, and the versions of cvxpy, Clarabel, numpy, scipy and CasADi (a stored
    record is never served to other code or another solver).

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted([*root.glob("design/*.py"), *root.glob("sim/*.py")]):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    for package in ("cvxpy", "clarabel", "numpy", "scipy", "casadi"):
        try:
            digest.update(f"{package}={metadata.version(package)}\0".encode())
        except metadata.PackageNotFoundError:
            digest.update(f"{package}=?\0".encode())
    return digest.hexdigest()


def forget_solved() -> None:
    """Forget the SDP certificates solved in this process (e.g. to time a fresh solve).

    Returns
    -------
    None
    """
    with _SOLVED_LOCK:
        _SOLVED.clear()


def ultimate_bound(design, spec, bounds: ModelBounds, gains: GainBounds, potential0: float | None = None,
                   solves: int | None = None) -> UltimateBound:
    """The SDP certificate of a design on the spec's uncertainty set and operating region, from
    the guaranteed model and gain bounds certify computes (``potential0``: a guaranteed upper
    bound of U at the initial error, computed when not given). Never raises for infeasible
    LMIs: ``feasible`` is then False and ``notes`` says why. ``solves``: SDP solves at most
    (default: the spec's ``sdp_solves``), a count, so the result is the same on every machine
    and under any load. A process remembers the last certificates it solved by their inputs, so
    a design certified by certify, compare and a report within one process is solved once, and
    the bounds' disk store (``design.bounds_store``) keeps them by the SHA-256 of their inputs,
    the code and the solvers' versions, so a later process reads them back (``from_cache``).

    Parameters
    ----------
    design : Design
        The design.
    spec : CertificateSpec
        Its uncertainty set and operating region.
    bounds : ModelBounds
        The model bounds.
    gains : GainBounds
        The gain bounds on the region.
    potential0 : float, optional
        A guaranteed upper bound of U at the initial error.
    solves : int, optional
        SDP solves at most (default ``spec.sdp_solves``).

    Returns
    -------
    UltimateBound
        The bound, its invariant set and stages, or why there is none.
    """
    solves = int(spec.sdp_solves if solves is None else solves)
    key = _inputs_digest(design, spec, bounds, gains, potential0, solves)
    with _SOLVED_LOCK:
        if key is not None and key in _SOLVED:
            _SOLVED.move_to_end(key)
            return _SOLVED[key]
    if key is None:
        result = _solve_ultimate(design, spec, bounds, gains, potential0, solves)
    else:  # kept on disk beside the model bounds: a warm certify solves nothing
        result = stored_record("ultimate-bound", (key,), lambda: _solve_ultimate(design, spec, bounds, gains,
                                                                                  potential0, solves),
                               UltimateBound.to_record, UltimateBound.from_record,
                               certificate_code_digest())
    if key is not None:
        with _SOLVED_LOCK:
            _SOLVED[key] = result
            while len(_SOLVED) > _SOLVED_MOST:
                _SOLVED.popitem(last=False)
    return result


def _solve_ultimate(design, spec, bounds: ModelBounds, gains: GainBounds, potential0: float | None,
                    solves: int) -> UltimateBound:
    """ultimate_bound, solved."""
    started = time.perf_counter()  # only for solve_time, which changes no result
    budget = SolveBudget(solves)
    ctx = _context(design, spec, bounds, gains, potential0)
    if isinstance(ctx, str):
        return _not_applicable(ctx, started, budget)
    initial = _initial(ctx)
    first = _first_stage(ctx, initial, budget)
    if first is None:
        return _not_applicable("infeasible: no lambda makes the invariant-set LMIs feasible on the region"
                               + (" or with a bound on ||q~||" if ctx.is_global else "")
                               + (f" (the budget of {solves} SDP solves spent: [certificate] sdp_solves)"
                                  if budget.refused else ""), started, budget)
    b0, sol0, x0_level = first
    level = max(1.0, sol0.rho)
    contains = x0_level <= 1.0
    stages = [Stage("invariant", b0, sol0, level, 0.0, level)]
    box = _settled_box(stages[0], b0.box)
    notes = []
    while len(stages) < MAX_STAGES:
        if not budget.left():
            break
        prev = stages[-1]
        e_norm = min(float(np.linalg.norm(box.error)), prev.solution.e_norm((1 + SETTLE_MARGIN) * prev.rho))
        b = stage_bounds(ctx, box, e_norm)
        if not b.finite:
            notes.append(f"stage {len(stages) + 1}: a bound is not finite on the box, stopped")
            break
        found = _line_search(_ultimate_score(b), budget, centre=prev.solution.lam)
        if found is None and budget.exhausted:
            break
        if found is None:
            notes.append(f"stage {len(stages) + 1}: the LMIs are infeasible on the box, stopped")
            break
        stages.append(Stage("ultimate", b, found[1], found[1].rho, 0.0, 0.0))
        new = _settled_box(stages[-1], box)
        n = ctx.n
        shrink = 1.0 - np.asarray(new.error) / np.asarray(box.error)
        box = new
        if np.all(shrink[:n] < SHRINK_STOP):
            break
    if budget.refused:
        notes.append(f"the budget of {solves} SDP solves ran out after {len(stages)} stage(s) ([certificate] "
                     "sdp_solves): a larger one may prove a smaller bound")
    general = _chain(stages, level)
    x0_chain = _chain(stages, x0_level * level) if contains else general
    n = ctx.n
    ultimate = np.min([s.extents() for s in general], axis=0)
    state = min(s.solution.state_norm(s.rho) for s in general)
    inv = stages[0].extents(level)
    region = np.r_[ctx.region.error, ctx.region.velocity_error]
    inside = bool(np.all(inv <= region))
    settle = x0_chain[-1].settled()
    if settle > ctx.horizon and not time_scope(ctx.trajectory, ctx.horizon).all_time:
        notes.append(f"the ultimate set is reached by t = {settle:.3g} s, after the horizon {ctx.horizon:g} s: "
                     "the bounds of the reference hold on the horizon only, so that time counts only for a "
                     "reference that stays within them (a periodic one whose period the horizon covers)")
    notes.append(f"{len(stages)} stage(s); invariant set {'contains' if contains else 'does NOT contain'} the initial "
                 f"error (V_0 there <= {x0_level:.4g} of the invariant level)")
    return UltimateBound(METHOD, True, tuple(ultimate[:n].tolist()), tuple(ultimate[n:].tolist()), state,
                         tuple(inv[:n].tolist()), tuple(inv[n:].tolist()), contains, x0_level, contains and inside,
                         inside, settle, time.perf_counter() - started, tuple(general), tuple(notes), budget.spent,
                         budget.limit, budget.refused)


__all__ = ["Box", "MAX_STAGES", "METHOD", "SETTLE_MARGIN", "Solution", "Stage", "SolveBudget", "StageBounds",
           "UltimateBound", "certificate_code_digest", "forget_solved", "inputs_digest", "stage_bounds",
           "ultimate_bound"]

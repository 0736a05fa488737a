"""Guaranteed bounds of Sections II-III: model uncertainty (2)-(7), (10)-(12) and gains (16)-(18).

Every number is an upper (or, for m1 and the gain minima, a lower) bound obtained by interval
evaluation of the CasADi model over a grid of cells, never a sampled extreme. Two modes:

- ``paper``: the paper's recipe: k_C and k_C_delta by the Christoffel bound (3),
  k_C >= n^2 max |c_ijk|, and the componentwise velocity bound ||(sup |q_d,i'|)_i||; for
  Section V this gives k_C_delta = 2 and delta_C = 2 * 1.11 = 2.22 (the paper prints 2.2);
- ``tight``: the same quantities as close to the true suprema as a guaranteed bound allows:
  ||C(q, y) z|| <= sqrt(sum_k ||Gamma_k(q)||^2) ||y|| ||z|| with (Gamma_k)_ij = c_ijk, and
  sup_t ||q_d'(t)|| itself.

m1, m2, delta_M, delta_g and the friction and disturbance bounds do not depend on the mode.
The ``methods`` field says how each number was obtained.
"""
from __future__ import annotations

import math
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
from ..sim.trajectory import Trajectory

from .families import GainFamily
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


def trajectory_bounds(trajectory: Trajectory, horizon: float, cells: int = 20000) -> dict[str, float]:
    """Guaranteed sup over [0, horizon] of |q_d,i'|, ||q_d'||, |q_d,i''|, ||q_d''||."""
    t = ca.SX.sym("t")
    _, v, a = trajectory.function(t)
    fn = ca.Function("va", [t], [ca.densify(ca.vertcat(v, a))])
    lo, hi = enclose(fn, [0.0], [horizon], cells)
    n = trajectory.n
    absmax = _upper_abs(lo, hi)
    v_abs, a_abs = absmax[:, :n], absmax[:, n:]
    return {
        "velocity_componentwise": float(np.linalg.norm(v_abs.max(axis=0))),
        "velocity_norm": float(np.linalg.norm(v_abs, axis=1).max()),
        "acceleration_componentwise": float(np.linalg.norm(a_abs.max(axis=0))),
        "acceleration_norm": float(np.linalg.norm(a_abs, axis=1).max()),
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


@lru_cache(maxsize=32)
def _model_bounds(robot: RobotSpec, trajectory: Trajectory, scenario: Scenario, uncertainty: UncertaintySet,
                  mode: str, tolerance: float, budget: float) -> ModelBounds:
    from .refine import SymmetricMatrixFunction, extreme_eigenvalue

    n = robot.n
    dyn = build_dynamics(robot)
    lo_m, hi_m, dev = uncertainty.payload_min, uncertainty.payload_max, uncertainty.max_deviation
    methods, refinement = {}, {}

    def refined(name: str, build, boxes, which: str, dims: int, squared: bool = False, factor: float = 1.0):
        """The refined bound of ``factor * extreme`` (``factor * sqrt(extreme)`` when ``squared``),
        recorded with its sampled value under ``name``."""
        # a bound on a square (|g|^2, ||C||^2) within 2 t of its sampled value gives its root within ~t
        raw = extreme_eigenvalue(SymmetricMatrixFunction(build, dims), boxes, which,
                                 2 * tolerance if squared else tolerance, budget)
        root = (lambda v: math.sqrt(max(v, 0.0))) if squared else (lambda v: v)
        result = replace(raw, bound=factor * root(raw.bound), sampled=factor * root(raw.sampled))
        refinement[name] = result
        return result.bound

    # Property 3: the payload adds m * J^T J (positive semidefinite), so M(q, m) grows with m.
    m1 = refined("m1", lambda q: dyn.M(q, lo_m), _over_q(n), "min", n)
    m2 = refined("m2", lambda q: dyn.M(q, hi_m), _over_q(n), "max", n)
    how = "adaptive mean-value enclosure in the eigenbasis of cell centres (design.refine)"
    methods["m1"] = f"lambda_min of M(q) at the lightest payload: {how}"
    methods["m2"] = f"lambda_max of M(q) at the heaviest payload: {how}"

    # (10), (12): M - M_n = (m - m_n) B(q), g - g_n = (m - m_n) g_B(q)
    if robot.payload:
        delta_M = refined("delta_M", lambda q: dyn.M(q, 1.0) - dyn.M(q, 0.0), _over_q(n), "max", n, factor=dev)
        g_B = lambda q: dyn.g(q, 1.0) - dyn.g(q, 0.0)  # noqa: E731
        delta_g = refined("delta_g", lambda q: ca.dot(g_B(q), g_B(q)), _over_q(n), "max", n, True, dev)
    else:
        delta_M = delta_g = 0.0
    methods["delta_M"] = f"max|m - m_n| * sup_q lambda_max(B(q)): {how}"
    methods["delta_g"] = f"max|m - m_n| * sup_q ||g_B(q)||: {how}"

    traj = trajectory_bounds(trajectory, scenario.steps * scenario.dt)
    if mode == "paper":
        k_C, k_C_delta = _christoffel_paper_bounds(dyn, n, lo_m, hi_m, dev, bool(robot.payload))
        k_qd1, k_qd2 = traj["velocity_componentwise"], traj["acceleration_componentwise"]
        methods["k_C"] = methods["k_C_delta"] = "paper: eq. (3), n^2 max |c_ijk| (interval), payload extremes"
        methods["k_qd1"] = methods["k_qd2"] = "paper: componentwise sup over [0, T], norm of the vector of sups"
    else:
        faces = _faces(n, n)
        k_C = max(refined(f"k_C (payload {m:g})", _coriolis_square(lambda q, x, m=m: dyn.C(q, x, m)),
                          faces, "max", 2 * n, True) for m in dict.fromkeys((lo_m, hi_m)))
        if robot.payload:
            k_C_delta = refined("k_C_delta", _coriolis_square(lambda q, x: dyn.C(q, x, 1.0) - dyn.C(q, x, 0.0)),
                                faces, "max", 2 * n, True, dev)
        else:
            k_C_delta = 0.0
        k_qd1, k_qd2 = traj["velocity_norm"], traj["acceleration_norm"]
        methods["k_C"] = methods["k_C_delta"] = ("tight: sup over q and unit y of ||C(q, y)||_2 (the operator norm "
                                                 f"of the Christoffel form), y on a cube-face cover of the sphere: {how}")
        methods["k_qd1"] = methods["k_qd2"] = "tight: sup over [0, T] of the norm (interval over time cells)"
    delta_C = k_C_delta * k_qd1
    methods["delta_C"] = f"{mode}: k_C_delta * k_qd1 (eq. 11 via Property 2)"

    f = plant_friction(robot, scenario)
    viscous = np.asarray(f.viscous) if f else np.zeros(n)
    coulomb = np.asarray(f.coulomb) if f else np.zeros(n)
    d = scenario.disturbance
    k_ud = float(np.linalg.norm(np.abs(d.bias) + np.abs(d.amplitude))) if d else 0.0
    methods.update(k_fd1="min F_d", k_fd2="max F_d", k_fs="||f_s amplitudes||", k_ud="||(|bias| + |amplitude|)_i||")
    return ModelBounds(mode, m1, m2, k_C, k_C_delta, delta_M, delta_C, delta_g, k_qd1, k_qd2,
                       float(viscous.min()), float(viscous.max()), float(np.linalg.norm(coulomb)), k_ud, methods,
                       refinement)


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


def gain_bounds_population(family: GainFamily, thetas, region: Region, budget: int = 256) -> list[GainBounds]:
    """Gain bounds of many parameter vectors in one vectorised interval evaluation.

    ``budget`` is the number of cells of the (e, ed) grid per candidate: every bound is
    guaranteed whatever the budget; more cells only make it tighter.
    """
    n = family.n_joints
    if len(region.error) != n or len(region.velocity_error) != n:
        raise ConfigError("certificate.error_bound", f"{n} half-widths (one per joint)", list(region.error))
    thetas = np.atleast_2d(np.asarray(thetas, float))
    fn, depends = _gain_enclosure_function(family)
    per = _cells_per_dim(sum(depends), budget, most=256)
    box = np.concatenate([region.error, region.velocity_error])
    cell_lo, cell_hi = cells(-box, box, [per if dep else 1 for dep in depends])
    count, P = cell_lo.shape[0], thetas.shape[0]
    lo = np.hstack([np.tile(cell_lo, (P, 1)), np.repeat(thetas, count, axis=0)])
    hi = np.hstack([np.tile(cell_hi, (P, 1)), np.repeat(thetas, count, axis=0)])
    out_lo, out_hi = evaluate(fn, lo, hi)
    return _reduce(family, thetas, out_lo.reshape(P, count, -1), out_hi.reshape(P, count, -1))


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
    out = []
    for i in range(P):
        notes = []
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
            k_d1=d1, k_d2=d2, structure_ok=bool(kp_constant[i] and kp_symmetric[i] and asym[i] <= 1e-9),
            structure_note="; ".join(notes) or "structure (15) holds", scope_note=scope_note,
        ))
    return out

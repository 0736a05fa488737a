"""Guaranteed model bounds of Sections II-III: the constants of Properties 2-3 and bounds (5)-(7), (10)-(12).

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
body spins about its own axis (or near it, as the Panda's wrist: ``near_axis``) by bounding
models that do not depend on the last joint either (``bounding_model``, ``split_last_body``, with
an analytic bound on what moving the centre of mass onto the axis changes): a 6-joint arm's M is
refined over 4 angles, not 5. m1 is the armature floor, unrefined, when that lies within
FLOOR_TOLERANCES tolerances of the best found minimum.

m1, m2, delta_M, delta_g and the friction and disturbance bounds do not depend on the mode.
The ``methods`` field says how each number was obtained, ``refinement`` how close it came to
its sampled value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from ..sim.dynamics import Dynamics, build_dynamics, christoffel
from ..sim.errors import ConfigError
from ..sim.robot import RobotSpec
from ..sim.scenario import Scenario, plant_friction
from ..sim.trajectory import Trajectory

from .bound_types import MODES, ModelBounds, UncertaintySet
from .bounding_models import (armature_floor, asymmetry_coriolis_bound, bounding_model, payload_coriolis_eps,
                              split_last_body)
from .bounds_store import BoundsPart, stored
from .budgets import MODEL_REFINE_CELLS
from .interval import cells_per_dim, enclose, upper_abs
from .refine import RefinedBound, SymmetricMatrixFunction, best_found, extreme_eigenvalue
from .trajectory_bounds import time_scope, trajectory_bounds


def _enclose_over_q(fn_of_q, n: int, budget: int = 200_000):
    """Enclose an SX function of q over [-pi, pi]^n, gridding only the angles it depends on."""
    q = ca.SX.sym("q", n)
    out = ca.densify(ca.vec(fn_of_q(q)))
    depends = [bool(ca.depends_on(out, q[i])) for i in range(n)]
    per = cells_per_dim(sum(depends), budget)
    counts = [per if d else 1 for d in depends]
    return enclose(ca.Function("f", [q], [out]), [-math.pi] * n, [math.pi] * n, counts)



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
                 mode: str = "paper", tolerance: float = 0.01, refine_cells: int = MODEL_REFINE_CELLS) -> ModelBounds:
    """All model-side constants of Theorem 1 for a robot, reference and uncertainty set.

    ``tolerance`` (relative) and ``refine_cells`` (cells per bound: work, never seconds) steer
    the adaptive refinement of the eigenvalue and norm bounds (``design.refine``); whatever they
    are, every number is guaranteed, the same on every machine, and ``refinement`` says how close
    each came to its sampled value, the cells it took and whether it came from the disk store.

    Parameters
    ----------
    robot : RobotSpec
        The arm (a planar chain or a URDF arm).
    trajectory : Trajectory
        The reference.
    scenario : Scenario
        The run: its horizon, friction and disturbance count.
    uncertainty : UncertaintySet
        The payload interval and the nominal payload.
    mode : str
        ``paper`` or ``tight`` (``MODES``).
    tolerance : float
        Relative tolerance of the refinement.
    refine_cells : int
        Cells per refined bound (``design.budgets.MODEL_REFINE_CELLS`` by default).

    Returns
    -------
    ModelBounds
        Every constant, with how it was obtained and its refinement record.
    """
    if mode not in MODES:
        raise ConfigError("certificate.bounds", f"one of {list(MODES)}", mode)
    return _model_bounds(robot, trajectory, _bounds_scenario(scenario), uncertainty, mode, float(tolerance),
                         int(refine_cells))


def _bounds_scenario(scenario: Scenario) -> Scenario:
    """Only the horizon, friction and disturbance enter the model bounds: one cache entry for
    scenarios that differ elsewhere (torque, velocity and position limits, payload, sampling)."""
    return replace(scenario, torque_limits=None, torque_tolerance=0.0, torque_margin=0.0,
                   saturate=False, tail_start=None, velocity_limits=None, torque_rate_limit=None, position_limits=None,
                   sampling=None, noise=None, payload=scenario.payload_nominal, q0=None, v0=None,
                   horizon=scenario.steps * scenario.plant_dt, dt=scenario.plant_dt)



def payload_matrix(dyn: Dynamics, q: ca.SX) -> ca.SX:
    """B(q) = dM/dm: the payload's own inertia matrix (M is affine in the payload's mass), built
    from the payload's terms alone, not as a difference of two inertia matrices.

    Parameters
    ----------
    dyn : sim.dynamics.Dynamics
        The model.
    q : casadi.SX
        The joint angles (n x 1).

    Returns
    -------
    casadi.SX
        B(q), n x n.
    """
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
    def build(q):
        c = christoffel(M_of(q), q)
        W = ca.vertcat(*[ca.horzcat(*[c[i][j][k] for i in range(n) for j in range(n)]) for k in range(n)])
        return W @ W.T
    return build


def _dependent_angles(M_of, n: int) -> int:
    q = ca.SX.sym("q", n)
    M = ca.vec(M_of(q))
    return sum(bool(ca.depends_on(M, q[i])) for i in range(n))



def _sampled_coriolis(dyn, n: int, mass: float | None, count: int = 8192, seed: int = 0) -> float:
    """The largest ||C(q, y) y|| found over q and unit y (C of M(q, mass), or of B = dM/dm when
    ``mass`` is None) by ``count`` seeded random points and a multi-start local search from the
    best of them (``best_found``): the value a k_C bound is compared with."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-math.pi, math.pi, (count, n))
    y = rng.normal(size=(count, n))
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    h = dyn.h.map(count)
    if mass is None:
        out = np.array(h(q.T, y.T, 1.0)) - np.array(h(q.T, y.T, 0.0))
    else:
        out = np.array(h(q.T, y.T, mass))
    sampled = float(np.linalg.norm(out, axis=0).max())
    velocity = (lambda q, x: dyn.h(q, x, 1.0) - dyn.h(q, x, 0.0)) if mass is None else (lambda q, x: dyn.h(q, x, mass))
    square = SymmetricMatrixFunction(_coriolis_vector_square(velocity), 2 * n)
    return math.sqrt(max(best_found(square, _faces(n, n), "max", seed=seed, known=sampled**2), 0.0))


def _coriolis_vector_square(h_of):
    """(q, x) -> ||h(q, x)||^2 / |x|^4 (a 1 x 1 matrix), h(q, x) = C(q, x) x: ``_coriolis_square``
    from the Coriolis vector."""
    def build(z):
        n = z.shape[0] // 2
        v, r = h_of(z[:n], z[n:]), ca.dot(z[n:], z[n:])
        return ca.dot(v, v) / (r * r)
    return build


def _record_operator_norms(robot, dyn, refinement: dict, k_C: float, k_C_delta: float, mass: float,
                           dev: float) -> None:
    """Record k_C and k_C_delta (sums of Gram bounds) against sampled operator norms, so their
    tightness is the honest one (the parts are only compared with sampled Gram values)."""
    refinement["k_C"] = RefinedBound(k_C, _sampled_coriolis(dyn, robot.n, mass), 0, False)
    if robot.payload:
        refinement["k_C_delta"] = RefinedBound(k_C_delta, dev * _sampled_coriolis(dyn, robot.n, None), 0, False)


@dataclass(frozen=True)
class _Coriolis:
    """k_C and k_C_delta, and how each was obtained."""

    k_C: float
    k_C_delta: float
    k_C_method: str
    k_C_delta_method: str


def _tight_coriolis_bounds(robot, dyn, lo_m: float, hi_m: float, dev: float, refined, refinement: dict,
                           how: str) -> _Coriolis:
    """k_C and k_C_delta in tight mode.

    Few dimensions: sup over q and unit y of ||C(q, y) y|| itself (``_coriolis_square``) at
    each payload extreme. More: C is linear in M, M(q, m) = M_sym(q) + M_delta(q) + m B(q), so
    k_C(m) <= k(M_sym) + k(M_delta) + m k(B), each by the Gram bound (``_gram``) over q alone,
    M_sym and B without their last joint when the arm allows it (``split_last_body``,
    ``bounding_model``)."""
    n = robot.n
    if _dependent_angles(lambda q: dyn.M(q, 1.0), n) + n - 1 <= FACES_MAX_DIMS:
        faces = _faces(n, n)
        k_C = max(refined(f"k_C (payload {m:g})", _coriolis_square(lambda q, x, m=m: dyn.C(q, x, m)),
                          faces, "max", 2 * n, True) for m in dict.fromkeys((lo_m, hi_m)))
        k_C_delta = refined("k_C_delta", _coriolis_square(lambda q, x: dyn.C(q, x, 1.0) - dyn.C(q, x, 0.0)),
                            faces, "max", 2 * n, True, dev) if robot.payload else 0.0
        note = ("tight: sup over q and unit y of ||C(q, y)||_2 (the operator norm of the Christoffel form), "
                f"y on a cube-face cover of the sphere: {how}")
        return _Coriolis(k_C, k_C_delta, note, note)
    split = split_last_body(robot)
    if split is None:
        k_arm = refined("k_C (no payload)", _gram(lambda q: dyn.M(q, 0.0), n), _over_q(n), "max", n, True)
        k_delta, parts = 0.0, "k(M(q, 0))"
    else:
        sym = build_dynamics(split[0])
        pin = lambda q: ca.vertcat(q[:n - 1], 0.0)  # noqa: E731 - M_sym does not depend on the last joint
        k_arm = refined("k_C (no payload, last body symmetric)", _gram(lambda q: sym.M(pin(q), 0.0), n),
                        _over_q(n), "max", n, True)
        k_delta = asymmetry_coriolis_bound(robot, split[1])
        parts = (f"k(M_sym) + k(M_delta) (joint {n} dropped from M_sym: last body averaged about its axis; "
                 f"k(M_delta) = {k_delta:.3g} analytic, see asymmetry_coriolis_bound)")
    if robot.payload:
        model = bounding_model(robot, 0)
        k_B = refined("k_C per kg of payload", _gram(lambda q: payload_matrix(model.dynamics, model.q(q)), n),
                      _over_q(n), "max", n, True) + payload_coriolis_eps(robot, model)
    else:
        k_B = 0.0
    k_C = k_arm + k_delta + max(lo_m, hi_m) * k_B
    _record_operator_norms(robot, dyn, refinement, k_C, dev * k_B, max(lo_m, hi_m), dev)
    gram = "sup_q sqrt(lambda_max(W W^T)), W the Christoffel matrices flattened (>= ||C(q, y) z|| for unit y, z)"
    return _Coriolis(k_C, dev * k_B, f"tight (Gram bound): {parts} + m_max k(B), each {gram}: {how}",
                     f"tight (Gram bound): max|m - m_n| k(B), B = dM/dm, {gram}: {how}")



def _refiner(tolerance: float, cells: int, refinement: dict):
    """``refined(name, build, boxes, which, dims, ...)``: a refined bound recorded in ``refinement``."""
    def refined(name: str, build, boxes, which: str, dims: int, squared: bool = False, factor: float = 1.0,
                shift: float = 0.0, max_cells: int | None = None) -> float:
        """The refined bound of ``factor * extreme`` (``factor * sqrt(extreme)`` when ``squared``),
        widened by ``shift`` (a perturbation bound, on the extreme itself), recorded with its
        sampled value under ``name``; ``max_cells`` (default ``cells``) is its budget."""
        # a bound on a square (|g|^2, ||C||^2) within 2 t of its sampled value gives its root within ~t
        raw = extreme_eigenvalue(SymmetricMatrixFunction(build, dims), boxes, which,
                                 2 * tolerance if squared else tolerance, cells if max_cells is None else max_cells)
        sign = -1.0 if which == "min" else 1.0
        root = (lambda v: math.sqrt(max(v, 0.0))) if squared else (lambda v: v)
        result = replace(raw, bound=factor * root(raw.bound + sign * shift), sampled=factor * root(raw.sampled))
        refinement[name] = result
        return result.bound
    return refined


HOW = "branch and bound proving S - mu I definite on every cell (design.refine)"
FLOOR_TOLERANCES = 5
"""m1 is the armature floor, unrefined, when the floor lies within this many tolerances of the best
found minimum of lambda_min(M): refining further would mean proving the rigid arm's own lambda_min
(0.0044 kg m^2 for the Panda, whose armature is 0.1) to within a fraction of itself, millions of
cells over six angles for a few per cent."""


@lru_cache(maxsize=32)
def _inertia_part(robot, uncertainty: UncertaintySet, tolerance: float, refine_cells: int) -> BoundsPart:
    """m1, m2, delta_M, delta_g: the same in both modes (stored on disk, see ``design.bounds_store``)."""
    return stored("inertia", (robot, uncertainty, tolerance, refine_cells),
                   lambda: _inertia_bounds(robot, uncertainty, tolerance, refine_cells))


def _inertia_bounds(robot, uncertainty: UncertaintySet, tolerance: float, refine_cells: int) -> BoundsPart:
    n = robot.n
    dyn = build_dynamics(robot)
    lo_m, hi_m, dev = uncertainty.payload_min, uncertainty.payload_max, uncertainty.max_deviation
    methods, refinement = {}, {}
    refined = _refiner(tolerance, refine_cells, refinement)
    low, high, payload = bounding_model(robot, -1), bounding_model(robot, 1), bounding_model(robot, 0)
    # Property 3: the payload adds m * J^T J (positive semidefinite), so M(q, m) grows with m.
    floor = armature_floor(robot)  # M = M_rigid + m B + diag(armature), the first two >= 0
    how_low = f"; {low.note}" if low.note else ""
    found = best_found(SymmetricMatrixFunction(lambda q: dyn.M(q, lo_m), n), _over_q(n), "min") if floor > 0 else 0.0
    if floor > 0 and floor >= found * (1 - FLOOR_TOLERANCES * tolerance):
        # the rigid arm's own lambda_min (near 0 for a wrist) would have to be proved to a fraction of itself
        refinement["m1"] = RefinedBound(floor, found, 0, floor >= found * (1 - tolerance), refine_cells)
        m1 = floor
        methods["m1"] = (f"the armature floor {floor:.6g} kg m^2 (lambda_min(M) >= min(armature) as M - "
                         "diag(armature) >= 0, design.bounding_models.armature_floor), within "
                         f"{FLOOR_TOLERANCES} tolerances of the best found minimum {found:.6g}: not refined")
    else:
        m1 = refined("m1", lambda q: low.dynamics.M(low.q(q), lo_m), _over_q(n), "min", n, shift=low.eps(lo_m))
        methods["m1"] = f"lambda_min of M(q) at the lightest payload: {HOW}" + how_low
        if 0 < floor and floor > m1:
            refinement["m1"] = replace(refinement["m1"], bound=floor)
            m1 = floor
            methods["m1"] = (f"the armature floor {floor:.6g} kg m^2 (lambda_min(M) >= min(armature) as M - "
                             "diag(armature) >= 0, design.bounding_models.armature_floor), above lambda_min of M(q) "
                             f"at the lightest payload by {HOW}" + how_low)
    m2 = refined("m2", lambda q: high.dynamics.M(high.q(q), hi_m), _over_q(n), "max", n, shift=high.eps(hi_m))
    methods["m2"] = f"lambda_max of M(q) at the heaviest payload: {HOW}" + (f"; {high.note}" if high.note else "")

    # (10), (12): M - M_n = (m - m_n) B(q), g - g_n = (m - m_n) g_B(q)
    delta_M = delta_g = 0.0
    if robot.payload:
        delta_M = refined("delta_M", lambda q: payload_matrix(payload.dynamics, payload.q(q)), _over_q(n), "max",
                          n, factor=dev, shift=payload.eps_per_kg)
        # a point mass: B = J^T J and g_B = -J^T a, so |g_B| <= |a| sqrt(lambda_max(B)) (free, and
        # within a few % for a spatial arm); the direct refinement is tighter where it converges
        via_B = _gravity_norm(robot) * math.sqrt(max(delta_M / dev, 0.0)) * dev if dev > 0 else 0.0
        g_B = lambda q: dyn.g(q, 1.0) - dyn.g(q, 0.0)  # noqa: E731
        square = lambda q: ca.dot(g_B(q), g_B(q))  # noqa: E731
        direct = _dependent_angles(g_B, n) <= DIRECT_G_MAX_DIMS
        # beyond DIRECT_G_MAX_DIMS angles only the first cells are evaluated (for a sampled value)
        delta_g = refined("delta_g", square, _over_q(n), "max", n, True, dev, max_cells=None if direct else 0)
        if via_B < delta_g:
            refinement["delta_g"] = replace(refinement["delta_g"], bound=via_B)
            delta_g = via_B
    methods["delta_M"] = f"max|m - m_n| * sup_q lambda_max(B(q)), B = dM/dm: {HOW}" + (
        f"; {payload.note}" if payload.note else "")
    methods["delta_g"] = (f"max|m - m_n| * sup_q ||g_B(q)||: {HOW}, or |gravity| sqrt(sup lambda_max(B)) "
                          "(a point-mass payload: g_B = -J^T a, B = J^T J), whichever is smaller")
    return BoundsPart({"m1": m1, "m2": m2, "delta_M": delta_M, "delta_g": delta_g}, methods, refinement)


@lru_cache(maxsize=32)
def _coriolis_part(robot, uncertainty: UncertaintySet, mode: str, tolerance: float, refine_cells: int) -> BoundsPart:
    """k_C and k_C_delta of one mode (stored on disk, see ``design.bounds_store``)."""
    return stored(f"coriolis-{mode}", (robot, uncertainty, tolerance, refine_cells),
                   lambda: _coriolis_bounds(robot, uncertainty, mode, tolerance, refine_cells))


def _coriolis_bounds(robot, uncertainty: UncertaintySet, mode: str, tolerance: float, refine_cells: int) -> BoundsPart:
    n, dyn = robot.n, build_dynamics(robot)
    lo_m, hi_m, dev = uncertainty.payload_min, uncertainty.payload_max, uncertainty.max_deviation
    methods, refinement = {}, {}
    if mode == "paper":
        k_C, k_C_delta = _christoffel_paper_bounds(dyn, n, lo_m, hi_m, dev, bool(robot.payload))
        methods["k_C"] = methods["k_C_delta"] = "paper: eq. (3), n^2 max |c_ijk| (interval), payload extremes"
    else:
        tight = _tight_coriolis_bounds(robot, dyn, lo_m, hi_m, dev, _refiner(tolerance, refine_cells, refinement),
                                       refinement, HOW)
        k_C, k_C_delta, methods["k_C"], methods["k_C_delta"] = (tight.k_C, tight.k_C_delta, tight.k_C_method,
                                                                tight.k_C_delta_method)
    return BoundsPart({"k_C": k_C, "k_C_delta": k_C_delta}, methods, refinement)


@lru_cache(maxsize=32)
def _model_bounds(robot: RobotSpec, trajectory: Trajectory, scenario: Scenario, uncertainty: UncertaintySet,
                  mode: str, tolerance: float, refine_cells: int) -> ModelBounds:
    n = robot.n
    inertia = _inertia_part(robot, uncertainty, tolerance, refine_cells)
    coriolis = _coriolis_part(robot, uncertainty, mode, tolerance, refine_cells)
    methods = {**inertia.methods, **coriolis.methods}
    refinement = {**inertia.refinement, **coriolis.refinement}
    traj = trajectory_bounds(trajectory, scenario.steps * scenario.dt)
    if mode == "paper":
        k_qd1, k_qd2 = traj["velocity_componentwise"], traj["acceleration_componentwise"]
        methods["k_qd1"] = methods["k_qd2"] = (f"paper: componentwise sup over {_times(trajectory, scenario)}, "
                                               "norm of the vector of sups")
    else:
        k_qd1, k_qd2 = traj["velocity_norm"], traj["acceleration_norm"]
        methods["k_qd1"] = methods["k_qd2"] = (f"tight: sup over {_times(trajectory, scenario)} of the norm "
                                               "(interval over time cells)")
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



def _times(trajectory: Trajectory, scenario: Scenario) -> str:
    """The times the reference's bounds cover, in words (``design.trajectory_bounds.time_scope``)."""
    scope = time_scope(trajectory, scenario.steps * scenario.dt)
    return "all t >= 0 (the whole range of the reference)" if scope.all_time else "[0, T]"


def clear_caches() -> None:
    """Forget the bounds computed in this process (the disk store stays: set
    GAINBENCH_BOUNDS_STORE=0 to bypass it, e.g. to time the computation).

    Returns
    -------
    None
    """
    for cached in (_model_bounds, _inertia_part, _coriolis_part, bounding_model):
        cached.cache_clear()


def _christoffel_paper_bounds(dyn, n: int, lo_m: float, hi_m: float, dev: float, payload: bool) -> tuple[float, float]:
    """Eq. (3): k >= n^2 max |c_ijk| over q (interval enclosure), for C at the payload extremes and for C - C_n."""
    def paper(payload_fn) -> float:
        lo, hi = _enclose_over_q(payload_fn, n, budget=40_000)
        return n**2 * float(upper_abs(lo, hi).max())

    k_C = max(paper(lambda q, m=m: dyn.christoffel(q, m)) for m in dict.fromkeys((lo_m, hi_m)))
    k_C_delta = dev * paper(lambda q: dyn.christoffel(q, 1.0) - dyn.christoffel(q, 0.0)) if payload else 0.0
    return k_C, k_C_delta



__all__ = ["DIRECT_G_MAX_DIMS", "FACES_MAX_DIMS", "FLOOR_TOLERANCES", "HOW", "clear_caches", "model_bounds",
           "payload_matrix"]

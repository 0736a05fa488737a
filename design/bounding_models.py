"""Bounding models of a URDF arm whose last body spins about (or near) its own axis.

For such an arm (centre of mass and payload on the last joint's axis, or, on an arm with more
than MAX_ANGLES_KEPT angles to refine over, off it by at most NEAR_AXIS of the arm's reach, as the
Panda's wrist is) the last body's inertia can be replaced by
the nearest one symmetric about that axis, from below or from above, and its centre of mass moved
onto the axis (``bounding_model``): M then does not depend on the last joint, so a bound of M is
refined over one angle fewer, and M_low - eps I <= M <= M_high + eps I, eps the analytic bound of
what moving the centre of mass changes. ``split_last_body`` writes M exactly as a symmetric part
and the rest, for the Coriolis bounds (``asymmetry_coriolis_bound`` bounds the rest). Every other
robot gets its own model, unchanged.

A robot's armature stays in every bounding model (it is M's, known, and cancels in each gap) and
out of the split's asymmetric part; ``armature_floor`` is the floor it puts under m1.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from ..sim.chain import PointLoad
from ..sim.dynamics import Dynamics, build_dynamics
from ..sim.robot import RobotSpec
from ..sim.urdf import UrdfArm


@dataclass(frozen=True)
class BoundingModel:
    """Dynamics whose M(q, m) bounds the robot's from one side (or equals it), and the last joint
    that none of its terms depends on: M_robot(q, m) - M(q, m) lies in [-eps(m) I, eps(m) I]
    shifted by the side's positive semidefinite gap, eps(m) = eps_fixed + m eps_per_kg."""

    dynamics: Dynamics
    pinned: tuple[int, ...]  # joints set to 0: the model provably does not depend on them
    eps_fixed: float = 0.0
    eps_per_kg: float = 0.0
    note: str = ""

    def q(self, q: ca.SX) -> ca.SX:
        """q with the pinned joints set to 0.

        Parameters
        ----------
        q : casadi.SX
            The joint angles.

        Returns
        -------
        casadi.SX
            ``q`` with the pinned joints replaced by 0.
        """
        return ca.vertcat(*[0.0 if i in self.pinned else q[i] for i in range(q.shape[0])])

    def eps(self, mass: float) -> float:
        """The perturbation bound eps(m) = eps_fixed + m eps_per_kg.

        Parameters
        ----------
        mass : float
            The payload, kg.

        Returns
        -------
        float
            The bound on ||M_robot - M|| beyond the side's gap.
        """
        return self.eps_fixed + mass * self.eps_per_kg


def _plain_model(robot) -> BoundingModel:
    return BoundingModel(build_dynamics(robot), ())


@lru_cache(maxsize=32)
def bounding_model(robot, side: int) -> BoundingModel:
    """The model used for a bound: ``side`` -1 for lower bounds of M, +1 for upper bounds, 0 for
    the payload's terms only (which see no body inertia). For a URDF arm whose last body spins
    about its own axis (centre of mass and payload on the axis, or within NEAR_AXIS of it), that
    body's inertia is replaced by the nearest one below (side -1) or above (+1) it that is
    symmetric about the axis: M then does not depend on the last joint (the body looks the same at
    every angle), so the refinement has one dimension fewer, and M_low <= M <= M_high (M is linear
    in each body's inertia, the gap is J^T (I - I_low) J >= 0). A centre of mass or payload off
    the axis is moved onto it and the change of M (at most eps_fixed + eps_per_kg per kg) is
    added to the bound.

    Parameters
    ----------
    robot : sim.robot.Robot
        The arm.
    side : int
        -1, 0 or +1.

    Returns
    -------
    BoundingModel
        The model, with the joints it does not depend on and its perturbation bound.
    """
    if not isinstance(robot, UrdfArm):
        return _plain_model(robot)
    axisymmetric = _axisymmetric_last_body(robot, side)
    if axisymmetric is None:
        return _plain_model(robot)
    arm, eps_fixed, eps_per_kg = axisymmetric.arm, axisymmetric.eps_fixed, axisymmetric.eps_per_kg
    return BoundingModel(build_dynamics(arm), (robot.n - 1,), eps_fixed, eps_per_kg,
                          f"joint {robot.n} dropped: the last body is taken symmetric about its axis "
                          f"({'from below' if side < 0 else 'from above' if side > 0 else 'payload only'}), "
                          f"perturbation bound {eps_fixed:.1e} + {eps_per_kg:.1e} per kg")


ON_AXIS = 1e-9
"""m (kg m for a first moment): a centre of mass or payload this close to the last joint's axis is on
it up to the rounding of a URDF's rpy (about 1e-13): the last joint is always dropped."""
NEAR_AXIS = 0.05
"""Further off the axis, but within this fraction of the arm's reach (``reach``), the last joint is
dropped when keeping it would leave more than MAX_ANGLES_KEPT angles to refine over: the centre of
mass and the payload are moved onto the axis and the change of M bounded analytically (the Panda's
wrist, 2.2 mm off for a reach of 1.09 m: 0.05 kg m^2 against lambda_max(M) of about 7), where a
refinement over one angle more would cost several times the cells and still end far looser (the
Panda's m2 over six angles: 29.7 against 7.3 found, 14.6 over five)."""
MAX_ANGLES_KEPT = 4
"""The most angles (q2..qn: M never depends on the first) over which an arm whose last body is off
its axis is refined as it is: the UR5's four converge within the default budget."""


def near_axis(robot, payload: bool = True) -> bool:
    """Whether the last body's centre of mass (and, with ``payload``, the payload) lies on the last
    joint's axis (to ON_AXIS), or within NEAR_AXIS of the arm's reach of it on an arm of more than
    MAX_ANGLES_KEPT + 1 joints (``bounding_model`` and ``split_last_body`` then drop the last
    joint).

    Parameters
    ----------
    robot : sim.robot.Robot
        The arm.
    payload : bool
        Whether the payload must be near the axis too (on the last body).

    Returns
    -------
    bool
        False for a robot that is not a URDF arm, or (with ``payload``) a payload on another body.
    """
    if not isinstance(robot, UrdfArm):
        return False
    return _body_near_axis(robot) and (not payload or _payload_near_axis(robot))


def _within(robot: UrdfArm, off: float, scale: float) -> bool:
    """Whether an offset ``off`` (m, or kg m with ``scale`` the mass) lets the last joint go."""
    if off <= ON_AXIS * max(scale, 1.0):
        return True
    return robot.n - 1 > MAX_ANGLES_KEPT and off <= NEAR_AXIS * reach(robot) * scale


def _body_near_axis(robot: UrdfArm) -> bool:
    last = robot.chain[-1]
    h_off = float(np.linalg.norm(_off_axis(np.asarray(last.first_moment, float), last.axis)))
    return _within(robot, h_off, max(last.mass, 0.0))  # (a first moment without mass keeps the joint)


def _payload_near_axis(robot: UrdfArm) -> bool:
    """No payload, or one on the last body near enough to its axis (``_within``)."""
    load = robot.payload.load if robot.payload is not None else None
    if load is None:
        return True
    last = robot.chain[-1]
    off = float(np.linalg.norm(_off_axis(np.asarray(load.point, float), last.axis)))
    return load.body == robot.n - 1 and _within(robot, off, 1.0)


def _off_axis(vector: np.ndarray, axis) -> np.ndarray:
    """The part of ``vector`` normal to the axis."""
    u, _ = _axis_frame(axis)
    return vector - (vector @ u) * u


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


def reach(robot) -> float:
    """An upper bound on the distance from any joint origin to the last body's origin or payload.

    Parameters
    ----------
    robot : sim.urdf.UrdfArm
        The arm.

    Returns
    -------
    float
        The bound, m.
    """
    chain = robot.chain
    total = sum(float(np.linalg.norm(b.translation)) for b in chain[1:])
    point = robot.payload.load.point if robot.payload is not None else (0.0, 0.0, 0.0)
    return total + float(np.linalg.norm(point))


@dataclass(frozen=True)
class _Axisymmetric:
    """The arm with its last body symmetric about its axis, and the perturbation bound of M."""

    arm: UrdfArm
    eps_fixed: float
    eps_per_kg: float


def _axisymmetric_last_body(robot, side: int) -> _Axisymmetric | None:
    """The arm for ``bounding_model``, or None when the last body's centre of mass or the payload
    is too far off its axis (``near_axis``: then M depends on the last joint)."""
    n, last = robot.n, robot.chain[-1]
    # the payload's terms (side 0) see no body: only the payload must be near the axis
    if not (_payload_near_axis(robot) if side == 0 else near_axis(robot)):
        return None
    h = np.asarray(last.first_moment, float)
    h_off = _off_axis(h, last.axis)
    load = robot.payload.load if robot.payload is not None else None
    p = np.asarray(load.point, float) if load is not None else np.zeros(3)
    p_off = _off_axis(p, last.axis) if load is not None else np.zeros(3)
    if side == 0:
        h_off = np.zeros(3)
    R = reach(robot)
    # M is linear in the spatial inertias: moving h onto the axis changes M by J^T [[0, H], [H^T, 0]] J,
    # ||J||^2 <= n (1 + R^2); moving the payload by d changes m J_p^T J_p by at most m (2 n R d + n d^2)
    eps_fixed = float(np.linalg.norm(h_off)) * n * (1 + R * R) * (1 + 1e-9)
    d = float(np.linalg.norm(p_off))
    eps_per_kg = (2 * n * R * d + n * d * d) * (1 + 1e-9)
    I = _symmetric_inertia(np.asarray(last.inertia, float), last.axis, side)
    body = replace(last, first_moment=tuple(float(v) for v in h - h_off),
                inertia=tuple(tuple(float(v) for v in row) for row in 0.5 * (I + I.T)))
    arm = replace(robot, chain=robot.chain[:-1] + (body,))
    if load is not None:
        arm = replace(arm, payload=replace(robot.payload, load=PointLoad(load.body, tuple(float(v) for v in p - p_off))))
    return _Axisymmetric(arm, eps_fixed, eps_per_kg)



def _orbit_average(I: np.ndarray, axis) -> np.ndarray:
    """The average of R I R^T over the rotations R about the axis: symmetric about it."""
    u, Q = _axis_frame(axis)
    a = float(u @ I @ u)
    return a * np.outer(u, u) + 0.5 * (float(np.trace(I)) - a) * (Q @ Q.T)


def split_last_body(robot) -> tuple[UrdfArm, UrdfArm] | None:
    """(arm_sym, arm_delta) with M0 = M_sym + M_delta exactly (M is linear in each body's
    inertia): the last body's inertia averaged about its axis and its centre of mass moved onto
    it in arm_sym (whose M0 does not depend on the last joint), the difference alone in
    arm_delta (every other body massless): its inertia's asymmetry and its first moment's part
    off the axis.

    Parameters
    ----------
    robot : sim.robot.Robot
        The arm.

    Returns
    -------
    tuple of two UrdfArm, or None
        (arm_sym, arm_delta); None for other robots, or a centre of mass off the axis by more
        than NEAR_AXIS (``near_axis``).
    """
    if not near_axis(robot, payload=False):
        return None
    last = robot.chain[-1]
    h = np.asarray(last.first_moment, float)
    h_off = _off_axis(h, last.axis)
    I = np.asarray(last.inertia, float)
    I_avg = _orbit_average(I, last.axis)
    as_tuple = lambda A: tuple(tuple(float(v) for v in row) for row in A)  # noqa: E731
    sym = replace(last, first_moment=tuple(float(v) for v in h - h_off), inertia=as_tuple(I_avg))
    delta = replace(last, mass=0.0, first_moment=tuple(float(v) for v in h_off), inertia=as_tuple(I - I_avg))
    zero = [replace(b, mass=0.0, first_moment=(0.0, 0.0, 0.0), inertia=((0.0,) * 3,) * 3) for b in robot.chain[:-1]]
    return (replace(robot, chain=robot.chain[:-1] + (sym,)),
            replace(robot, chain=tuple(zero) + (delta,), payload=None, armature=None))


def asymmetry_coriolis_bound(robot, delta_arm) -> float:
    """A bound on sup ||C(q, y) z|| for M_delta = J^T dI J, the last body's inertia minus its
    average about the axis (plus the first moment's part off the axis, within NEAR_AXIS). In the last
    body's frame its joint axes J_a are unit vectors, |d J_a / d q_i| = |u_i x J_a| <= 1, and dI is
    constant, so |dM_kj / dq_i| <= 2 ||dI|| and every Christoffel symbol |c_ijk| <= 3 ||dI||;
    then ||C(q, y) z|| <= ||W||_F <= 3 ||dI|| n^1.5. A first moment h adds
    J^T [[0, H], [H^T, 0]] J with linear velocities up to R: 3 (2 |h| (1 + R)^2) n^1.5 more.

    Parameters
    ----------
    robot : sim.urdf.UrdfArm
        The arm.
    delta_arm : sim.urdf.UrdfArm
        The second arm of ``split_last_body``.

    Returns
    -------
    float
        The bound.
    """
    n, last = robot.n, delta_arm.chain[-1]
    dI = float(np.linalg.norm(np.asarray(last.inertia, float), 2))
    h = float(np.linalg.norm(last.first_moment))
    R = reach(robot)
    return 3.0 * (dI + 2 * h * (1 + R) ** 2) * n**1.5 * (1 + 1e-9)


def _spatial_inertia(mass: float, first_moment, inertia) -> np.ndarray:
    """The 6 x 6 inertia of a body about its frame's origin, acting on (omega, v): its kinetic
    energy is 1/2 (omega^T I omega + 2 omega^T [h]x v + m v^T v)."""
    h = np.asarray(first_moment, float)
    H = np.array([[0.0, -h[2], h[1]], [h[2], 0.0, -h[0]], [-h[1], h[0], 0.0]])
    return np.block([[np.asarray(inertia, float), H], [H.T, mass * np.eye(3)]])


def armature_floor(robot) -> float:
    """A lower bound on lambda_min(M(q, m)) from the armature alone, at every q and payload m >= 0.

    M = M_rigid(q) + m B(q) + diag(armature) with B = J_p^T J_p >= 0 and M_rigid = sum over
    bodies of J_b^T S_b J_b, S_b a body's 6 x 6 inertia about its frame's origin. When every S_b
    is positive semidefinite (a physical body) M_rigid >= 0 and lambda_min(M) >= min(armature).
    A body whose S_b is not (a round-off, or data no rigid body has) costs its most negative
    eigenvalue times ||J_b||^2 <= n (1 + R^2), R = ``reach``: the floor stays a guarantee. A planar
    arm's bodies (masses and inertias >= 0, as validated) are all physical.

    Parameters
    ----------
    robot : sim.robot.Robot
        The arm.

    Returns
    -------
    float
        The floor, kg m^2 (0 without armature, or for a robot type it does not know).
    """
    if robot.armature is None:
        return 0.0
    floor = float(min(robot.armature))
    if isinstance(robot, RobotSpec):
        return floor
    if not isinstance(robot, UrdfArm):
        return 0.0
    negative = sum(max(0.0, -float(np.linalg.eigvalsh(_spatial_inertia(b.mass, b.first_moment, b.inertia))[0]))
                   for b in robot.chain)
    R = reach(robot)
    return max(0.0, floor - negative * robot.n * (1 + R * R) * (1 + 1e-9))


def payload_coriolis_eps(robot, model: BoundingModel) -> float:
    """A bound on how much moving the payload onto the last axis (by d) changes
    sup ||C_B(q, y) z|| per kg: C_B(q, y) z = J^T P(y, z), P = sum p_ij y_i z_j (p_ij the
    second derivatives of the payload's position, at most R), so the change is at most
    n^1.5 d (2 R + 2 d).

    Parameters
    ----------
    robot : sim.robot.Robot
        The arm.
    model : BoundingModel
        Its payload model (``bounding_model(robot, 0)``).

    Returns
    -------
    float
        The bound per kg of payload (0 when the payload was not moved).
    """
    if model.eps_per_kg == 0 or robot.payload is None:
        return 0.0
    n, R = robot.n, reach(robot)
    p = np.asarray(robot.payload.load.point, float)
    u, _ = _axis_frame(robot.chain[-1].axis)
    d = float(np.linalg.norm(p - (p @ u) * u))
    return n**1.5 * d * (2 * R + 2 * d) * (1 + 1e-9)



__all__ = ["BoundingModel", "MAX_ANGLES_KEPT", "NEAR_AXIS", "ON_AXIS", "armature_floor", "asymmetry_coriolis_bound",
           "bounding_model", "near_axis", "payload_coriolis_eps", "reach", "split_last_body"]

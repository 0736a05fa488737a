"""Rigid-body dynamics of a fixed-base serial chain of revolute joints, in CasADi.

Each body is the child frame of one joint, every link fixed to it already merged in (``urdf``
builds them). M(q) comes from the composite-rigid-body algorithm and g(q) from the static
Newton-Euler recursion, both written with 3-vectors, numeric placements and the payload as a
point mass whose mass is an argument: every entry is affine in that mass, exactly. The
transforms' numbers fold into the expressions, so the generated code is about a third of the
size of a general spatial-algebra library's (the research memo of issue 13 measured adam's
against this; both agree with Pinocchio to 1e-15).

Frames: body i's frame is joint i's frame (its placement in body i-1's frame at q_i = 0, then
the rotation by q_i about its unit axis); body -1 is the fixed base, in which gravity is given.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

Vector3 = tuple[float, float, float]
Matrix3 = tuple[Vector3, Vector3, Vector3]


@dataclass(frozen=True)
class Body:
    """One moving body: the joint that moves it and its inertia, all in the joint's frame.

    ``rotation``/``translation``: the joint's placement in the parent body's frame at q = 0;
    ``axis``: unit rotation axis; ``mass`` (kg), ``first_moment`` = mass * centre of mass (kg m),
    ``inertia`` about the frame's origin (kg m^2).
    """

    joint: str
    rotation: Matrix3
    translation: Vector3
    axis: Vector3
    mass: float
    first_moment: Vector3
    inertia: Matrix3


@dataclass(frozen=True)
class PointLoad:
    """A point mass on body ``body`` at ``point`` (m, in that body's frame)."""

    body: int
    point: Vector3


def _dm(values) -> ca.DM:
    return ca.DM(np.asarray(values, dtype=float))


def _cross(a, b):
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _rotation(axis: Vector3, angle):
    """Rodrigues' rotation by ``angle`` (symbolic) about a numeric unit axis: zeros fold away."""
    S = _dm([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return ca.DM.eye(3) + ca.sin(angle) * S + (1 - ca.cos(angle)) * (S @ S)


def kinematics(bodies: tuple[Body, ...], q) -> tuple[list, list]:
    """E_i (body i -> body i-1 rotation) and r_i (joint i's origin in body i-1) at q.

    Parameters
    ----------
    bodies : tuple of Body
        The chain, base first.
    q : casadi.SX or array_like
        Joint angles (rad), one per body.

    Returns
    -------
    E : list of casadi.DM or casadi.SX
        Each body's 3 x 3 rotation into its parent's frame.
    r : list of casadi.DM
        Each joint's origin in its parent's frame (m).
    """
    E = [_dm(b.rotation) @ _rotation(b.axis, q[i]) for i, b in enumerate(bodies)]
    return E, [_dm(b.translation) for b in bodies]


def inertias(bodies: tuple[Body, ...], load: PointLoad | None, mass) -> list[tuple]:
    """(m, h, I) of every body with the point load of mass ``mass`` (a number or a symbol) added.

    Parameters
    ----------
    bodies : tuple of Body
        The chain, base first.
    load : PointLoad or None
        Where the payload sits; None for no payload.
    mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    list of tuple
        Per body ``(m, h, I)``: mass (kg), first moment (kg m) and inertia about the frame's
        origin (kg m^2), in the body's frame.
    """
    out = [(b.mass, _dm(b.first_moment), _dm(b.inertia)) for b in bodies]
    if load is not None:
        p = np.asarray(load.point, dtype=float)
        m, h, I = out[load.body]
        out[load.body] = (m + mass, h + mass * _dm(p), I + mass * _dm(p @ p * np.eye(3) - np.outer(p, p)))
    return out


def _to_parent(m, h, I, R, p):
    """(m, h, I) given about a frame's origin, moved to its parent frame (rotation R, origin p)."""
    hR = R @ h
    shift = m * (ca.dot(p, p) * ca.DM.eye(3) - p @ p.T) + 2 * ca.dot(hR, p) * ca.DM.eye(3) - hR @ p.T - p @ hR.T
    return m, hR + m * p, R @ I @ R.T + shift


def mass_matrix(bodies: tuple[Body, ...], q, load: PointLoad | None = None, mass=0.0):
    """M(q) by the composite-rigid-body algorithm (n x n, symmetric).

    Parameters
    ----------
    bodies : tuple of Body
        The chain, base first.
    q : casadi.SX or array_like
        Joint angles (rad).
    load : PointLoad or None
        Where the payload sits; None for no payload.
    mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    casadi.SX
        M(q), n x n (kg m^2).
    """
    n = len(bodies)
    E, r = kinematics(bodies, q)
    composite = inertias(bodies, load, mass)
    for i in reversed(range(1, n)):  # body i's composite joins its parent's
        m, h, I = _to_parent(*composite[i], E[i], r[i])
        pm, ph, pI = composite[i - 1]
        composite[i - 1] = (pm + m, ph + h, pI + I)
    M = ca.SX.zeros(n, n)
    for i in range(n):
        axis = _dm(bodies[i].axis)
        m, h, I = composite[i]
        force, moment = _cross(axis, h), I @ axis  # what unit acceleration of joint i takes
        M[i, i] = ca.dot(axis, moment)
        for j in reversed(range(i)):  # carried down to joint j
            force = E[j + 1] @ force
            moment = E[j + 1] @ moment + _cross(r[j + 1], force)
            M[i, j] = M[j, i] = ca.dot(_dm(bodies[j].axis), moment)
    return M


def newton_euler(bodies: tuple[Body, ...], q, v=None, gravity: Vector3 = (0.0, 0.0, 0.0),
                 load: PointLoad | None = None, mass=0.0):
    """The joint torques that keep the chain at velocity v (None: at rest) with no joint
    acceleration, under gravity (a vector in the base frame): C(q, v) v + g(q), by the recursive
    Newton-Euler algorithm with the base accelerating at -gravity.

    Parameters
    ----------
    bodies : tuple of Body
        The chain, base first.
    q : casadi.SX or array_like
        Joint angles (rad).
    v : casadi.SX or array_like or None
        Joint velocities (rad/s); None for the chain at rest.
    gravity : tuple of float
        Gravity's acceleration in the base frame (m/s^2).
    load : PointLoad or None
        Where the payload sits; None for no payload.
    mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    casadi.SX
        The n joint torques (N m).
    """
    n = len(bodies)
    E, r = kinematics(bodies, q)
    parts = inertias(bodies, load, mass)
    w = al = ca.DM.zeros(3)
    acceleration, forces, moments = -_dm(gravity), [], []
    for i in range(n):
        m, h, I = parts[i]
        if v is None:
            acceleration = E[i].T @ acceleration
            forces.append(m * acceleration)
            moments.append(_cross(h, acceleration))
            continue
        axis = _dm(bodies[i].axis)
        acceleration = E[i].T @ (acceleration + _cross(al, r[i]) + _cross(w, _cross(w, r[i])))
        w_parent = E[i].T @ w
        w = w_parent + axis * v[i]
        al = E[i].T @ al + _cross(w_parent, axis * v[i])
        forces.append(m * acceleration + _cross(al, h) + _cross(w, _cross(w, h)))
        moments.append(I @ al + _cross(w, I @ w) + _cross(h, acceleration))
    tau = [None] * n
    force, moment = forces[-1], moments[-1]
    tau[-1] = ca.dot(_dm(bodies[-1].axis), moment)
    for i in reversed(range(n - 1)):
        carried = E[i + 1] @ force
        moment = moments[i] + E[i + 1] @ moment + _cross(r[i + 1], carried)
        force = forces[i] + carried
        tau[i] = ca.dot(_dm(bodies[i].axis), moment)
    return ca.vertcat(*tau)


def gravity_torques(bodies: tuple[Body, ...], q, gravity: Vector3, load: PointLoad | None = None, mass=0.0):
    """g(q): the torques that hold the chain still against gravity.

    Parameters
    ----------
    bodies : tuple of Body
        The chain, base first.
    q : casadi.SX or array_like
        Joint angles (rad).
    gravity : tuple of float
        Gravity's acceleration in the base frame (m/s^2).
    load : PointLoad or None
        Where the payload sits; None for no payload.
    mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    casadi.SX
        g(q), the n joint torques (N m).
    """
    return newton_euler(bodies, q, None, gravity, load, mass)


def velocity_torques(bodies: tuple[Body, ...], q, v, load: PointLoad | None = None, mass=0.0):
    """C(q, v) v: the velocity-product torques (Coriolis and centrifugal), without gravity.

    Parameters
    ----------
    bodies : tuple of Body
        The chain, base first.
    q : casadi.SX or array_like
        Joint angles (rad).
    v : casadi.SX or array_like
        Joint velocities (rad/s).
    load : PointLoad or None
        Where the payload sits; None for no payload.
    mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    casadi.SX
        C(q, v) v, the n joint torques (N m).
    """
    return newton_euler(bodies, q, v, (0.0, 0.0, 0.0), load, mass)

__all__ = ["Body", "PointLoad", "kinematics", "inertias", "mass_matrix", "newton_euler", "gravity_torques",
           "velocity_torques"]

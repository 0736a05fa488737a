"""Symbolic rigid-body dynamics in CasADi: M(q), Christoffel symbols, C(q, v), g(q).

Each robot type provides M(q, m) and g(q, m) (``model_terms``, dispatched on the type: planar
arms below, URDF arms in ``sim.chain``); C is formed here, the same way for every type. The
simulator needs C only in products, C(q, q') q' (the plant) and C(q, q') q_d' (the
feedforward (9)): a type may give C(q, v) v by a cheaper recursion (``velocity_terms``), and
then C(q, v) w = (h(v + w) - h(v - w)) / 4 with h(v) = C(q, v) v, exactly, because the
Christoffel symbols are symmetric in their first two indices (C(q, v) w = C(q, w) v, so the
bilinear form is the polarization of h). For a 6-joint URDF arm that is a third of the
expression of C's n^3 symbols, and the closed loop compiles 2 to 3 times faster. For a
planar arm M comes from the body Jacobians and g from the potential, both in closed form with their
numbers folded in Python (fixed + per-kg-of-payload coefficient times a cosine), so the
generated code is as lean as a hand-derived model; C comes from the Christoffel symbols of M,
so Property 1 (dM/dt = C + C^T) holds by construction. Every quantity takes the payload mass as
an argument, so the actual and the nominal model are the same expressions evaluated at two
masses, and their payload coefficients depend on run-time parameters only (computed once per
block of the compiled loop).

A robot's armature (reflected rotor inertia, ``robot.armature``) is added to M's diagonal here,
once for every type (``with_armature``), so the plant, the nominal model and every bound see it.
C is unchanged: its Christoffel symbols come from dM/dq, and a constant diagonal has none.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import singledispatch

import casadi as ca

from . import chain
from .robot import Robot, RobotSpec
from .urdf import UrdfArm


_PAYLOAD = object()  # stands for the payload's mass in robot.bodies, to tell its terms apart


def _affine(fixed: float, per_kg: float, payload_mass):
    """fixed + per_kg * m, without the terms that are zero."""
    if per_kg == 0:
        return fixed
    return per_kg * payload_mass if fixed == 0 else fixed + per_kg * payload_mass


def _bodies(robot: RobotSpec):
    """(mass or None for the payload, link, distance, inertia, reach per link up to it)."""
    for mass, link, dist, inertia in robot.bodies(_PAYLOAD):
        reach = [robot.links[j].length for j in range(link)] + [dist]
        yield (None if mass is _PAYLOAD else mass), link, inertia, reach


def inertia_coefficients(robot: RobotSpec) -> list[list[dict]]:
    """M_kl = sum over keys of (fixed + per_kg m) * basis: key None is the constant 1, key
    (a, b) is cos(q_(a+1) + ... + q_b), the cosine of the angle between links a < b.

    For a planar chain J_k . J_l = sum_{a>=k, b>=l} r_a r_b cos(phi_a - phi_b), so M depends on
    q_2..q_n only, through one cosine per pair of links. Folding the numbers here, rather
    than in the generated code, keeps that code as lean as a hand-derived model.

    Parameters
    ----------
    robot : RobotSpec
        A planar arm.

    Returns
    -------
    list of list of dict
        ``coef[k][l]`` (k <= l) maps each basis key to its (fixed (kg m^2), per kg of payload
        (m^2)) coefficients.
    """
    n = robot.n
    coef = [[{} for _ in range(n)] for _ in range(n)]
    for mass, link, inertia, reach in _bodies(robot):
        for k in range(link + 1):
            for l in range(k, link + 1):
                entry = coef[k][l]
                for a in range(k, link + 1):
                    for b in range(l, link + 1):
                        key = None if a == b else (min(a, b), max(a, b))
                        fixed, per_kg = entry.get(key, (0.0, 0.0))
                        r2 = reach[a] * reach[b]
                        entry[key] = (fixed, per_kg + r2) if mass is None else (fixed + mass * r2, per_kg)
                fixed, per_kg = entry.get(None, (0.0, 0.0))
                entry[None] = (fixed + inertia, per_kg)
    return coef


def inertia_matrix(robot: RobotSpec, q, payload_mass):
    """M(q) = sum m J_v^T J_v + I J_w^T J_w over all bodies, in closed form (inertia_coefficients).

    Parameters
    ----------
    robot : RobotSpec
        A planar arm.
    q : casadi.SX
        Joint angles (rad).
    payload_mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    casadi.SX
        M(q), n x n (kg m^2).
    """
    n = robot.n
    cosines = {}

    def basis(key):
        if key is None:
            return 1.0
        if key not in cosines:
            cosines[key] = ca.cos(sum(q[j] for j in range(key[0] + 1, key[1] + 1)))
        return cosines[key]

    coef = inertia_coefficients(robot)
    entries = [[sum(_affine(*c, payload_mass) * basis(key) for key, c in coef[k][l].items())
                for l in range(n)] for k in range(n)]
    rows = [[entries[min(k, l)][max(k, l)] for l in range(n)] for k in range(n)]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def gravity_coefficients(robot: RobotSpec) -> list[tuple[float, float]]:
    """g_i = sum_{a >= i} (fixed_a + per_kg_a m) cos(phi_a), phi_a = q_1 + ... + q_(a+1):
    the (fixed, per kg of payload) weight of every link's absolute angle.

    Parameters
    ----------
    robot : RobotSpec
        A planar arm.

    Returns
    -------
    list of tuple of float
        Per link angle, (fixed (N m), per kg of payload (N m / kg)).
    """
    weights = [(0.0, 0.0)] * robot.n
    for mass, link, _, reach in _bodies(robot):
        for a in range(link + 1):
            fixed, per_kg = weights[a]
            w = robot.gravity * reach[a]
            weights[a] = (fixed, per_kg + w) if mass is None else (fixed + mass * w, per_kg)
    return weights


def gravity_vector(robot: RobotSpec, q, payload_mass):
    """g(q) = dP/dq for the potential of every body (gravity along -y), in closed form.

    Parameters
    ----------
    robot : RobotSpec
        A planar arm.
    q : casadi.SX
        Joint angles (rad).
    payload_mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    casadi.SX
        g(q), n joint torques (N m).
    """
    n = robot.n
    phi = [sum(q[j] for j in range(a + 1)) for a in range(n)]
    terms = [_affine(*w, payload_mass) * ca.cos(phi[a]) for a, w in enumerate(gravity_coefficients(robot))]
    return ca.vertcat(*[sum(terms[i:], 0) for i in range(n)])


def with_armature(M, armature: tuple[float, ...] | None):
    """M + diag(armature): the reflected rotor inertias on the diagonal (the expression itself
    when there are none, so an arm without armature gets the same generated code as before).

    Parameters
    ----------
    M : casadi.SX
        The rigid-body inertia matrix, n x n.
    armature : tuple of float or None
        One rotor inertia per joint (kg m^2), or None for none.

    Returns
    -------
    casadi.SX
        M with the armature on its diagonal (kg m^2).
    """
    if armature is None or not any(armature):
        return M
    out = ca.SX(M)
    for i, a in enumerate(armature):
        if a != 0:
            out[i, i] = out[i, i] + float(a)
    return out


def christoffel(M, q) -> list[list[list]]:
    """c[i][j][k] = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k), so C_kj = sum_i c_ijk v_i.

    Parameters
    ----------
    M : casadi.SX
        The inertia matrix, an expression of ``q``.
    q : casadi.SX
        The joint angle symbols (rad).

    Returns
    -------
    list of list of list of casadi.SX
        ``c[i][j][k]``, n x n x n.
    """
    n = M.shape[0]
    dM = [ca.jacobian(M[:, :].reshape((n * n, 1)), q[i]).reshape((n, n)) for i in range(n)]
    return [
        [[0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) for k in range(n)] for j in range(n)]
        for i in range(n)
    ]


def coriolis_matrix(c, v):
    """C(q, v) from the Christoffel symbols: C_kj = sum_i c_ijk v_i.

    Parameters
    ----------
    c : list of list of list of casadi.SX
        The Christoffel symbols (``christoffel``).
    v : casadi.SX
        Joint velocities (rad/s).

    Returns
    -------
    casadi.SX
        C(q, v), n x n (kg m^2 / s).
    """
    n = len(c)
    rows = [[sum(c[i][j][k] * v[i] for i in range(n)) for j in range(n)] for k in range(n)]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


@dataclass(frozen=True)
class Dynamics:
    """CasADi functions of a robot's dynamics; the payload mass is always the last argument.

    - ``M(q, m) -> n x n``; ``g(q, m) -> n``; ``C(q, v, m) -> n x n``;
    - ``christoffel(q, m) -> n*n*n`` vector, entry ``(i*n + j)*n + k`` is c_ijk (eq. 3);
    - ``h(q, v, m) -> n`` is C(q, v) v and ``Cw(q, v, w, m) -> n`` is C(q, v) w, the same C,
      by the cheapest expressions the robot type has (see the module's docstring).
    """

    robot: Robot
    M: ca.Function
    C: ca.Function
    g: ca.Function
    christoffel: ca.Function
    h: ca.Function
    Cw: ca.Function

    @property
    def n(self) -> int:
        return self.robot.n


@singledispatch
def model_terms(robot, q, payload_mass) -> tuple:
    """(M(q), g(q)) of a robot as CasADi expressions of q and the payload mass. A new robot
    type registers its own (``@model_terms.register``).

    Parameters
    ----------
    robot : RobotSpec or UrdfArm
        The robot; its type picks the implementation.
    q : casadi.SX
        Joint angle symbols (rad).
    payload_mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    tuple of casadi.SX
        (M(q) (kg m^2), g(q) (N m)).
    """
    raise TypeError(f"no dynamics for a robot of type {type(robot).__name__}")


@model_terms.register
def _planar_terms(robot: RobotSpec, q, payload_mass) -> tuple:
    return inertia_matrix(robot, q, payload_mass), gravity_vector(robot, q, payload_mass)


@model_terms.register
def _urdf_terms(robot: UrdfArm, q, payload_mass) -> tuple:
    load = None if robot.payload is None else robot.payload.load
    return (chain.mass_matrix(robot.chain, q, load, payload_mass),
            chain.gravity_torques(robot.chain, q, robot.gravity, load, payload_mass))


@singledispatch
def velocity_terms(robot, q, v, payload_mass):
    """C(q, v) v by a recursion of the robot type, or None (then it is formed from C).

    Parameters
    ----------
    robot : RobotSpec or UrdfArm
        The robot; its type picks the implementation.
    q : casadi.SX
        Joint angle symbols (rad).
    v : casadi.SX
        Joint velocity symbols (rad/s).
    payload_mass : float or casadi.SX
        The payload's mass (kg).

    Returns
    -------
    casadi.SX or None
        C(q, v) v (N m), or None when the type has no recursion.
    """
    return None


@velocity_terms.register
def _urdf_velocity_terms(robot: UrdfArm, q, v, payload_mass):
    load = None if robot.payload is None else robot.payload.load
    return chain.velocity_torques(robot.chain, q, v, load, payload_mass)


def _products(robot: Robot, q, v, w, m, C) -> tuple:
    """(C(q, v) v, C(q, v) w): by polarization of the robot type's h when it has one."""
    h = velocity_terms(robot, q, v, m)
    if h is None:
        return C @ v, C @ w
    return h, (velocity_terms(robot, q, v + w, m) - velocity_terms(robot, q, v - w, m)) / 4


def build_dynamics(robot: Robot) -> Dynamics:
    """Derive M, C, g and the Christoffel symbols symbolically from the robot data.

    Parameters
    ----------
    robot : Robot
        A planar arm or a URDF arm.

    Returns
    -------
    Dynamics
        Its CasADi functions.
    """
    n = robot.n
    q = ca.SX.sym("q", n)
    v = ca.SX.sym("v", n)
    m = ca.SX.sym("payload")
    M, g = model_terms(robot, q, m)
    M = with_armature(M, robot.armature)
    c = christoffel(M, q)
    C = coriolis_matrix(c, v)
    w = ca.SX.sym("w", n)
    h, Cw = _products(robot, q, v, w, m, C)
    flat = ca.vertcat(*[c[i][j][k] for i in range(n) for j in range(n) for k in range(n)])
    return Dynamics(
        robot=robot,
        M=ca.Function("M", [q, m], [M], ["q", "payload"], ["M"]),
        C=ca.Function("C", [q, v, m], [C], ["q", "v", "payload"], ["C"]),
        g=ca.Function("g", [q, m], [g], ["q", "payload"], ["g"]),
        christoffel=ca.Function("christoffel", [q, m], [flat], ["q", "payload"], ["c"]),
        h=ca.Function("h", [q, v, m], [h], ["q", "v", "payload"], ["h"]),
        Cw=ca.Function("Cw", [q, v, w, m], [Cw], ["q", "v", "w", "payload"], ["Cw"]),
    )

__all__ = ["inertia_coefficients", "inertia_matrix", "gravity_coefficients", "gravity_vector", "with_armature",
           "christoffel", "coriolis_matrix", "Dynamics", "model_terms", "velocity_terms", "build_dynamics"]

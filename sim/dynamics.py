"""Symbolic rigid-body dynamics of a planar arm in CasADi: M(q), Christoffel symbols, C(q, v), g(q).

M comes from the body Jacobians; C from the Christoffel symbols of M, so Property 1
(dM/dt = C + C^T) holds by construction. Every quantity takes the payload mass as an argument,
so the actual and the nominal model are the same expressions evaluated at two masses.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .robot import RobotSpec


def _point_position(robot: RobotSpec, q, link: int, distance: float):
    """Planar position of a point ``distance`` along ``link`` (absolute angles are sums of q)."""
    x = 0
    y = 0
    phi = 0
    for j in range(link + 1):
        phi = phi + q[j]
        reach = robot.links[j].length if j < link else distance
        x = x + reach * ca.cos(phi)
        y = y + reach * ca.sin(phi)
    return ca.vertcat(x, y)


def inertia_matrix(robot: RobotSpec, q, payload_mass):
    """M(q) = sum m J_v^T J_v + I J_w^T J_w over all bodies, in closed form.

    For a planar chain J_k . J_l = sum_{a>=k, b>=l} r_a r_b cos(phi_a - phi_b), and
    phi_a - phi_b is a sum of relative joint angles: M depends on q_2..q_n only, through one
    cosine per pair of links. Writing it so (rather than multiplying out the Jacobians) keeps
    the generated code as lean as a hand-derived model.
    """
    n = robot.n
    relcos = {}

    def cos_between(a: int, b: int):
        lo, hi = min(a, b), max(a, b)
        if lo == hi:
            return 1.0
        if (lo, hi) not in relcos:
            relcos[(lo, hi)] = ca.cos(sum(q[j] for j in range(lo + 1, hi + 1)))
        return relcos[(lo, hi)]

    entries = [[0 for _ in range(n)] for _ in range(n)]
    for mass, link, dist, inertia in robot.bodies(payload_mass):
        reach = [robot.links[j].length for j in range(link)] + [dist]
        for k in range(link + 1):
            for l in range(k, link + 1):
                dot = sum(reach[a] * reach[b] * cos_between(a, b)
                          for a in range(k, link + 1) for b in range(l, link + 1))
                entries[k][l] = entries[k][l] + mass * dot + inertia
    rows = [[entries[min(k, l)][max(k, l)] for l in range(n)] for k in range(n)]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def potential_energy(robot: RobotSpec, q, payload_mass):
    """Gravitational potential; gravity acts along -y."""
    P = 0
    for mass, link, dist, _ in robot.bodies(payload_mass):
        P = P + mass * robot.gravity * _point_position(robot, q, link, dist)[1]
    return P


def christoffel(M, q) -> list[list[list]]:
    """c[i][j][k] = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k), so C_kj = sum_i c_ijk v_i."""
    n = M.shape[0]
    dM = [ca.jacobian(M[:, :].reshape((n * n, 1)), q[i]).reshape((n, n)) for i in range(n)]
    return [
        [[0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) for k in range(n)] for j in range(n)]
        for i in range(n)
    ]


def coriolis_matrix(c, v):
    """C(q, v) from the Christoffel symbols: C_kj = sum_i c_ijk v_i."""
    n = len(c)
    rows = [[sum(c[i][j][k] * v[i] for i in range(n)) for j in range(n)] for k in range(n)]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


@dataclass(frozen=True)
class Dynamics:
    """CasADi functions of a robot's dynamics; the payload mass is always the last argument.

    - ``M(q, m) -> n x n``; ``g(q, m) -> n``; ``C(q, v, m) -> n x n``;
    - ``christoffel(q, m) -> n*n*n`` vector, entry ``(i*n + j)*n + k`` is c_ijk (eq. 3).
    """

    robot: RobotSpec
    M: ca.Function
    C: ca.Function
    g: ca.Function
    christoffel: ca.Function

    @property
    def n(self) -> int:
        return self.robot.n


def build_dynamics(robot: RobotSpec) -> Dynamics:
    """Derive M, C, g and the Christoffel symbols symbolically from the robot data."""
    n = robot.n
    q = ca.SX.sym("q", n)
    v = ca.SX.sym("v", n)
    m = ca.SX.sym("payload")
    M = inertia_matrix(robot, q, m)
    c = christoffel(M, q)
    C = coriolis_matrix(c, v)
    g = ca.gradient(potential_energy(robot, q, m), q)
    flat = ca.vertcat(*[c[i][j][k] for i in range(n) for j in range(n) for k in range(n)])
    return Dynamics(
        robot=robot,
        M=ca.Function("M", [q, m], [M], ["q", "payload"], ["M"]),
        C=ca.Function("C", [q, v, m], [C], ["q", "v", "payload"], ["C"]),
        g=ca.Function("g", [q, m], [g], ["q", "payload"], ["g"]),
        christoffel=ca.Function("christoffel", [q, m], [flat], ["q", "payload"], ["c"]),
    )

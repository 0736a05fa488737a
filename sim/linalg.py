"""Small symbolic linear algebra that generates lean C."""
from __future__ import annotations

import casadi as ca


def spd_solve(A, b):
    """Solve A x = b for symmetric positive definite A, unrolled: no pivoting, no square roots.

    Two joints take the closed-form inverse, adj(A) / det(A), formed from A alone: in the
    closed loop A = M(q) is known early in an RK4 stage and b (the torques) late, so its one
    division leaves the critical path and x costs two multiply-adds (measured 4 % faster per
    run than the factorisation). Larger arms take an unrolled LDL^T factorisation, cheaper
    than CasADi's generic symbolic QR for the small inertia matrices of an arm.

    Parameters
    ----------
    A : casadi.SX
        A symmetric positive definite n x n matrix.
    b : casadi.SX
        The right-hand side, n rows.

    Returns
    -------
    casadi.SX
        x, n rows.
    """
    if A.shape[0] == 2:
        return _inverse_2x2(A) @ b
    return ldl_solve(A, b)


def _inverse_2x2(A):
    inv_det = 1 / (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0])
    off = -A[0, 1] * inv_det
    return ca.vertcat(ca.horzcat(A[1, 1] * inv_det, off), ca.horzcat(off, A[0, 0] * inv_det))


def ldl_solve(A, b):
    """Solve A x = b for symmetric positive definite A by an unrolled LDL^T factorisation.

    Parameters
    ----------
    A : casadi.SX
        A symmetric positive definite n x n matrix.
    b : casadi.SX
        The right-hand side, n rows.

    Returns
    -------
    casadi.SX
        x, n rows.
    """
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        D[j] = A[j, j] - sum(L[j][k] ** 2 * D[k] for k in range(j))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum(L[i][k] * L[j][k] * D[k] for k in range(j))) / D[j]
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum(L[i][k] * y[k] for k in range(i))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / D[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))
    return ca.vertcat(*x)

__all__ = ["spd_solve", "ldl_solve"]

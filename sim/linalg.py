"""Small symbolic linear algebra that generates lean C."""
from __future__ import annotations

import casadi as ca


def spd_solve(A, b):
    """Solve A x = b for symmetric positive definite A by an unrolled LDL^T factorisation.

    No pivoting and no square roots: cheaper than CasADi's generic symbolic QR for the small
    inertia matrices of an arm, and exact for any SPD matrix.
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

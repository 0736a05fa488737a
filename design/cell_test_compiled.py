"""The branch and bound's cell test (``design.refine``) in compiled C: per cell, in plain loops,
in a fixed order of operations, the same mathematics as the numpy reference in ``design.refine``.

For a cell with centre c, S(c) and the affine enclosure of S over the cell (S(x) in
S0' + sum_i G_i eps_i + [-R, R], S0 = S0' - S(c); ``design.affine_compiled`` computes it), and a
level mu, the kernel (``CELL_TEST_SOURCE``) returns

- ``lam``: lambda_min(S(c)), by cyclic Jacobi rotations (the lower triangle of S(c), as LAPACK's
  eigvalsh reads it); -inf where S(c) is not finite;
- ``proved``: S(x) - mu I > 0 on the whole cell, by the tip-first factorisation S(c) - mu I =
  U diag(D) U^T (``design.refine``'s module docstring), P = U^-1 (back substitution, exact zeros
  below the diagonal) and
  E^ = |P S0 P^T| + sum_i |P G_i P^T| + |P| R |P|^T + |P A P^T - diag(D)| + 1e-13 |P| (|S(c)| + |mu| + W) |P|^T
  (A = S(c) - mu I, W = |S0| + sum_i |G_i| + R): proved when every pivot is > 0, lam > mu and a
  rigorous upper bound of ||D^-1/2 E^ D^-1/2||_2 is below 1 - 1e-9;
- ``plain``: for a cell not proved, lam - (Jacobi's error bound) - (an upper bound of ||W||_2),
  a guaranteed lower bound of lambda_min(S(x)) over the cell (Weyl), then the larger of it and
  the bound the cell inherited; a proved cell gets the inherited bound (it retires);
- ``split``: the dimension to halve, scored as the numpy reference scores it (the linear terms'
  weight in that norm, the remainder shared out by half width); 0 for a proved cell.

Why every quantity that enters a guarantee is a rigorous bound of its exact value (u = 2^-53):

- *The proof.* P is the computed inverse, but it is an exactly invertible unit triangular matrix,
  so S(x) - mu I = P^-1 (P (S(x) - mu I) P^T) P^-T and positivity is that of the congruent matrix
  diag(D) + Delta + P (S(x) - S(c)) P^T with Delta = P A_exact P^T - diag(D) exact. Every matrix
  product of the test is computed as sums of products in a fixed order; for a signed product
  X -> P X P^T the computed value is within gamma_{2n} |P| |X| |P|^T of the exact one (gamma_k =
  k u / (1 - k u), Higham's bound for inner products), and A itself is within u |A| of A_exact. The
  signed products are those of S0, of every G_i and of A, and |S0| + sum |G_i| <= W, |A| <= |S(c)|
  + |mu| entrywise, so 1e-13 |P| (|S(c)| + |mu| + W) |P|^T covers all their rounding (gamma_{2n} <
  1e-13 for n <= 16, the largest n the kernel accepts). The rest of E^ is sums of nonnegative
  terms, each computed within gamma_m relative (m < 4n + rows + 8, below 1e-12 for every size
  accepted), as are F = E^ scaled by D^-1/2 on both sides (three roundings per entry) and the
  power iteration below. |F~| <= F entrywise for F~ = D^-1/2 (Delta + P (S(x) - S(c)) P^T) D^-1/2
  gives ||F~||_2 <= rho(Fs), Fs = max(F, F^T), and ||F~||_2 < 1 is D + ... > 0 (scaled Weyl).
  rho(Fs) <= max_i (Fs x)_i / x_i for any positive x (Collatz-Wielandt); x comes from power
  iterations, and the computed ratio, padded by (1 + 1e-12) + 1e-300 (the gamma_m above, twice),
  is compared with 1 - 1e-9: a True is proved whatever x is.
- *The plain bound.* lambda_min(S(x)) >= lambda_min(S(c)) - ||S(x) - S(c)||_2 >=
  lambda_min(S(c)) - rho(max(W, W^T)) (|S(x) - S(c)| <= W entrywise). rho is bounded above by the
  same Collatz-Wielandt ratio, padded the same way. lambda_min(S(c)) is bounded below by Jacobi's
  result minus its error: each rotation applied in floating point is an exact orthogonal
  similarity of a matrix perturbed by at most 8 u ||A||_F (its cosine and sine within a few u of
  an exact rotation's, each updated entry two products and a sum), so k rotations move the
  eigenvalues by at most 8 k u ||S(c)||_F (1 + 8 k u); the final off-diagonal part moves them by at
  most its Frobenius norm (Weyl). The pad, (8 k + 4) u (1 + 1e-12) ||S(c)||_F + ||off||_F, is
  computed per cell (k counted).
- *lam* itself (the centre's value: a sample, which lowers mu when below it) need not be a bound;
  Jacobi's eigenvalues agree with LAPACK's to a few u ||S(c)||_F.

Differences from the numpy reference, none of which weakens a bound: the diagonal of the
factorisation's residual is |(P A P^T)_ii - D_i| (numpy's ||.| - |D_i||, the same when both are
positive, which every cell that can be proved has); the rounding term also covers W (the signed
products of S0 and G_i, whose rounding numpy leaves to the 1e-9 margin); the plain bound is padded
for Jacobi's error; and the norms are Collatz-Wielandt bounds where numpy takes LAPACK's
eigenvalue and pads it. The results agree with numpy's to about 1e-12 (tests/design/
test_cell_test_compiled.py); a cell whose ||F|| lies within about 1e-9 of the limit may be decided
differently.

Every cell's arithmetic is its own, in loops of fixed order, without allocation (the work arrays
are on the stack, n <= 16): cells are taken 8 at a time side by side, so that the loops over them
vectorise, but no operation mixes two cells, and a cell that is done (a Jacobi sweep that moved
nothing, a power iteration that decided) is left as it is while the others go on. So the results
are the same on every machine and whatever else is in the batch (unlike BLAS, whose kernels differ
by CPU), compiled with ``CELL_TEST_FLAGS`` (no FMA contraction, no fast-math) and
``isa_flags()``, through ``sim.compile.load_library`` (cached under the source's hash; libm only).
Without a C compiler ``cell_test_compiled`` returns None and ``design.refine`` uses its numpy
reference.

The cell test is a kernel of its own rather than fused into the affine one
(``design.affine_compiled``): that kernel serves every function and equals numpy's enclosures bit
for bit, which a fused test would have to re-prove; the enclosure passes through numpy only as
arrays handed from one library to the other (a few MB per batch, read once), and the test can be
checked against the numpy reference on the very same enclosures.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from ..sim.compile import loaded_once, optional_library

from .affine import AffineEnclosure
from .affine_compiled import FLAGS, isa_flags

MAX_SIZE = 16
"""The largest matrix the kernel accepts (n x n); larger ones go to the numpy reference."""

CELL_TEST_SOURCE = r'''
/* The branch and bound's cell test of design/refine.py, per cell, in plain loops of fixed order
 * (design/cell_test_compiled.py's docstring gives the argument that every bound is rigorous).
 * Cells are taken LANES at a time, side by side (array[k * LANES + l]: entry k of lane l's
 * matrix), so that the loops over the lanes vectorise; every lane's arithmetic is its own, the
 * same operations in the same order whatever the other lanes hold (a lane that is done is left
 * as it is while the others go on). */
#include <math.h>

#define EXPORT __attribute__((visibility("default")))
#define NMAX 16
#define LANES 8
#define U_ROUND 1.1102230246251565e-16  /* 2^-53 */
#define FOR_L for (int l = 0; l < LANES; l++)

/* rho(Fs[l]) of nonnegative symmetric matrices (lanes), bounded above by the Collatz-Wielandt
 * ratio max_i (Fs x)_i / x_i after power iterations from ones, padded by (1 + 1e-12) + 1e-300. A
 * lane stops when its padded ratio is below ``limit``, when its Rayleigh quotient (a lower bound
 * of rho, up to rounding) shows the ratio can never get there (limit > 0), when the ratio is
 * within 1e-9 (limit > 0: the ratio is then within 1e-9 of rho, which the numpy reference decides
 * alike but within 1e-6 of the limit) or 1e-11 (a norm) of the quotient, or after 200 steps; a
 * lane not ``wanted`` is not computed (inf).
 * out[l]: the smallest padded ratio seen (NaN for a NaN entry). */
static void perron_upper(int n, const double *Fs, double limit, const int *wanted, double *out) {
    double x[NMAX * LANES], y[NMAX * LANES], best[LANES], upper[LANES], xy[LANES], xx[LANES], top[LANES];
    int done[LANES], nan_[LANES];
    const double gap = limit > 0 ? 1e-9 : 1e-11;  /* a decision near the limit; a norm to within 1e-11 */
    FOR_L { best[l] = INFINITY; done[l] = !wanted[l]; }
    for (int i = 0; i < n; i++) FOR_L x[i * LANES + l] = 1.0;
    for (int it = 0; it < 200; it++) {
        FOR_L { upper[l] = 0.0; xy[l] = 0.0; xx[l] = 0.0; top[l] = 0.0; nan_[l] = 0; }
        for (int i = 0; i < n; i++) {
            double s[LANES];
            FOR_L s[l] = 0.0;
            for (int j = 0; j < n; j++) {
                const double *f = Fs + (i * n + j) * LANES, *xj = x + j * LANES;
                FOR_L s[l] += f[l] * xj[l];
            }
            FOR_L {
                double v = s[l], ratio = v / x[i * LANES + l];
                y[i * LANES + l] = v;
                nan_[l] |= !(v <= INFINITY);
                upper[l] = ratio > upper[l] ? ratio : upper[l];
                xy[l] += x[i * LANES + l] * v;
                xx[l] += x[i * LANES + l] * x[i * LANES + l];
                top[l] = v > top[l] ? v : top[l];
            }
        }
        int active = 0;
        FOR_L {
            if (done[l]) continue;
            if (nan_[l]) { best[l] = NAN; done[l] = 1; continue; }
            double padded = upper[l] * (1.0 + 1e-12) + 1e-300;
            best[l] = padded < best[l] ? padded : best[l];
            double lower = xy[l] / xx[l];
            if (best[l] < limit || (limit > 0 && lower * (1.0 - 1e-12) > limit)
                || upper[l] - lower <= gap * upper[l] || top[l] == 0.0) { done[l] = 1; continue; }
            active = 1;
            for (int i = 0; i < n; i++) {
                double v = y[i * LANES + l] / top[l];
                x[i * LANES + l] = v > 1e-200 ? v : 1e-200;  /* positive: the ratio bounds rho for any positive x */
            }
        }
        if (!active) break;
    }
    FOR_L out[l] = best[l];
}

/* lambda_min of symmetric matrices (lanes; a = their entries, both triangles, overwritten) by
 * cyclic Jacobi rotations in Rutishauser's form (the two updated entries of each other row from
 * the old ones, the diagonal by t a_pq). A rotation whose a_pq is at most 1e-20 ||S||_F is the
 * identity (t = 0: every update adds an exact zero), so a lane none of whose rotations moved in a
 * sweep stays as it is while the others go on. pad[l]: the bound on its error,
 * (8 k + 4) u (1 + 1e-12) ||S||_F + ||off||_F, k its rotations. */
static void jacobi_min(int n, double *a, double *lam, double *pad) {
    double norm2[LANES], tiny[LANES], rotations[LANES], t_[LANES], s_[LANES], tau_[LANES];
    FOR_L { norm2[l] = 0.0; rotations[l] = 0.0; }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) FOR_L norm2[l] += a[(i * n + j) * LANES + l] * a[(i * n + j) * LANES + l];
    FOR_L tiny[l] = 1e-20 * sqrt(norm2[l]);  /* a smaller a_pq is left: it counts in ||off||_F */
    for (int sweep = 0; sweep < 60; sweep++) {
        /* done when no lane has an a_pq past its threshold (a sweep would move nothing) */
        int open_ = 0;
        for (int p = 0; p < n - 1; p++)
            for (int q = p + 1; q < n; q++) FOR_L open_ |= fabs(a[(p * n + q) * LANES + l]) > tiny[l];
        if (!open_) break;
        double moved = 0.0;
        for (int p = 0; p < n - 1; p++)
            for (int q = p + 1; q < n; q++) {
                double *Apq = a + (p * n + q) * LANES, *Aqp = a + (q * n + p) * LANES;
                double *App = a + (p * n + p) * LANES, *Aqq = a + (q * n + q) * LANES;
                FOR_L {
                    double apq = Apq[l], app = App[l], aqq = Aqq[l];
                    int go = fabs(apq) > tiny[l];
                    double theta = (aqq - app) / (2.0 * apq);  /* (inf or NaN where apq is 0: not used) */
                    double at = fabs(theta);
                    /* (past 1e150, theta^2 would overflow: t ~ 1 / (2 theta)) */
                    double t = at < 1e150 ? 1.0 / (at + sqrt(theta * theta + 1.0)) : 0.5 / at;
                    t = theta < 0 ? -t : t;
                    t = go ? t : 0.0;
                    double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                    t_[l] = t;
                    s_[l] = s;
                    tau_[l] = s / (1.0 + c);
                    App[l] = app - t * apq;
                    Aqq[l] = aqq + t * apq;
                    Apq[l] = go ? 0.0 : apq;
                    Aqp[l] = go ? 0.0 : apq;
                    rotations[l] += go ? 1.0 : 0.0;
                    moved += go ? 1.0 : 0.0;
                }
                for (int k = 0; k < n; k++) {
                    if (k == p || k == q) continue;
                    double *Akp = a + (k * n + p) * LANES, *Apk = a + (p * n + k) * LANES;
                    double *Akq = a + (k * n + q) * LANES, *Aqk = a + (q * n + k) * LANES;
                    FOR_L {
                        double g = Akp[l], h = Akq[l];
                        double gp = g - s_[l] * (h + g * tau_[l]), hq = h + s_[l] * (g - h * tau_[l]);
                        Akp[l] = gp;
                        Apk[l] = gp;
                        Akq[l] = hq;
                        Aqk[l] = hq;
                    }
                }
            }
        if (moved == 0.0) break;
    }
    FOR_L {
        double off2 = 0.0, m = a[l];
        for (int p = 0; p < n; p++)
            for (int q = 0; q < n; q++)
                if (p != q) off2 += a[(p * n + q) * LANES + l] * a[(p * n + q) * LANES + l];
        for (int i = 1; i < n; i++) {
            double v = a[(i * n + i) * LANES + l];
            m = v < m ? v : m;
        }
        lam[l] = m;
        pad[l] = (8.0 * rotations[l] + 4.0) * U_ROUND * (1.0 + 1e-12) * sqrt(norm2[l]) * (1.0 + 1e-12)
                 + sqrt(off2) * (1.0 + 1e-12);
    }
}

/* out = P X P^T (lanes) for unit upper triangular P (its strict upper part in P, zeros below);
 * with ``absolute``, |P| X |P|^T */
static void congruence(int n, const double *P, const double *X, double *out, int absolute) {
    double t[NMAX * NMAX * LANES];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s[LANES];
            FOR_L s[l] = X[(i * n + j) * LANES + l];
            for (int k = i + 1; k < n; k++) {
                const double *p = P + (i * n + k) * LANES, *x = X + (k * n + j) * LANES;
                if (absolute) FOR_L s[l] += fabs(p[l]) * x[l];
                else FOR_L s[l] += p[l] * x[l];
            }
            FOR_L t[(i * n + j) * LANES + l] = s[l];
        }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s[LANES];
            FOR_L s[l] = t[(i * n + j) * LANES + l];
            for (int k = j + 1; k < n; k++) {
                const double *p = P + (j * n + k) * LANES, *x = t + (i * n + k) * LANES;
                if (absolute) FOR_L s[l] += x[l] * fabs(p[l]);
                else FOR_L s[l] += x[l] * p[l];
            }
            FOR_L out[(i * n + j) * LANES + l] = s[l];
        }
}

static int all_finite(long m, const double *v) {
    for (long k = 0; k < m; k++)
        if (!isfinite(v[k])) return 0;
    return 1;
}

/* For each of ``count`` cells: Sc (n x n, row-major), centre and R (the enclosure's, n x n as
 * numpy reshapes them), G (rows x n x n), use[rows] (a row that may be skipped when it is all
 * zero), split_dims[dims], half[count x dims], inherited[count]. Out: proved, lam, plain, split.
 * Returns 0, or -1 for a size it does not take. */
EXPORT int gainbench_cell_test(long count, int n, int rows, int dims, const double *Sc, const double *centre,
                               const double *G, const double *R, double mu, const unsigned char *use,
                               const unsigned char *split_dims, const double *half, const double *inherited,
                               unsigned char *proved, double *lam_out, double *plain_out, long *split_out) {
    if (n < 1 || n > NMAX || dims > NMAX * NMAX || rows < 0) return -1;
    const int nn = n * n;
    const double limit = 1.0 - 1e-9;
    for (long b0 = 0; b0 < count; b0 += LANES) {
        const int lanes = count - b0 < LANES ? (int)(count - b0) : LANES;
        double S[NMAX * NMAX * LANES], S0[NMAX * NMAX * LANES], W[NMAX * NMAX * LANES], A[NMAX * NMAX * LANES];
        double P[NMAX * NMAX * LANES], E[NMAX * NMAX * LANES], X[NMAX * NMAX * LANES], Y[NMAX * NMAX * LANES];
        double D[NMAX * LANES], s[NMAX * LANES], weight[NMAX * NMAX * LANES];
        double lam[LANES], pad[LANES], rest[LANES], norm[LANES];
        int finite_S[LANES], finite_W[LANES], ok[LANES], pivots[LANES], is_proved[LANES];
        /* the lanes' S(c), S0 = centre - S(c), R; a lane past the batch or with S(c) not finite
         * computes on the identity (its results are replaced below) */
        FOR_L {
            long b = b0 + l;
            finite_S[l] = l < lanes && all_finite(nn, Sc + b * nn);
            for (int k = 0; k < nn; k++) {
                double v = finite_S[l] ? Sc[b * nn + k] : (k % (n + 1) == 0 ? 1.0 : 0.0);
                S[k * LANES + l] = v;
                S0[k * LANES + l] = l < lanes ? centre[b * nn + k] - Sc[b * nn + k] : 0.0;
                W[k * LANES + l] = fabs(S0[k * LANES + l]);
                Y[k * LANES + l] = l < lanes ? R[b * nn + k] : 0.0;  /* R */
            }
        }
        /* lam: lambda_min(S(c)) from its lower triangle, as LAPACK reads it, and Jacobi's error bound */
        for (int i = 0; i < n; i++)
            for (int j = 0; j <= i; j++) FOR_L {
                A[(i * n + j) * LANES + l] = S[(i * n + j) * LANES + l];
                A[(j * n + i) * LANES + l] = S[(i * n + j) * LANES + l];
            }
        jacobi_min(n, A, lam, pad);
        /* tip-first LDL of A = S(c) - mu I (L overwritten; U's strict upper part into P) */
        for (int k = 0; k < nn; k++) FOR_L A[k * LANES + l] = S[k * LANES + l];
        for (int i = 0; i < n; i++) FOR_L A[(i * n + i) * LANES + l] = S[(i * n + i) * LANES + l] - mu;
        for (int k = 0; k < nn; k++) FOR_L { E[k * LANES + l] = A[k * LANES + l]; X[k * LANES + l] = 0.0; }
        FOR_L ok[l] = finite_S[l];
        for (int k = n - 1; k >= 0; k--) {
            FOR_L {
                double d = E[(k * n + k) * LANES + l];
                int good = d > 0 && isfinite(d);
                ok[l] &= good;
                D[k * LANES + l] = ok[l] ? d : 1.0;  /* a lane that failed goes on with 1 (its results are replaced) */
            }
            for (int i = 0; i < k; i++)
                FOR_L X[(i * n + k) * LANES + l] = E[(i * n + k) * LANES + l] / D[k * LANES + l];
            for (int i = 0; i < k; i++)
                for (int j = 0; j < k; j++)
                    FOR_L E[(i * n + j) * LANES + l] -= X[(i * n + k) * LANES + l] * E[(j * n + k) * LANES + l];
        }
        FOR_L pivots[l] = ok[l];
        /* P = U^-1 by back substitution (unit upper triangular): row i of P from the rows below */
        for (int k = 0; k < nn; k++) FOR_L P[k * LANES + l] = 0.0;
        for (int i = n - 1; i >= 0; i--)
            for (int j = i + 1; j < n; j++) {
                double v[LANES];
                FOR_L v[l] = -X[(i * n + j) * LANES + l];
                for (int k = i + 1; k < j; k++)
                    FOR_L v[l] -= X[(i * n + k) * LANES + l] * P[(k * n + j) * LANES + l];
                FOR_L P[(i * n + j) * LANES + l] = v[l];
            }
        for (int i = 0; i < n; i++) FOR_L s[i * LANES + l] = 1.0 / sqrt(D[i * LANES + l]);
        /* E^ = |P A P^T - diag D| + 1e-13 |P| (|S(c)| + |mu| + W) |P|^T + |P S0 P^T| + sum |P G_i P^T| + |P| R |P|^T */
        congruence(n, P, A, X, 0);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) FOR_L {
                double v = X[(i * n + j) * LANES + l];
                E[(i * n + j) * LANES + l] = fabs(i == j ? v - D[i * LANES + l] : v);
            }
        congruence(n, P, S0, X, 0);
        for (int k = 0; k < nn; k++) FOR_L E[k * LANES + l] += fabs(X[k * LANES + l]);
        /* the rows of G, each gathered into the lanes once: W += |G_i| (W = |S0| + sum |G_i| + R in
         * that order), then its terms of E^ */
        const double *gl[LANES];
        FOR_L gl[l] = G + (b0 + (l < lanes ? l : 0)) * rows * nn;
        for (int r = 0; r < rows; r++) {
            int zero = 1;
            for (int k = 0; k < nn; k++) {
                FOR_L {
                    double g = l < lanes ? gl[l][r * nn + k] : 0.0;
                    A[k * LANES + l] = g;
                    W[k * LANES + l] += fabs(g);
                }
            }
            if (!use[r])
                for (int k = 0; k < nn * LANES; k++) zero &= A[k] == 0.0;
            if (!use[r] && zero) {  /* an exact zero in every lane: its terms are zeros */
                if (r < dims) FOR_L weight[r * LANES + l] = 0.0;
                continue;
            }
            congruence(n, P, A, X, 0);
            double w[LANES];
            FOR_L w[l] = 0.0;
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) FOR_L {
                    double v = fabs(X[(i * n + j) * LANES + l]);
                    E[(i * n + j) * LANES + l] += v;
                    double t = v * s[i * LANES + l] * s[j * LANES + l];
                    w[l] += t * t;
                }
            if (r < dims) FOR_L weight[r * LANES + l] = sqrt(w[l]);
        }
        congruence(n, P, Y, X, 1);  /* |P| R |P|^T */
        FOR_L rest[l] = 0.0;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) FOR_L {
                double v = X[(i * n + j) * LANES + l];
                E[(i * n + j) * LANES + l] += v;
                double t = v * s[i * LANES + l] * s[j * LANES + l];
                rest[l] += t * t;
            }
        FOR_L rest[l] = sqrt(rest[l]);
        FOR_L {
            int f = 1;
            for (int k = 0; k < nn; k++) {
                W[k * LANES + l] += Y[k * LANES + l];
                f &= isfinite(W[k * LANES + l]) != 0;
            }
            finite_W[l] = f;
        }
        /* the rounding of the signed products: 1e-13 |P| (|S(c)| + |mu| + W) |P|^T */
        for (int k = 0; k < nn; k++)
            FOR_L A[k * LANES + l] = 1e-13 * ((fabs(S[k * LANES + l]) + fabs(mu)) + W[k * LANES + l]);
        congruence(n, P, A, X, 1);
        for (int k = 0; k < nn; k++) FOR_L E[k * LANES + l] += X[k * LANES + l];
        /* F = D^-1/2 E^ D^-1/2 and Fs = max(F, F^T) (into A) */
        int any = 0, wanted[LANES];
        FOR_L {
            int f = 1;
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) {
                    double v = E[(i * n + j) * LANES + l] * s[i * LANES + l] * s[j * LANES + l];
                    A[(i * n + j) * LANES + l] = v;
                    f &= isfinite(v) != 0;
                }
            ok[l] &= f;
            is_proved[l] = 0;
            wanted[l] = ok[l] && lam[l] > mu;
            any |= wanted[l];
        }
        if (any) {
            for (int i = 0; i < n; i++)
                for (int j = 0; j < i; j++) FOR_L {
                    double u = A[(i * n + j) * LANES + l], v = A[(j * n + i) * LANES + l];
                    double f = u > v ? u : v;
                    A[(i * n + j) * LANES + l] = f;
                    A[(j * n + i) * LANES + l] = f;
                }
            perron_upper(n, A, limit, wanted, norm);
            FOR_L is_proved[l] = ok[l] && lam[l] > mu && norm[l] < limit;
        }
        /* the plain bound of the cells not proved: lam - Jacobi's error - ||W||, W's symmetric part's maximum */
        int plain_needed = 0;
        FOR_L {
            wanted[l] = l < lanes && !is_proved[l] && finite_W[l] && finite_S[l];
            plain_needed |= wanted[l];
        }
        if (plain_needed) {
            for (int i = 0; i < n; i++)
                for (int j = 0; j <= i; j++) FOR_L {
                    double u = W[(i * n + j) * LANES + l], v = W[(j * n + i) * LANES + l];
                    double f = u > v ? u : v;
                    f = finite_W[l] ? f : 0.0;
                    A[(i * n + j) * LANES + l] = f;
                    A[(j * n + i) * LANES + l] = f;
                }
            perron_upper(n, A, -1.0, wanted, norm);
        }
        for (int l = 0; l < lanes; l++) {
            long b = b0 + l;
            const double *hb = half + b * dims;
            proved[b] = (unsigned char)is_proved[l];
            lam_out[b] = finite_S[l] ? lam[l] : -INFINITY;
            double plain = -INFINITY;
            if (!is_proved[l] && finite_W[l] && finite_S[l]) plain = (lam[l] - pad[l]) - norm[l];
            plain_out[b] = plain > inherited[b] ? plain : inherited[b];
            /* the split: where the linear terms weigh most, the remainder shared out by width (a
             * lane whose pivots failed: the numpy reference's NaN weights, 0, and remainder, 1e300) */
            long best = 0;
            if (!is_proved[l]) {
                double total = 0.0, top = -INFINITY;
                for (int r = 0; r < dims; r++) total += split_dims[r] ? hb[r] : 0.0;
                total = total > 1e-300 ? total : 1e-300;
                double rest_ = pivots[l] && isfinite(rest[l]) ? rest[l] : 1e300;
                for (int r = 0; r < dims; r++) {
                    double share = (split_dims[r] ? hb[r] : 0.0) / total;
                    double wr = pivots[l] && r < rows ? weight[r * LANES + l] : 0.0;
                    double score = (isfinite(wr) ? wr : 0.0) + rest_ * share;
                    if (!(split_dims[r] && hb[r] > 0)) score = -1.0;
                    if (score > top) { top = score; best = r; }
                }
            }
            split_out[b] = best;
        }
    }
    return 0;
}
'''
"""The cell test's C source (one library for every function: sizes are arguments)."""

CELL_TEST_FLAGS = FLAGS + ("-fno-math-errno",)
"""``design.affine_compiled.FLAGS`` (no FMA contraction, no fast-math) and ``-fno-math-errno``
(sqrt need not set errno, so the loops over the Jacobi lanes vectorise; no result changes)."""

_LIBRARY = "gainbench_cell_test"
_ENTRY = "gainbench_cell_test"


@dataclass(frozen=True)
class CellTest:
    """What the cell test says of each cell of a batch."""

    proved: np.ndarray  # bool: S(x) - mu I > 0 proved on the whole cell
    lam: np.ndarray  # lambda_min(S(c)) at the centre (-inf where S(c) is not finite)
    plain: np.ndarray  # a guaranteed lower bound of lambda_min over the cell (the inherited one if larger)
    split: np.ndarray  # intp: the dimension to halve (0 for a proved cell)


def cell_test_library() -> ctypes.CDLL | None:
    """The cell test's library from the compile cache, built there first when no library its
    record vouches for is there (``sim.compile.load_library``).

    Returns
    -------
    ctypes.CDLL or None
        The loaded library, compiled with ``FLAGS`` and ``isa_flags()``; None without a C
        compiler.
    """
    return optional_library(_LIBRARY, CELL_TEST_SOURCE, CELL_TEST_FLAGS + isa_flags())


@loaded_once
def _entry():
    """The kernel's entry point, typed; None without a C compiler."""
    lib = cell_test_library()
    if lib is None:
        return None
    fn = lib[_ENTRY]
    doubles = np.ctypeslib.ndpointer(np.float64, flags="C")
    bytes_ = np.ctypeslib.ndpointer(np.uint8, flags="C")
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_long, ctypes.c_int, ctypes.c_int, ctypes.c_int, doubles, doubles, doubles, doubles,
                   ctypes.c_double, bytes_, bytes_, doubles, doubles, bytes_, doubles, doubles,
                   np.ctypeslib.ndpointer(np.int64, flags="C")]
    return fn


def prepare_cell_test() -> bool:
    """Load (building it first if the cache lacks it) the cell test's library now, so that its
    compilation is never charged to a refinement.

    Returns
    -------
    bool
        Whether the compiled cell test is available.
    """
    return _entry() is not None


def cell_test_compiled(Sc: np.ndarray, enclosure: AffineEnclosure, mu: float, split_dims: np.ndarray,
                       half: np.ndarray, inherited: np.ndarray) -> CellTest | None:
    """The cell test of a batch of cells by the compiled kernel (the module's docstring says what
    it computes and why it is sound).

    Parameters
    ----------
    Sc : numpy.ndarray
        S at the cells' centres, (cells, n, n).
    enclosure : AffineEnclosure
        The affine enclosure of vec S over the cells (outputs n * n, as ``design.refine`` reshapes
        them).
    mu : float
        The level to prove lambda_min above.
    split_dims : numpy.ndarray
        bool, (dims,): the dimensions a cell may be halved across (those S depends on).
    half : numpy.ndarray
        The cells' half widths, (cells, dims).
    inherited : numpy.ndarray
        The plain bounds the cells inherited, (cells,).

    Returns
    -------
    CellTest or None
        Per cell: proved, lam, plain (never below the inherited bound) and the split dimension;
        None without a C compiler or for a matrix larger than ``MAX_SIZE``.
    """
    count, n = Sc.shape[0], Sc.shape[1]
    entry = _entry() if n <= MAX_SIZE else None
    if entry is None:
        return None
    dims = len(split_dims)
    G = np.ascontiguousarray(enclosure.coefficients, dtype=float)
    rows = G.shape[1]
    use = np.ones(rows, dtype=np.uint8)
    use[:min(rows, dims)] = np.asarray(split_dims[:rows], dtype=np.uint8)
    proved = np.zeros(count, dtype=np.uint8)
    lam, plain, split = np.empty(count), np.empty(count), np.empty(count, dtype=np.int64)
    status = entry(count, n, rows, dims, np.ascontiguousarray(Sc, dtype=float),
                   np.ascontiguousarray(enclosure.centre, dtype=float), G,
                   np.ascontiguousarray(enclosure.radius, dtype=float), float(mu), use,
                   np.ascontiguousarray(split_dims, dtype=np.uint8), np.ascontiguousarray(half, dtype=float),
                   np.ascontiguousarray(inherited, dtype=float), proved, lam, plain, split)
    if status != 0:
        return None
    return CellTest(proved.astype(bool), lam, plain, split.astype(np.intp))


__all__ = ["CELL_TEST_FLAGS", "CELL_TEST_SOURCE", "MAX_SIZE", "CellTest", "cell_test_compiled", "cell_test_library",
           "prepare_cell_test"]

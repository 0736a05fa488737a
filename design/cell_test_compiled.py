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
  1e-13 for n <= 32, the largest n the kernel accepts). The rest of E^ is sums of nonnegative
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

Everything is per cell, in loops of fixed order, without allocation (the work arrays are on the
stack, n <= 32), so the results are the same on every machine (unlike BLAS, whose kernels differ
by CPU), compiled with ``design.affine_compiled.FLAGS`` (no FMA contraction, no fast-math) and
``isa_flags()``, through ``sim.compile.load_library`` (cached under the source's hash; libm only).
Without a C compiler ``cell_test_compiled`` returns None and ``design.refine`` uses its numpy
reference.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..sim.compile import find_compiler, load_library

from .affine import AffineEnclosure
from .affine_compiled import FLAGS, isa_flags

MAX_SIZE = 32
"""The largest matrix the kernel accepts (n x n); larger ones go to the numpy reference."""

CELL_TEST_SOURCE = r'''
/* The branch and bound's cell test of design/refine.py, per cell, in plain loops of fixed order
 * (design/cell_test_compiled.py's docstring gives the argument that every bound is rigorous). */
#include <math.h>

#define EXPORT __attribute__((visibility("default")))
#define NMAX 32
#define U_ROUND 1.1102230246251565e-16  /* 2^-53 */

/* rho(Fs) of the nonnegative symmetric Fs (n x n, row-major) bounded above by the Collatz-Wielandt
 * ratio after power iterations from ones. Stops when the padded ratio is below ``limit`` (returns
 * it), when the Rayleigh quotient (a lower bound of rho, up to rounding) shows the ratio can never
 * get there (limit > 0), or when the ratio is within 1e-13 of the quotient; at most 200 steps.
 * Returns the padded upper bound (a NaN entry gives NaN). */
static double perron_upper(int n, const double *Fs, double limit) {
    double x[NMAX], y[NMAX], best = INFINITY;
    for (int i = 0; i < n; i++) x[i] = 1.0;
    for (int it = 0; it < 200; it++) {
        double upper = 0.0, xy = 0.0, xx = 0.0, top = 0.0;
        for (int i = 0; i < n; i++) {
            const double *row = Fs + i * n;
            double s = 0.0;
            for (int j = 0; j < n; j++) s += row[j] * x[j];
            y[i] = s;
            if (!(s <= INFINITY)) return NAN;
            double ratio = s / x[i];
            if (ratio > upper) upper = ratio;
            xy += x[i] * s;
            xx += x[i] * x[i];
            if (s > top) top = s;
        }
        double padded = upper * (1.0 + 1e-12) + 1e-300;
        if (padded < best) best = padded;
        double lower = xy / xx;
        if (best < limit) return best;
        if (limit > 0 && lower * (1.0 - 1e-12) > limit) return best;
        if (upper - lower <= 1e-13 * upper) return best;
        if (top == 0.0) return best;
        for (int i = 0; i < n; i++) {
            double v = y[i] / top;
            x[i] = v > 1e-200 ? v : 1e-200;  /* positive: the ratio bounds rho for any positive x */
        }
    }
    return best;
}

/* lambda_min of LANES symmetric matrices S[l] (their lower triangles) by cyclic Jacobi rotations
 * in Rutishauser's form (the two updated entries of each other row from the old ones, the
 * diagonal by t a_pq), the matrices side by side so that the loops over them vectorise. Each
 * matrix is rotated exactly as it would be alone: a rotation whose a_pq is at most
 * 1e-20 ||S[l]||_F is the identity (t = 0: every update adds an exact zero), and a matrix none of
 * whose rotations moved in a sweep stays as it is while the others go on. pad[l]: the bound on
 * its error, (8 k + 4) u (1 + 1e-12) ||S[l]||_F + ||off||_F, k its rotations. Lanes past ``lanes``
 * are zero matrices. */
#define LANES 8
static void jacobi_min(int n, int lanes, const double *const *S, double *lam, double *pad) {
    double a[NMAX * NMAX * LANES];
    double norm2[LANES], tiny[LANES], rotations[LANES], t_[LANES], s_[LANES], tau_[LANES];
    for (int l = 0; l < LANES; l++) { norm2[l] = 0.0; rotations[l] = 0.0; }
    for (int i = 0; i < n; i++)
        for (int j = 0; j <= i; j++)
            for (int l = 0; l < LANES; l++) {
                double v = l < lanes ? S[l][i * n + j] : 0.0;
                a[(i * n + j) * LANES + l] = v;
                a[(j * n + i) * LANES + l] = v;
                norm2[l] += (i == j ? 1.0 : 2.0) * v * v;
            }
    for (int l = 0; l < LANES; l++) tiny[l] = 1e-20 * sqrt(norm2[l]);  /* a smaller a_pq is left: it counts in ||off||_F */
    for (int sweep = 0; sweep < 60; sweep++) {
        double moved = 0.0;
        for (int p = 0; p < n - 1; p++)
            for (int q = p + 1; q < n; q++) {
                double *Apq = a + (p * n + q) * LANES, *Aqp = a + (q * n + p) * LANES;
                double *App = a + (p * n + p) * LANES, *Aqq = a + (q * n + q) * LANES;
                for (int l = 0; l < LANES; l++) {
                    double apq = Apq[l], app = App[l], aqq = Aqq[l];
                    int go = fabs(apq) > tiny[l];
                    double theta = (aqq - app) / (2.0 * apq);  /* (inf or NaN where apq is 0: not used) */
                    double at = fabs(theta);
                    double t = at < 1e150 ? 1.0 / (at + sqrt(theta * theta + 1.0)) : 0.5 / at;  /* theta^2 would overflow */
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
                    for (int l = 0; l < LANES; l++) {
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
    for (int l = 0; l < lanes; l++) {
        double off2 = 0.0, m = a[l];
        for (int p = 0; p < n; p++)
            for (int q = 0; q < n; q++)
                if (p != q) off2 += a[(p * n + q) * LANES + l] * a[(p * n + q) * LANES + l];
        for (int i = 1; i < n; i++) {
            double v = a[(i * n + i) * LANES + l];
            if (v < m) m = v;
        }
        lam[l] = m;
        pad[l] = (8.0 * rotations[l] + 4.0) * U_ROUND * (1.0 + 1e-12) * sqrt(norm2[l]) * (1.0 + 1e-12)
                 + sqrt(off2) * (1.0 + 1e-12);
    }
}

/* out = P X P^T for unit upper triangular P (its strict upper part in P, zeros below) */
static void congruence(int n, const double *P, const double *X, double *out) {
    double t[NMAX * NMAX];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = X[i * n + j];
            for (int k = i + 1; k < n; k++) s += P[i * n + k] * X[k * n + j];
            t[i * n + j] = s;
        }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = t[i * n + j];
            for (int l = j + 1; l < n; l++) s += t[i * n + l] * P[j * n + l];
            out[i * n + j] = s;
        }
}

/* out = |P| X |P|^T for nonnegative X */
static void abs_congruence(int n, const double *P, const double *X, double *out) {
    double t[NMAX * NMAX];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = X[i * n + j];
            for (int k = i + 1; k < n; k++) s += fabs(P[i * n + k]) * X[k * n + j];
            t[i * n + j] = s;
        }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = t[i * n + j];
            for (int l = j + 1; l < n; l++) s += t[i * n + l] * fabs(P[j * n + l]);
            out[i * n + j] = s;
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
    const long nn = (long)n * n;
    const double limit = 1.0 - 1e-9;
    double group_lam[LANES], group_pad[LANES];
    for (long b = 0; b < count; b++) {
        const double *S = Sc + b * nn, *C = centre + b * nn, *Rb = R + b * nn, *Gb = G + b * rows * nn;
        const double *hb = half + b * dims;
        if (b % LANES == 0) {  /* lambda_min of the next LANES centres' finite matrices at once */
            const double *which[LANES];
            long slot[LANES];
            int lanes = 0;
            for (long c = b; c < b + LANES && c < count; c++) {
                slot[c - b] = -1;
                if (all_finite(nn, Sc + c * nn)) { slot[c - b] = lanes; which[lanes++] = Sc + c * nn; }
            }
            double l_[LANES], p_[LANES];
            if (lanes) jacobi_min(n, lanes, which, l_, p_);
            for (long c = b; c < b + LANES && c < count; c++) {
                group_lam[c - b] = slot[c - b] < 0 ? -INFINITY : l_[slot[c - b]];
                group_pad[c - b] = slot[c - b] < 0 ? 0.0 : p_[slot[c - b]];
            }
        }
        double S0[NMAX * NMAX], W[NMAX * NMAX], A[NMAX * NMAX], P[NMAX * NMAX], E[NMAX * NMAX], X[NMAX * NMAX];
        double D[NMAX], s[NMAX], weight[NMAX * NMAX];
        int finite_S = all_finite(nn, S);
        /* lam, and Jacobi's error bound */
        double pad = group_pad[b % LANES], lam = group_lam[b % LANES];
        /* S0 = centre - S(c); W = |S0| + sum |G_i| + R */
        int finite_W = 1;
        for (long k = 0; k < nn; k++) {
            S0[k] = C[k] - S[k];
            W[k] = fabs(S0[k]);
        }
        for (int r = 0; r < rows; r++) {
            const double *g = Gb + r * nn;
            for (long k = 0; k < nn; k++) W[k] += fabs(g[k]);
        }
        for (long k = 0; k < nn; k++) {
            W[k] += Rb[k];
            finite_W &= isfinite(W[k]) != 0;
        }
        /* tip-first LDL of A = S(c) - mu I (A is overwritten; U's strict upper part in P first) */
        for (long k = 0; k < nn; k++) A[k] = S[k];
        for (int i = 0; i < n; i++) A[i * n + i] = S[i * n + i] - mu;
        double L[NMAX * NMAX];
        for (long k = 0; k < nn; k++) L[k] = A[k];
        for (long k = 0; k < nn; k++) P[k] = 0.0;
        int pivots = 1;
        for (int k = n - 1; k >= 0; k--) {
            D[k] = L[k * n + k];
            if (!(D[k] > 0) || !isfinite(D[k])) { pivots = 0; break; }
            for (int i = 0; i < k; i++) P[i * n + k] = L[i * n + k] / D[k];
            for (int i = 0; i < k; i++)
                for (int j = 0; j < k; j++) L[i * n + j] -= P[i * n + k] * L[j * n + k];
        }
        int ok = pivots && finite_S;
        if (ok) {
            /* P = U^-1 by back substitution (unit upper triangular): row i of P from the rows below */
            double Ui[NMAX * NMAX];
            for (long k = 0; k < nn; k++) Ui[k] = P[k];
            for (long k = 0; k < nn; k++) P[k] = 0.0;
            for (int i = n - 1; i >= 0; i--)
                for (int j = i + 1; j < n; j++) {
                    double v = -Ui[i * n + j];
                    for (int k = i + 1; k < j; k++) v -= Ui[i * n + k] * P[k * n + j];
                    P[i * n + j] = v;
                }
            for (int i = 0; i < n; i++) s[i] = 1.0 / sqrt(D[i]);
        } else {
            for (int i = 0; i < n; i++) s[i] = NAN;
        }
        double rest = NAN;
        for (int r = 0; r < dims; r++) weight[r] = NAN;
        int is_proved = 0;
        if (ok) {
            /* E^ = |P A P^T - diag D| + 1e-13 |P| (|S(c)| + |mu| + W) |P|^T + |P S0 P^T| + sum |P G_i P^T| + |P| R |P|^T */
            congruence(n, P, A, X);
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) E[i * n + j] = fabs(i == j ? X[i * n + j] - D[i] : X[i * n + j]);
            for (long k = 0; k < nn; k++) X[k] = 1e-13 * ((fabs(S[k]) + fabs(mu)) + W[k]);
            abs_congruence(n, P, X, A);  /* A is free now */
            for (long k = 0; k < nn; k++) E[k] += A[k];
            congruence(n, P, S0, X);
            for (long k = 0; k < nn; k++) E[k] += fabs(X[k]);
            for (int r = 0; r < rows; r++) {
                const double *g = Gb + r * nn;
                if (!use[r]) {
                    int zero = 1;
                    for (long k = 0; k < nn; k++) zero &= g[k] == 0.0;
                    if (zero) {
                        if (r < dims) weight[r] = 0.0;
                        continue;
                    }
                }
                congruence(n, P, g, X);
                double w = 0.0;
                for (int i = 0; i < n; i++)
                    for (int j = 0; j < n; j++) {
                        double v = fabs(X[i * n + j]);
                        E[i * n + j] += v;
                        double t = v * s[i] * s[j];
                        w += t * t;
                    }
                if (r < dims) weight[r] = sqrt(w);
            }
            abs_congruence(n, P, Rb, X);
            double rr = 0.0;
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) {
                    E[i * n + j] += X[i * n + j];
                    double t = X[i * n + j] * s[i] * s[j];
                    rr += t * t;
                }
            rest = sqrt(rr);
            /* F = D^-1/2 E^ D^-1/2, Fs = max(F, F^T) */
            int finite_F = 1;
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) {
                    double f = E[i * n + j] * s[i] * s[j];
                    A[i * n + j] = f;
                    finite_F &= isfinite(f) != 0;
                }
            if (finite_F && lam > mu) {
                for (int i = 0; i < n; i++)
                    for (int j = 0; j < i; j++) {
                        double f = A[i * n + j] > A[j * n + i] ? A[i * n + j] : A[j * n + i];
                        A[i * n + j] = f;
                        A[j * n + i] = f;
                    }
                is_proved = perron_upper(n, A, limit) < limit;
            }
        }
        proved[b] = (unsigned char)is_proved;
        lam_out[b] = lam;
        double plain = -INFINITY;
        if (!is_proved && finite_W && finite_S) {
            for (int i = 0; i < n; i++)
                for (int j = 0; j < i; j++) {
                    double w = W[i * n + j] > W[j * n + i] ? W[i * n + j] : W[j * n + i];
                    X[i * n + j] = w;
                    X[j * n + i] = w;
                }
            for (int i = 0; i < n; i++) X[i * n + i] = W[i * n + i];
            plain = (lam - pad) - perron_upper(n, X, -1.0);
        }
        plain_out[b] = plain > inherited[b] ? plain : inherited[b];
        /* the split: where the linear terms weigh most, the remainder shared out by width */
        long best = 0;
        if (!is_proved) {
            double total = 0.0, top = -INFINITY;
            for (int r = 0; r < dims; r++) total += split_dims[r] ? hb[r] : 0.0;
            total = total > 1e-300 ? total : 1e-300;
            double rest_ = isfinite(rest) ? rest : 1e300;
            for (int r = 0; r < dims; r++) {
                double share = (split_dims[r] ? hb[r] : 0.0) / total;
                double score = (isfinite(weight[r]) ? weight[r] : 0.0) + rest_ * share;
                if (!(split_dims[r] && hb[r] > 0)) score = -1.0;
                if (score > top) { top = score; best = r; }
            }
        }
        split_out[b] = best;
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
    if find_compiler() is None:
        return None
    return load_library(_LIBRARY, CELL_TEST_SOURCE, CELL_TEST_FLAGS + isa_flags())


@lru_cache(maxsize=1)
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


__all__ = ["CELL_TEST_FLAGS", "CELL_TEST_SOURCE", "MAX_SIZE", "CellTest", "cell_test_compiled", "cell_test_library", "prepare_cell_test"]

"""Affine-arithmetic enclosures of CasADi SX functions in compiled C: ``design.affine``'s rules,
bit for bit, about two orders of magnitude faster.

``design.affine.affine_enclose`` interprets a function's instruction list with numpy, a few
array operations per instruction; over the cells of a branch and bound that is most of a
certificate's time. Here one C kernel (``KERNEL_SOURCE``) performs exactly the same rules, in
the same order, with the same rounding margins and the same interval fallbacks inside them
(the tangent of sin where the interval is narrower, 1/x's straddling case, |x|'s chord),
looping over blocks of boxes in C. The instruction list is data: the kernel is compiled once
(``gcc -O2 -ffp-contract=off``, never ``-ffast-math``: no contraction into FMAs, no
reassociation), cached in the project's compile cache folder under the SHA-256 of its source,
compiler and flags (``sim.compile.load_library``: the simulator's checks and locks), and serves
every function. Sums of |G| follow numpy's pairwise summation,
so the enclosures equal numpy's bit for bit (the tests check it on the certificate's
functions); soundness is therefore exactly ``design.affine``'s. The kernel stores, per form, only
the rows of G of the symbols the form depends on (known from the instruction list; the other rows
are exactly zero, and skipping a zero in a sum of |G| or a product is exact); where numpy's rules
would make such a zero NaN (times a factor that is not finite) it stores every row as numpy does.
The one difference left is the sign of a zero coefficient, which no result tells apart (G enters
only through |G|, sums and products).

A function with an operation that has no affine rule (``design.affine`` evaluates those in
interval arithmetic on a new noise symbol), or a machine without a C compiler, is handed to
``design.affine.affine_enclose`` unchanged.

The same instruction list also drives a point evaluator (``POINT_SOURCE``, ``evaluate_compiled``):
the function's values at many points by CasADi's own rule for each operation on doubles, bit for
bit the values of CasADi's virtual machine, an order of magnitude faster than its ``map`` and
without a compiler run per function (the branch and bound's functions change with every stage of
the SDP bound; one library serves them all).
"""
from __future__ import annotations

import ctypes
import platform
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..sim.compile import loaded_once, optional_library

from .affine import UNIT_ROUNDOFF, AffineEnclosure, affine_enclose

FLAGS = ("-O2", "-ftree-vectorize", "-fvect-cost-model=dynamic", "-fPIC", "-shared", "-fvisibility=hidden",
         "-ffp-contract=off", "-fno-fast-math")
"""The kernel's compiler flags: no FMA contraction and no fast-math, so every operation rounds as
numpy's (vectorising the loops over boxes changes no result: each box's operations are its own)."""

KERNEL_SOURCE = r'''
/* The affine-arithmetic rules of design/affine.py, in C: one kernel, compiled once, that walks
 * any CasADi SX instruction list (passed as arrays) over blocks of boxes. Every rule performs
 * the same IEEE double operations in the same order as the numpy interpreter (no -ffast-math,
 * no FMA contraction), so the enclosures are bit for bit the same. Sums of |G| follow numpy's
 * pairwise summation (np.add.reduce over a contiguous axis). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define EXPORT __attribute__((visibility("default")))

enum { K_INPUT, K_OUTPUT, K_CONST, K_ASSIGN, K_ADD, K_SUB, K_MUL, K_NEG, K_TWICE, K_SQ, K_SIN, K_COS,
       K_INV, K_DIV, K_FABS };

#define BLOCK 128

static const double HALF_PI = 1.5707963267948966;  /* math.pi / 2 */
static const double NEG_HALF_PI = -1.5707963267948966;  /* -math.pi / 2 */
static const double TWO_PI = 6.283185307179586;  /* 2.0 * math.pi */

/* np.minimum / np.maximum: a NaN in either argument gives NaN */
static inline double nmin(double a, double b) { return (a < b || a != a) ? a : b; }
static inline double nmax(double a, double b) { return (a > b || a != a) ? a : b; }
/* np.sign */
static inline double nsign(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : (x == 0 ? 0.0 : x)); }

/* numpy's pairwise_sum of a[0..n) (stride s), started from -0.0 as np.add.reduce is */
static double pairwise(const double *a, long n, long s) {
    if (n < 8) {
        double res = -0.0;
        for (long i = 0; i < n; i++) res += a[i * s];
        return res;
    } else if (n <= 128) {
        double r[8], res;
        long i;
        for (int j = 0; j < 8; j++) r[j] = a[j * s];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++) r[j] += a[(i + j) * s];
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) res += a[i * s];
        return res;
    } else {
        long n2 = n / 2;
        n2 -= n2 % 8;
        return pairwise(a, n2, s) + pairwise(a + n2 * s, n - n2, s);
    }
}

/* One form over a block: c, r, mag (BLOCK each) then G (d rows of BLOCK); has_g: G is not None.
 * mask: the rows of G that are stored; every other row is exactly zero (0.0 or -0.0, which no
 * result tells apart: G enters only through |G|, sums and products) and is neither written nor
 * read (ROW gives a row of zeros for it). A row is a symbol the form depends on, known from the
 * instruction list alone; an operation that would turn a zero row into something else (0 times a
 * factor that is not finite: NaN) stores every row, exactly as numpy computes them. With more
 * than 64 symbols every row is stored. */
typedef struct { double *c, *r, *mag, *G; int has_g; unsigned long long mask; } Form;

typedef struct { long nb; int d; double margin; double *rho_a, *rho_b, *tmp, *acc, *zero; unsigned long long all; } Ctx;

#define G_(f, j) ((f)->G + (long)(j) * BLOCK)
/* row j of form f: stored, or zeros */
#define BIT(m, j) ((j) >= 64 || (((m) >> (j)) & 1ULL))
#define HAS(x, f, j) BIT((f)->mask, j)
#define ROW(x, f, j) (HAS(x, f, j) ? (const double *)G_(f, j) : (const double *)(x)->zero)

/* whether every factor[b] is finite: 0 * factor is then 0 and a zero row stays one */
static inline int finite_all(long nb, const double *factor) {
    int ok = 1;
    for (long b = 0; b < nb; b++) ok &= isfinite(factor[b]) != 0;
    return ok;
}

/* rho = sum |G_i| + r */
static void spread(const Ctx *x, const Form *a, double *rho) {
    long nb = x->nb;
    int d = x->d;
    if (!a->has_g) {
        for (long b = 0; b < nb; b++) rho[b] = a->r[b];
        return;
    }
    /* a zero row adds +0.0 to a sum of |.| (>= +0.0, or NaN): nothing; skipping it is exact */
    if (d < 8) {
        for (long b = 0; b < nb; b++) rho[b] = -0.0;
        for (int j = 0; j < d; j++) {
            if (!HAS(x, a, j)) continue;
            const double *g = G_(a, j);
            for (long b = 0; b < nb; b++) rho[b] += fabs(g[b]);
        }
    } else if (d <= 128) {
        /* pairwise's 8 accumulators, each a row of the block */
        double *acc = x->acc;
        long i;
        for (int j = 0; j < 8; j++) {
            const double *g = ROW(x, a, j);
            for (long b = 0; b < nb; b++) acc[j * BLOCK + b] = fabs(g[b]);
        }
        for (i = 8; i < d - (d % 8); i += 8)
            for (int j = 0; j < 8; j++) {
                if (!HAS(x, a, i + j)) continue;
                const double *g = G_(a, i + j);
                for (long b = 0; b < nb; b++) acc[j * BLOCK + b] += fabs(g[b]);
            }
        for (long b = 0; b < nb; b++)
            rho[b] = ((acc[b] + acc[BLOCK + b]) + (acc[2 * BLOCK + b] + acc[3 * BLOCK + b]))
                     + ((acc[4 * BLOCK + b] + acc[5 * BLOCK + b]) + (acc[6 * BLOCK + b] + acc[7 * BLOCK + b]));
        for (; i < d; i++) {
            if (!HAS(x, a, i)) continue;
            const double *g = G_(a, i);
            for (long b = 0; b < nb; b++) rho[b] += fabs(g[b]);
        }
    } else {
        double *t = x->tmp;  /* d values of one box */
        for (long b = 0; b < nb; b++) {
            for (int j = 0; j < d; j++) t[j] = fabs(G_(a, j)[b]);
            rho[b] = pairwise(t, d, 1);
        }
    }
    for (long b = 0; b < nb; b++) rho[b] = rho[b] + a->r[b];
}

/* a point: G None and r == 0 (constant-derived forms hold one value for every box) */
static inline int is_point(const Form *a) { return !a->has_g && a->r[0] == 0; }

static void add(const Ctx *x, const Form *a, const Form *q, Form *o, int sub) {
    long nb = x->nb;
    /* a row zero in both operands is zero in the result (0 + 0, 0 - 0) */
    unsigned long long m = (a->has_g ? a->mask : 0) | (q->has_g ? q->mask : 0);
    for (int j = 0; j < x->d; j++) {
        if (!BIT(m, j)) continue;
        double *go = G_(o, j);
        if (a->has_g && q->has_g) {
            const double *ga = ROW(x, a, j), *gq = ROW(x, q, j);
            if (sub) for (long b = 0; b < nb; b++) go[b] = ga[b] - gq[b];
            else for (long b = 0; b < nb; b++) go[b] = ga[b] + gq[b];
        } else if (a->has_g) {
            memcpy(go, G_(a, j), nb * sizeof(double));
        } else if (q->has_g) {
            const double *gq = G_(q, j);
            if (sub) for (long b = 0; b < nb; b++) go[b] = -gq[b];
            else for (long b = 0; b < nb; b++) go[b] = gq[b];
        }
    }
    o->has_g = a->has_g || q->has_g;
    o->mask = m;
    for (long b = 0; b < nb; b++) {
        double c = sub ? a->c[b] - q->c[b] : a->c[b] + q->c[b];
        double mag = a->mag[b] + q->mag[b];
        o->r[b] = (a->r[b] + q->r[b]) + x->margin * mag;
        o->c[b] = c;
        o->mag[b] = mag;
    }
}

/* k a for k one value per box (a pointer) */
static void scale(const Ctx *x, const Form *a, const double *k, Form *o) {
    long nb = x->nb;
    unsigned long long m = 0;
    if (a->has_g) {
        m = (a->mask == x->all || finite_all(nb, k)) ? a->mask : x->all;
        for (int j = 0; j < x->d; j++) {
            if (!BIT(m, j)) continue;
            const double *ga = ROW(x, a, j);
            double *go = G_(o, j);
            for (long b = 0; b < nb; b++) go[b] = ga[b] * k[b];
        }
    }
    o->has_g = a->has_g;
    o->mask = m;
    for (long b = 0; b < nb; b++) {
        double ak = fabs(k[b]);
        double mag = ak * a->mag[b];
        o->r[b] = ak * a->r[b] + x->margin * mag;
        o->c[b] = a->c[b] * k[b];
        o->mag[b] = mag;
    }
}

static void scale_by(const Ctx *x, const Form *a, double k, Form *o) {
    double *t = x->tmp;
    for (long b = 0; b < x->nb; b++) t[b] = k;
    scale(x, a, t, o);
}

static void mul(const Ctx *x, const Form *a, const Form *q, Form *o) {
    long nb = x->nb;
    if (is_point(a)) { scale(x, q, a->c, o); return; }
    if (is_point(q)) { scale(x, a, q->c, o); return; }
    spread(x, a, x->rho_a);
    spread(x, q, x->rho_b);
    /* a zero row stays zero when the centres it is multiplied by are finite */
    unsigned long long m = (a->has_g ? a->mask : 0) | (q->has_g ? q->mask : 0);
    if (m != x->all && !((!q->has_g || finite_all(nb, a->c)) && (!a->has_g || finite_all(nb, q->c))))
        m = x->all;
    for (int j = 0; j < x->d; j++) {
        if (!BIT(m, j)) continue;
        double *go = G_(o, j);
        if (a->has_g && q->has_g) {
            const double *ga = ROW(x, a, j), *gq = ROW(x, q, j);
            for (long b = 0; b < nb; b++) go[b] = gq[b] * a->c[b] + ga[b] * q->c[b];
        } else if (q->has_g) {
            const double *gq = ROW(x, q, j);
            for (long b = 0; b < nb; b++) go[b] = gq[b] * a->c[b];
        } else if (a->has_g) {
            const double *ga = ROW(x, a, j);
            for (long b = 0; b < nb; b++) go[b] = ga[b] * q->c[b];
        }
    }
    o->has_g = a->has_g || q->has_g;
    o->mask = a->has_g || q->has_g ? m : 0;
    for (long b = 0; b < nb; b++) {
        double r = (fabs(a->c[b]) * q->r[b] + fabs(q->c[b]) * a->r[b]) + x->rho_a[b] * x->rho_b[b];
        double mag = a->mag[b] * q->mag[b];
        o->r[b] = r + x->margin * mag;
        o->c[b] = a->c[b] * q->c[b];
        o->mag[b] = mag;
    }
}

static void sq(const Ctx *x, const Form *a, Form *o) {
    long nb = x->nb;
    double *rho = x->rho_a;
    spread(x, a, rho);
    unsigned long long m = 0;
    if (a->has_g) {
        int ok = 1;
        for (long b = 0; b < nb; b++) ok &= isfinite(2 * a->c[b]) != 0;
        m = (a->mask == x->all || ok) ? a->mask : x->all;
        for (int j = 0; j < x->d; j++) {
            if (!BIT(m, j)) continue;
            const double *ga = ROW(x, a, j);
            double *go = G_(o, j);
            for (long b = 0; b < nb; b++) go[b] = ga[b] * (2 * a->c[b]);
        }
    }
    o->has_g = a->has_g;
    o->mask = m;
    for (long b = 0; b < nb; b++) {
        double half = 0.5 * rho[b] * rho[b];
        double c = a->c[b] * a->c[b] + half;
        double r = 2 * fabs(a->c[b]) * a->r[b] + half;
        double mag = a->mag[b] * a->mag[b];
        o->r[b] = r + x->margin * mag;
        o->c[b] = c;
        o->mag[b] = mag;
    }
}

/* interval._sin */
static inline void interval_sin(double lo, double hi, double *out_lo, double *out_hi) {
    double s_lo = sin(lo), s_hi = sin(hi);
    double l = nmin(s_lo, s_hi), h = nmax(s_lo, s_hi);
    double peak = HALF_PI + TWO_PI * ceil((lo - HALF_PI) / TWO_PI);
    double trough = NEG_HALF_PI + TWO_PI * ceil((lo + HALF_PI) / TWO_PI);
    int wide = (hi - lo) >= TWO_PI;
    *out_hi = ((peak <= hi) || wide) ? 1.0 : h;
    *out_lo = ((trough <= hi) || wide) ? -1.0 : l;
}

static void sine(const Ctx *x, const Form *a, double shift, Form *o) {
    long nb = x->nb;
    double *rho = x->rho_a, *slope = x->rho_b;
    spread(x, a, rho);
    /* first pass: per-box scalars; the G scaling needs slope and whether the box went plain */
    double *plain = x->tmp;
    for (long b = 0; b < nb; b++) {
        double c = a->c[b] + shift;
        double s = sin(c), sl = cos(c);
        double remainder = 0.5 * rho[b] * rho[b] * nmin(1.0, fabs(s) + rho[b]);
        double r = fabs(sl) * a->r[b] + remainder;
        double lo, hi;
        interval_sin(c - rho[b], c + rho[b], &lo, &hi);
        int p = 0.5 * (hi - lo) <= r;
        if (p) { s = 0.5 * (lo + hi); r = 0.5 * (hi - lo); }
        slope[b] = sl;
        plain[b] = p;
        o->c[b] = s;
        o->r[b] = r + x->margin * 1.0;
        o->mag[b] = 1.0;
    }
    unsigned long long m = 0;
    if (a->has_g) {
        int ok = 1;  /* a zero row stays zero where the box went plain or the slope is finite */
        for (long b = 0; b < nb; b++) ok &= (plain[b] != 0) | (isfinite(slope[b]) != 0);
        m = (a->mask == x->all || ok) ? a->mask : x->all;
        for (int j = 0; j < x->d; j++) {
            if (!BIT(m, j)) continue;
            const double *ga = ROW(x, a, j);
            double *go = G_(o, j);
            for (long b = 0; b < nb; b++) go[b] = plain[b] != 0 ? 0.0 : ga[b] * slope[b];
        }
    }
    o->has_g = a->has_g;
    o->mask = m;
}

static void inv(const Ctx *x, const Form *a, Form *o) {
    long nb = x->nb;
    double *rho = x->rho_a, *slope = x->rho_b, *str = x->tmp;
    spread(x, a, rho);
    for (long b = 0; b < nb; b++) {
        double c0 = a->c[b];
        double lo = c0 - rho[b], hi = c0 + rho[b];
        double far = c0 >= 0 ? hi : lo, near = c0 >= 0 ? lo : hi;
        double sl = -1.0 / (far * far);
        double e0 = 1.0 / far - sl * far, e1 = 1.0 / near - sl * near;
        double zeta = 0.5 * (e0 + e1), delta = 0.5 * fabs(e1 - e0);
        int s = (lo <= 0) && (hi >= 0);
        double c = s ? 0.0 : sl * c0 + zeta;
        double r = s ? INFINITY : fabs(sl) * a->r[b] + delta;
        double mag = s ? INFINITY : 1.0 / nmax(fabs(near), 1e-300);
        slope[b] = sl;
        str[b] = s;
        o->r[b] = r + x->margin * mag;
        o->c[b] = c;
        o->mag[b] = mag;
    }
    unsigned long long m = 0;
    if (a->has_g) {
        int ok = 1;  /* a zero row stays zero where the box went plain or the slope is finite */
        for (long b = 0; b < nb; b++) ok &= (str[b] != 0) | (isfinite(slope[b]) != 0);
        m = (a->mask == x->all || ok) ? a->mask : x->all;
        for (int j = 0; j < x->d; j++) {
            if (!BIT(m, j)) continue;
            const double *ga = ROW(x, a, j);
            double *go = G_(o, j);
            for (long b = 0; b < nb; b++) go[b] = str[b] != 0 ? 0.0 : ga[b] * slope[b];
        }
    }
    o->has_g = a->has_g;
    o->mask = m;
}

static void fabs_(const Ctx *x, const Form *a, Form *o) {
    long nb = x->nb;
    double *rho = x->rho_a, *alpha = x->rho_b;
    spread(x, a, rho);
    for (long b = 0; b < nb; b++) {
        double c0 = a->c[b];
        double lo = c0 - rho[b], hi = c0 + rho[b];
        int s = (lo < 0) && (hi > 0);
        double al = s ? (hi + lo) / (hi - lo) : nsign(c0);
        double delta = s ? 0.5 * hi * (1 - al) : 0.0;
        double r = fabs(al) * a->r[b] + delta;
        alpha[b] = al;
        o->r[b] = r + x->margin * a->mag[b];
        o->c[b] = al * c0 + delta;
        o->mag[b] = a->mag[b];
    }
    unsigned long long m = 0;
    if (a->has_g) {
        m = (a->mask == x->all || finite_all(nb, alpha)) ? a->mask : x->all;
        for (int j = 0; j < x->d; j++) {
            if (!BIT(m, j)) continue;
            const double *ga = ROW(x, a, j);
            double *go = G_(o, j);
            for (long b = 0; b < nb; b++) go[b] = ga[b] * alpha[b];
        }
    }
    o->has_g = a->has_g;
    o->mask = m;
}

static void copy_form(const Ctx *x, const Form *a, Form *o) {
    long nb = x->nb;
    memcpy(o->c, a->c, nb * sizeof(double));
    memcpy(o->r, a->r, nb * sizeof(double));
    memcpy(o->mag, a->mag, nb * sizeof(double));
    if (a->has_g)
        for (int j = 0; j < x->d; j++)
            if (HAS(x, a, j)) memcpy(G_(o, j), G_(a, j), nb * sizeof(double));
    o->has_g = a->has_g;
    o->mask = a->has_g ? a->mask : 0;
}

/* The walk: instructions k = 0..n_ins-1 with kind[k], arg0[k], arg1[k] (work slots), out[k]
 * (a work slot, or for K_OUTPUT the column of the stacked outputs), index[k] (K_INPUT: the
 * input's entry) and value[k] (K_CONST). lo, hi: (boxes, n_in); centre, radius: (boxes, m);
 * coefficients: (boxes, d, m), zero on entry. Returns 0, or -1 when out of memory. */
EXPORT int gainbench_affine_walk(long n_ins, const int *kind, const int *arg0, const int *arg1, const int *out,
                                 const int *index, const double *value, long n_slots, int d, long n_in, long m,
                                 long boxes, const double *lo, const double *hi, double margin, double *centre,
                                 double *coefficients, double *radius) {
    long per = (3 + (long)d) * BLOCK;
    long total_slots = n_slots + 2;  /* two scratch forms: a result before it replaces its slot, 1/b of a division */
    long tail = 11 * BLOCK + (d > BLOCK ? d : BLOCK);  /* rho_a, rho_b, acc (8 rows), tmp; then a zero row */
    double *work = malloc(sizeof(double) * (per * total_slots + tail + BLOCK));
    Form *forms = malloc(sizeof(Form) * total_slots);
    if (!work || !forms) { free(work); free(forms); return -1; }
    for (long s = 0; s < total_slots; s++) {
        double *base = work + s * per;
        forms[s].c = base; forms[s].r = base + BLOCK; forms[s].mag = base + 2 * BLOCK;
        forms[s].G = base + 3 * BLOCK; forms[s].has_g = 0; forms[s].mask = 0;
    }
    double *extra = work + per * total_slots;
    for (long b = 0; b < BLOCK; b++) extra[tail + b] = 0.0;
    Ctx x = {0, d, margin, extra, extra + BLOCK, extra + 11 * BLOCK, extra + 3 * BLOCK, extra + tail,
             d >= 64 ? ~0ULL : (1ULL << d) - 1};
    for (long start = 0; start < boxes; start += BLOCK) {
        long nb = boxes - start < BLOCK ? boxes - start : BLOCK;
        x.nb = nb;
        for (long k = 0; k < n_ins; k++) {
            Form *scratch = &forms[n_slots], *a = &forms[arg0[k]], *q = &forms[arg1[k]];
            Form *o = scratch;
            switch (kind[k]) {
            case K_INPUT: {
                long i = index[k];
                for (long b = 0; b < nb; b++) {
                    double l = lo[(start + b) * n_in + i], h = hi[(start + b) * n_in + i];
                    o->c[b] = 0.5 * (l + h);
                    o->r[b] = 0.0;
                    o->mag[b] = fabs(l) + fabs(h);
                }
                o->mask = d > 64 ? x.all : 1ULL << i;  /* its own symbol's row; the others zero */
                for (int j = 0; j < d; j++) {
                    if (!HAS(&x, o, j)) continue;
                    double *g = G_(o, j);
                    if (j == i)
                        for (long b = 0; b < nb; b++)
                            g[b] = 0.5 * (hi[(start + b) * n_in + i] - lo[(start + b) * n_in + i]);
                    else
                        for (long b = 0; b < nb; b++) g[b] = 0.0;
                }
                o->has_g = 1;
                break;
            }
            case K_OUTPUT: {
                long col = out[k];
                for (long b = 0; b < nb; b++) {
                    centre[(start + b) * m + col] = a->c[b];
                    radius[(start + b) * m + col] = a->r[b];
                }
                if (a->has_g)
                    for (int j = 0; j < d; j++) {
                        if (!HAS(&x, a, j)) continue;  /* zero on entry, and zero */
                        for (long b = 0; b < nb; b++)
                            coefficients[((start + b) * d + j) * m + col] = G_(a, j)[b];
                    }
                continue;  /* writes no slot */
            }
            case K_CONST:
                for (long b = 0; b < nb; b++) { o->c[b] = value[k]; o->r[b] = 0.0; o->mag[b] = fabs(value[k]); }
                o->has_g = 0;
                o->mask = 0;
                break;
            case K_ASSIGN: copy_form(&x, a, o); break;
            case K_ADD: add(&x, a, q, o, 0); break;
            case K_SUB: add(&x, a, q, o, 1); break;
            case K_MUL: mul(&x, a, q, o); break;
            case K_NEG: scale_by(&x, a, -1.0, o); break;
            case K_TWICE: scale_by(&x, a, 2.0, o); break;
            case K_SQ: sq(&x, a, o); break;
            case K_SIN: sine(&x, a, 0.0, o); break;
            case K_COS: sine(&x, a, HALF_PI, o); break;
            case K_INV: inv(&x, a, o); break;
            case K_FABS: fabs_(&x, a, o); break;
            case K_DIV:
                if (is_point(q) && q->c[0] != 0) {
                    double *t = x.rho_b;  /* 1.0 / b.c: scale reads it before it writes rho */
                    for (long b = 0; b < nb; b++) t[b] = 1.0 / q->c[b];
                    scale(&x, a, t, o);
                } else {
                    Form *w = &forms[n_slots + 1];
                    inv(&x, q, w);
                    mul(&x, a, w, o);
                }
                break;
            default:
                free(work); free(forms);
                return -2;
            }
            /* the result takes its slot: swap the storage, no copy */
            Form held = forms[out[k]];
            forms[out[k]] = *scratch;
            forms[n_slots] = held;
        }
    }
    free(work);
    free(forms);
    return 0;
}

/* affine_enclose's last lines: the outputs' rounding margin, and an output with anything not
 * finite made (0, 0, inf). |G| is summed over the symbols in order, as np.sum over a middle axis. */
EXPORT void gainbench_affine_finish(long boxes, int d, long m, double *centre, double *coefficients, double *radius) {
    for (long b = 0; b < boxes; b++) {
        double *c = centre + b * m, *r = radius + b * m, *G = coefficients + b * d * m;
        for (long k = 0; k < m; k++) {
            double s = -0.0;
            int finite = 1;
            for (int j = 0; j < d; j++) {
                double g = G[j * m + k];
                s += fabs(g);
                finite &= isfinite(g) != 0;
            }
            double rk = r[k] + 1e-12 * (fabs(c[k]) + s + r[k]) + 1e-14;
            if (!(isfinite(c[k]) && isfinite(rk) && finite)) {
                c[k] = 0.0;
                rk = INFINITY;
                for (int j = 0; j < d; j++) G[j * m + k] = 0.0;
            }
            r[k] = rk;
        }
    }
}
'''

POINT_SOURCE = r"""
/* CasADi's virtual machine for SX functions of doubles, in C: the values (not enclosures) of a
 * function at many points, walking the same instruction list as the affine kernel. Each
 * instruction is CasADi's own rule for doubles (casadi/core/calculus.hpp: f = x + y, x - y,
 * x * y, -x, 2. * x, x * x, sin(x), cos(x), 1. / x, x / y, fabs(x), the constant, x): one IEEE
 * operation each, compiled without FMA contraction and without fast-math, so every value is the
 * one the virtual machine computes, bit for bit. */
#include <math.h>
#include <stdlib.h>

#define EXPORT __attribute__((visibility("default")))

enum { K_INPUT, K_OUTPUT, K_CONST, K_ASSIGN, K_ADD, K_SUB, K_MUL, K_NEG, K_TWICE, K_SQ, K_SIN, K_COS,
       K_INV, K_DIV, K_FABS };

#define BLOCK 256

/* x: (points, n_in); out: (points, m), zero on entry. Returns 0, -1 out of memory, -2 unknown kind. */
EXPORT int gainbench_point_walk(long n_ins, const int *kind, const int *arg0, const int *arg1, const int *out,
                                const int *index, const double *value, long n_slots, long n_in, long m,
                                long points, const double *x, double *result) {
    double *w = malloc(sizeof(double) * (n_slots + 1) * BLOCK);
    if (!w) return -1;
    for (long start = 0; start < points; start += BLOCK) {
        long nb = points - start < BLOCK ? points - start : BLOCK;
        for (long k = 0; k < n_ins; k++) {
            double *o = w + (kind[k] == K_OUTPUT ? 0 : (long)out[k] * BLOCK);  /* an output writes no slot */
            const double *a = w + (long)arg0[k] * BLOCK, *q = w + (long)arg1[k] * BLOCK;
            long b;
            switch (kind[k]) {
            case K_INPUT: for (b = 0; b < nb; b++) o[b] = x[(start + b) * n_in + index[k]]; break;
            case K_OUTPUT:
                for (b = 0; b < nb; b++) result[(start + b) * m + out[k]] = a[b];
                break;
            case K_CONST: for (b = 0; b < nb; b++) o[b] = value[k]; break;
            case K_ASSIGN: for (b = 0; b < nb; b++) o[b] = a[b]; break;
            case K_ADD: for (b = 0; b < nb; b++) o[b] = a[b] + q[b]; break;
            case K_SUB: for (b = 0; b < nb; b++) o[b] = a[b] - q[b]; break;
            case K_MUL: for (b = 0; b < nb; b++) o[b] = a[b] * q[b]; break;
            case K_NEG: for (b = 0; b < nb; b++) o[b] = -a[b]; break;
            case K_TWICE: for (b = 0; b < nb; b++) o[b] = 2. * a[b]; break;
            case K_SQ: for (b = 0; b < nb; b++) o[b] = a[b] * a[b]; break;
            case K_SIN: for (b = 0; b < nb; b++) o[b] = sin(a[b]); break;
            case K_COS: for (b = 0; b < nb; b++) o[b] = cos(a[b]); break;
            case K_INV: for (b = 0; b < nb; b++) o[b] = 1. / a[b]; break;
            case K_DIV: for (b = 0; b < nb; b++) o[b] = a[b] / q[b]; break;
            case K_FABS: for (b = 0; b < nb; b++) o[b] = fabs(a[b]); break;
            default: free(w); return -2;
            }
        }
    }
    free(w);
    return 0;
}
"""
"""The point evaluator: CasADi's virtual machine's rules for doubles over blocks of points (one
library for every function; the instruction list is data, as for ``KERNEL_SOURCE``)."""

_LIBRARY = "gainbench_affine"
_POINT_LIBRARY = "gainbench_point"
_POINT_ENTRY = "gainbench_point_walk"
_ENTRY = "gainbench_affine_walk"
_FINISH = "gainbench_affine_finish"
# the kernel's instruction kinds (its enum), by CasADi operation
_KINDS = {ca.OP_INPUT: 0, ca.OP_OUTPUT: 1, ca.OP_CONST: 2, ca.OP_ASSIGN: 3, ca.OP_ADD: 4, ca.OP_SUB: 5,
          ca.OP_MUL: 6, ca.OP_NEG: 7, ca.OP_TWICE: 8, ca.OP_SQ: 9, ca.OP_SIN: 10, ca.OP_COS: 11, ca.OP_INV: 12,
          ca.OP_DIV: 13, ca.OP_FABS: 14}
_PROGRAMS_KEPT = 64


@dataclass(frozen=True)
class Program:
    """A function's instruction list as the kernel reads it: one entry per instruction."""

    kind: np.ndarray  # int32: the kernel's instruction kind
    arg0: np.ndarray  # int32: first operand's work slot
    arg1: np.ndarray  # int32: second operand's work slot (0 when unused)
    out: np.ndarray  # int32: result's work slot; for an output, its column in the stacked outputs
    index: np.ndarray  # int32: an input's entry
    value: np.ndarray  # float64: a constant's value
    slots: int  # work slots
    inputs: int  # entries of the one input vector: the noise symbols
    outputs: int  # entries of the outputs, stacked as design.affine stacks them


def program(fn: ca.Function) -> Program | None:
    """``fn``'s instruction list for the kernel, or None when an operation has no affine rule.

    Parameters
    ----------
    fn : casadi.Function
        An SX function of one dense vector.

    Returns
    -------
    Program or None
        The encoded instruction list; None when ``fn`` needs ``design.affine``'s interval
        fallback (an operation such as fmin, exp or a comparison).
    """
    count = fn.n_instructions()
    offsets = np.cumsum([0] + [fn.numel_out(i) for i in range(fn.n_out())])
    finds = [fn.sparsity_out(i).find() for i in range(fn.n_out())]
    table = np.zeros((5, count), dtype=np.int32)
    value = np.zeros(count)
    for k in range(count):
        op = fn.instruction_id(k)
        if op not in _KINDS:
            return None
        i, o = fn.instruction_input(k), fn.instruction_output(k)
        table[0, k] = _KINDS[op]
        if op == ca.OP_INPUT:
            table[3, k], table[4, k] = o[0], i[1]
        elif op == ca.OP_OUTPUT:
            table[1, k], table[3, k] = i[0], offsets[o[0]] + finds[o[0]][o[1]]
        elif op == ca.OP_CONST:
            table[3, k], value[k] = o[0], fn.instruction_constant(k)
        else:
            table[1, k], table[3, k] = i[0], o[0]
            if len(i) > 1:
                table[2, k] = i[1]
    return Program(*table, value, fn.sz_w(), fn.nnz_in(0), int(offsets[-1]))


def affine_enclose_compiled(fn: ca.Function, lo: np.ndarray, hi: np.ndarray) -> AffineEnclosure:
    """``design.affine.affine_enclose(fn, lo, hi)``, computed by the compiled kernel.

    The same enclosure bit for bit; functions the kernel has no rule for, and machines without a
    C compiler, get ``affine_enclose``'s own result.

    Parameters
    ----------
    fn : casadi.Function
        An SX function of one dense vector.
    lo, hi : numpy.ndarray
        The boxes, (boxes, inputs).

    Returns
    -------
    AffineEnclosure
        The enclosures of ``fn``'s outputs over the boxes.
    """
    if not fn.is_a("SXFunction"):
        raise TypeError("affine evaluation needs an SX function")
    prog, kernel = _program_of(fn), _kernel()
    if prog is None or kernel is None:
        return affine_enclose(fn, lo, hi)
    lo = np.ascontiguousarray(np.atleast_2d(np.asarray(lo, float)))
    hi = np.ascontiguousarray(np.atleast_2d(np.asarray(hi, float)))
    boxes, d = lo.shape
    if hi.shape != lo.shape or d != prog.inputs:
        raise ValueError(f"boxes of shape {lo.shape} and {hi.shape} for a function of {prog.inputs} inputs")
    centre, radius = np.zeros((boxes, prog.outputs)), np.zeros((boxes, prog.outputs))
    out_G = np.zeros((boxes, d, prog.outputs))
    walk, finish = kernel
    status = walk(len(prog.kind), prog.kind, prog.arg0, prog.arg1, prog.out, prog.index, prog.value, prog.slots,
                  d, d, prog.outputs, boxes, lo, hi, (d + 4) * UNIT_ROUNDOFF, centre, out_G, radius)
    if status != 0:
        raise MemoryError(f"the affine kernel could not allocate its work space ({status})")
    finish(boxes, d, prog.outputs, centre, out_G, radius)  # as affine_enclose finishes (no extra symbols here)
    return AffineEnclosure(centre, out_G, radius)



def evaluate_compiled(fn: ca.Function, points: np.ndarray) -> np.ndarray | None:
    """``fn`` at many points by the compiled point evaluator: CasADi's virtual machine's values,
    bit for bit, without its per-call overhead.

    Parameters
    ----------
    fn : casadi.Function
        An SX function of one dense vector.
    points : numpy.ndarray
        The points, (points, inputs).

    Returns
    -------
    numpy.ndarray or None
        (points, outputs): the outputs stacked as ``program`` stacks them (structural zeros 0);
        None when ``fn`` has an operation the evaluator has no rule for, or there is no C
        compiler (the caller then evaluates ``fn`` itself).
    """
    if not fn.is_a("SXFunction"):
        raise TypeError("the point evaluator needs an SX function")
    prog, walk = _program_of(fn), _point_kernel()
    if prog is None or walk is None:
        return None
    x = np.ascontiguousarray(np.atleast_2d(np.asarray(points, float)))
    if x.shape[1] != prog.inputs:
        raise ValueError(f"points of shape {x.shape} for a function of {prog.inputs} inputs")
    result = np.zeros((x.shape[0], prog.outputs))
    status = walk(len(prog.kind), prog.kind, prog.arg0, prog.arg1, prog.out, prog.index, prog.value, prog.slots,
                  prog.inputs, prog.outputs, x.shape[0], x, result)
    if status != 0:
        raise MemoryError(f"the point evaluator could not allocate its work space ({status})")
    return result

_programs: OrderedDict = OrderedDict()


def _program_of(fn: ca.Function) -> Program | None:
    """``program(fn)``, kept for the last functions seen (the function itself is kept with it,
    so its id cannot be reused while the entry lives)."""
    key = id(fn)
    if key in _programs:
        _programs.move_to_end(key)
        return _programs[key][1]
    prog = program(fn)
    _programs[key] = (fn, prog)
    if len(_programs) > _PROGRAMS_KEPT:
        _programs.popitem(last=False)
    return prog


def kernel_library() -> ctypes.CDLL | None:
    """The kernel's library from the compile cache, built there first when no library its record
    vouches for is there (``sim.compile.load_library``).

    Returns
    -------
    ctypes.CDLL or None
        The loaded library, compiled with ``FLAGS`` and ``isa_flags()``; None without a C
        compiler.
    """
    return optional_library(_LIBRARY, KERNEL_SOURCE, FLAGS + isa_flags())


def prepare_kernel() -> bool:
    """Load (building them first if the cache lacks them) the affine kernel and the point
    evaluator now, so that their compilation is never charged to a refinement's budget.

    Returns
    -------
    bool
        Whether the compiled kernels are available (False: no C compiler, numpy and CasADi's
        virtual machine are used).
    """
    return _kernel() is not None and _point_kernel() is not None


@loaded_once
def _kernel():
    """The kernel's two entry points (walk, finish), typed; None without a C compiler."""
    lib = kernel_library()
    if lib is None:
        return None
    walk = lib[_ENTRY]
    ints, doubles = np.ctypeslib.ndpointer(np.int32, flags="C"), np.ctypeslib.ndpointer(np.float64, flags="C")
    walk.restype = ctypes.c_int
    walk.argtypes = [ctypes.c_long, ints, ints, ints, ints, ints, doubles, ctypes.c_long, ctypes.c_int,
                     ctypes.c_long, ctypes.c_long, ctypes.c_long, doubles, doubles, ctypes.c_double, doubles,
                     doubles, doubles]
    finish = lib[_FINISH]
    finish.restype = None
    finish.argtypes = [ctypes.c_long, ctypes.c_int, ctypes.c_long, doubles, doubles, doubles]
    return walk, finish



def point_library() -> ctypes.CDLL | None:
    """The point evaluator's library (``POINT_SOURCE``) from the compile cache, built there first
    when no library its record vouches for is there (``sim.compile.load_library``).

    Returns
    -------
    ctypes.CDLL or None
        The loaded library, compiled with ``FLAGS`` and ``isa_flags()``; None without a C
        compiler.
    """
    return optional_library(_POINT_LIBRARY, POINT_SOURCE, FLAGS + isa_flags())


@loaded_once
def _point_kernel():
    """The point evaluator's entry point, typed; None without a C compiler."""
    lib = point_library()
    if lib is None:
        return None
    walk = lib[_POINT_ENTRY]
    ints, doubles = np.ctypeslib.ndpointer(np.int32, flags="C"), np.ctypeslib.ndpointer(np.float64, flags="C")
    walk.restype = ctypes.c_int
    walk.argtypes = [ctypes.c_long, ints, ints, ints, ints, ints, doubles, ctypes.c_long, ctypes.c_long,
                     ctypes.c_long, ctypes.c_long, doubles, doubles]
    return walk

def isa_flags() -> tuple[str, ...]:
    """The x86-64 level this CPU runs (``-march=x86-64-v4`` with AVX-512, ``-v3`` with AVX2),
    added to ``FLAGS``: wider vectors over the boxes, the same results (no FMA: contraction is
    off). The flags are part of the library's key, so a cache shared between machines never
    hands one a library its CPU cannot run.

    Returns
    -------
    tuple of str
        The ``-march`` flag, or nothing (another architecture, or no /proc/cpuinfo).
    """
    if platform.machine() not in ("x86_64", "AMD64"):
        return ()
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return ()
    flags = set(next((line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")), []))
    if {"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl", "avx2", "fma", "bmi2", "movbe"} <= flags:
        return ("-march=x86-64-v4",)
    if {"avx2", "fma", "bmi1", "bmi2", "movbe", "f16c", "lzcnt" if "lzcnt" in flags else "abm"} <= flags:
        return ("-march=x86-64-v3",)
    return ()


__all__ = ["FLAGS", "KERNEL_SOURCE", "POINT_SOURCE", "Program", "affine_enclose_compiled", "evaluate_compiled",
           "isa_flags", "kernel_library", "point_library", "prepare_kernel", "program"]

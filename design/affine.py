"""Affine-arithmetic enclosures of CasADi SX functions, vectorised over many boxes at once.

Interval arithmetic forgets that two quantities depend on the same angle: through the products
of rotations of a 6-joint chain, cos(q) and sin(q) of one cell multiply each other dozens of
times, and an interval enclosure of M(q) over a cell of 0.5 rad is wider than M's whole range.
Affine arithmetic keeps every quantity as

    x = c + sum_i G_i eps_i + r eps_r,   eps in [-1, 1],

with one noise symbol eps_i per input (the input's half-width) and one private error term r:
the linear dependence on the inputs is carried exactly, only nonlinear remainders (second order
in the cell's width) and rounding go into r. An enclosure of f over a cell is then f's value and
gradient there (to first order) plus a remainder that shrinks as the square of the cell's width,
and it costs a few numpy operations per instruction of f itself: no Jacobian or Hessian of f is
formed (for the Coriolis term of a 6-joint arm, 2400 instructions instead of the 70 000 of its
Hessian).

Rounding: every operation adds (d + 4) u |x| to r (u the unit roundoff, |x| an upper bound on
the magnitude of everything that went into x, tracked alongside), and the outputs are widened as
``interval.evaluate`` widens its own, so an enclosure is guaranteed as the interval ones are.
Operations without an affine rule here (fmin, exp, comparisons, ...) are evaluated in interval
arithmetic on the enclosing interval of their inputs: still guaranteed, only not affine.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import interval

UNIT_ROUNDOFF = 2.0**-53


@dataclass(frozen=True)
class AffineEnclosure:
    """f over boxes: f(x) in centre + sum_i coefficients[:, i] eps_i + [-radius, radius].

    ``centre`` and ``radius`` are (boxes, outputs), ``coefficients`` (boxes, inputs, outputs);
    eps_i = (x_i - mid_i) / half_i ranges over [-1, 1] on each box."""

    centre: np.ndarray
    coefficients: np.ndarray
    radius: np.ndarray

    def interval(self) -> tuple[np.ndarray, np.ndarray]:
        """The enclosing intervals (lo, hi), (boxes, outputs)."""
        spread = np.abs(self.coefficients).sum(axis=1) + self.radius
        return self.centre - spread, self.centre + spread


class _Form:
    """One affine form over all boxes: c (boxes,) or a float, G (boxes, d) or None, r, and a bound
    ``mag`` on the magnitude of everything computed to reach it (for the rounding margin)."""

    __slots__ = ("c", "G", "r", "mag", "_rho")

    def __init__(self, c, G, r, mag):
        self.c, self.G, self.r, self.mag, self._rho = c, G, r, mag, None

    def spread(self):
        """rho = sum |G_i| + r: the form's half-width as an interval."""
        if self._rho is None:
            self._rho = self.r if self.G is None else np.abs(self.G).sum(axis=1) + self.r
        return self._rho

    @property
    def point(self) -> bool:
        """A constant (no linear part, no error): multiplying by it is a scaling."""
        return self.G is None and np.ndim(self.r) == 0 and self.r == 0


class _Ops:
    """The affine rules, for forms with ``d`` noise symbols."""

    def __init__(self, d: int):
        self.margin = (d + 4) * UNIT_ROUNDOFF

    def _form(self, c, G, r, mag) -> _Form:
        return _Form(c, G, r + self.margin * mag, mag)

    def add(self, a: _Form, b: _Form, sign: float = 1.0) -> _Form:
        if a.G is None:
            G = None if b.G is None else sign * b.G
        else:
            G = a.G if b.G is None else (a.G + b.G if sign > 0 else a.G - b.G)
        return self._form(a.c + sign * b.c, G, a.r + b.r, a.mag + b.mag)

    def scale(self, a: _Form, k) -> _Form:
        """k a for a point k (a float or one value per box)."""
        G = None if a.G is None else (a.G * k if np.ndim(k) == 0 else a.G * np.asarray(k)[:, None])
        return self._form(a.c * k, G, np.abs(k) * a.r, np.abs(k) * a.mag)

    def mul(self, a: _Form, b: _Form) -> _Form:
        if a.point:
            return self.scale(b, a.c)
        if b.point:
            return self.scale(a, b.c)
        parts = [g for g in ((None if b.G is None else b.G * np.reshape(a.c, (-1, 1))),
                             (None if a.G is None else a.G * np.reshape(b.c, (-1, 1)))) if g is not None]
        G = parts[0] + parts[1] if len(parts) == 2 else (parts[0] if parts else None)
        r = np.abs(a.c) * b.r + np.abs(b.c) * a.r + a.spread() * b.spread()
        return self._form(a.c * b.c, G, r, a.mag * b.mag)

    def sq(self, a: _Form) -> _Form:
        rho = a.spread()
        half = 0.5 * rho * rho  # delta^2 lies in [0, rho^2]: centre rho^2 / 2, radius rho^2 / 2
        G = None if a.G is None else a.G * np.reshape(2 * a.c, (-1, 1))
        return self._form(a.c * a.c + half, G, 2 * np.abs(a.c) * a.r + half, a.mag * a.mag)

    def sin(self, a: _Form, shift: float = 0.0) -> _Form:
        """sin(a + shift): the tangent at the centre with its Lagrange remainder, or the interval
        enclosure of sin where even the remainder alone is wider than it (a cell of radians)."""
        rho = a.spread()
        c = a.c + shift
        s, slope = np.sin(c), np.cos(c)
        remainder = 0.5 * rho * rho * np.minimum(1.0, np.abs(s) + rho)
        G = None if a.G is None else a.G * np.reshape(slope, (-1, 1))
        r = np.abs(slope) * a.r + remainder
        lo, hi = interval._sin(c - rho, c + rho)
        plain = 0.5 * (hi - lo) <= r
        if np.any(plain):
            s, r = np.where(plain, 0.5 * (lo + hi), s), np.where(plain, 0.5 * (hi - lo), r)
            G = None if G is None else np.where(np.reshape(plain, (-1, 1)), 0.0, G)
        return self._form(s, G, r, 1.0)

    def inv(self, a: _Form) -> _Form:
        """1 / a by the min-range linearisation on the enclosing interval (Stolfi): the slope of
        1/x at the end where it is flattest, the rest of 1/x's range as the radius; infinite
        when the interval holds 0."""
        rho = a.spread()
        lo, hi = a.c - rho, a.c + rho
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            far = np.where(a.c >= 0, hi, lo)  # the end farthest from 0: 1/x is flattest there
            near = np.where(a.c >= 0, lo, hi)
            slope = -1.0 / (far * far)
            ends = (1.0 / far - slope * far, 1.0 / near - slope * near)
            zeta, delta = 0.5 * (ends[0] + ends[1]), 0.5 * np.abs(ends[1] - ends[0])
            straddles = (lo <= 0) & (hi >= 0)
            c = np.where(straddles, 0.0, slope * a.c + zeta)
            r = np.where(straddles, np.inf, np.abs(slope) * a.r + delta)
            G = None if a.G is None else np.where(np.reshape(straddles, (-1, 1)), 0.0,
                                                   a.G * np.reshape(slope, (-1, 1)))
            mag = np.where(straddles, np.inf, 1.0 / np.maximum(np.abs(near), 1e-300))
        return self._form(c, G, r, mag)

    def fabs(self, a: _Form) -> _Form:
        """|a|: +-a where the enclosing interval keeps one sign, else the chord slope
        alpha = (hi + lo) / (hi - lo) with |x| - alpha x in [0, 2 delta] (min-range, Stolfi)."""
        rho = a.spread()
        lo, hi = a.c - rho, a.c + rho
        with np.errstate(divide="ignore", invalid="ignore"):
            straddles = (lo < 0) & (hi > 0)
            alpha = np.where(straddles, (hi + lo) / np.where(straddles, hi - lo, 1.0), np.sign(a.c))
            delta = np.where(straddles, 0.5 * hi * (1 - alpha), 0.0)
        G = None if a.G is None else a.G * np.reshape(alpha, (-1, 1))
        return self._form(alpha * a.c + delta, G, np.abs(alpha) * a.r + delta, a.mag)

    def from_interval(self, lo, hi) -> _Form:
        """The form of an interval: its midpoint with its half-width as the private error."""
        with np.errstate(invalid="ignore", over="ignore"):
            c, r = 0.5 * (lo + hi), 0.5 * (hi - lo)
        bad = ~(np.isfinite(c) & np.isfinite(r))
        c, r = np.where(bad, 0.0, c), np.where(bad, np.inf, r)
        return self._form(c, None, r, np.abs(c) + r)


def _interval_of(form: _Form, boxes: int) -> tuple[np.ndarray, np.ndarray]:
    rho = form.spread()
    c = np.broadcast_to(np.asarray(form.c, float), (boxes,))
    rho = np.broadcast_to(np.asarray(rho, float), (boxes,))
    return c - rho, c + rho


def _fallback(fn: ca.Function, k: int, args: list, boxes: int, ops: _Ops, symbol: int, d: int) -> _Form:
    """An instruction without an affine rule, in interval arithmetic on its inputs' intervals,
    its result a new noise symbol (column ``symbol`` of ``d``): two uses of one uncertain sign or
    comparison then cancel where they should (a clamped quintic's velocity at its kink)."""
    x = [ca.SX.sym(f"a{i}") for i in range(len(args))]
    op = fn.instruction_id(k)
    expr = ca.SX.binary(op, x[0], x[1]) if len(args) > 1 else ca.SX.unary(op, x[0])
    single = ca.Function("op", [ca.vertcat(*x)], [expr])
    bounds = [_interval_of(a, boxes) for a in args]
    lo = np.column_stack([b[0] for b in bounds])
    hi = np.column_stack([b[1] for b in bounds])
    out_lo, out_hi = interval._walk(single, lo, hi)
    form = ops.from_interval(out_lo[:, 0], out_hi[:, 0])
    finite = np.isfinite(form.r)
    G = np.zeros((boxes, d))
    G[:, symbol] = np.where(finite, form.r, 0.0)
    return _Form(form.c, G, np.where(finite, 0.0, np.inf), form.mag)


def affine_enclose(fn: ca.Function, lo: np.ndarray, hi: np.ndarray) -> AffineEnclosure:
    """Affine enclosures of ``fn``'s outputs over boxes [lo, hi] (shape (boxes, n_in)).

    ``fn`` is an SX function of one dense vector; its outputs are stacked as ``interval.evaluate``
    stacks them. Overflow gives an infinite radius, never a finite wrong enclosure.

    Parameters
    ----------
    fn : casadi.Function
        An SX function of one dense vector of n_in inputs.
    lo, hi : numpy.ndarray
        The boxes' lower and upper corners, (boxes, n_in) (one box may be given as a vector).

    Returns
    -------
    AffineEnclosure
        Centre and radius (boxes, n_out) and coefficients (boxes, n_in, n_out) on each box, the
        outputs' rounding margin included in the radius.

    Raises
    ------
    TypeError
        If ``fn`` is not an SX function.
    """
    if not fn.is_a("SXFunction"):
        raise TypeError("affine evaluation needs an SX function")
    lo, hi = np.atleast_2d(np.asarray(lo, float)), np.atleast_2d(np.asarray(hi, float))
    boxes, d = lo.shape
    extra = {k: d + j for j, k in enumerate(k for k in range(fn.n_instructions())
                                            if fn.instruction_id(k) not in _NATIVE)}
    with np.errstate(over="ignore", invalid="ignore"):
        centre, out_G, radius = _walk(fn, lo, hi, _Ops(d + len(extra)), extra)
        # the outputs' rounding margin, as interval.widen pads an interval enclosure; the symbols
        # of the operations without an affine rule join the radius (only the inputs' are kept)
        radius = radius + np.abs(out_G[:, d:]).sum(axis=1)
        out_G = out_G[:, :d]
        radius = radius + 1e-12 * (np.abs(centre) + np.abs(out_G).sum(axis=1) + radius) + 1e-14
    bad = ~(np.isfinite(centre) & np.isfinite(radius) & np.isfinite(out_G).all(axis=1))
    return AffineEnclosure(np.where(bad, 0.0, centre), np.where(bad[:, None, :], 0.0, out_G),
                           np.where(bad, np.inf, radius))


def _walk(fn: ca.Function, lo: np.ndarray, hi: np.ndarray, ops: _Ops, extra: dict[int, int]):
    """The instruction list of ``fn`` in affine arithmetic: (centre, coefficients, radius), with
    a noise symbol per input and one per instruction in ``extra`` (instruction -> symbol)."""
    boxes, inputs = lo.shape
    d = inputs + len(extra)
    offsets = np.cumsum([0] + [fn.numel_out(i) for i in range(fn.n_out())])
    centre, radius = np.zeros((boxes, offsets[-1])), np.zeros((boxes, offsets[-1]))
    out_G = np.zeros((boxes, d, offsets[-1]))
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    w: list[_Form | None] = [None] * fn.sz_w()
    for k in range(fn.n_instructions()):
        op, i, o = fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_INPUT:
            G = np.zeros((boxes, d))
            G[:, i[1]] = half[:, i[1]]
            w[o[0]] = _Form(mid[:, i[1]], G, np.zeros(boxes), np.abs(lo[:, i[1]]) + np.abs(hi[:, i[1]]))
            continue
        if op == ca.OP_OUTPUT:
            nz = offsets[o[0]] + fn.sparsity_out(o[0]).find()[o[1]]
            a = w[i[0]]
            centre[:, nz] = a.c
            radius[:, nz] = a.r
            if a.G is not None:
                out_G[:, :, nz] = a.G
            continue
        if op == ca.OP_CONST:
            c = fn.instruction_constant(k)
            w[o[0]] = _Form(c, None, 0.0, abs(c))
            continue
        args = [w[j] for j in i]
        w[o[0]] = _fallback(fn, k, args, boxes, ops, extra[k], d) if k in extra else _apply(op, args, ops)
    return centre, out_G, radius


_NATIVE = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_ASSIGN, ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_NEG,
           ca.OP_TWICE, ca.OP_SQ, ca.OP_SIN, ca.OP_COS, ca.OP_INV, ca.OP_DIV, ca.OP_FABS}


def _apply(op: int, args: list, ops: _Ops) -> _Form:
    """An operation with an affine rule."""
    a = args[0]
    if op == ca.OP_ASSIGN:
        return a
    if op == ca.OP_ADD:
        return ops.add(a, args[1])
    if op == ca.OP_SUB:
        return ops.add(a, args[1], -1.0)
    if op == ca.OP_MUL:
        return ops.mul(a, args[1])
    if op == ca.OP_NEG:
        return ops.scale(a, -1.0)
    if op == ca.OP_TWICE:
        return ops.scale(a, 2.0)
    if op == ca.OP_SQ:
        return ops.sq(a)
    if op == ca.OP_SIN:
        return ops.sin(a)
    if op == ca.OP_COS:
        return ops.sin(a, math.pi / 2)
    if op == ca.OP_INV:
        return ops.inv(a)
    if op == ca.OP_FABS:
        return ops.fabs(a)
    if op == ca.OP_DIV:
        b = args[1]
        if b.point and np.all(b.c != 0):
            return ops.scale(a, 1.0 / np.asarray(b.c))
        return ops.mul(a, ops.inv(b))
    raise AssertionError(f"no affine rule for operation {op}")


__all__ = ["AffineEnclosure", "affine_enclose"]

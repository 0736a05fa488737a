"""The affine kernel's stored rows: a form keeps only the rows of G of the symbols it depends on
(the others are exactly zero). Where numpy's rules would turn such a zero into NaN (zero times an
overflowing centre, a slope that is not finite, |x| of NaN) the kernel must store every row as
numpy does; these functions, each term of a few of many symbols, check that the enclosures equal
``design.affine.affine_enclose``'s (sign of zero aside, which no result tells apart)."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gainbench.design.affine import affine_enclose
from gainbench.design.affine_compiled import affine_enclose_compiled


def _functions():
    x = ca.SX.sym("x", 9)
    big = x[0] * 1e200 * x[1] * 1e200  # overflows to inf on most boxes: 0 * inf in the other rows
    outs = [big * x[2], x[3] * big, big ** 2, ca.sin(big * x[4]), ca.cos(x[5] + big), 1 / (x[6] * 1e-300 * 1e-300),
            x[7] / (x[8] - x[8]), ca.fabs(big - x[7]), (x[2] + x[3]) * (x[4] - x[5]), 2 * x[6] - x[7] * x[8],
            ca.sin(x[0]) * ca.cos(x[1]) + x[2] * x[3] * x[4], (x[5] - 1) ** 2 / (x[6] + 4), -(x[7] * 3.0) + x[8]]
    yield ca.Function("rows", [x], [ca.vertcat(*outs)])
    y = ca.SX.sym("y", 70)  # more than 64 symbols: every row stored
    yield ca.Function("wide", [y], [ca.vertcat(y[0] * y[69], ca.sin(y[65]) * y[3], ca.sum1(y) ** 2, y[10] / y[66])])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_enclosures_equal_numpys_with_rows_dropped(seed):
    rng = np.random.default_rng(seed)
    for fn in _functions():
        d = fn.nnz_in(0)
        lo = rng.uniform(-2, 2, (700, d))
        hi = lo + rng.choice([0.0, 1e-9, 0.3, 3.0], size=lo.shape)
        lo[:50] *= 1e-300  # tiny boxes: 1 / x overflows, the slope of 1 / x is not finite
        hi[:50] *= 1e-300
        with np.errstate(all="ignore"):
            ours, theirs = affine_enclose_compiled(fn, lo, hi), affine_enclose(fn, lo, hi)
        for name in ("centre", "coefficients", "radius"):
            a, b = getattr(ours, name), getattr(theirs, name)
            differ = np.sum(~((a == b) | (np.isnan(a) & np.isnan(b))))
            assert np.array_equal(a, b, equal_nan=True), f"{fn.name()} {name}: {differ} differ"

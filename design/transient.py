"""The validated transient: guaranteed enclosures of the closed loop from the design's initial
state, over the whole payload interval, until they lie inside the SDP's invariant set.

The SDP certificate (``design.ultimate``) proves a sublevel set {V <= level} invariant, but a
design's own initial error may lie far outside it. This module carries the initial state into
it: a Taylor method with Lohner's QR wrapping control, on the compiled affine arithmetic of
``design.affine_compiled``, for the field x' = f(t, x, m) that the simulator integrates
(``sim.closed_loop.ClosedLoop.field``: no second model).

- The payload interval is cut into pieces [m_c - g_m, m_c + g_m]; in each the state is kept as
  x in c + A r + g mu, r in [-rr, rr] (a box), mu in [-1, 1] the payload, its own exact column g.
- One step t -> t + h for every live piece at once: an a-priori box B over [t, t + h] by
  epsilon-inflation (Picard-Lindeloef: Y + [0, h] F(B) inside B); where no argument of the law's
  |.| can change sign on B, f is analytic and the step is of order 2 (remainder h^3/6 x'''(B)),
  elsewhere of order 1 with the Clarke hull (sign in [-1, 1], remainder h^2/2 x''(B)); the
  mean-value form around the centre; the new frame A = T^-1 Q from the QR factors of T D A with
  T^T T the SDP's quadratic bound Q_hi of V (the closed loop contracts in V's metric, not in
  (q, q')), its inverse verified (``design.interval.verified_inverse``), every product a
  verified midpoint-radius one.
- Entry: sup V over the piece's hull <= the stage's level (affine arithmetic for V's quadratic
  part, ``design.enclosures.PotentialBound`` for the potential) and the hull inside the stage's
  box: from then on the SDP's invariant set holds the piece for all the time the stage covers.
- A piece whose a-priori box fails is bisected and restarted from t = 0, up to ``max_depth``.

The work is counted in piece-steps (one piece advanced by one step) and bounded by a budget,
never by seconds: the same input gives the same numbers. A field with a non-smooth operation
other than the law's |.| (torque clipping when the scenario saturates, the kinks of a quintic or
waypoint reference, Coulomb friction's sign) is refused: nothing is proved for it.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ..sim.errors import ConfigError
from .affine_compiled import affine_enclose_compiled
from .bounds_store import stored_record
from .budgets import TRANSIENT_PIECE_STEPS
from .enclosures import PotentialBound, kp_separable, potential_bound
from .families import CASADI_OPS
from .files import CertificateSpec, Design
from .interval import ETA, UNIT, gamma, mid_rad, mr_matmul, round_up, verified_inverse
from .ultimate import Stage, certificate_code_digest, inputs_digest

__all__ = ["METHOD", "NON_SMOOTH", "PIECES", "STEP", "MAX_DEPTH", "TUBE_POINTS", "Transient", "WatchedRun",
           "TransientField", "entry_time_at", "stored_transient", "transient_field", "validated_transient"]

METHOD = "taylor2-lohner-qr"
"""Taylor order 2 (order 1 with the Clarke hull of sign where a |.| argument of the law may
vanish), mean-value form, Lohner's QR in the V metric, affine arithmetic; the payload exact."""
PIECES = 256
"""Payload pieces: the paper's arm needs pieces of 1/256 kg (1/128: some fail at 0.2 s)."""
STEP = 1e-3
"""The step (s)."""
MAX_DEPTH = 3
"""Bisections of a piece whose a-priori box fails."""
TUBE_POINTS = 120
"""Time windows of the tube a certificate stores (``Transient.tube_dict``): enough for a plot."""

NON_SMOOTH = {getattr(ca, name): name[3:].lower() for name in (
    "OP_FABS", "OP_SIGN", "OP_FMIN", "OP_FMAX", "OP_IF_ELSE_ZERO", "OP_LT", "OP_LE", "OP_EQ", "OP_NE", "OP_NOT",
    "OP_AND", "OP_OR", "OP_FLOOR", "OP_CEIL", "OP_FMOD", "OP_REMAINDER", "OP_COPYSIGN")}
"""CasADi operations that are not smooth: the field may have none once the law's |.| are lifted."""


@dataclass(frozen=True)
class WatchedRun:
    """The enclosure of one payload's runs: the hull of x = (q, q') of the piece holding it, at
    every step time it was live (before its entry; a pass that failed and was bisected counts)."""

    payload: float
    times: np.ndarray  # (k,)
    lo: np.ndarray  # (k, 2n)
    hi: np.ndarray  # (k, 2n)
    sets: tuple = ()  # per time (c + g mu, A, rr): the piece's set at this payload, x in c + g mu + A [-rr, rr]


@dataclass(frozen=True)
class Transient:
    """A validated transient (``validated_transient``).

    ``proved``: every piece of the payload interval entered the invariant set; ``covered`` is the
    fraction of the interval that did. ``entry_time`` is the last piece's entry (None unless
    proved), ``widths`` the largest hull widths at entry, per state (q, then q'). The tube: at
    every step time, the hull of q~ and q~' over the pieces still outside the set."""

    method: str
    h: float
    pieces: int
    proved: bool
    reason: str
    entry_time: float | None
    first_entry: float | None
    widths: tuple[float, ...] | None
    steps: int
    work: int
    covered: float
    level: float
    max_v: float | None  # the largest sup V at entry (<= level)
    order1_steps: int  # piece-steps taken at order 1 (a kink of the law's |.| in the box)
    region_exit: float | None  # the end of the first step in which the enclosure left the region (None: never)
    bisected: int  # pieces whose a-priori box failed and that were bisected and restarted
    tube_times: np.ndarray
    tube_lo: np.ndarray  # (steps, 2n): q~, q~'
    tube_hi: np.ndarray
    watched: tuple[WatchedRun, ...] = ()
    entries: tuple[tuple[float, float, float], ...] = ()  # (m_lo, m_hi, entry time) per piece that entered
    from_cache: bool = False  # read from the bounds' disk store (``stored_transient``), not integrated now

    def to_record(self) -> dict:
        """Every field as JSON data for the disk store (the tube whole; no watched runs).

        Returns
        -------
        dict
            The fields by name, arrays as nested lists.
        """
        scalars = {f: getattr(self, f) for f in _SCALARS}
        return {**scalars, "widths": None if self.widths is None else list(self.widths),
                "tube_times": self.tube_times.tolist(), "tube_lo": self.tube_lo.tolist(),
                "tube_hi": self.tube_hi.tolist(), "columns": int(self.tube_lo.shape[1]),
                "entries": [list(e) for e in self.entries]}

    @classmethod
    def from_record(cls, data: dict) -> "Transient":
        """The transient ``to_record`` wrote, marked ``from_cache``.

        Parameters
        ----------
        data : dict
            ``to_record``'s data.

        Returns
        -------
        Transient
            The record.
        """
        shape = (-1, int(data["columns"]))
        return cls(**{f: data[f] for f in _SCALARS},
                   widths=None if data["widths"] is None else tuple(float(w) for w in data["widths"]),
                   tube_times=np.array(data["tube_times"], float),
                   tube_lo=np.array(data["tube_lo"], float).reshape(shape),
                   tube_hi=np.array(data["tube_hi"], float).reshape(shape),
                   entries=tuple((float(a), float(b), float(t)) for a, b, t in data["entries"]), from_cache=True)

    def tube_dict(self, points: int = TUBE_POINTS) -> dict:
        """The tube thinned to at most ``points`` time windows for storage and plots: per window,
        its first and last step times and the hull of the tube's bounds over its steps (a
        window's box holds every enclosure of the steps in it, so thinning loses no guarantee),
        with the pieces' entry times.

        Returns
        -------
        dict
            start, end (s, per window), lo, hi (per window, q~ then q~'), entries [m_lo, m_hi, t].
        """
        k = len(self.tube_times)
        edges = np.unique(np.linspace(0, k, min(points, k) + 1).round().astype(int)) if k else np.array([0])
        windows = list(zip(edges[:-1], edges[1:]))
        return {"start": [float(self.tube_times[a]) for a, _ in windows],
                "end": [float(self.tube_times[b - 1]) for _, b in windows],
                "lo": [[float(v) for v in self.tube_lo[a:b].min(axis=0)] for a, b in windows],
                "hi": [[float(v) for v in self.tube_hi[a:b].max(axis=0)] for a, b in windows],
                "entries": [[float(a), float(b), float(t)] for a, b, t in self.entries]}

    def to_dict(self) -> dict:
        """The JSON block of the certificate's ``transient``.

        Returns
        -------
        dict
            method, h, pieces, proved, reason, entry_time, first_entry, widths, steps, work,
            covered, level, max_v, order1_steps, region_exit, bisected, from_cache, and the
            thinned tube (``tube_dict``).
        """
        return {"method": self.method, "h": self.h, "pieces": self.pieces, "proved": self.proved,
                "reason": self.reason, "entry_time": self.entry_time, "first_entry": self.first_entry,
                "widths": None if self.widths is None else list(self.widths), "steps": self.steps,
                "work": self.work, "covered": self.covered, "level": self.level, "max_v": self.max_v,
                "order1_steps": self.order1_steps, "region_exit": self.region_exit, "bisected": self.bisected,
                "from_cache": self.from_cache, "tube": self.tube_dict()}


_SCALARS = ("method", "h", "pieces", "proved", "reason", "entry_time", "first_entry", "steps", "work", "covered",
            "level", "max_v", "order1_steps", "region_exit", "bisected")
"""The fields of a Transient that are plain numbers or text (``Transient.to_record``)."""


def entry_time_at(tube: Mapping, payload: float) -> float | None:
    """When the piece holding ``payload`` entered the invariant set, from a stored tube.

    Parameters
    ----------
    tube : mapping
        A stored tube (``Transient.tube_dict``), its ``entries`` [m_lo, m_hi, t].
    payload : float
        The payload (kg).

    Returns
    -------
    float or None
        The entry time (s) of the first piece holding it to enter; None when none did.
    """
    times = [t for low, high, t in tube.get("entries", ()) if low <= payload <= high]
    return min(times) if times else None


@dataclass(frozen=True)
class TransientField:
    """The closed loop's field with the law's |w_k| lifted to symbols a_k (value) and s_k (sign),
    as SX functions of z = (t, q, q', m) (``transient_field``)."""

    n: int
    f: ca.Function  # z -> x'
    w: ca.Function  # z -> the arguments of the law's |.|
    j1: ca.Function  # (z, a, s) -> vec J, J = df/dy with the chain rule through |w| (Clarke hull)
    f2: ca.Function  # (z, a, s) -> x''
    f2s: ca.Function  # (z, s) -> x'' where the signs s are fixed (order 2)
    j1s: ca.Function  # (z, s) -> vec df/dy
    j2s: ca.Function  # (z, s) -> vec dx''/dy
    f3s: ca.Function  # (z, s) -> x'''
    errors: ca.Function  # z -> (q~, q~')


def _non_smooth(fn: ca.Function) -> set[str]:
    return {NON_SMOOTH[fn.instruction_id(k)] for k in range(fn.n_instructions()) if fn.instruction_id(k) in NON_SMOOTH}


def transient_field(design: Design) -> TransientField:
    """The design's closed loop as a ``TransientField``: its law's |.| lifted, checked smooth.

    Parameters
    ----------
    design : Design
        The design (``design.files.Design``).

    Returns
    -------
    TransientField
        The field, its lifted Jacobian and its Taylor coefficients.

    Raises
    ------
    ConfigError
        When the field has a non-smooth operation other than the law's |.| (torque clipping,
        a reference's kinks, friction's sign), or an |.| argument that is itself non-smooth.
    """
    loop = design.closed_loop()
    n = loop.n
    args, syms = [], []

    def lifted_abs(x):
        x = ca.SX(x)
        for prev, sym in zip(args, syms):
            if x.shape == prev.shape and ca.is_equal(x, prev, 20):
                return sym
        sym = ca.SX.sym(f"a{len(syms)}", *x.shape)
        args.append(x)
        syms.append(sym)
        return sym

    ops = SimpleNamespace(**{**vars(CASADI_OPS), "abs": lifted_abs})
    field = loop.field(np.asarray(design.theta, float), ops)
    z = ca.vertcat(field.t, field.x, field.m)
    t, y = field.t, ca.vertcat(field.x, field.m)
    a = ca.vertcat(*[ca.vec(s) for s in syms]) if syms else ca.SX(0, 1)
    w = ca.vertcat(*[ca.vec(x) for x in args]) if args else ca.SX(0, 1)
    ft = field.f
    lifted = ca.Function("lifted", [z, a], [ft, w])
    kinks = _non_smooth(lifted)
    nested = a.numel() > 0 and w.numel() > 0 and ca.depends_on(w, a)
    if kinks or nested:
        why = ", ".join(sorted(kinks)) or "an |.| of an |.|"
        raise ConfigError("transient", "a closed loop whose only non-smooth operations are the law's |.| "
                          "(no torque saturation, no reference kinks, no Coulomb sign)", why)
    s = ca.SX.sym("s", w.numel())
    ydot = ca.vertcat(ft, 0)
    dw = ca.jacobian(w, y)
    J = ca.jacobian(ft, y) + ca.jacobian(ft, a) @ ca.diag(s) @ dw
    wdot = ca.jacobian(w, t) + dw @ ydot
    F2 = ca.jacobian(ft, t) + ca.jacobian(ft, y) @ ydot + ca.jacobian(ft, a) @ (s * wdot)
    f_plain = ca.substitute(ft, a, ca.fabs(w))
    F2s = ca.substitute(F2, a, s * w)
    fs = ca.substitute(ft, a, s * w)
    J1s = ca.jacobian(fs, y)
    J2s = ca.jacobian(F2s, y)
    F3s = ca.jacobian(F2s, t) + J2s @ ca.vertcat(fs, 0)
    Z, Zs = ca.vertcat(z, a, s), ca.vertcat(z, s)
    r = field.r
    errors = ca.vertcat(r[0:n] - field.x[0:n], r[n:2 * n] - field.x[n:2 * n])
    return TransientField(n, ca.Function("f", [z], [f_plain]), ca.Function("w", [z], [w]),
                          ca.Function("j1", [Z], [ca.vec(J)]), ca.Function("f2", [Z], [F2]),
                          ca.Function("f2s", [Zs], [F2s]), ca.Function("j1s", [Zs], [ca.vec(J1s)]),
                          ca.Function("j2s", [Zs], [ca.vec(J2s)]), ca.Function("f3s", [Zs], [F3s]),
                          ca.Function("errors", [z], [errors]))


def _hull(fn: ca.Function, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return affine_enclose_compiled(fn, lo, hi).interval()


def _outward(mid: np.ndarray, rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[mid - rad, mid + rad] rounded outward."""
    pad = 2 * UNIT * (np.abs(mid) + rad) + ETA
    return mid - rad - pad, mid + rad + pad


def _times(P: int, t) -> np.ndarray:
    return np.full((P, 1), float(t))


class _Invariant:
    """The stage's entry test on boxes of (t, q, q', m)."""

    def __init__(self, design: Design, stage: Stage, field: TransientField, reach: np.ndarray):
        n = field.n
        self.level = float(stage.level)
        self.box = np.r_[stage.bounds.box.error, stage.bounds.box.velocity]
        self.kappa = float(stage.solution.kappa)
        t, x, m = ca.SX.sym("t"), ca.SX.sym("x", 2 * n), ca.SX.sym("m")
        z = ca.vertcat(t, x, m)
        ev = field.errors(z)
        e, ed = ev[0:n], ev[n:2 * n]
        loop = design.closed_loop()
        self.potential: PotentialBound = potential_bound(design.family, design.theta, reach)
        coupling = 0.5 * (e.T @ ca.DM(self.potential.couplings) @ e)
        self.v = ca.Function("v", [z], [stage.lyapunov(e, ed, loop.dynamics.M(x[0:n], m), coupling)])
        self.errors = field.errors
        self.n = n

    def test(self, t: float, lo: np.ndarray, hi: np.ndarray):
        """(inside, sup V, error lo, error hi) per box (P, 2n + 1: x, m) at time t."""
        P = lo.shape[0]
        zl, zh = np.hstack([_times(P, t), lo]), np.hstack([_times(P, t), hi])
        elo, ehi = _hull(self.errors, zl, zh)
        _, vq = _hull(self.v, zl, zh)
        vu = self.potential.upper(elo[:, :self.n], ehi[:, :self.n])
        total = vq[:, 0] + self.kappa * vu
        sup_v = total + 4 * UNIT * (np.abs(vq[:, 0]) + self.kappa * vu) + ETA
        in_box = np.all(np.maximum(np.abs(elo), np.abs(ehi)) < self.box, axis=1)
        return (sup_v <= self.level) & in_box, sup_v, elo, ehi

    def error_bounds(self, t0: float, t1: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """max |q~_i|, |q~'_i| over times [t0, t1] and boxes (P, 2n + 1: x, m), over all boxes."""
        P = lo.shape[0]
        if not P:
            return np.zeros(2 * self.n)
        elo, ehi = _hull(self.errors, np.hstack([_times(P, t0), lo]), np.hstack([_times(P, t1), hi]))
        return np.maximum(np.abs(elo), np.abs(ehi)).max(axis=0)


class _Pieces:
    """The live payload pieces of one pass: x in c + A r + g mu, all advanced together."""

    def __init__(self, field: TransientField, metric: np.ndarray, x0: np.ndarray, x0_radius: np.ndarray,
                 m_lo: np.ndarray, m_hi: np.ndarray):
        self.field, self.T = field, metric
        P, d = len(m_lo), len(x0)
        self.m_lo, self.m_hi = m_lo, m_hi
        self.mc = 0.5 * m_lo + 0.5 * m_hi
        # m in [mc - gm, mc + gm] must hold [m_lo, m_hi]: gm rounded up
        self.gm = round_up(np.maximum(m_hi - self.mc, self.mc - m_lo))
        self.c = np.tile(x0, (P, 1))
        self.A = np.tile(np.eye(d), (P, 1, 1))
        self.rr = np.tile(x0_radius, (P, 1))
        self.g = np.zeros((P, d))
        self.order1 = 0
        self.between = (np.zeros((0, d + 1)), np.zeros((0, d + 1)))

    @property
    def P(self) -> int:
        return len(self.mc)

    def keep(self, mask: np.ndarray) -> None:
        for key in ("m_lo", "m_hi", "mc", "gm", "c", "A", "rr", "g"):
            setattr(self, key, getattr(self, key)[mask])

    def hull(self) -> tuple[np.ndarray, np.ndarray]:
        """The boxes of (x, m) that hold the pieces."""
        mid, rad = mr_matmul(np.abs(self.A), None, self.rr[:, :, None], None)
        lo, hi = _outward(self.c, round_up(mid[:, :, 0] + rad[:, :, 0] + np.abs(self.g)))
        return np.column_stack([lo, self.m_lo]), np.column_stack([hi, self.m_hi])

    def _f(self, t0, t1, lo, hi):
        P = lo.shape[0]
        return _hull(self.field.f, np.hstack([_times(P, t0), lo]), np.hstack([_times(P, t1), hi]))

    def a_priori(self, t0: float, t1: float, h: float, Ylo, Yhi, tries: int = 10, widen: float = 1.5):
        """Boxes B of (x, m) with every solution from Y inside over [t0, t1], and where shown."""
        d = Ylo.shape[1] - 1
        m_lo, m_hi = Ylo[:, d:], Yhi[:, d:]

        def image(blo, bhi, index):
            flo, fhi = self._f(t0, t1, np.hstack([blo, m_lo[index]]), np.hstack([bhi, m_hi[index]]))
            lo = Ylo[index, :d] + h * np.minimum(flo, 0)
            hi = Yhi[index, :d] + h * np.maximum(fhi, 0)
            pad = 2 * UNIT * (np.abs(Ylo[index, :d]) + np.abs(Yhi[index, :d]) + h * (np.abs(flo) + np.abs(fhi))) + ETA
            return lo - pad, hi + pad

        P = Ylo.shape[0]
        every = np.arange(P)
        with np.errstate(invalid="ignore", over="ignore"):
            Nlo, Nhi = image(Ylo[:, :d], Yhi[:, :d], every)
        ok = np.zeros(P, bool)
        out_lo, out_hi = Nlo.copy(), Nhi.copy()
        todo = every
        for _ in range(tries):
            with np.errstate(invalid="ignore", over="ignore"):
                mid, rad = 0.5 * (Nlo[todo] + Nhi[todo]), 0.5 * (Nhi[todo] - Nlo[todo])
                rad = rad * widen + 1e-12 + 1e-9 * np.abs(mid)
                Blo, Bhi = mid - rad, mid + rad
                nlo, nhi = image(Blo, Bhi, todo)
                good = np.all(nlo >= Blo, axis=1) & np.all(nhi <= Bhi, axis=1)
            out_lo[todo[good]], out_hi[todo[good]] = nlo[good], nhi[good]
            ok[todo[good]] = True
            Nlo[todo], Nhi[todo] = nlo, nhi
            todo = todo[~good]
            todo = todo[np.all(np.isfinite(Nlo[todo]) & np.isfinite(Nhi[todo]), axis=1)]
            if not len(todo):
                break
        return np.hstack([out_lo, m_lo]), np.hstack([out_hi, m_hi]), ok

    def step(self, t0: float, t1: float) -> np.ndarray:
        """Advance every piece from t0 to t1; the mask of the pieces that failed (dropped)."""
        F = self.field
        h = t1 - t0  # exact (Sterbenz: t1 <= 2 t0, or t0 = 0)
        Ylo, Yhi = self.hull()
        Blo, Bhi, ok = self.a_priori(t0, t1, h, Ylo, Yhi)
        if not ok.all():
            self.keep(ok)
            Ylo, Yhi, Blo, Bhi = Ylo[ok], Yhi[ok], Blo[ok], Bhi[ok]
        self.between = (Blo, Bhi)  # every solution of the live pieces over [t0, t1]
        P, d = self.P, self.c.shape[1]
        if P == 0:
            return ~ok
        wl, wh = _hull(F.w, np.hstack([_times(P, t0), Blo]), np.hstack([_times(P, t1), Bhi]))
        fixed = np.all((wl > 0) | (wh < 0), axis=1)
        s = np.where(wh < 0, -1.0, 1.0)
        k2, k3 = 0.5 * h * h, h * h * h / 6
        cz = np.column_stack([self.c, self.mc])
        fm, fr = mid_rad(*self._f(t0, t0, cz, cz))
        terms = [np.abs(self.c), np.abs(h * fm)]
        sm, sr = self.c + h * fm, h * fr
        Jm, Jr = np.zeros((P, d, d + 1)), np.zeros((P, d, d + 1))

        def jac(fn, lo, hi):
            mid, rad = mid_rad(*_hull(fn, lo, hi))
            return mid.reshape(-1, d + 1, d).transpose(0, 2, 1), rad.reshape(-1, d + 1, d).transpose(0, 2, 1)

        i2, i1 = np.where(fixed)[0], np.where(~fixed)[0]
        if len(i2):  # order 2: f is analytic on B
            def boxes(lo, hi, a, b):
                return (np.hstack([_times(len(i2), a), lo[i2], s[i2]]), np.hstack([_times(len(i2), b), hi[i2], s[i2]]))
            f3m, f3r = mid_rad(*_hull(F.f3s, *boxes(Blo, Bhi, t0, t1)))
            centre = np.hstack([_times(len(i2), t0), cz[i2], s[i2]])
            f2m, f2r = mid_rad(*_hull(F.f2s, centre, centre))
            sm[i2] += k2 * f2m + k3 * f3m
            sr[i2] += k2 * f2r + k3 * f3r
            terms[0][i2] += np.abs(k2 * f2m) + np.abs(k3 * f3m)
            J1m, J1r = jac(F.j1s, *boxes(Ylo, Yhi, t0, t0))
            J2m, J2r = jac(F.j2s, *boxes(Ylo, Yhi, t0, t0))
            Jm[i2] = h * J1m + k2 * J2m
            Jr[i2] = h * J1r + k2 * J2r + gamma(4) * (np.abs(h * J1m) + np.abs(k2 * J2m))
        if len(i1):  # order 1 through a kink: the Clarke hull of the signs
            def boxes(lo, hi, a, b):
                zl, zh = np.hstack([_times(len(i1), a), lo[i1]]), np.hstack([_times(len(i1), b), hi[i1]])
                ul, uh = _hull(F.w, zl, zh)
                straddle = (ul < 0) & (uh > 0)
                al = np.where(straddle, 0.0, np.minimum(np.abs(ul), np.abs(uh)))
                ah = np.maximum(np.abs(ul), np.abs(uh))
                return np.hstack([zl, al, np.sign(ul)]), np.hstack([zh, ah, np.sign(uh)])
            f2m, f2r = mid_rad(*_hull(F.f2, *boxes(Blo, Bhi, t0, t1)))
            sm[i1] += k2 * f2m
            sr[i1] += k2 * f2r
            terms[0][i1] += np.abs(k2 * f2m)
            J1m, J1r = jac(F.j1, *boxes(Ylo, Yhi, t0, t0))
            Jm[i1], Jr[i1] = h * J1m, h * J1r + gamma(2) * np.abs(h * J1m)
            self.order1 += len(i1)
        # the rounding of sm (a few sums and products, the coefficients h, h^2/2, h^3/6 rounded too)
        sr = round_up(sr * (1 + 8 * UNIT) + gamma(12) * (terms[0] + terms[1]))
        # mean value around (c, mc): x' in S + D_x (A r + g mu) + d_m g_m mu
        Dm = np.eye(d)[None] + Jm[:, :, :d]
        Dr = round_up(Jr[:, :, :d] + gamma(2) * np.abs(Dm))
        dm, dr = Jm[:, :, d], Jr[:, :, d]
        Dg_m, Dg_r = mr_matmul(Dm, Dr, self.g[:, :, None], None)
        g_new = Dg_m[:, :, 0] + dm * self.gm[:, None]
        payload = np.abs(dm) * self.gm[:, None]
        E = round_up(Dg_r[:, :, 0] + dr * self.gm[:, None] + gamma(3) * (np.abs(Dg_m[:, :, 0]) + payload))
        Cm, Cr = mr_matmul(Dm, Dr, self.A, None)
        # Lohner's QR in the V metric: A' = T^-1 Q, the columns ordered by their extent
        TC = self.T[None] @ Cm
        extent = np.linalg.norm(TC * self.rr[:, None, :], axis=1)
        order = np.argsort(-extent, axis=1, kind="stable")
        Q, _ = np.linalg.qr(np.take_along_axis(TC, order[:, None, :], axis=2))
        A_new = np.linalg.solve(self.T[None], Q)
        inverse = verified_inverse(A_new)
        if inverse is None:  # a frame too ill-conditioned to invert: keep the old one
            A_new = self.A
            inverse = verified_inverse(A_new)
        if inverse is None:
            failed = ~ok
            failed[np.where(ok)[0]] = True
            self.keep(np.zeros(self.P, bool))
            return failed
        Ai_m, Ai_r = inverse
        Mm, Mr = mr_matmul(Ai_m, Ai_r, Cm, Cr)
        left = mr_matmul(np.abs(Mm) + Mr, None, self.rr[:, :, None], None)
        push = mr_matmul(np.abs(Ai_m) + Ai_r, None, (sr + E)[:, :, None], None)
        rr = round_up(left[0][:, :, 0] + left[1][:, :, 0] + push[0][:, :, 0] + push[1][:, :, 0])
        self.c, self.A, self.g, self.rr = sm, A_new, g_new, rr
        return ~ok


def _watch(watched: dict, pieces: _Pieces, t: float, lo: np.ndarray, hi: np.ndarray) -> None:
    for m, rows in watched.items():
        j = np.where((pieces.m_lo <= m) & (m <= pieces.m_hi))[0]
        if len(j):
            i = j[0]
            mu = (m - pieces.mc[i]) / pieces.gm[i] if pieces.gm[i] > 0 else 0.0
            parallelepiped = (pieces.c[i] + pieces.g[i] * mu, pieces.A[i].copy(), pieces.rr[i].copy())
            rows.append((t, lo[i, :-1], hi[i, :-1], parallelepiped))


def validated_transient(design: Design, stage: Stage | None, budget: int = TRANSIENT_PIECE_STEPS,
                        pieces: int = PIECES, h: float = STEP, max_depth: int = MAX_DEPTH,
                        spec: CertificateSpec | None = None, x0_radius: Sequence[float] | None = None,
                        t_max: float | None = None, watch: Sequence[float] = (),
                        stay_in_region: bool = True) -> Transient:
    """Enclose the closed loop from the design's initial state over its payload interval until
    every piece lies inside the stage's invariant set {V <= level}.

    Parameters
    ----------
    design : Design
        The design (``design.files.Design``).
    stage : Stage or None
        The SDP's first stage of this design's gains, robot and spec
        (``certify(design).ultimate.invariant``): its V, level and box. It does not depend on the
        initial state. None (no invariant stage) is not proved.
    budget : int
        Piece-steps at most (one piece advanced one step counts one).
    pieces : int
        Payload pieces of the first pass.
    h : float
        The step (s).
    max_depth : int
        Bisections of a piece whose a-priori box fails.
    spec : CertificateSpec, optional
        The payload interval's and the region's source (default: the design's own
        [certificate]); it must be the spec the stage was certified against (``certify``
        passes it), since the stage's invariance holds only for its payload interval.
    x0_radius : array_like, optional
        Half-widths of a box of initial states (q, q') around the design's (default: a point).
    t_max : float, optional
        The last time (s) tried (default: the scenario's horizon).
    watch : sequence of float
        Payloads whose pieces' hulls are kept at every step (``Transient.watched``).
    stay_in_region : bool
        Require the enclosure of (q~, q~') to stay inside the operating region (``spec.region``,
        where the certificate's bounds hold) at every step: a design that leaves it is not proved.

    Returns
    -------
    Transient
        The result: proved or not, and why; the entry time, widths, steps and work.
    """
    spec = design.certificate_spec() if spec is None else spec
    loop = design.closed_loop()
    n = loop.n
    t_max = float(design.scenario.horizon if t_max is None else t_max)
    level = float(stage.level) if stage is not None else float("nan")
    region = np.r_[spec.region.error, spec.region.velocity_error] if stay_in_region else np.full(2 * n, np.inf)

    def refused(reason: str) -> Transient:
        return Transient(METHOD, h, pieces, False, reason, None, None, None, 0, 0, 0.0, level, None, 0, None, 0,
                         np.zeros(0), np.zeros((0, 2 * n)), np.zeros((0, 2 * n)))

    if stage is None or stage.kind != "invariant":
        return refused("no invariant stage of the SDP certificate to enter")
    if not kp_separable(design.family):
        return refused("the family's k_pii are not functions of q~_i alone: no potential U to bound")
    try:
        field = transient_field(design)
    except ConfigError as error:
        return refused(f"not smooth: {error}")
    # the potential's tables reach the stage's box (a hull past it is not inside anyway), else the region
    box, limit = np.asarray(stage.bounds.box.error, float), np.asarray(spec.region.error, float)
    reach = np.where(np.isfinite(box), box, limit)
    if not np.all(np.isfinite(reach)):
        return refused("neither the stage's box nor the operating region bounds the errors: no table of U")
    test = _Invariant(design, stage, field, reach)
    Q_hi = np.asarray(stage.solution.Q_hi, float)
    metric = np.linalg.cholesky(0.5 * (Q_hi + Q_hi.T)).T
    x0 = np.asarray(loop.initial_state(), float)
    radius = np.zeros(2 * n) if x0_radius is None else np.abs(np.asarray(x0_radius, float))
    m_min, m_max = spec.uncertainty.payload_min, spec.uncertainty.payload_max
    edges = np.linspace(m_min, m_max, pieces + 1)
    edges[0], edges[-1] = m_min, m_max
    queue = [(edges[:-1], edges[1:], 0)]
    entered: list[tuple[float, float, float, np.ndarray, float]] = []  # (m_lo, m_hi, t, widths, sup V)
    lost: list[tuple[float, float]] = []
    work, steps, order1, exhausted, exit_time = 0, 0, 0, False, None
    bisected, broken = 0, 0  # pieces bisected; pieces whose a-priori box failed at the last depth
    tube: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    watched = {float(m): [] for m in watch}
    last = int(np.floor(t_max / h + 1e-9))
    while queue:
        lo_m, hi_m, depth = queue.pop(0)
        live = _Pieces(field, metric, x0, radius, lo_m, hi_m)
        retry = []
        k = 0
        while live.P:
            t = k * h
            Ylo, Yhi = live.hull()
            _watch(watched, live, t, Ylo, Yhi)
            inside, sup_v, elo, ehi = test.test(t, Ylo, Yhi)
            row = (elo.min(axis=0), ehi.max(axis=0))
            tube[k] = row if k not in tube else (np.minimum(tube[k][0], row[0]), np.maximum(tube[k][1], row[1]))
            if not np.all(np.maximum(np.abs(row[0]), np.abs(row[1])) <= region):  # a NaN is outside too
                exit_time = t
                break
            for j in np.where(inside)[0]:
                entered.append((live.m_lo[j], live.m_hi[j], t, Yhi[j, :-1] - Ylo[j, :-1], float(sup_v[j])))
            if inside.any():
                live.keep(~inside)
            if not live.P or k >= last:
                break
            if work + live.P > budget:
                exhausted = True
                break
            before_lo, before_hi = live.m_lo.copy(), live.m_hi.copy()
            failed = live.step(k * h, (k + 1) * h)
            work += len(before_lo)
            k += 1
            if not np.all(test.error_bounds((k - 1) * h, k * h, *live.between) <= region):  # between the steps
                exit_time = k * h
                break
            if failed.any():
                if depth < max_depth:
                    a, b = before_lo[failed], before_hi[failed]
                    mid = 0.5 * (a + b)
                    retry.append((np.r_[a, mid], np.r_[mid, b]))
                else:
                    lost.extend(zip(before_lo[failed], before_hi[failed]))
                    broken += int(failed.sum())
                bisected += int(failed.sum()) if depth < max_depth else 0
        steps = max(steps, k)
        order1 += live.order1
        if live.P:
            lost.extend(zip(live.m_lo, live.m_hi))
        if retry:
            queue.append((np.concatenate([r[0] for r in retry]), np.concatenate([r[1] for r in retry]), depth + 1))
        if exhausted or exit_time is not None:
            lost.extend((a, b) for lo_q, hi_q, _ in queue for a, b in zip(lo_q, hi_q))
            queue = []
    span = m_max - m_min
    covered = float(sum(b - a for a, b, *_ in entered) / span) if span > 0 else float(bool(entered) and not lost)
    proved = bool(entered) and not lost and exit_time is None and not exhausted
    if proved:
        reason = "every payload piece entered the invariant set"
    elif exit_time is not None:
        reason = f"the enclosure of the errors leaves the operating region at t = {exit_time:.4g} s"
    elif exhausted:
        reason = f"the budget of {budget} piece-steps ran out"
    elif lost:
        parts = [f"{broken} whose a-priori enclosure failed after {max_depth} bisection(s)"] if broken else []
        if len(lost) > broken:
            parts.append(f"{len(lost) - broken} still outside at t = {t_max:g} s")
        reason = f"{len(lost)} payload piece(s) not carried into the invariant set: {', '.join(parts)}"
    else:
        reason = "nothing entered"
    keys = sorted(tube)
    widths = tuple(float(x) for x in np.max([e[3] for e in entered], axis=0)) if entered else None
    return Transient(
        METHOD, h, pieces, proved, reason,
        max(e[2] for e in entered) if proved else None,
        min(e[2] for e in entered) if entered else None,
        widths if proved else None, steps, work, covered, level,
        max(e[4] for e in entered) if entered else None, order1, exit_time, bisected,
        np.array([k * h for k in keys]), np.array([tube[k][0] for k in keys]).reshape(-1, 2 * n),
        np.array([tube[k][1] for k in keys]).reshape(-1, 2 * n),
        tuple(WatchedRun(m, np.array([r[0] for r in rows]), np.array([r[1] for r in rows]).reshape(-1, 2 * n),
                         np.array([r[2] for r in rows]).reshape(-1, 2 * n), tuple(r[3] for r in rows))
              for m, rows in watched.items()),
        tuple(sorted((float(e[0]), float(e[1]), float(e[2])) for e in entered)))


def stored_transient(design: Design, stage: Stage | None, budget: int = TRANSIENT_PIECE_STEPS,
                     spec: CertificateSpec | None = None) -> Transient:
    """``validated_transient`` with the method's defaults, kept in the bounds' disk store
    (``design.bounds_store.stored_record``) under the SHA-256 of everything it is a function of
    (the design, the spec, the stage, the budget, the method's constants) and of the code and
    solvers: the same input gives the same record, so a second certify of a design reads it
    back (``from_cache``) instead of integrating again.

    Parameters
    ----------
    design : Design
        The design.
    stage : Stage or None
        The SDP's invariant stage to enter.
    budget : int
        Piece-steps at most.
    spec : CertificateSpec, optional
        The certificate's spec (default: the design's).

    Returns
    -------
    Transient
        The transient, computed or read back.
    """
    spec = design.certificate_spec() if spec is None else spec
    key = inputs_digest(design.robot, design.trajectory, design.scenario, design.family,
                        np.asarray(design.theta, float), spec, stage, int(budget), METHOD, PIECES, STEP, MAX_DEPTH)

    def compute() -> Transient:
        return validated_transient(design, stage, budget=budget, spec=spec)
    if key is None:
        return compute()
    return stored_record("validated-transient", (key,), compute, Transient.to_record, Transient.from_record,
                         certificate_code_digest())

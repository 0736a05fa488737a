"""Theorem 1 as a certificate: its conditions with margins, its constants, and what they guarantee.

For a design (robot, reference, scenario, family, gains), an uncertainty set, an operating
region and a bounds mode, ``certify`` computes the bounds of ``design.model_bounds`` and ``design.gain_bounds``, checks the
conditions (K_d > 0 with k_d1 > delta_C, structure (15)-(16), K_p^m > 0 and K_p^M > 0 as SDPs),
chooses alpha, rho and beta2 to make the ultimate-bound radius r = sqrt(eps / (mu c_lo)) as
small as the theorem allows, and says whether the set the theorem confines the errors to stays
inside the region where a regional certificate's bounds hold. Beside it, the SDP certificate of
``design.ultimate`` (the ultimate bound), on the same bounds: a regional certificate whose SDP
invariant set holds the initial error and lies in the region is proved.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..sim.scenario import initial_error

from .bound_types import CONSTANTS, GainBounds, ModelBounds, Region
from .describe import time_scope_note, transient_note, ultimate_notes
from .enclosures import confinement_radius, k_star, potentials_population
from .files import CertificateSpec, Design
from .gain_bounds import gain_bounds
from .model_bounds import model_bounds
from .sdp import psd_margin
from .theorem import AlphaRhoSearch, TheoremConstants, theorem_constants
from .trajectory_bounds import time_scope
from .transient import Transient, stored_transient
from .ultimate import UltimateBound, ultimate_bound


@dataclass(frozen=True)
class Condition:
    """One hypothesis of Theorem 1: whether it holds and by how much (margin > 0 means it holds).

    ``key`` is its stable identifier (stored with every evaluation, read by reports); ``name``
    the text shown to people; ``scale`` the size a violation is measured against when
    candidates are ranked (delta_C for the damping condition, 1 otherwise).
    """

    key: str
    name: str
    holds: bool
    margin: float
    detail: str = ""
    scale: float = 1.0


VERDICTS = ("failed", "conditional", "proved")  # weakest first


@dataclass(frozen=True)
class Requirement:
    """A certificate quality a campaign may demand of every candidate.

    ``verdict``: at least "conditional" or "proved"; ``min_mu``: a rate mu (1/s) at least this;
    ``max_r``: an ultimate-bound radius r at most this; ``damping_margin`` m: k_d1 >= (1 + m)
    delta_C, which keeps designs off the boundary k_d1 = delta_C where mu tends to 0. The rate
    and radius must be met at one admissible choice of alpha and rho. ``max_position_bound``
    (rad, per joint): the SDP ultimate bound (``design.ultimate``) proved, from an invariant set
    holding the design's own initial error, and at most this on every joint; it costs an SDP
    solve per design, so a campaign checks it on its finalists, not in the screening.
    ``position_from_start``: whether that SDP invariant set must hold the design's own initial
    error (True, the default); False asks only for the ultimate bound (a baseline whose own
    invariant set misses its initial error asks no more of a candidate than it has itself).
    """

    verdict: str | None = None
    min_mu: float = 0.0
    max_r: float = math.inf
    damping_margin: float = 0.0
    max_position_bound: tuple[float, ...] | None = None
    position_from_start: bool = True

    def __post_init__(self) -> None:
        if self.max_position_bound is not None:  # read back from JSON as a list
            object.__setattr__(self, "max_position_bound", tuple(float(x) for x in self.max_position_bound))

    @property
    def active(self) -> bool:
        return (self.verdict is not None or self.min_mu > 0 or math.isfinite(self.max_r) or self.damping_margin > 0
                or self.max_position_bound is not None)

    def at_least(self, verdict: str) -> bool:
        """Whether ``verdict`` meets this requirement's verdict."""
        return self.verdict is None or VERDICTS.index(verdict) >= VERDICTS.index(self.verdict)

    @classmethod
    def as_strong_as(cls, certificate: "Certificate", damping_margin: float = 0.0) -> "Requirement":
        """At least the quality of a given certificate (e.g. the paper's own design of a family):
        its verdict or better, a rate no smaller, a radius no larger."""
        if certificate.verdict == "failed":
            return cls(damping_margin=damping_margin)
        return cls(certificate.verdict, certificate.mu, certificate.r, damping_margin)

    def stronger(self, other: "Requirement") -> "Requirement":
        """Both requirements at once."""
        verdict = max((v for v in (self.verdict, other.verdict) if v), key=VERDICTS.index, default=None)
        asking = [r for r in (self, other) if r.max_position_bound is not None]
        position = tuple(min(pair) for pair in zip(*(r.max_position_bound for r in asking))) if asking else None
        from_start = any(r.position_from_start for r in asking) if asking else True
        return Requirement(verdict, max(self.min_mu, other.min_mu), min(self.max_r, other.max_r),
                           max(self.damping_margin, other.damping_margin), position, from_start)

    def describe(self) -> str:
        parts = [f"verdict {self.verdict} or better"] if self.verdict else []
        if self.min_mu > 0:
            parts.append(f"mu >= {self.min_mu:.4g} 1/s")
        if math.isfinite(self.max_r):
            parts.append(f"r <= {self.max_r:.4g}")
        if self.damping_margin > 0:
            parts.append(f"k_d1 >= {1 + self.damping_margin:g} delta_C")
        if self.max_position_bound is not None:
            bound = ", ".join(f"{b:.4g}" for b in self.max_position_bound)
            parts.append(f"SDP ultimate bound |q~_i| <= ({bound}) rad"
                         + (", its invariant set holding the initial error" if self.position_from_start else ""))
        return ", ".join(parts) or "none"


@dataclass(frozen=True)
class Certificate:
    """The outcome of checking Theorem 1 (and optionally the SDP bound) for one design.

    ``bounds`` and ``gains`` are the model and gain bounds the conditions were checked with,
    ``conditions`` each condition with its margin, ``certified`` whether all of them hold, and
    ``constants`` the chosen (alpha, rho) with mu (1/s), epsilon and r (None when no admissible
    pair exists). ``confinement_radius`` is the radius of the ball ||(q~, q~')|| the theorem
    confines the errors to (inf without constants); ``region_invariant`` whether that ball, and
    the initial error, lie in the operating region (always, for a global certificate);
    ``ball_in_region`` whether the ultimate-bound ball B(r) does. ``notes`` explain the verdict;
    ``ultimate`` is the SDP certificate (``design.ultimate``), None when not computed.
    ``time_scope`` the times the certificate covers: ``"all t >= 0"`` for a reference bounded for
    all time (its bounds taken over its whole range), ``"0 <= t <= T s"`` for one known on the
    horizon T only (user formulas); see ``design.trajectory_bounds.time_scope``.
    """

    bounds: ModelBounds
    gains: GainBounds
    conditions: tuple[Condition, ...]
    certified: bool
    constants: TheoremConstants | None
    confinement_radius: float
    region_invariant: bool
    ball_in_region: bool
    notes: tuple[str, ...] = field(default=())
    ultimate: UltimateBound | None = None  # the SDP certificate (design.ultimate), None when not computed
    time_scope: str = ""  # the times covered: "all t >= 0" or "0 <= t <= T s" (design.trajectory_bounds.time_scope)
    transient: Transient | None = None  # the validated transient into the SDP invariant set, None when not run

    @property
    def scope(self) -> str:
        return self.gains.scope

    @property
    def invariant_in_region(self) -> bool:
        """Whether some proof keeps the errors in the region: Theorem 1's confinement set or the
        SDP invariant set (holding the initial error) lies inside it."""
        return (self.region_invariant or bool(self.ultimate is not None and self.ultimate.invariant_set_in_region)
                or bool(self.transient is not None and self.transient.proved))

    @property
    def proved_by(self) -> str:
        """What shows the errors stay where the bounds hold: Theorem 1 alone (global, or its
        confinement set inside the region), with the SDP invariant set, or with the validated
        transient that carries the initial error into that set. "Theorem 1" when nothing does."""
        if self.scope == "global" or self.region_invariant:
            return "Theorem 1"
        if self.ultimate is not None and self.ultimate.invariant_set_in_region:
            return "Theorem 1 and the SDP invariant set"
        if self.transient is not None and self.transient.proved:
            return "Theorem 1, the SDP invariant set and the validated transient"
        return "Theorem 1"

    @property
    def verdict(self) -> str:
        """``proved``: every condition holds and the conclusion is valid where it is claimed (a
        global certificate, or a regional one whose confinement set, or SDP invariant set holding
        the initial error, lies inside the region); ``conditional``: the conditions hold on the
        region but the region is not shown invariant, so the conclusion holds only while the
        errors stay in it; ``failed``: a condition fails (see ``failures``)."""
        if not self.certified:
            return "failed"
        return "proved" if self.invariant_in_region else "conditional"

    @property
    def failures(self) -> list[Condition]:
        return [c for c in self.conditions if not c.holds]

    @property
    def r(self) -> float:
        return self.constants.r if self.constants else math.inf

    @property
    def mu(self) -> float:
        return self.constants.mu if self.constants else 0.0

    def to_dict(self) -> dict:
        b, g = self.bounds, self.gains
        out = {k: getattr(b, k) for k in CONSTANTS}
        out.update(
            bounds_mode=b.mode, methods=b.methods,
            k_p1=g.k_p1, k_p2=g.k_p2, k_d1=g.k_d1, k_d2=g.k_d2,
            kp_min=list(g.kp_min), kp_max=list(g.kp_max), Kp_m=g.Kp_m.tolist(), Kp_M=g.Kp_M.tolist(),
            scope=g.scope, scope_note=g.scope_note, time_scope=self.time_scope,
            conditions=[asdict(c) for c in self.conditions], conditions_hold=self.certified, verdict=self.verdict,
            proved_by=self.proved_by,
            refinement={name: {"bound": r.bound, "sampled": r.sampled, "tightness": r.tightness, "cells": r.cells,
                               "max_cells": r.max_cells, "converged": r.converged, "from_cache": r.from_cache}
                        for name, r in b.refinement.items()},
            region_invariant=self.region_invariant, ball_in_region=self.ball_in_region,
            confinement_radius=self.confinement_radius, notes=list(self.notes),
        )
        constants = asdict(self.constants) if self.constants else {}
        for key in ("alpha", "rho", "mu", "epsilon", "r"):
            out[key] = constants.get(key)
        out["theorem"] = constants
        out["ultimate_bound"] = self.ultimate.to_dict() if self.ultimate is not None else None
        out["transient"] = self.transient.to_dict() if self.transient is not None else None
        return _json_safe(out)


def _json_safe(value):
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def quality_population(b: ModelBounds, gains: list[GainBounds], potentials: np.ndarray, e0: np.ndarray,
                       ed0: np.ndarray, requirement: "Requirement | None" = None, region: Region | None = None,
                       refine: int = 24) -> dict[str, np.ndarray]:
    """For every candidate at once: the radius r and rate mu at the best admissible (alpha, rho)
    and the smallest violation of ``requirement`` there (0: met), searched on the grid
    ``best_constants`` uses, then by ``refine`` rounds of a pattern search that halves its step
    (``design.theorem.AlphaRhoSearch``).

    Vectorised over the population: one numpy pass per round judges a whole generation (a
    campaign's screening step). Every value is achieved at some admissible alpha, rho, so a
    candidate judged to meet a requirement here meets it; "proved" for a regional certificate
    means a confinement ball sqrt(max(V0, eps/mu) / c_lo) inside ``region``.

    Parameters
    ----------
    b : ModelBounds
        The model bounds.
    gains : list of GainBounds
        Each candidate's gain bounds.
    potentials : numpy.ndarray
        Each candidate's bound of the potential at the initial error.
    e0, ed0 : numpy.ndarray
        The initial error q~(0), q~'(0).
    requirement : Requirement, optional
        What a candidate must meet (none by default).
    region : Region, optional
        The operating region (for a regional "proved").
    refine : int
        Rounds of the pattern search.

    Returns
    -------
    dict of str to numpy.ndarray
        ``r``, ``mu`` and ``violation``, one per candidate.
    """
    req = requirement or Requirement()
    P = len(gains)
    search = AlphaRhoSearch.of(b, gains, potentials, e0, ed0)
    regional = np.array([g.scope != "global" for g in gains])
    inside = region is None or bool(np.all(np.abs(e0) <= region.error) and np.all(np.abs(ed0) <= region.velocity_error))
    half = math.inf if region is None else region.smallest_half_width

    def judge(s, w, index, req):
        """(score, miss, r, mu) at grid coordinates s, w (arrays broadcast against ``index``)."""
        with np.errstate(all="ignore"):
            c = search.constants(s, w, index)
            feasible = c["feasible"] & (search.k_p1[index] > 0) & (b.m1 > 0)
            r, mu = np.where(feasible, c["r"], np.inf), np.where(feasible, c["mu"], 0.0)
            confinement = confinement_radius(c["V0"], c["epsilon"], mu, c["c_lo"])
            misses = [np.zeros(np.shape(r))]
            if req.min_mu > 0:
                misses.append(np.maximum(0.0, 1.0 - mu / req.min_mu))
            if math.isfinite(req.max_r):
                misses.append(np.where(np.isfinite(r), np.maximum(0.0, np.log(r / req.max_r)), 1e3))
            if req.verdict == "proved":
                invariant = ~regional[index] | ((confinement <= half) & inside)
                misses.append(np.where(invariant, 0.0, np.where(np.isfinite(confinement),
                                                                np.log(np.maximum(confinement / half, 1.0)) + 1e-3, 1e3)))
            miss = np.where(feasible, np.maximum.reduce(misses), np.inf)
            score = np.where(feasible, 1e3 * miss + np.log(np.where(np.isfinite(r), r, 1e300)), np.inf)
        return score, miss, r, mu

    def search_for(req):
        """Each candidate's (s, w): the best grid point, then the pattern search from it."""
        return search.patterned(lambda s, w, index: judge(s, w, index, req)[0], refine)

    # The search for the requirement, and, when it asks for a rate or a radius, the plain one
    # (smallest r) as a second start: a design whose requirement was set from its own plain
    # search (a baseline) then meets it exactly, wherever the requirement's own search ends.
    wants_quality = req.min_mu > 0 or math.isfinite(req.max_r)
    starts = [search_for(req)] + ([search_for(Requirement())] if wants_quality else [])
    judged = [judge(s_best, w_best, np.arange(P), req) for s_best, w_best in starts]
    pick = np.argmin(np.stack([score for score, *_ in judged]), axis=0)
    rows = np.arange(P)
    score, miss, r, mu = (np.stack(column)[pick, rows] for column in zip(*judged))
    return {"r": r, "mu": mu, "violation": miss}


def best_constants(b: ModelBounds, g: GainBounds, potential0: float, e0, ed0, half: float | None = None,
                   min_mu: float = 0.0) -> TheoremConstants | None:
    """Choose alpha and rho to minimise r (or, when epsilon = 0, to maximise the rate mu).

    With ``half`` (a regional certificate's smallest region half-width), choices whose
    confinement ball sqrt(max(V0, eps/mu) / c_lo) fits inside the region come first: a radius
    is worth having only where the regional bounds hold. With ``min_mu``, choices whose rate
    reaches it come first (a campaign's requirement is then met at the reported constants).
    Searched on the grid of ``quality_population``, then by Nelder-Mead
    (``design.theorem.AlphaRhoSearch``).

    Parameters
    ----------
    b : ModelBounds
        The model bounds.
    g : GainBounds
        The gain bounds.
    potential0 : float
        A guaranteed upper bound of the potential at the initial error.
    e0, ed0 : array_like
        The initial error q~(0), q~'(0).
    half : float, optional
        The region's smallest half-width (regional certificates).
    min_mu : float
        A rate to reach, 1/s.

    Returns
    -------
    TheoremConstants or None
        The constants at the best choice; None when no choice is admissible.
    """
    if g.k_p1 <= 0 or b.m1 <= 0:
        return None
    search = AlphaRhoSearch.of(b, [g], [potential0], e0, ed0)

    def scores(s, w, index) -> np.ndarray:
        """The objective at grid coordinates (arrays): one numpy pass for the whole grid."""
        c = search.constants(s, w, index)
        with np.errstate(all="ignore"):
            value = np.where(c["epsilon"] > 0, np.log(c["r"]), -np.log(c["mu"]))
            if min_mu > 0:
                value = value + np.where(c["mu"] < min_mu, 1e3 + np.log(min_mu / c["mu"]), 0.0)
            if half is not None:
                confinement = confinement_radius(c["V0"], c["epsilon"], c["mu"], c["c_lo"])
                value = value + np.where(confinement > half, 1e3 + np.log(confinement / half), 0.0)
        return np.where(c["feasible"], value, np.inf)

    best = search.polished(scores)
    if best is None:
        return None
    alpha, rho = search.coordinates(*best, 0)
    return theorem_constants(b, g, potential0, e0, ed0, float(alpha), float(rho))


LOOSE_HINTS = ("m1_positive", "bounds_finite", "gains_finite", "finite", "admissible_alpha_rho")  # notes that give their detail
_CONSTANT_KEYS = ("alpha", "rho", "beta2", "mu", "epsilon", "r", "V0")


def _non_finite_constants(c: TheoremConstants) -> list[str]:
    """The constants of (27)-(57) that are not finite numbers (empty: all are)."""
    return [key for key in _CONSTANT_KEYS if not math.isfinite(getattr(c, key))]


def _non_finite_gains(g: GainBounds) -> list[str]:
    """The gain bounds of (16)-(18) that are not finite numbers (empty: all are)."""
    values = {"k_p1": g.k_p1, "k_p2": g.k_p2, "k_d1": g.k_d1, "k_d2": g.k_d2, "k_pii^m": g.kp_min,
              "k_pii^M": g.kp_max, "K_p^m": g.Kp_m, "K_p^M": g.Kp_M}
    return [name for name, value in values.items() if not np.all(np.isfinite(np.asarray(value, float)))]


def _overflowing_constants(b: ModelBounds, g: GainBounds, potential0: float, e0, ed0) -> list[str]:
    """The constants of (27)-(57) that are not finite at a middle choice of alpha and rho (gains or
    model bounds so large that the theorem's arithmetic overflows), for a failure's detail."""
    if not (math.isfinite(potential0) and g.k_p1 > 0 and b.m2 > 0):
        return ["V0"] if not math.isfinite(potential0) else []
    with np.errstate(all="ignore"):
        alpha = np.float64(min(g.k_p1 / b.m2, b.m1 / b.m2)) * 1e-5
        rho = np.float64(k_star(b, g.k_d2)) / g.k_p1  # numpy numbers: an overflow is inf, not an exception
        c = AlphaRhoSearch.of(b, [g], [potential0], e0, ed0).at(alpha, rho, 0)
    raw = ("c1", "c2", "c3", "c4", "eta1", "eta2", "nu1", "nu2", "gamma1", "gamma2", "gamma21", "V0")
    return [key for key in raw if not np.all(np.isfinite(c[key]))]  # beta2, mu, r: NaN whenever infeasible


def _sdp_margin(K: np.ndarray) -> tuple[float, str]:
    """The SDP margin of K, or -inf with the reason when no trustworthy margin exists (a
    non-finite entry, a solver that does not converge): never a pass by default."""
    if not np.all(np.isfinite(K)):
        return -math.inf, "a non-finite entry: no margin"
    try:
        return psd_margin(K), ""
    except Exception as exc:  # noqa: BLE001 - any solver failure proves nothing
        return -math.inf, f"the SDP solver failed ({type(exc).__name__}: {exc}): no margin"


NEAR_SINGULAR = 0.01
"""A best-found lambda_min(M) below this fraction of m2 is near singular: a failing m1 then says
what armature would do (the Panda without it: 0.0038 against 14.4)."""


def model_conditions(b: ModelBounds) -> list[Condition]:
    """What the model bounds must satisfy before the theorem can be applied: finite numbers,
    and a positive guaranteed m1 (Property 3). When m1 is not positive only because its
    guaranteed bound is looser than the truth, the detail says so and how to refine it.

    Parameters
    ----------
    b : ModelBounds
        The model bounds.

    Returns
    -------
    list of Condition
        ``bounds_finite`` and ``m1_positive``.
    """
    finite = b.finite
    out = [Condition("bounds_finite", "every model bound is a finite number", finite, 0.0 if finite else -1.0,
                     "non-finite: " + ", ".join(k for k in CONSTANTS if not math.isfinite(getattr(b, k)))
                     if not finite else "")]
    m1_ok = math.isfinite(b.m1) and b.m1 > 0
    refined = b.refinement.get("m1")
    detail = f"m1 = {b.m1:.4g} (guaranteed)"
    if refined is not None:
        detail += f"; sampled minimum {refined.sampled:.4g}"
        if b.m1 <= 0 < refined.sampled:
            detail += (": the guaranteed bound is too loose to certify; refine it with a smaller "
                       "[certificate] tolerance or a larger refine_cells")
            if refined.sampled < NEAR_SINGULAR * b.m2 and "armature" not in b.methods.get("m1", ""):
                detail += (f"; M is near singular (its smallest eigenvalue below {NEAR_SINGULAR:.0%} of m2), as "
                           "an arm's wrist is without its motors' rotor inertia: [robot] armature (kg m^2 per "
                           "joint) puts min(armature) under m1")
    out.append(Condition("m1_positive", "Property 3: m1 > 0 (M(q) positive definite, guaranteed)",
                         m1_ok, b.m1 if math.isfinite(b.m1) else -1.0, detail))
    return out


def damping_condition(b: ModelBounds, g: GainBounds, margin: float) -> Condition:
    """k_d1 >= (1 + margin) delta_C: a relative damping margin that keeps a design off the
    boundary k_d1 = delta_C of Theorem 1, where the rate mu tends to 0 and r to infinity.

    Parameters
    ----------
    b : ModelBounds
        The model bounds.
    g : GainBounds
        The gain bounds.
    margin : float
        The relative margin m.

    Returns
    -------
    Condition
        ``damping_margin``.
    """
    need = (1.0 + margin) * b.delta_C
    return Condition("damping_margin", f"k_d1 >= (1 + {margin:g}) delta_C", g.k_d1 >= need, g.k_d1 - need,
                     f"k_d1 = {g.k_d1:.6g}, (1 + {margin:g}) delta_C = {need:.6g}", scale=1.0 + abs(b.delta_C))


def meets(cert: "Certificate", requirement: Requirement) -> tuple[bool, list[str]]:
    """Whether a certificate has the quality a requirement asks for, and what it misses.

    Parameters
    ----------
    cert : Certificate
        The certificate.
    requirement : Requirement
        What it must meet.

    Returns
    -------
    tuple of (bool, list of str)
        Whether it meets it, and each miss in words.
    """
    misses = []
    if not requirement.at_least(cert.verdict):
        misses.append(f"verdict {cert.verdict}, not {requirement.verdict} or better")
    if requirement.min_mu > 0 and not cert.mu >= requirement.min_mu:
        misses.append(f"mu {cert.mu:.4g} < {requirement.min_mu:.4g}")
    if math.isfinite(requirement.max_r) and not cert.r <= requirement.max_r:
        misses.append(f"r {cert.r:.4g} > {requirement.max_r:.4g}")
    if requirement.damping_margin > 0 and not cert.gains.k_d1 >= (1 + requirement.damping_margin) * cert.bounds.delta_C:
        misses.append(f"k_d1 {cert.gains.k_d1:.4g} < (1 + {requirement.damping_margin:g}) delta_C")
    if requirement.max_position_bound is not None:
        carried = getattr(cert, "transient", None) is not None and cert.transient.proved
        misses.extend(_position_misses(cert.ultimate, requirement.max_position_bound, requirement.position_from_start,
                                       carried))
    return not misses, misses


def _position_misses(sdp: "UltimateBound | None", limits: tuple[float, ...], from_start: bool = True,
                     carried: bool = False) -> list[str]:
    """Why an SDP ultimate bound does not meet ``limits`` (nothing when it does); ``from_start``:
    the design's initial error must reach its invariant set (the set holds it, or the validated
    transient carries it there: ``carried``)."""
    if sdp is None or not sdp.feasible or sdp.position_bound is None:
        return ["no SDP ultimate bound proved" + (f" ({sdp.notes[0]})" if sdp is not None and sdp.notes else "")]
    if from_start and not (sdp.contains_initial_error or carried):
        return ["the SDP invariant set does not hold the initial error, and no validated transient carries it there"]
    over = [f"joint {i + 1}: {b:.4g} > {m:.4g}" for i, (b, m) in enumerate(zip(sdp.position_bound, limits))
            if not b <= m]
    return [f"SDP ultimate bound over max_position_bound ({', '.join(over)}) rad"] if over else []


def hypotheses(b: ModelBounds, g: GainBounds, kd_margin: float = 0.0) -> list[Condition]:
    """The hypotheses of Theorem 1, each with its margin (margin > 0: it holds).

    ``kd_margin`` asks for k_d1 > delta_C + kd_margin: the theorem needs only k_d1 > delta_C,
    but a design on that boundary has a rate mu near 0 and a huge radius r.

    The matrix conditions are SDPs (cvxpy); for a diagonal K_p^m the SDP margin is its
    smallest diagonal entry, which is used directly (the optimiser calls this per candidate).

    Parameters
    ----------
    b : ModelBounds
        The model bounds.
    g : GainBounds
        The gain bounds.
    kd_margin : float
        The required margin of k_d1 over delta_C.

    Returns
    -------
    list of Condition
        Finite gains, structure (15), (16), K_d > 0, k_d1 > delta_C, K_p^m > 0, K_p^M > 0.
    """
    non_finite = _non_finite_gains(g)
    if g.has_couplings:
        (kp_m_margin, why_m), (kp_M_margin, why_M) = _sdp_margin(g.Kp_m), _sdp_margin(g.Kp_M)
        how = "SDP margin: largest t with K - t I >= 0"
    else:
        kp_m_margin, kp_M_margin = min(g.kp_min), min(g.kp_max)
        why_m = why_M = ""
        how = "diagonal: the SDP margin is the smallest diagonal entry"
    tol = 1e-7 * max(1.0, float(np.abs(g.Kp_M).max()))
    return [
        Condition("gains_finite", "every gain bound is a finite number", not non_finite, -1.0 if non_finite else 0.0,
                  "non-finite: " + ", ".join(non_finite) if non_finite else ""),
        Condition("structure", "structure (15): K_p symmetric with constant off-diagonal entries, each k_pii a "
                               "function of q~_i, K_d symmetric",
                  g.structure_ok, 0.0 if g.structure_ok else -1.0, g.structure_note),
        Condition("kp_min", "(16): k_pii^m > 0", min(g.kp_min) > 0, min(g.kp_min), f"k_pii^m = {list(g.kp_min)}"),
        Condition("kd_positive", "K_d positive definite: k_d1 > 0", g.k_d1 > 0, g.k_d1, g.scope_note),
        Condition("kd_over_delta_C", "k_d1 > delta_C", g.k_d1 > b.delta_C + kd_margin, g.k_d1 - b.delta_C - kd_margin,
                  f"k_d1 = {g.k_d1:.6g}, delta_C = {b.delta_C:.6g} ({b.mode})"
                  + (f", required margin {kd_margin:g}" if kd_margin else ""), scale=1.0 + abs(b.delta_C)),
        Condition("kp_m_pd", "K_p^m positive definite (SDP margin)", kp_m_margin > tol, kp_m_margin, why_m or how),
        Condition("kp_M_pd", "K_p^M positive definite (SDP margin)", kp_M_margin > tol, kp_M_margin, why_M or how),
    ]


def certify(design: Design, spec: CertificateSpec | None = None, requirement: Requirement | None = None,
            ultimate: bool = True) -> Certificate:
    """The Theorem 1 certificate of one design against ``spec`` (default: the design's own
    [certificate] table). The one entry point: the CLI, campaigns, reports and compare all
    certify through it, so every option of the spec counts everywhere alike. With a campaign's
    ``requirement``, alpha and rho are chosen to meet its rate where they can. With
    ``ultimate`` the SDP certificate of ``design.ultimate`` is computed beside it (about 2 s for
    the paper's arm): its bound, and a regional verdict it can upgrade to proved.

    Parameters
    ----------
    design : Design
        The design.
    spec : CertificateSpec, optional
        The uncertainty set, region, bounds mode and refinement (default: the design's own).
    requirement : Requirement, optional
        A campaign's requirement (its rate steers alpha and rho).
    ultimate : bool
        Compute the SDP certificate beside Theorem 1's.

    Returns
    -------
    Certificate
        The conditions, constants, notes and verdict.
    """
    spec = design.certificate_spec() if spec is None else spec
    robot, trajectory, scenario = design.robot, design.trajectory, design.scenario
    family, theta, region = design.family, np.asarray(design.theta, float), spec.region
    b = model_bounds(robot, trajectory, scenario, spec.uncertainty, spec.mode, spec.tolerance, spec.refine_cells)
    g = gain_bounds(family, theta, region)
    n = robot.n
    e0, ed0 = initial_error(trajectory, scenario, n)

    conditions = model_conditions(b) + hypotheses(b, g, spec.kd_margin)
    notes: list[str] = []
    constants = None
    potential0 = None
    if all(c.holds for c in conditions):
        potential0 = float(potentials_population(family, theta[None, :], e0, cells_per_joint=2048)[0])
        half = region.smallest_half_width if g.scope != "global" else None
        constants = best_constants(b, g, potential0, e0, ed0, half, requirement.min_mu if requirement else 0.0)
        gap = (constants.gamma2 - constants.gamma21 * constants.omega) if constants else -math.inf
        detail = "gamma2 - gamma21 * omega at the chosen alpha"
        if constants is None:
            overflow = _overflowing_constants(b, g, potential0, e0, ed0)
            detail = "no alpha, rho in the search meets them" + (
                f"; the arithmetic of (27)-(57) overflows: non-finite {', '.join(overflow)}" if overflow else "")
        conditions.append(Condition("admissible_alpha_rho", "admissible alpha, rho: (27), (28) and (56)", constants is not None,
                                    gap if constants else -1.0, detail))
    missing = _non_finite_constants(constants) if constants is not None else []
    if missing:
        conditions.append(Condition("finite", "every constant of (27)-(57) is a finite number", False, -1.0,
                                    "non-finite: " + ", ".join(missing) + " (a non-finite constant proves nothing)"))
    certified = all(c.holds for c in conditions)
    for c in conditions:
        if not c.holds:
            notes.append(f"fails: {c.name} (margin {c.margin:.4g})" + (f": {c.detail}" if c.key in LOOSE_HINTS else ""))

    sdp = ultimate_bound(design, spec, b, g, potential0) if ultimate else None
    upgraded = sdp is not None and sdp.invariant_set_in_region
    half = region.smallest_half_width
    outside = [i for i in range(n) if abs(e0[i]) > region.error[i] or abs(ed0[i]) > region.velocity_error[i]]
    confinement = math.inf if constants is None else float(
        confinement_radius(constants.V0, constants.epsilon, constants.mu, constants.c_lo))
    transient = None
    if (certified and g.scope != "global" and not upgraded and not (confinement <= half and not outside)
            and sdp is not None and sdp.feasible and sdp.invariant_set_inside and spec.transient_steps > 0):
        # the SDP set lies in the region but does not hold q~(0): carry the start into it, guaranteed
        transient = stored_transient(design, sdp.invariant, budget=spec.transient_steps, spec=spec)
        notes.append(transient_note(transient, spec))
        upgraded = transient.proved
    ball_in_region = constants is not None and constants.r <= half
    if g.scope == "global":
        region_invariant = certified
        notes.append("global certificate: the bounds hold everywhere, so no region needs to be invariant")
    else:
        region_invariant = certified and confinement <= half and not outside
        if outside:
            notes.append(f"the initial error lies outside the operating region on joints {[i + 1 for i in outside]}")
        if certified and not region_invariant and not upgraded:
            notes.append(
                f"CONDITIONAL: the theorem confines the errors to ||(q~, q~')|| <= {confinement:.4g}, which does not "
                f"lie inside the operating region (smallest half-width {half:.4g}); the regional bounds are only "
                f"known to hold inside it, so the conclusion holds only while the errors stay in the region")
        if certified and not ball_in_region:
            notes.append(f"the ultimate-bound ball B(r), r = {constants.r:.4g}, is larger than the region itself")
    if sdp is not None:
        notes.extend(ultimate_notes(sdp, certified, g.scope == "global" or region_invariant,
                                    carried=transient is not None and transient.proved))
    times = time_scope(trajectory, scenario.steps * scenario.plant_dt)
    if not times.all_time:
        notes.append(time_scope_note(times))
    return Certificate(b, g, tuple(conditions), certified, constants, confinement, region_invariant,
                       ball_in_region, tuple(notes), sdp, times.text, transient)


__all__ = ["Certificate", "Condition", "LOOSE_HINTS", "NEAR_SINGULAR", "Requirement", "VERDICTS", "best_constants", "certify",
           "damping_condition", "hypotheses", "meets", "model_conditions", "quality_population"]

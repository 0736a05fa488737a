"""A family's best design against its baseline on every axis, and the words for a comparison.

One home for "how does the best compare": the objective, the tail error, the peak torque
against the limits, and every claim the certificate makes (Theorem 1's verdict, rate mu and
radius r, the SDP ultimate position bound and whether its invariant set holds the initial
error). Each axis says which design is better, in the words people use ("8.0 x worse",
"11.3 % better", "equal"; never a negative "lower"); the axes on which the best is worse are
flagged, and a gain on its search bound is named. The summary of ``gainbench run``, the report's
title page and ``gainbench compare`` all read their comparisons from here.

It reads what a campaign already stores (records and certificate records, ``Certificate.
to_dict``); nothing is simulated or certified again.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..design.families import GainFamily
from ..sim.robot import paper_two_link
from .evaluate import Evaluation
from .spec import FamilySearch, Study

__all__ = ["EQUAL", "BOUND_TOLERANCE", "PUBLISHED_GAINS", "VERDICT_ORDER", "Axis", "Standing", "FamilyTradeoffs",
           "direction", "say_change", "compared_with", "standing", "compare_standings", "gains_on_bounds",
           "is_paper_study", "baseline_label", "family_tradeoffs", "AXIS_COLUMNS", "axis_rows", "tradeoff_lines"]

EQUAL = 5e-4
"""Relative difference under which two values are "equal" (they print alike to 0.1 %)."""

BOUND_TOLERANCE = 1e-3
"""A gain within this fraction of its search interval (log-scaled where the parameter is) of a
[family.bounds] end sits on that bound."""

PUBLISHED_GAINS: Mapping[str, Mapping[str, tuple[float, ...]]] = {
    "linear_pd": {"kp": (197.06, 41.94), "kd": (70.11, 14.6)},
    "paper_nonlinear": {"kp_num": (194.2, 74.3), "kp_off": (0.2, 0.2), "kd_num": (74.4, 7.6),
                        "kd_off": (0.5, 0.1), "kd_vel": (0.07, 0.07)},
}
"""The gains the paper publishes in Section V for its two-link arm, per family."""

VERDICT_ORDER = ("failed", "conditional", "proved")
"""Theorem 1's verdicts, weakest first."""

BETTER, WORSE, SAME, UNKNOWN = "better", "worse", "equal", "unknown"


@dataclass(frozen=True)
class Axis:
    """One axis of a comparison: the two designs' values as text, which is better and in words.

    ``verdict`` is "better", "worse", "equal" or "unknown" (for the best design against the
    baseline); ``certified`` marks the claims of the certificate (verdict, mu, r, SDP bound,
    invariant set).
    """

    name: str
    best: str
    baseline: str
    verdict: str
    words: str
    certified: bool = False

    @property
    def worse(self) -> bool:
        """Whether the best design is worse than the baseline on this axis."""
        return self.verdict == WORSE


@dataclass(frozen=True)
class Standing:
    """What one design is on every axis: its objective, its tail error (rad) and peak torque
    (N m) per joint, and its certificate's claims in the spec's own bounds mode: Theorem 1's
    verdict, rate mu (1/s; 0 without the theorem's constants) and radius r (inf without them),
    and the SDP ultimate bound's record (``UltimateBound.to_dict``); None where not certified.
    ``carried``: whether the validated transient (``design.transient``) carries the design's
    initial error into the SDP's invariant set."""

    objective: float
    tail: tuple[float, ...]
    peak_torque: tuple[float, ...]
    verdict: str | None = None
    mu: float | None = None
    r: float | None = None
    sdp: Mapping | None = None
    carried: bool = False


@dataclass(frozen=True)
class FamilyTradeoffs:
    """A family's best design against its baseline: every axis, and the gains on their bounds."""

    family: str
    design: str  # the design compared, as the lines name it ("best linear_pd")
    baseline: str  # the baseline as ``baseline_label`` names it ("" without a baseline)
    axes: tuple[Axis, ...]
    on_bounds: tuple[str, ...] = ()  # "kp[2] = 400 on its upper search bound 400"
    exported: bool = True  # False: the design compared is the best searched one, and the baseline was kept

    @property
    def worse(self) -> tuple[Axis, ...]:
        """The axes on which the best design is worse than the baseline."""
        return tuple(a for a in self.axes if a.worse)

    @property
    def warnings(self) -> tuple[str, ...]:
        """WARNING lines: the best worse than its baseline on the objective or a certified claim
        (every worse axis named), a gain on its search bound; a note when it is worse on the tail
        error or peak torque only."""
        out = []
        worse = self.worse
        if worse and not self.exported:
            out.append(f"WARNING: the search found no design better than {self.baseline} under the requirement; "
                       f"{self.design} is worse on " + "; ".join(f"{a.name} ({a.words})" for a in worse)
                       + "; the baseline is exported instead")
        elif worse:
            serious = any(a.certified or a.name == "objective" for a in worse)
            out.append(f"{'WARNING' if serious else 'note'}: {self.design} is worse than {self.baseline} on "
                       + "; ".join(f"{a.name} ({a.words})" for a in worse))
        if self.on_bounds:
            out.append(f"WARNING: {self.design} has gains on their search bounds ([family.bounds]): "
                       + "; ".join(self.on_bounds))
        return tuple(out)


def direction(value: float | None, reference: float | None, higher_is_better: bool = False,
              equal: float = EQUAL) -> str:
    """Whether ``value`` is better, worse or equal to ``reference``.

    Parameters
    ----------
    value, reference : float or None
        The two values (None: not known); infinities are allowed.
    higher_is_better : bool
        True for a rate (mu), False for an error, a radius or a bound.
    equal : float
        The relative difference under which they are equal.

    Returns
    -------
    str
        "better", "worse", "equal" or "unknown" (a value None or NaN).
    """
    if value is None or reference is None or math.isnan(value) or math.isnan(reference):
        return UNKNOWN
    if value == reference or (math.isfinite(value) and math.isfinite(reference)
                              and abs(value - reference) <= equal * max(abs(value), abs(reference))):
        return SAME
    return BETTER if (value > reference) == higher_is_better else WORSE


def say_change(value: float | None, reference: float | None, higher_is_better: bool = False,
               equal: float = EQUAL) -> str:
    """A comparison the way people say it: "8.0 x worse", "11.3 % better", "equal".

    A factor of 2 or more is said as a factor, a smaller change as a percentage of the
    reference; the number is never negative: the word says the direction.

    Parameters
    ----------
    value, reference : float or None
        The value compared and the one it is compared with.
    higher_is_better : bool
        True for a rate (mu), False for an error, a radius or a bound.
    equal : float
        The relative difference under which they are "equal".

    Returns
    -------
    str
        The words ("not known" when either is None or NaN; "better" or "worse" alone when no
        ratio can be formed, as against zero or infinity).
    """
    way = direction(value, reference, higher_is_better, equal)
    if way == UNKNOWN:
        return "not known"
    if way == SAME:
        return "equal"
    if not (math.isfinite(value) and math.isfinite(reference)) or value <= 0 or reference <= 0:
        return way
    factor = max(value / reference, reference / value)
    if factor >= 2.0:
        return f"{factor:.1f} x {way}"
    return f"{abs(value / reference - 1) * 100:.1f} % {way}"


def compared_with(value: float | None, reference: float | None, what: str, higher_is_better: bool = False) -> str:
    """``say_change`` with what it is compared with: "2.4 x worse than X", "equal to X".

    Parameters
    ----------
    value, reference : float or None
        The value compared and the one it is compared with.
    what : str
        What the reference is (e.g. "the paper's gains (paper_linear.toml)").
    higher_is_better : bool
        True for a rate (mu), False for an error, a radius or a bound.

    Returns
    -------
    str
        The words.
    """
    words = say_change(value, reference, higher_is_better)
    if words == "not known":
        return f"not comparable with {what}"
    return f"equal to {what}" if words == "equal" else f"{words} than {what}"


def standing(record: Evaluation, certificate: Mapping | None) -> Standing:
    """A stored evaluation and certificate record as a Standing.

    Parameters
    ----------
    record : Evaluation
        The design's stored evaluation (its metrics ``tail_max_error`` and ``peak_torque``).
    certificate : mapping or None
        Its certificate record in the spec's own bounds mode (``Certificate.to_dict``), None
        when it has none.

    Returns
    -------
    Standing
        The design on every axis.
    """
    metrics = record.metrics
    tail = metrics.get("tail_max_error") or ([metrics["tail"]] if "tail" in metrics else [])
    verdict, mu, r = _theorem(certificate or None)
    return Standing(float(record.objective), tuple(float(t) for t in tail),
                    tuple(float(p) for p in metrics.get("peak_torque", [])), verdict, mu, r,
                    certificate.get("ultimate_bound") if certificate else None,
                    bool(certificate and (certificate.get("transient") or {}).get("proved")))


def _numbers(values: Sequence[float], digits: int = 3) -> str:
    return ", ".join(f"{v:.{digits}g}" for v in values) if len(values) else "-"


def _largest(values: Sequence[float]) -> float | None:
    return max(values) if len(values) else None


def _peak_axis(best: Standing, base: Standing, limits: Sequence[float] | None) -> Axis:
    """Peak torque per joint; with limits, as a share of each limit (less of it is better)."""
    if limits is None or len(limits) != len(best.peak_torque) or len(limits) != len(base.peak_torque):
        a, b = _largest(best.peak_torque), _largest(base.peak_torque)
        a, b = _largest(best.peak_torque), _largest(base.peak_torque)
        return Axis("peak torque, N m", _numbers(best.peak_torque, 4), _numbers(base.peak_torque, 4),
                    direction(a, b), say_change(a, b))
    share = lambda peaks: [p / l for p, l in zip(peaks, limits)]  # noqa: E731
    a, b = share(best.peak_torque), share(base.peak_torque)
    text = lambda peaks, s: (f"{_numbers(peaks, 4)} ("  # noqa: E731
                             + ", ".join(f"{x * 100:.0f}" for x in s) + " %)")
    return Axis(f"peak torque, N m (% of {_numbers(limits, 4)})", text(best.peak_torque, a),
                text(base.peak_torque, b), direction(max(a), max(b)), say_change(max(a), max(b)))


def _theorem(cert: Mapping | None) -> tuple[str | None, float | None, float | None]:
    """(verdict, mu, r) of a certificate record: mu 0 and r inf without the theorem's constants."""
    if cert is None:
        return None, None, None
    if not cert.get("theorem"):
        return cert.get("verdict"), 0.0, math.inf
    r = cert.get("r")
    return cert.get("verdict"), cert.get("mu"), math.inf if r is None else r


def _verdict_axis(a: str | None, b: str | None) -> Axis:
    rank = {v: i for i, v in enumerate(VERDICT_ORDER)}
    if a not in rank or b not in rank:
        way = UNKNOWN
    else:
        way = SAME if a == b else (BETTER if rank[a] > rank[b] else WORSE)
    words = {SAME: "equal", UNKNOWN: "not known", BETTER: "stronger", WORSE: "weaker"}[way]
    return Axis("verdict", a or "not certified", b or "not certified", way, words, certified=True)


def _sdp(sdp: Mapping | None) -> tuple[str, Mapping | None]:
    """("not computed" | "not proved" | "proved", the SDP record)."""
    if sdp is None:
        return "not computed", None
    if not sdp.get("feasible") or sdp.get("position_bound") is None:
        return "not proved", sdp
    return "proved", sdp


def _sdp_axes(best: Mapping | None, base: Mapping | None, carried: tuple[bool, bool] = (False, False)
              ) -> tuple[Axis, Axis]:
    """The SDP ultimate position bound per joint (no larger is better; proved beats not proved)
    and whether its invariant set holds the initial error (yes beats no)."""
    (state_a, a), (state_b, b) = _sdp(best), _sdp(base)
    text = lambda state, sdp: (_numbers(sdp["position_bound"]) if state == "proved" else state)  # noqa: E731
    name = "SDP bound |q~_i|, rad"
    if "not computed" in (state_a, state_b):
        bound = Axis(name, text(state_a, a), text(state_b, b), UNKNOWN, "not known", True)
    elif state_a != state_b:
        way = BETTER if state_a == "proved" else WORSE
        bound = Axis(name, text(state_a, a), text(state_b, b), way,
                     "proved, the other's not" if way == BETTER else "not proved, the other's is", True)
    elif state_a == "not proved":
        bound = Axis(name, "not proved", "not proved", SAME, "neither proved", True)
    else:
        pa, pb = list(a["position_bound"]), list(b["position_bound"])
        ways = [direction(x, y) for x, y in zip(pa, pb)]
        ratios = [x / y if y > 0 else math.inf for x, y in zip(pa, pb)]
        worst = int(np.argmax(ratios))
        way = WORSE if WORSE in ways else BETTER if BETTER in ways else SAME
        words = say_change(pa[worst], pb[worst]) + (f" (joint {worst + 1})" if len(pa) > 1 and way != SAME else "")
        bound = Axis(name, text(state_a, a), text(state_b, b), way, words, True)
    holds = lambda sdp, by_transient: (None if sdp is None  # noqa: E731
                                       else bool(sdp.get("contains_initial_error")) or by_transient)
    ha, hb = holds(a, carried[0]), holds(b, carried[1])
    if ha is None or hb is None:
        way = UNKNOWN
    else:
        way = SAME if ha == hb else (BETTER if ha else WORSE)
    yes = lambda h: "not computed" if h is None else "yes" if h else "no"  # noqa: E731
    held = Axis("q~(0) reaches the SDP set", yes(ha), yes(hb), way,
                {SAME: "equal", UNKNOWN: "not known", BETTER: "holds it, the other's does not",
                 WORSE: "does not, the other's does"}[way], True)
    return bound, held


def compare_standings(best: Standing, baseline: Standing, limits: Sequence[float] | None = None,
                      objective: str = "objective") -> tuple[Axis, ...]:
    """One design against another on every axis: objective, tail error, peak torque against the
    limits, Theorem 1's verdict, mu, r, the SDP ultimate position bound and its invariant set.

    Parameters
    ----------
    best : Standing
        The design judged (the best found).
    baseline : Standing
        The design it is judged against.
    limits : sequence of float or None
        The torque limits per joint, N m (None: peaks compared in N m).
    objective : str
        The objective axis's name ("objective" in a campaign, "ISE" in ``gainbench compare``).

    Returns
    -------
    tuple of Axis
        The axes, in that order.
    """
    ta, tb = _largest(best.tail), _largest(baseline.tail)
    (va, mua, ra), (vb, mub, rb) = (best.verdict, best.mu, best.r), (baseline.verdict, baseline.mu, baseline.r)
    number = lambda x, unit="": "-" if x is None else f"{x:.3g}{unit}"  # noqa: E731
    return (
        Axis(objective, f"{best.objective:.5g}", f"{baseline.objective:.5g}",
             direction(best.objective, baseline.objective), say_change(best.objective, baseline.objective)),
        Axis("tail error, rad", _numbers(best.tail), _numbers(baseline.tail), direction(ta, tb),
             say_change(ta, tb)),
        _peak_axis(best, baseline, limits),
        _verdict_axis(va, vb),
        Axis("mu, 1/s", number(mua), number(mub), direction(mua, mub, True), say_change(mua, mub, True), True),
        Axis("r", number(ra), number(rb), direction(ra, rb), say_change(ra, rb), True),
        *_sdp_axes(best.sdp, baseline.sdp, (best.carried, baseline.carried)),
    )


def gains_on_bounds(search: FamilySearch, theta: Sequence[float], tolerance: float = BOUND_TOLERANCE
                    ) -> tuple[str, ...]:
    """The gains of a design that sit on their search bounds ([family.bounds], as the search
    maps them: log-scaled where the parameter is).

    Parameters
    ----------
    search : FamilySearch
        The family searched, with its bounds.
    theta : sequence of float
        The design's parameters.
    tolerance : float
        How near a bound, as a fraction of the search interval, counts as on it.

    Returns
    -------
    tuple of str
        One "kp[2] = 400 on its upper search bound 400" per gain on a bound, in parameter order.
    """
    theta = np.asarray(theta, float)
    unit = search.encode(theta)[0]
    names = [f"{p.key}[{j + 1}]" for p in search.family.parameters for j in range(p.length(search.family.n_joints))]
    out = []
    for i, name in enumerate(names):
        if not search.upper[i] > search.lower[i]:
            continue  # a parameter held fixed is not searched
        for side, bound, near in (("lower", search.lower[i], unit[i] <= tolerance),
                                  ("upper", search.upper[i], unit[i] >= 1.0 - tolerance)):
            if near:
                out.append(f"{name} = {theta[i]:.4g} on its {side} search bound {bound:.4g}")
    return tuple(out)


def is_paper_study(study: Study) -> bool:
    """Whether a study is the paper's Section V set-up: the builtin paper_two_link arm on the
    paper's trajectory (eq. 58).

    Parameters
    ----------
    study : Study
        The study.

    Returns
    -------
    bool
        True for the paper's arm and reference.
    """
    robot, trajectory = study.tables.get("robot") or {}, study.tables.get("trajectory") or {}
    return robot.get("builtin") == "paper_two_link" and trajectory.get("kind") == "paper" \
        and study.robot == paper_two_link()


def _published(family: GainFamily, theta: Sequence[float]) -> bool:
    gains = PUBLISHED_GAINS.get(family.name)
    if gains is None or family.n_joints != 2:
        return False
    values = family.as_dict(np.asarray(theta, float))
    return set(values) == set(gains) and all(np.allclose(values[k], gains[k], rtol=1e-12, atol=0.0) for k in gains)


def baseline_label(search: FamilySearch, study: Study, theta: Sequence[float] | None = None) -> str:
    """A family's baseline named by its file: "baseline paper_linear.toml", or "the paper's gains
    (paper_linear.toml)" only when the study is the paper's (``is_paper_study``) and the
    baseline's gains are the published ones.

    Parameters
    ----------
    search : FamilySearch
        The family (its ``baseline_file``; its loaded ``baseline`` design, if any, gives the gains).
    study : Study
        The campaign's study.
    theta : sequence of float, optional
        The baseline's gains, when the baseline file was not read (a stored campaign).

    Returns
    -------
    str
        The name ("no baseline" for a family without one).
    """
    if not search.baseline_file:
        return "no baseline"
    if theta is None and search.baseline is not None:
        theta = search.baseline.theta
    if theta is not None and is_paper_study(study) and _published(search.family, theta):
        return f"the paper's gains ({search.baseline_file})"
    return f"baseline {search.baseline_file}"


def family_tradeoffs(search: FamilySearch, study: Study, best: Evaluation, best_certificate: Mapping | None,
                     baseline: Evaluation | None, baseline_certificate: Mapping | None,
                     design: str = "", exported: bool = True) -> FamilyTradeoffs:
    """A family's best design against its baseline on every axis, with its gains on their bounds.

    Parameters
    ----------
    search : FamilySearch
        The family searched (its bounds and baseline file).
    study : Study
        The campaign's study (its torque limits; whether it is the paper's).
    best : Evaluation
        The best design's stored evaluation.
    best_certificate : mapping or None
        Its certificate record in the spec's own bounds mode, SDP bound included.
    baseline : Evaluation or None
        The baseline's stored evaluation (None: the family has none; no axes then); an
        infeasible one is named so.
    baseline_certificate : mapping or None
        The baseline's certificate record in the same mode.
    design : str
        How the lines name the design compared (default "best FAMILY").
    exported : bool
        Whether the design compared is the one exported; False for the best searched design of a
        family whose baseline was kept (its warning then says the search found nothing better).

    Returns
    -------
    FamilyTradeoffs
        Every axis, and the gains on their bounds.
    """
    axes: tuple[Axis, ...] = ()
    label = ""
    if baseline is not None:
        label = baseline_label(search, study, baseline.theta) + ("" if baseline.feasible else " (infeasible)")
        axes = compare_standings(standing(best, best_certificate), standing(baseline, baseline_certificate),
                                 study.scenario.torque_limits)
    return FamilyTradeoffs(search.name, design or f"best {search.name}", label, axes, gains_on_bounds(search, best.theta),
                           exported)


AXIS_COLUMNS = ("axis", "best", "baseline", "the best is")
"""The columns of ``axis_rows``."""


def axis_rows(tradeoffs: FamilyTradeoffs) -> list[list[str]]:
    """The axes as table rows (``AXIS_COLUMNS``), an axis on which the best is worse flagged
    "WORSE".

    Parameters
    ----------
    tradeoffs : FamilyTradeoffs
        A family's comparison.

    Returns
    -------
    list of list of str
        One row per axis: its name, the best's value, the baseline's, and the comparison.
    """
    return [[a.name, a.best, a.baseline, f"WORSE: {a.words}" if a.worse else a.words] for a in tradeoffs.axes]


def tradeoff_lines(tradeoffs: FamilyTradeoffs, indent: str = "  ", columns: Sequence[str] = AXIS_COLUMNS,
                   warnings: bool = True) -> list[str]:
    """The comparison as aligned plain-text lines (a header naming the baseline, one line per
    axis), then its warnings.

    Parameters
    ----------
    tradeoffs : FamilyTradeoffs
        A family's comparison.
    indent : str
        What each axis line starts with.
    columns : sequence of str
        The four column headers.
    warnings : bool
        Add the warnings (else one line naming the axes on which it is worse, if any).

    Returns
    -------
    list of str
        The lines (only the warnings when the family has no baseline).
    """
    rows = axis_rows(tradeoffs)
    lines = []
    if rows:
        table = [list(columns), *rows]
        widths = [max(len(r[i]) for r in table) for i in range(3)]
        lines.append(f"{indent}{tradeoffs.design} against {tradeoffs.baseline}, every axis:")
        lines += [2 * indent + "  ".join(c.ljust(w) for c, w in zip(r[:3], widths)) + "  " + r[3] for r in table]
    if warnings:
        return lines + list(tradeoffs.warnings)
    worse = tradeoffs.worse
    return lines + ([f"{tradeoffs.design} is worse than {tradeoffs.baseline} on: " + "; ".join(a.name for a in worse)]
                    if worse else [])

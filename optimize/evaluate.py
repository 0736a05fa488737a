"""Evaluating candidates: certify first, simulate only what can be certified, rank by feasibility.

An evaluation record is immutable. Its ``fitness`` encodes the feasibility-first ranking in one
number that both optimisers compare consistently: a feasible candidate scores
objective / (1 + objective) in [0, 1), an infeasible one 1 + its total violation, so every
feasible candidate beats every infeasible one, infeasible ones are ordered by how far they
miss, and no arbitrary penalty constant is involved.
"""
from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..design.bound_types import ModelBounds
from ..design.certificate import Requirement, damping_condition, hypotheses, model_conditions, quality_population
from ..design.enclosures import potentials_population
from ..design.gain_bounds import gain_bounds_population
from ..design.model_bounds import model_bounds
from ..sim.closed_loop import METRICS, ClosedLoop
from ..sim.compile import use_cache_dir
from ..sim.scenario import Scenario, initial_error, limit_misses, position_misses
from ..sim.simulator import SimResult, Simulator
from .spec import Campaign, FamilySearch, Objective, Study, parse_campaign

__all__ = ["STATUSES", "NON_FINITE_VIOLATION", "MOTION_CONSTRAINTS", "Evaluation", "Evaluator", "judged",
           "objective_value", "motion_limit_metrics", "motion_violation", "infeasible_reasons", "evaluate_chunk"]

STATUSES = ("ok", "diverged", "uncertified", "over_cap", "error")  # "error": stores written before 0.3 only
NON_FINITE_VIOLATION = 1e6  # the violation of a candidate whose numbers are not finite: worse than any measured miss
MOTION_CONSTRAINTS = ("velocity", "torque_rate", "position")
"""The constraints of the limits beyond torque (``Scenario.required_limits``), by margin key."""


@dataclass(frozen=True)
class Evaluation:
    """One candidate, judged. ``constraints`` holds every margin (> 0: satisfied)."""

    theta: tuple[float, ...]
    objective: float
    violation: float
    feasible: bool
    status: str
    constraints: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    wall_ms: float = 0.0

    @property
    def fitness(self) -> float:
        if self.feasible:
            return self.objective / (1.0 + self.objective)
        return 1.0 + self.violation


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _clean(value):
    """A margin or metric as stored: finite numbers as they are, non-finite ones as None (JSON
    null), lists and dicts entry by entry."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float, np.floating, np.integer)):
        return _finite(float(value))
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def judged(theta, objective: float, violation: float, status: str, margins: dict, metrics: dict,
           wall_ms: float) -> Evaluation:
    """The record of one candidate, with every number finite where the store needs it.

    A non-finite violation (a NaN margin, an overflowing gain bound) makes the candidate
    infeasible with the finite violation NON_FINITE_VIOLATION, so it ranks below every candidate
    whose miss was measured; a non-finite objective is never feasible. Margins and metrics keep
    their finite values; the others are stored as null.

    Parameters
    ----------
    theta : sequence of float
        The candidate's parameters.
    objective : float
        The campaign's objective (inf when it was not simulated).
    violation : float
        The total constraint violation (0: every constraint holds).
    status : str
        One of ``STATUSES``.
    margins : dict
        Every constraint's margin (> 0: satisfied).
    metrics : dict
        The simulated metrics.
    wall_ms : float
        The evaluation's wall time per candidate.

    Returns
    -------
    Evaluation
        The immutable record.
    """
    violation = float(violation)
    if not math.isfinite(violation):
        violation = NON_FINITE_VIOLATION
    if not math.isfinite(objective) and status == "ok" and violation == 0.0:
        status, violation = "diverged", 1.0
    if math.isnan(objective):
        objective = math.inf
    feasible = status == "ok" and violation == 0.0 and math.isfinite(objective)
    return Evaluation(tuple(float(v) for v in theta), float(objective), violation, feasible, status,
                      _clean(margins), _clean(metrics), float(wall_ms) if math.isfinite(wall_ms) else 0.0)


def objective_value(objective: Objective, results: list[SimResult]) -> float:
    """The campaign's objective for one candidate's runs.

    Parameters
    ----------
    objective : Objective
        The campaign's [objective]: the metric (or weighted sum) and how runs combine.
    results : list of SimResult
        One run per payload (and noise seed).

    Returns
    -------
    float
        The mean or the worst of the runs' scores, as ``objective.robust`` says.
    """
    def single(r: SimResult) -> float:
        values = {"ise": r.ise, "iae": r.iae, "itae": r.itae, "tail": max(r.tail_max_error)}
        if objective.kind == "weighted":
            return sum(w * values[k] for k, w in objective.weights.items())
        return values[objective.kind]
    scores = [single(r) for r in results]
    if objective.robust == "mean":
        return float(np.mean(scores))
    return float(max(scores))


def _torque_violation(r: SimResult, allowed: tuple[float, ...] | None) -> float:
    """The summed relative excess of the peaks over the allowed torques (0: every joint within)."""
    if allowed is None:
        return 0.0
    if not all(map(math.isfinite, r.peak_torque)):
        return math.inf  # a NaN peak is no proof the limits held
    return float(sum(max(0.0, peak / most - 1.0) for peak, most in zip(r.peak_torque, allowed)))


def motion_limit_metrics(runs: list[SimResult], scenario: Scenario) -> dict:
    """What a record stores of the limits beyond torque its scenario requires, over a
    candidate's runs: the peaks per joint (the largest of the runs), the position range (the
    widest), the earliest first excursion ([joint from 0, time s] or None) and the limits, as
    flat lists of numbers (what the store keeps: the position limits as ``position_lower`` and
    ``position_upper``).

    Parameters
    ----------
    runs : list of SimResult
        One candidate's runs.
    scenario : Scenario
        The study's scenario (its requirements).

    Returns
    -------
    dict
        Empty when the scenario requires none of these limits.
    """
    out: dict = {}
    n = len(runs[0].final_state) // 2
    if scenario.velocity_limits is not None:
        out.update(peak_velocity=[max(r.peak_velocity[j] for r in runs) for j in range(n)],
                   velocity_limits=list(scenario.velocity_limits))
    if scenario.torque_rate_limit is not None:
        out.update(peak_torque_rate=[max(r.peak_torque_rate[j] for r in runs) for j in range(n)],
                   torque_rate_limit=list(scenario.torque_rate_limit))
    if scenario.position_limits is not None:
        firsts = [r.first_excursion for r in runs if r.first_excursion is not None]
        out.update(position_min=[min(r.position_min[j] for r in runs) for j in range(n)],
                   position_max=[max(r.position_max[j] for r in runs) for j in range(n)],
                   position_lower=[lo for lo, _ in scenario.position_limits],
                   position_upper=[hi for _, hi in scenario.position_limits],
                   first_excursion=list(min(firsts, key=lambda f: f[1])) if firsts else None)
    return out


def _nan(values) -> list[float]:
    """Stored values (None where not finite) as floats (NaN)."""
    return [math.nan if v is None else float(v) for v in values]


def motion_violation(metrics: dict) -> dict[str, float]:
    """The relative miss of each limit beyond torque a record's ``metrics`` hold (0: held), summed
    over joints as the torque's is: |q'_i| and the torque rate over their limits, a position
    past a bound over the range's width (``sim.scenario.limit_misses``, ``position_misses``);
    a value that is not finite is an infinite miss.

    Parameters
    ----------
    metrics : dict
        ``motion_limit_metrics`` of a candidate (or a stored record's metrics).

    Returns
    -------
    dict
        Constraint key (MOTION_CONSTRAINTS) -> violation, for the limits the metrics hold.
    """
    out = {}
    if "velocity_limits" in metrics:
        out["velocity"] = sum(m.relative for m in limit_misses(_nan(metrics["peak_velocity"]), metrics["velocity_limits"]))
    if "torque_rate_limit" in metrics:
        out["torque_rate"] = sum(m.relative for m in limit_misses(_nan(metrics["peak_torque_rate"]),
                                                                  metrics["torque_rate_limit"]))
    if "position_lower" in metrics:
        limits = _position_limits(metrics)
        out["position"] = sum(m.relative for m in position_misses(_nan(metrics["position_min"]),
                                                                  _nan(metrics["position_max"]), limits))
    return out


def _position_limits(metrics: dict) -> list[tuple[float, float]]:
    """The stored (lower, upper) pairs: None is an infinite bound (JSON has no infinity)."""
    return [(-math.inf if lo is None else float(lo), math.inf if hi is None else float(hi))
            for lo, hi in zip(metrics["position_lower"], metrics["position_upper"])]


def _motion_reasons(metrics: dict) -> list[str]:
    """Each joint past a limit beyond torque, in words."""
    out = []
    for key, unit, word in (("velocity", "rad/s", "velocity"), ("torque_rate", "N m/s", "torque rate")):
        limits = metrics.get("velocity_limits" if key == "velocity" else "torque_rate_limit")
        if limits is None:
            continue
        peaks = metrics["peak_velocity" if key == "velocity" else "peak_torque_rate"]
        for m in limit_misses(_nan(peaks), limits):
            out.append(f"joint {m.joint + 1} {word} unknown (not finite)" if math.isnan(m.value) else
                       f"joint {m.joint + 1} {word} {m.value:.4g} {unit} > {m.limit:.4g} {unit} by "
                       f"{m.relative * 100:.3g} %")
    if "position_lower" in metrics:
        limits = _position_limits(metrics)
        first = metrics.get("first_excursion")
        for m in position_misses(_nan(metrics["position_min"]), _nan(metrics["position_max"]), limits):
            if math.isnan(m.value):
                out.append(f"joint {m.joint + 1} position unknown (not finite)")
                continue
            side = "<" if m.value < m.limit else ">"
            when = (f", first out of its limits at t = {first[1]:.4g} s" if first and first[0] == m.joint else "")
            out.append(f"joint {m.joint + 1} position {m.value:.4g} rad {side} {m.limit:.4g} rad by "
                       f"{m.relative * 100:.3g} % of its range{when}")
    return out


def infeasible_reasons(record: Evaluation) -> tuple[str, ...]:
    """Why a judged candidate is not feasible, in words: each joint over its allowed torque (its
    peak, the torque allowed and the limit it comes from, and by how much), each joint past its
    velocity, torque-rate or position limits ("joint 2 velocity 3.1 rad/s > 2.175 rad/s by
    42 %"), each failing certificate condition or requirement, each cap exceeded, a diverged run.

    Parameters
    ----------
    record : Evaluation
        The candidate's record.

    Returns
    -------
    tuple of str
        Empty for a feasible candidate.
    """
    if record.feasible:
        return ()
    if record.status == "diverged":
        return ("the simulation diverged (an error passed the divergence limit or became non-finite)",)
    out = []
    peaks, allowed = record.metrics.get("peak_torque"), record.metrics.get("torque_allowed")
    limits = record.metrics.get("torque_limits") or allowed
    if peaks and allowed:
        for joint, (peak, most, limit) in enumerate(zip(peaks, allowed, limits), 1):
            if peak is None or most is None:
                out.append(f"joint {joint}: peak torque unknown (not finite)")
            elif peak > most:
                share = 0.0 if limit is None else most / limit - 1
                rule = "" if abs(share) <= 1e-12 else (
                    f" (the limit {limit:.6g} N m plus its {share * 100:.3g} % tolerance)" if share > 0 else
                    f" (the limit {limit:.6g} N m less its {-share * 100:.3g} % torque_margin)")
                out.append(f"joint {joint}: peak torque {peak:.6g} N m over the {most:.6g} N m allowed{rule} "
                           f"by {peak - most:.3g} N m ({(peak / most - 1) * 100:.3g} %)")
    out += _motion_reasons(record.metrics)
    for key, margin in record.constraints.items():
        if (key in ("torque", "scope", "rate_mu", "radius_r", *MOTION_CONSTRAINTS) or not isinstance(margin, (int, float))
                or margin >= 0):
            continue
        label = {"kp_cap": "over the k_p cap", "kd_cap": "over the k_d cap",
                 "requirement": "below the required certificate quality"}.get(key, f"condition {key} fails")
        out.append(f"{label} (margin {margin:.3g})")
    return tuple(out) or (f"status {record.status}, violation {record.violation:.3g}",)


class Evaluator:
    """Judges populations of one family on one study; built once per process (workers too)."""

    def __init__(self, study: Study, search: FamilySearch, objective: Objective, threads: int | None = None,
                 bounds: ModelBounds | None = None, requirement: Requirement | None = None, baseline: bool = False):
        """``requirement``: the certificate quality every candidate must have (default: the
        family's explicit [family.require]); ``baseline``: judge a published design, whose
        rounded digits the scenario's torque_tolerance forgives (searched designs keep the
        scenario's torque_margin free: ``Scenario.allowed_torque``)."""
        self.study, self.search, self.objective = study, search, objective
        self.requirement = search.requirement if requirement is None else requirement
        self.allowed_torque = study.scenario.allowed_torque(searched=not baseline)
        self.threads = threads
        self.payloads = objective.payloads if objective.payloads else (study.scenario.payload,)
        noisy = study.scenario.noise is not None and study.scenario.noise.active
        self.noise_seeds = (objective.noise_seeds or (study.scenario.noise.seed,)) if noisy else (None,)
        if bounds is not None:
            self.__dict__["bounds"] = bounds

    @cached_property
    def bounds(self) -> ModelBounds:
        """Model bounds: they depend on the study only, so every family of a campaign shares them."""
        cert = self.study.certificate
        return model_bounds(self.study.robot, self.study.trajectory, self.study.scenario, cert.uncertainty, cert.mode,
                            cert.tolerance, cert.refine_cells)

    @property
    def metrics(self) -> tuple[str, ...]:
        """What the compiled loop must integrate: the objective's metrics, the torque peaks (a
        constraint), the tail error (every record shows it) and the limits beyond torque the
        scenario requires; an ISE campaign needs no IAE or ITAE states, nor any of those limits
        when it requires none."""
        keys = set(self.objective.weights) if self.objective.kind == "weighted" else {self.objective.kind}
        return tuple(m for m in METRICS if m in keys | {"peak", "tail", *self.study.scenario.required_limits()})

    @cached_property
    def simulator(self) -> Simulator:
        loop = ClosedLoop(self.study.robot, self.study.trajectory, self.search.family, self.study.scenario)
        return Simulator(loop, threads=self.threads, metrics=self.metrics)

    @cached_property
    def initial_error(self) -> tuple[np.ndarray, np.ndarray]:
        """(q~(0), q~'(0)): where the errors start (V0 and the confinement ball depend on it)."""
        return initial_error(self.study.trajectory, self.study.scenario, self.study.robot.n)

    def screen(self, thetas: np.ndarray) -> list[tuple[float, dict, str]]:
        """(violation, margins, status) of the certificate hypotheses, the required certificate
        quality and the caps, for a whole population before any of it is simulated."""
        spec, req = self.study.certificate, self.requirement
        gains = gain_bounds_population(self.search.family, thetas, spec.region)
        quality = None
        if req.verdict == "proved" or req.min_mu > 0 or math.isfinite(req.max_r):
            e0, ed0 = self.initial_error
            potentials = potentials_population(self.search.family, thetas, e0)
            quality = quality_population(self.bounds, gains, potentials, e0, ed0, req, spec.region)
        out = []
        model = model_conditions(self.bounds)  # the same for every candidate
        for index, g in enumerate(gains):
            margins, violation = {}, 0.0
            conditions = model + hypotheses(self.bounds, g, spec.kd_margin)
            if req.damping_margin > 0:
                conditions.append(damping_condition(self.bounds, g, req.damping_margin))
            for cond in conditions:
                margins[cond.key] = cond.margin if math.isfinite(cond.margin) else -1e300
                if not cond.holds:
                    violation += min(max(-cond.margin, 1e-9) / cond.scale, 1e6) if math.isfinite(cond.margin) else 1e6
            if quality is not None:
                miss = float(quality["violation"][index])
                margins["requirement"] = -miss if math.isfinite(miss) else -1e6
                margins["rate_mu"], margins["radius_r"] = float(quality["mu"][index]), _finite(quality["r"][index])
                if violation == 0 and miss > 0:
                    violation += min(miss, 1e6) + 1e-9
            status = "ok" if violation == 0 else "uncertified"
            cap_violation = 0.0
            for name, values, caps in (("kp_cap", g.kp_max, self.search.kp_cap), ("kd_cap", g.kd_max, self.search.kd_cap)):
                if caps is not None:
                    margins[name] = min(c - v for v, c in zip(values, caps))
                    cap_violation += sum(max(0.0, v / c - 1.0) if c > 0 else (1.0 if v > 0 else 0.0)
                                         for v, c in zip(values, caps))
            if cap_violation > 0 and status == "ok":
                status = "over_cap"
            margins["scope"] = g.scope
            out.append((violation + cap_violation, margins, status))
        return out

    def evaluate(self, thetas) -> list[Evaluation]:
        """Judge a population: screen all, simulate the admissible ones in one batch."""
        start = time.perf_counter()
        thetas = np.atleast_2d(np.asarray(thetas, float))
        screened = self.screen(thetas)
        admissible = [i for i, (v, _, _) in enumerate(screened) if v == 0]
        results: dict[int, list[SimResult]] = {}
        if admissible:
            cases = [(m, s) for m in self.payloads for s in self.noise_seeds]
            P = len(cases)
            batch = np.repeat(thetas[admissible], P, axis=0)
            payloads = np.tile([m for m, _ in cases], len(admissible))
            seeds = None if self.noise_seeds == (None,) else np.tile([s for _, s in cases], len(admissible))
            runs = self.simulator.run_batch(batch, payloads, noise_seeds=seeds)
            for k, i in enumerate(admissible):
                results[i] = runs[k * P:(k + 1) * P]
        per = (time.perf_counter() - start) * 1e3 / len(thetas)
        records = []
        for i, theta in enumerate(thetas):
            violation, margins, status = screened[i]
            metrics: dict = {}
            objective = math.inf
            if i in results:
                runs = results[i]
                worst = max(runs, key=lambda r: r.ise)
                integrals = {key: max(getattr(r, key) for r in runs) for key in ("ise", "iae", "itae")
                             if key in self.metrics}
                metrics = {**integrals, "tail": max(max(r.tail_max_error) for r in runs),
                           "tail_max_error": list(worst.tail_max_error),
                           "peak_torque": [max(r.peak_torque[j] for r in runs) for j in range(len(worst.peak_torque))],
                           "initial_torque": list(worst.initial_torque), "payloads": list(self.payloads),
                           **({"torque_allowed": list(self.allowed_torque),
                               "torque_limits": list(self.study.scenario.torque_limits)} if self.allowed_torque else {}),
                           "noise_seeds": [s for s in self.noise_seeds if s is not None],
                           **motion_limit_metrics(runs, self.study.scenario)}
                torque = max(_torque_violation(r, self.allowed_torque) for r in runs)
                margins["torque"] = -torque
                motion = motion_violation(metrics)
                margins.update({key: -miss for key, miss in motion.items()})
                total = torque + sum(motion.values())
                if any(r.diverged for r in runs) or not math.isfinite(total):
                    status, violation = "diverged", max(total, 1.0) if math.isfinite(total) else 1.0
                else:
                    objective = objective_value(self.objective, runs)
                    violation = total
            records.append(judged(theta, objective, violation, status, margins, metrics, per))
        return records


_EVALUATORS: dict[tuple, Evaluator] = {}
_BOUNDS: dict[tuple, ModelBounds] = {}


def evaluate_chunk(campaign_text: str, campaign_file: str, family: str, thetas, threads: int | None = 1,
                   torque_scale: float = 1.0, requirement: Requirement | None = None) -> list[Evaluation]:
    """Worker entry point: rebuild (once per process) the evaluator from the campaign text.

    Parameters
    ----------
    campaign_text : str
        The campaign file's text (workers receive a spec, never compiled objects).
    campaign_file : str
        Its path, against which the file's relative paths resolve.
    family : str
        The family whose candidates ``thetas`` are.
    thetas : array_like
        The candidates, one per row.
    threads : int or None
        Simulator threads (1 in a worker process).
    torque_scale : float
        The factor on the torque limits (a Pareto run's), 1 for the main runs.
    requirement : Requirement or None
        The family's certificate requirement as the coordinator resolved it (a
        baseline-relative one needs the baseline's certificate, which workers do not compute).

    Returns
    -------
    list of Evaluation
        One record per row of ``thetas``, in order.
    """
    key = (hash(campaign_text), campaign_file, family, threads, torque_scale, requirement)
    if key not in _EVALUATORS:
        campaign: Campaign = parse_campaign(tomllib.loads(campaign_text), campaign_text, Path(campaign_file),
                                            load_baselines=False)
        if campaign.cache_dir is not None:
            use_cache_dir(configured=campaign.cache_dir)  # a remote worker: the coordinator's environment is not here
        study_key = (hash(campaign_text), campaign_file)
        evaluator = Evaluator(campaign.study_for(torque_scale), campaign.family(family), campaign.objective, threads=threads,
                              bounds=_BOUNDS.get(study_key), requirement=requirement)  # limits do not enter the bounds
        _BOUNDS[study_key] = evaluator.bounds
        _EVALUATORS[key] = evaluator
    return _EVALUATORS[key].evaluate(thetas)

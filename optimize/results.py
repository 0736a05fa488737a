"""The one reader of a campaign's results: runs, best designs, baselines, their stored
certificates, histories, checks and Pareto fronts, read from the output folder without running
anything.

The command line's summary, the reports and Python users all read a campaign through
``load_results``, so "which design is best" and "which runs are finished" are decided here
once; ``exported_certificates`` reads the stored certificates of one exported design file.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..design.families import GainFamily
from ..design.files import Design
from ..sim.errors import ConfigError, GainbenchError, shorten
from .evaluate import Evaluation
from .spec import Campaign, parse_campaign, pareto_envelope
from .tradeoffs import FamilyTradeoffs, baseline_label, compared_with, family_tradeoffs, tradeoff_lines
from .store import (FINISHED, NO_RESUME, READS_NOTHING, Contents, Damage, DesignCertificates, Store, StoreDamaged,
                    StoredEvaluation, damaged, open_existing)

__all__ = ["BestDesign", "CampaignResult", "FamilyOutcome", "RunSummary", "capped", "certificate_summary",
           "exported_certificates", "family_sizes", "load_results", "pareto_fronts", "summary_table",
           "baseline_of", "tradeoffs_of", "campaign_tradeoffs"]


@dataclass(frozen=True)
class RunSummary:
    """One (family, seed[, variant]) run: its status, counts and the history of its best."""

    family: str
    seed: int
    variant: str
    torque_scale: float  # 1 for the main runs; the limit factor of a Pareto run
    status: str
    evaluations: int
    generations: int
    best: StoredEvaluation | None
    message: str
    wall_s: float
    counts: np.ndarray = field(repr=False)  # evaluations so far, one entry per generation
    best_so_far: np.ndarray = field(repr=False)  # best feasible objective so far (inf before the first)

    @property
    def finished(self) -> bool:
        """Whether the run ended (one of the store's ``FINISHED`` statuses)."""
        return self.status in FINISHED


@dataclass(frozen=True)
class BestDesign:
    """The best feasible design of a family over its main runs, with its stored certificates:
    ``certificate`` the final one (with the requirement it was held to), ``certificates`` the
    report's, one per bounds mode (empty when the store holds none for this design).
    ``kept_baseline``: why the exported design is the family's baseline (no searched design beat
    it under the requirement; "" when it is a searched one); ``stored`` is then the best searched
    design (None when none was feasible), what the baseline was preferred to."""

    family: str
    seed: int | None
    stored: StoredEvaluation | None
    design_file: Path
    certificate: dict
    certificates: Mapping[str, dict] = field(default_factory=dict)
    kept_baseline: str = ""
    baseline_record: Evaluation | None = None  # the exported baseline's evaluation, when it was kept

    @property
    def record(self) -> Evaluation:
        """The exported design's evaluation (the baseline's when it was kept)."""
        return self.baseline_record if self.kept_baseline else self.stored.record


@dataclass(frozen=True)
class FamilyOutcome:
    """What a campaign found for one family."""

    name: str
    family: GainFamily
    best: BestDesign | None
    baseline: Evaluation | None
    baseline_name: str | None
    runs: tuple[RunSummary, ...]  # the main runs, in seed order
    baseline_certificates: Mapping[str, dict] = field(default_factory=dict)  # bounds mode -> stored record

    @property
    def certificate(self) -> dict:
        """The best design's final certificate record ({} without a best design)."""
        return self.best.certificate if self.best else {}


@dataclass(frozen=True)
class CampaignResult:
    """Everything a campaign's output folder holds, read and checked (see ``load_results``)."""

    name: str
    folder: Path
    campaign: Campaign
    meta: dict
    runs: tuple[RunSummary, ...]  # every run, main and Pareto
    families: tuple[FamilyOutcome, ...]
    status_counts: dict
    complete: bool
    notes: tuple[str, ...] = ()
    checks: tuple = ()  # (family, design, check name, Evaluation), in the file's order
    pareto: dict = field(default_factory=dict)  # family -> [(torque-limit factor, best Evaluation or None)]
    damage: tuple[Damage, ...] = ()  # what a damaged store's reading left out (load_results(partial=True))
    nothing_to_do: bool = False  # run_campaign(resume=True) found it finished: it ran nothing, wrote nothing

    @property
    def config_hash(self) -> str:
        """The hash of the campaign's parsed configuration ("" when the store has none)."""
        return self.meta.get("config_hash") or ""

    @property
    def best(self) -> dict[str, BestDesign]:
        """family -> its best design, for the families that have one."""
        return {f.name: f.best for f in self.families if f.best is not None}

    @property
    def baselines(self) -> dict[str, Evaluation]:
        """family -> its baseline's evaluation, for the families that have one."""
        return {f.name: f.baseline for f in self.families if f.baseline is not None}

    def outcome(self, name: str) -> FamilyOutcome:
        """What the campaign found for one family.

        Parameters
        ----------
        name : str
            The family's name.

        Returns
        -------
        FamilyOutcome
            Its outcome (StopIteration for a family the campaign does not search).
        """
        return next(f for f in self.families if f.name == name)


def family_sizes(campaign: Campaign) -> dict[str, int]:
    """How many parameters each family of a campaign has (what its store's rows must hold).

    Parameters
    ----------
    campaign : Campaign
        The campaign.

    Returns
    -------
    dict
        family name -> parameter count.
    """
    return {f.name: f.family.n_params for f in campaign.families}


def capped(campaign: Campaign, budget: int) -> Campaign:
    """The campaign as it was run with every run's budget capped (``gainbench run --budget``).

    Parameters
    ----------
    campaign : Campaign
        The campaign as its file reads.
    budget : int
        The cap on every run's evaluations (the Pareto runs' too).

    Returns
    -------
    Campaign
        The campaign with the budgets capped.
    """
    pareto = campaign.pareto and replace(campaign.pareto, budget=min(campaign.pareto.budget, budget))
    return replace(campaign, budget=min(campaign.budget, budget), pareto=pareto)


def _history(generations: dict) -> tuple[np.ndarray, np.ndarray]:
    counts, best, running = [], [], math.inf
    for _, items in sorted(generations.items()):
        for item in items:
            if item.record.feasible:
                running = min(running, item.record.objective)
        counts.append((counts[-1] if counts else 0) + len(items))
        best.append(running)
    return np.array(counts, dtype=int), np.array(best, dtype=float)


def load_results(folder: str | Path, partial: bool = False) -> CampaignResult:
    """Read a campaign's output folder; a folder that holds no campaign is a ConfigError naming it.

    A damaged store is a ``StoreDamaged`` error naming the table, field and rows; with
    ``partial`` (reports), its intact parts are read instead, the damage listed in ``damage``
    and first among the notes. Nothing in the store is changed either way (an older store is
    read through an upgraded copy in memory).

    Parameters
    ----------
    folder : str or Path
        The campaign's output folder (the one holding campaign.sqlite).
    partial : bool
        Read the intact parts of a damaged store instead of refusing it.

    Returns
    -------
    CampaignResult
        The campaign as stored.
    """
    folder = _run_folder(folder)
    with open_existing(folder) as store:
        path = store.path
        campaign = _stored_campaign(store, folder)
        contents = store.contents(family_sizes(campaign))
    if contents.damage and not partial:
        raise damaged(path, contents.damage, NO_RESUME.format(folder=folder))
    return _result(folder, campaign, contents)


def _run_folder(folder: str | Path) -> Path:
    folder = Path(folder)
    if folder.is_file() and folder.name == Store.FILE:
        raise ConfigError("RUN_DIR", f"the campaign output folder that holds {Store.FILE}, not the file itself",
                          str(folder))
    if not folder.is_dir():
        raise ConfigError("RUN_DIR", f"a campaign output folder (one holding {Store.FILE})", str(folder))
    return folder


def _stored_campaign(store: Store, folder: Path) -> Campaign:
    """The campaign as the store holds it (its config text, checked by ``open_existing``),
    capped as it was run (a damaged cap is left to ``contents`` to name)."""
    text, file, cap = store.meta("config_text"), store.meta("campaign_file"), store.meta("budget_cap")
    file = Path(file) if isinstance(file, str) and file else folder / "campaign.toml"
    try:
        campaign = parse_campaign(tomllib.loads(text), text, file, load_baselines=False)
    except (tomllib.TOMLDecodeError, ConfigError) as exc:
        raise StoreDamaged(store.path, "meta.config_text", "the text of a valid campaign file", shorten(str(exc), 160),
                           READS_NOTHING + " without the campaign it belongs to") from None
    return capped(campaign, int(cap)) if isinstance(cap, str) and cap.isdigit() and int(cap) > 0 else campaign


def _result(folder: Path, campaign: Campaign, contents: Contents) -> CampaignResult:
    meta = {key: contents.meta.get(key) for key in ("config_hash", "created", "backend", "seeds", "campaign_file",
                                                     "budget_cap", "finished_at")}
    meta["versions"] = json.loads(contents.meta.get("versions") or "{}")
    runs = []
    for row in contents.runs:
        counts, best_so_far = _history(contents.generations(row.run_id))
        runs.append(RunSummary(row.family, row.seed, row.variant, row.torque_scale, row.status, row.evaluations,
                               row.generations, contents.best(run_id=row.run_id), row.message, row.wall_s or 0.0,
                               counts, best_so_far))
    main = {(r.family, r.seed): r for r in runs if r.variant == ""}
    families, notes = [], [f"DAMAGED store, left out: {d.describe()}" for d in contents.damage]
    lost = any(d.table in ("evaluations", "runs") for d in contents.damage)
    if lost:
        notes.append("the best designs shown are the best of the intact evaluations (a damaged one may have been better)")
    for search in campaign.families:
        stored = contents.best(family=search.name)
        chosen = contents.certificates.get(search.name, {}).get("eval_id")
        if stored is not None and chosen is not None and chosen != stored.eval_id:
            # the export chose a later finalist: the best that meets a requirement checked at the end
            stored = next((e for e in contents.evaluations if e.eval_id == chosen), stored)
        best = None
        base = contents.baselines.get(search.name)
        kept = contents.certificates.get(search.name, {}).get("kept_baseline")
        if kept and base is not None:
            searched = contents.certificates[search.name].get("searched_eval_id")
            stored = next((e for e in contents.evaluations if e.eval_id == searched), stored) if searched else stored
            seed = None if stored is None else next(
                (r.seed for r in main.values() if r.family == search.name and r.best is not None
                 and r.best.run_id == stored.run_id), None)
            best = BestDesign(search.name, seed, stored, folder / f"best_{search.name}.toml",
                              contents.certificates.get(search.name, {}),
                              _certificates_of(contents, search.name, "best", base[1].theta), kept, base[1])
        elif stored is not None:
            seed = next(r.seed for r in main.values() if r.family == search.name and r.best is not None
                        and r.best.run_id == stored.run_id)
            best = BestDesign(search.name, seed, stored, folder / f"best_{search.name}.toml",
                              contents.certificates.get(search.name, {}),
                              _certificates_of(contents, search.name, "best", stored.record.theta))
        else:
            notes.append(f"{search.name}: no feasible design was found" + (" among the intact evaluations" if lost else ""))
        family_runs = tuple(main[(search.name, s)] for s in campaign.seeds if (search.name, s) in main)
        families.append(FamilyOutcome(search.name, search.family, best, base[1] if base else None,
                                      base[0] if base else None, family_runs,
                                      _certificates_of(contents, search.name, "baseline", base[1].theta) if base else {}))
    expected = [(f.name, s) for f in campaign.families for s in campaign.seeds]
    missing = [pair for pair in expected if pair not in main or not main[pair].finished]
    if missing:
        notes.insert(len(contents.damage) + lost, "INCOMPLETE campaign: " + ", ".join(f"{f} seed {s}" for f, s in missing)
                     + " not finished; what is shown is what is stored so far")
    searched = {f.name: f.best.stored.record if f.best.kept_baseline else f.best.record
                for f in families if f.best is not None and f.best.stored is not None}
    pareto = pareto_fronts(runs, searched)  # the fronts of the searched designs, never of a kept baseline
    return CampaignResult(campaign.name, folder, campaign, meta, tuple(runs), tuple(families),
                          contents.status_counts(), not missing, tuple(notes), contents.checks, pareto,
                          contents.damage)


def _certificates_of(contents: Contents, family: str, design: str, theta) -> dict[str, dict]:
    """The stored certificates of a family's design (bounds mode -> record), when they are
    those of these parameters; else none."""
    return _matching(contents.design_certificates, family, design, theta)


def _matching(stored: tuple[DesignCertificates, ...], family: str, design: str, theta) -> dict[str, dict]:
    found = next((d for d in stored if (d.family, d.design) == (family, design)), None)
    return dict(found.records) if found is not None and found.theta == tuple(float(x) for x in theta) else {}


def exported_certificates(design_file: str | Path, design: Design, tables: Mapping[str, Any]) -> dict[str, dict]:
    """The certificates a campaign stored for one of its exported design files
    (FOLDER/best_<family>.toml beside FOLDER/campaign.sqlite), when they hold for the study
    the caller certifies on: the store still holds them for the design's parameters, and the
    campaign's robot, trajectory, scenario and [certificate] tables are ``tables``. Else none
    (no such store, one that cannot be read, another study): the caller certifies itself.

    Parameters
    ----------
    design_file : str or Path
        The design file.
    design : Design
        The design it holds, as loaded.
    tables : mapping
        The robot, trajectory, scenario and certificate tables of the file whose study the
        design is certified on.

    Returns
    -------
    dict
        bounds mode -> certificate record (``Certificate.to_dict``), the spec's own first; {}
        when none applies.
    """
    path, family = Path(design_file), design.family.name
    if path.name != f"best_{family}.toml" or not (path.parent / Store.FILE).is_file():
        return {}
    try:
        with open_existing(path.parent) as store:
            campaign = _stored_campaign(store, path.parent)
            stored = store.design_certificates()
    except GainbenchError:
        return {}
    if dict(campaign.study.tables) != dict(tables) or campaign.study.robot != design.robot:
        return {}
    return _matching(stored, family, "best", design.theta)


def pareto_fronts(runs: list[RunSummary], main_best: dict[str, Evaluation]) -> dict:
    """family -> [(torque-limit factor, best record or None)], the campaign's own best at factor 1,
    as the non-dominated envelope (see ``pareto_envelope``).

    Parameters
    ----------
    runs : list of RunSummary
        Every run; those with a variant are the Pareto runs.
    main_best : dict
        family -> the best record of its main runs (the point at factor 1).

    Returns
    -------
    dict
        family -> [(torque-limit factor, best Evaluation or None)], the envelope.
    """
    fronts: dict = {}
    for run in runs:
        if run.variant:
            fronts.setdefault(run.family, []).append((run.torque_scale, run.best.record if run.best else None))
    return {family: pareto_envelope(points + [(1.0, main_best.get(family))]) for family, points in fronts.items()}


def certificate_summary(cert: dict) -> str:
    """One line on a stored certificate: verdict, scope, rate, radius, damping margin, requirement.

    Parameters
    ----------
    cert : dict
        A stored final certificate record ({} when none is stored).

    Returns
    -------
    str
        The line.
    """
    if not cert:
        return "no certificate stored"
    def g(value, fmt=".3g"):
        return "-" if value is None else format(value, fmt)
    text = (f"certificate {cert.get('verdict', 'failed')} ({cert.get('scope')}), mu {g(cert.get('mu'))} 1/s, "
            f"r {g(cert.get('r'))}, damping margin (k_d1 - delta_C)/delta_C {g(cert.get('damping_margin'), '.2f')}")
    if cert.get("requirement") and cert.get("requirement") != "none":
        text += ("; meets its requirement" if cert.get("meets_requirement") else
                 f"; MISSES its requirement ({'; '.join(cert.get('requirement_misses', []))})")
    return text


def baseline_of(result: CampaignResult, outcome: FamilyOutcome) -> str:
    """A family's baseline named by its file ("the paper's gains (FILE)" only for the paper's
    published gains on its study; see ``tradeoffs.baseline_label``).

    Parameters
    ----------
    result : CampaignResult
        The campaign read by ``load_results``.
    outcome : FamilyOutcome
        One of its families.

    Returns
    -------
    str
        The name ("no baseline" for a family without one).
    """
    theta = outcome.baseline.theta if outcome.baseline is not None else None
    return baseline_label(result.campaign.family(outcome.name), result.campaign.study, theta)


def tradeoffs_of(result: CampaignResult, outcome: FamilyOutcome, best_certificate: Mapping | None = None,
                 baseline_certificate: Mapping | None = None) -> FamilyTradeoffs | None:
    """A family's best design against its baseline on every axis, from the stored records and
    certificates (both in the [certificate] table's own bounds mode, the SDP bound included).

    Parameters
    ----------
    result : CampaignResult
        The campaign read by ``load_results``.
    outcome : FamilyOutcome
        One of its families.
    best_certificate, baseline_certificate : mapping, optional
        The designs' certificate records in the spec's own mode when the caller has them (a
        report certifies the designs of a store from before they were stored); by default the
        stored ones.

    Returns
    -------
    FamilyTradeoffs or None
        The comparison (no axes without a baseline); None without a best design.
    """
    if outcome.best is None:
        return None
    mode = result.campaign.study.certificate.mode
    baseline_certificate = baseline_certificate or outcome.baseline_certificates.get(mode)
    search = result.campaign.family(outcome.name)
    if outcome.best.kept_baseline:  # the baseline was kept: what it was preferred to, beside it
        if outcome.best.stored is None:
            return None
        return family_tradeoffs(search, result.campaign.study, outcome.best.stored.record,
                                outcome.best.certificate.get("searched_certificate"), outcome.baseline,
                                baseline_certificate, design=f"best searched {outcome.name}", exported=False)
    best_certificate = best_certificate or outcome.best.certificates.get(mode) or outcome.best.certificate or None
    return family_tradeoffs(search, result.campaign.study, outcome.best.record,
                            best_certificate, outcome.baseline, baseline_certificate)


def campaign_tradeoffs(result: CampaignResult, certificates: Mapping[tuple[str, str], Mapping] | None = None
                       ) -> dict[str, FamilyTradeoffs]:
    """Every family's best design against its baseline (``tradeoffs_of``).

    Parameters
    ----------
    result : CampaignResult
        The campaign read by ``load_results``.
    certificates : mapping, optional
        (family, "best" or "baseline") -> certificate record in the spec's own mode, where the
        caller has them (else the stored ones).

    Returns
    -------
    dict
        family name -> its comparison, for the families with a best design.
    """
    given = certificates or {}
    out = {}
    for f in result.families:
        t = tradeoffs_of(result, f, given.get((f.name, "best")), given.get((f.name, "baseline")))
        if t is not None:
            out[f.name] = t
    return out


def summary_table(result: CampaignResult) -> str:
    """A plain-text table of every main run and the best design of each family, with the
    certificates stored (nothing is certified again).

    Parameters
    ----------
    result : CampaignResult
        The campaign read by ``load_results``.

    Returns
    -------
    str
        The table and the lines under it.
    """
    lines = [f"{'family':<18} {'seed':>5} {'status':<20} {'evals':>6} {'best ISE':>10} {'objective':>10} "
             f"{'tail':>8} {'peak torque':>18} {'wall s':>7}"]
    for r in result.runs:
        if r.variant:
            continue
        rec = r.best.record if r.best else None
        head = f"{r.family:<18} {r.seed:>5} {r.status:<20} {r.evaluations:>6} "
        if rec is None:
            lines.append(head + f"{f'no feasible design in {r.evaluations} evaluations':<50} {r.wall_s:>7.1f}")
            continue
        peak = ", ".join(f"{p:.1f}" for p in rec.metrics.get("peak_torque", []))
        lines.append(head + f"{rec.metrics.get('ise', math.nan):>10.5g} {rec.objective:>10.5g} "
                     f"{rec.metrics.get('tail', math.nan):>8.4g} {peak:>18} {r.wall_s:>7.1f}")
    lines.append("")
    for f in result.families:
        if f.best is None:
            if not any(r.status == "no_certified_design" for r in result.runs if r.family == f.name):
                lines.append(f"best {f.name}: none: no evaluated design was feasible (see the evaluations by status)")
            continue
        b, cert, base = f.best, f.best.certificate, f.baseline
        if b.kept_baseline:
            searched = (f"; the best searched design scores {b.stored.record.objective:.5g} (seed {b.seed})"
                        if b.stored is not None else "")
            lines.append(f"best {f.name}: {baseline_of(result, f)}, kept: {b.kept_baseline}{searched}; "
                         f"objective {b.record.objective:.5g}; {certificate_summary(cert)}; {b.design_file}")
            comparison = tradeoffs_of(result, f)
            lines.extend(tradeoff_lines(comparison) if comparison is not None else [])
            continue
        versus = ""
        if base is not None and base.feasible:
            versus = (f"; {compared_with(b.record.objective, base.objective, baseline_of(result, f))} "
                      f"({base.objective:.5g})")
        lines.append(f"best {f.name}: objective {b.record.objective:.5g} (seed {b.seed}){versus}; "
                     f"{certificate_summary(cert)}; {b.design_file}")
        lines.extend(tradeoff_lines(tradeoffs_of(result, f)))
    for r in result.runs:
        if r.status == "no_certified_design":
            lines.append(f"{r.family} seed {r.seed}{f' ({r.variant})' if r.variant else ''}: {r.message}")
    for family, points in (result.pareto or {}).items():
        front = ", ".join(f"x{s:g}: {p.objective:.4g}" if p else f"x{s:g}: none" for s, p in points)
        lines.append(f"Pareto front of {family} (torque limits scaled, best objective): {front}")
    counts = ", ".join(f"{k} {v}" for k, v in sorted(result.status_counts.items()))
    lines.append(f"evaluations by status: {counts}")
    for note in result.notes:
        if note.startswith("INCOMPLETE"):
            lines.append(note)
    return "\n".join(lines)

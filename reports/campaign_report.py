"""The PDF report of a campaign, one function per page: title, set-up with the best gains,
certificates with the runs on the study's scenario, tracking performance (Figure 1), convergence,
robustness, re-checks with the control-rate sweep, the sweep's plot, Pareto front and provenance.
Small tables share a page (the gains head the certificates page when they do not fit under the
set-up); every table's headings carry their units and every "-" cell is explained under its
table; the paper's wording is used only for the paper's study (``layout.is_paper_study``).
Reads the stored campaign (the intact parts of a damaged one, with a note); changes nothing in it.

Every page function returns a list of ``Page``s: empty when the campaign has nothing for it,
more than one when a long table or text continues on further pages.
"""
from __future__ import annotations

import contextlib
import errno
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..design.describe import ultimate_cells
from .analysis import (LIMIT_DASHES, DesignView, Views, comparison_cells, comparison_rows, finite, fmt,
                       motion_limit_cells, motion_limit_notes)
from .figures import (convergence_figure, figure1, pareto_figure, rate_sweep_figure, robustness_figure,
                      role_colours, sdp_bounds)
from .layout import (A4, Flow, Page, Section, baselines_phrase, best_label,
                     plot_page, put_section, section, section_pages, text_pages)
from ..optimize.results import (CampaignResult, RunSummary, baseline_of, campaign_tradeoffs, certificate_summary,
                                load_results)
from ..optimize.tradeoffs import AXIS_COLUMNS, axis_rows, compared_with, is_paper_study, say_change
from ..optimize.evaluate import infeasible_reasons
from ..optimize.store import Damage, Store
from ..sim.errors import ConfigError, EnvironmentFault
from ..sim.robot import armature_line
from .tube import transient_pages

__all__ = ["FIGURES", "FORMULA_SHOWN", "PER_JOINT_ROWS", "report_colours", "gains_rows", "waypoint_table",
           "robustness_page",
           "report_pages", "Written", "write_report", "write_campaign_report", "write_pdf"]

FIGURES = ("figure1", "convergence", "robustness")  # the pages --figures writes as PNG files


def _report_date() -> str:
    """SOURCE_DATE_EPOCH when set (reproducible builds), else now; UTC."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    seconds = int(epoch) if epoch and epoch.isdigit() else time.time()
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(seconds))


# -- the designs shown and their colours ----------------------------------------------------

def _design_views(data: CampaignResult) -> list[DesignView]:
    """The best design and the baseline of every family, simulated on the study's scenario (what
    the figures plot), with the certificates the campaign stored for them (a store from before
    they were stored: certified here). When the baseline was kept, "best" is the best searched
    design, the one the baseline was preferred to, so the pages show the trade-off."""
    study = data.campaign.study
    builder = Views(study.robot, study.trajectory, study.scenario, study.certificate)
    views = []
    for f in data.families:
        if f.best is not None and f.best.kept_baseline:  # the baseline is exported: show what it was preferred to
            if f.best.stored is not None:
                views.append(builder.view(_best_label(f.name), f.family, f.best.stored.record.theta,
                                          stored=f.best.certificate.get("searched_certificates") or {}))
        elif f.best is not None:
            views.append(builder.view(_best_label(f.name), f.family, f.best.record.theta, stored=f.best.certificates))
        if f.baseline is not None:
            views.append(builder.view(_baseline_of(data, f.name), f.family, f.baseline.theta,
                                      stored=f.baseline_certificates))
    return views


def _best_label(family: str) -> str:
    return best_label(family)


def _baseline_of(data: CampaignResult, family: str) -> str:
    """The label of the family's baseline (``results.baseline_of``: named by its file)."""
    outcome = next((f for f in data.families if f.name == family), None)
    return baseline_of(data, outcome) if outcome is not None else f"baseline of {family}"


def report_colours(data: CampaignResult) -> dict[str, str]:
    """One colour per design of the report, fixed before any page is drawn.

    Parameters
    ----------
    data : CampaignResult
        The stored campaign.

    Returns
    -------
    dict of str to str
        Design label ("best <family>", and the baseline's label) to colour, as
        ``figures.role_colours`` gives it (so ``compare`` shows the same design in the same colour).
    """
    designs = []
    for f in data.families:
        designs.append((_best_label(f.name), f.name, "best"))
        if f.baseline is not None:
            designs.append((_baseline_of(data, f.name), f.name, "baseline"))
    return role_colours(designs)


# -- pages ----------------------------------------------------------------------------------

def _title_page(data: CampaignResult, views: Sequence[DesignView] = ()) -> list[Page]:
    """Title, what was optimised, when and by what, the verdict, each best design against its
    baseline on every axis (the axes where it is worse flagged, the certificates those of
    ``views`` where given: the ones the other pages show), the warnings and the notes."""
    versions = data.meta["versions"]
    flow = Flow("title", f"gainbench report: {data.campaign.name}", subtitle=f"run folder {data.folder}")
    c = data.campaign
    _lines(flow, "What was optimised", [f"{c.description or c.name}",
                                        f"families {[f.name for f in data.families]}, seeds {list(c.seeds)}, "
                                        f"budget {c.budget} evaluations per run"])
    _lines(flow, "When, and by what", [f"campaign started {data.meta['created']}; report {_report_date()}",
                                       f"gainbench {versions.get('gainbench', '?')}, "
                                       f"config hash {data.meta['config_hash']}"])
    _lines(flow, "Verdict", _verdict(data) or ["nothing to report yet"])
    shown = {view.label: view.certificate for view in views}
    compared = campaign_tradeoffs(data, {(f.name, design): shown.get(label(f.name)) for f in data.families
                                         for design, label in (("best", _best_label),
                                                               ("baseline", lambda name: _baseline_of(data, name)))})
    warnings = [w for t in compared.values() for w in t.warnings]
    if warnings:
        _lines(flow, "Warnings", warnings, color="darkred")
    _lines(flow, "Notes", _notes(data) or ["campaign complete; every run finished"])
    if any(t.axes for t in compared.values()):
        flow.heading("Best against baseline, every axis")
        for t in compared.values():
            if t.axes:
                flow.text(f"{t.design} against {t.baseline}", indent=0.2, gap=2, weight="bold")
                flow.table(AXIS_COLUMNS, axis_rows(t))
        flow.text("Lower is better on every axis but mu (higher) and the verdict (proved > conditional > failed); "
                  "tail error: the largest joint's; peak torque: the largest share of a joint's limit; SDP bound: "
                  "joint by joint, the worst joint's change shown. Certificates in the [certificate] bounds mode.",
                  indent=0.2, gap=2, color="0.3")
    return flow.pages


def _lines(flow: Flow, heading: str, lines: Sequence[str], **style) -> None:
    flow.heading(heading)
    for line in lines:
        flow.text(line, indent=0.2, mono=True, gap=2, **style)


def _verdict(data: CampaignResult) -> list[str]:
    lines = []
    for f in data.families:
        if f.best is None:
            lines.append(f"{f.name}: no feasible design found")
            continue
        r, cert = f.best.record, f.certificate
        if f.best.kept_baseline:
            lines.append(f"{f.name}: {baseline_of(data, f)} kept, objective {r.objective:.5g}: {f.best.kept_baseline}; "
                         f"{certificate_summary(cert)}")
            continue
        versus = ""
        if f.baseline is not None and f.baseline.feasible:
            versus = f", {compared_with(r.objective, f.baseline.objective, baseline_of(data, f))}"
        lines.append(f"{f.name}: objective {r.objective:.5g} (seed {f.best.seed}){versus}; "
                     f"{certificate_summary(cert)}")
    linear = next((f for f in data.families if f.name == "linear_pd" and f.best is not None), None)
    for f in data.families:
        if linear is None or f is linear or f.best is None:
            continue
        a, b = f.best.record.metrics, linear.best.record.metrics
        if finite(a.get("ise")) and finite(b.get("ise")):
            line = f"{_exported(f)} {f.name} against {_exported(linear)} linear_pd: ISE {say_change(a['ise'], b['ise'])}"
            if finite(a.get("tail")) and finite(b.get("tail")):
                line += f", tail error {say_change(a['tail'], b['tail'])}"
            lines.append(line)
    return lines


def _exported(outcome) -> str:
    """What a family's exported design is, in one word: its best searched design or its baseline."""
    return "baseline" if outcome.best.kept_baseline else "best"


def _notes(data: CampaignResult) -> list[str]:
    counts = data.status_counts
    failed, diverged = counts.get("error", 0), counts.get("diverged", 0)
    notes = list(data.notes)
    if failed or diverged:
        notes.append(f"{failed} evaluation(s) failed and {diverged} diverged (kept in the store, ranked infeasible)")
    return notes


def _setup_page(data: CampaignResult, gains: bool = True) -> list[Page]:
    """Robot data, payloads, uncertainty set, trajectory (waypoints as a table), limits, region,
    objective, optimiser; then (``gains``) the best gains beside the baselines'."""
    flow = Flow("setup", "Set-up", A4)
    waypoints = waypoint_table(data.campaign.study.tables.get("trajectory", {}))
    for heading, lines in _setup_blocks(data):
        flow.heading(heading)
        for line in lines:
            flow.text(line, indent=0.2, mono=True, gap=2)
        if heading == "Trajectory" and waypoints is not None:
            put_section(flow, section("", *waypoints, notes=[
                "at rest at each waypoint at its time; each move a rest-to-rest quintic blend; two equal "
                "waypoints in a row are a dwell; held at the last one after its time"],
                dashes={"t [s]": "no time given for the waypoint"}), font=7.5)
    if gains:
        put_section(flow, _gains_section(data))
    return flow.pages


def _setup_and_gains(data: CampaignResult, views: Sequence[DesignView]) -> tuple[list[Page], list[Section]]:
    """The set-up pages with the gains table under them when it fits on their last page; else
    the set-up alone, and the gains table to head the certificates page (no page of its own)."""
    together = _setup_page(data)
    if not views:
        return together, []
    alone = _setup_page(data, gains=False)
    return (together, []) if len(together) == len(alone) else (alone, [_gains_section(data)])


def waypoint_table(table: Mapping) -> tuple[list[str], list[list[str]]] | None:
    """A waypoints [trajectory] table as a table: waypoint, its time, then every joint's angle.

    Parameters
    ----------
    table : mapping
        The [trajectory] table as read from the campaign file.

    Returns
    -------
    tuple of (list of str, list of list of str) or None
        The column headings (with units) and the rows, one per waypoint; None for a
        trajectory of another kind.
    """
    if table.get("kind") != "waypoints" or not table.get("points"):
        return None
    points, times = table["points"], list(table.get("times") or [])
    n = max(len(p) for p in points)
    columns = ["waypoint", "t [s]", *[f"q_d,{j + 1} [rad]" for j in range(n)]]
    rows = [[str(k + 1), fmt(float(times[k]), 4) if k < len(times) else "-",
             *[fmt(float(v), 5) for v in point]] for k, point in enumerate(points)]
    return columns, rows


def _setup_blocks(data: CampaignResult) -> list[tuple[str, list[str]]]:
    c = data.campaign
    study, sc, cert = c.study, c.study.scenario, c.study.certificate
    robot = study.robot
    traj = study.tables.get("trajectory", {})
    traj_lines = _trajectory_lines(traj)
    if traj.get("kind") == "paper":
        traj_lines.append("eq. (58): q_d1 = pi/4 + 0.5 (1 - cos(pi t / 2)), q_d2 = pi/2 + 0.25 (1 - cos(pi t))")
    o, opt = c.objective, c.optimizer
    objective = o.kind + (f" {dict(o.weights)}" if o.weights else "")
    if o.robust != "none":
        objective += f", {o.robust} case over payloads {list(o.payloads)} kg"
    return [
        ("Robot", _robot_lines(robot)),
        ("Payload and uncertainty", [f"actual {sc.payload} kg, nominal (feedforward) {sc.payload_nominal} kg",
                                     f"uncertainty set [{cert.uncertainty.payload_min}, {cert.uncertainty.payload_max}] kg"]),
        ("Trajectory", traj_lines),
        ("Scenario", [f"horizon {sc.horizon} s, RK4 step {sc.dt} s, start q0 = {list(sc.q0 or [0.0] * robot.n)} rad at rest",
                      f"{_torque_limit_text(sc, robot)} (tolerance {sc.torque_tolerance * 100:g} %), "
                      f"saturation {'on' if sc.saturate else 'off'}, tail window from {sc.tail_time} s",
                      *_motion_limit_lines(sc)]),
        ("Operating region and bounds", [f"|q~_i| <= {list(cert.region.error)} rad, |q~'_i| <= "
                                         f"{list(cert.region.velocity_error)} rad/s; bounds mode {cert.mode}"]),
        ("Objective and search", [f"minimise {objective}",
                                  f"{opt.name}, population {opt.popsize}" + (f", sigma0 {opt.sigma0}, {opt.restarts} IPOP restarts"
                                                                           if opt.name == "cmaes" else ""),
                                  f"budget {c.budget} evaluations per run, seeds {list(c.seeds)}"]),
        ("Families", [f"{f.name}: {f.family.description}"
                      + (f"; caps k_pii^M <= {list(f.kp_cap)}" if f.kp_cap else "")
                      + (f", k_dii <= {list(f.kd_cap)}" if f.kd_cap else "") for f in c.families]),
    ]


FORMULA_SHOWN = 90
"""Characters of a trajectory formula the set-up page shows (a pick-and-place joint's has 600)."""


def _trajectory_lines(table: Mapping) -> list[str]:
    """The [trajectory] table: its scalar keys on one line, a formula or a list per joint on its own
    (waypoints' times and points are a table of their own: ``waypoint_table``)."""
    skip = {"q", "times", "points"} if table.get("kind") == "waypoints" else {"q"}
    lines = [", ".join(f"{k} = {v}" for k, v in table.items() if k not in skip)]
    for joint, formula in enumerate(table.get("q", []) or []):
        text = str(formula)
        shown = text if len(text) <= FORMULA_SHOWN else f"{text[:FORMULA_SHOWN]}... ({len(text)} characters)"
        lines.append(f"q_d,{joint + 1}(t) = {shown}")
    return lines


def _robot_lines(robot) -> list[str]:
    """The robot's description: its own ``describe()`` when it has one (a URDF arm: source,
    chain, the mass each joint moves, effort limits, payload mount, armature), else the planar
    arm's links, friction and armature."""
    describe = getattr(robot, "describe", None)
    if callable(describe):
        return list(describe())
    lines = [f"{robot.name}: {robot.n} links, gravity {robot.gravity} m/s^2 (along -y), q1 from the horizontal"]
    for i, link in enumerate(robot.links):
        lines.append(f"  link {i + 1}: length {link.length} m, mass {link.mass} kg, COM {link.com} m, "
                     f"inertia {link.inertia} kg m^2")
    for pm in robot.point_masses:
        lines.append(f"  point mass {pm.name or ''}: {pm.mass} kg on link {pm.link + 1} at {pm.position} m")
    if robot.payload:
        lines.append(f"  payload on link {robot.payload.link + 1} at {robot.payload.position} m")
    if robot.friction:
        lines.append(f"  friction: viscous {list(robot.friction.viscous)}, Coulomb {list(robot.friction.coulomb)}")
    if robot.armature is not None:
        lines.append(armature_line(robot.armature))
    return lines


def _motion_limit_lines(scenario) -> list[str]:
    """The limits beyond torque the campaign requires (its searched designs must hold them)."""
    lines = []
    if scenario.velocity_limits is not None:
        lines.append(f"required velocity limits {list(scenario.velocity_limits)} rad/s")
    if scenario.torque_rate_limit is not None:
        lines.append(f"required torque-rate limit {list(scenario.torque_rate_limit)} N m/s")
    if scenario.position_limits is not None:
        lines.append("required position limits " + ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in scenario.position_limits)
                     + " rad")
    return lines


def _torque_limit_text(scenario, robot) -> str:
    """The scenario's torque limits, or the robot's effort limits that stand in for them."""
    if scenario.torque_limits is not None:
        return f"torque limits {list(scenario.torque_limits)} N m"
    effort = getattr(robot, "effort_limits", None)
    return f"torque limits (the robot's effort limits) {list(effort)} N m" if effort else "no torque limits"


PER_JOINT_ROWS = 3
"""Up to this many joints the gains table has one row per parameter and joint; beyond, one row
per parameter with every joint's value in it (a 6-joint arm's two families: 17 rows, not 102)."""


def _gains_section(data: CampaignResult) -> Section:
    """The best gains of every family beside its baseline's (no baseline column when no family
    has a baseline)."""
    wide = any(f.family.n_joints > PER_JOINT_ROWS for f in data.families)
    paper = is_paper_study(data.campaign.study)
    other = "paper" if paper else "baseline"
    best, base = ("best found (joint 1, 2, ...)", f"{other} (joint 1, 2, ...)") if wide else ("best found", other)
    rows = gains_rows(data.families)
    if not any(f.baseline is not None for f in data.families):
        return section("Best gains of each family", ["family", "parameter", "unit", best], [r[:4] for r in rows],
                       dashes={best: "no feasible design was found for the family"})
    title = ("Best gains of each family, and the paper's published gains" if paper
             else "Best gains of each family, and the baseline's")
    return section(title, ["family", "parameter", "unit", best, base], rows,
                   dashes={best: "no feasible design was found for the family",
                           base: "the family has no baseline design file"})


def gains_rows(families) -> list[list[str]]:
    """family, parameter, unit, best, paper: per parameter and joint, or per parameter with every
    joint's value in one cell for arms of more than PER_JOINT_ROWS joints.

    Parameters
    ----------
    families : sequence
        The campaign's family results (``CampaignResult.families``).

    Returns
    -------
    list of list of str
        One row of cells per table line; "-" where a family has no best design or no paper gains.
    """
    rows = []
    for f in families:
        best = f.family.as_dict(np.array(f.best.record.theta)) if f.best else {}
        paper = f.family.as_dict(np.array(f.baseline.theta)) if f.baseline else {}
        for p in f.family.parameters:
            length = p.length(f.family.n_joints)
            if f.family.n_joints > PER_JOINT_ROWS:
                cells = [", ".join(fmt(v[p.key][j], 4) for j in range(length)) if v else "-" for v in (best, paper)]
                rows.append([f.name, p.key, p.unit, *cells])
                continue
            for j in range(length):
                rows.append([f.name, f"{p.key}[{j + 1}]", p.unit, fmt(best[p.key][j], 5) if best else "-",
                             fmt(paper[p.key][j], 5) if paper else "-"])
    return rows


CERTIFICATE_COLUMNS = {
    "design": "", "bounds": "",
    "delta_C\n[N m s/rad]": "not a finite number (a model bound it needs is unbounded on the region)",
    "k_d1\n[N m s/rad]": "not a finite number",
    "k_d1 - delta_C\n[N m s/rad]": "not computed, as delta_C or k_d1 is not a finite number",
    "K_p^m margin\n[N m/rad]": "the certificate has no K_p^m condition, or its margin is not a finite number",
    "scope": "",
    "times": "no time scope recorded (a store written before it was)",
    "rate mu\n[1/s]": "no rate: a condition of Theorem 1 fails, so it guarantees none",
    "radius r\n[rad, rad/s]": "no radius: a condition of Theorem 1 fails, so it guarantees none",
    "SDP bound |q~_i|\n[rad]": "not computed: the SDP ultimate bound is computed in the [certificate] table's own "
                               "bounds mode only",
    "SDP\ninvariant set": "none, as the SDP bound is not computed in this bounds mode or not proved",
    "region\ninvariant": "not computed",
    "verdict": "",
}
"""The certificate table's headings (each unit on a line of its own, so the table keeps to the
page's width) and what a "-" cell means under each."""
def _certificates_page(data: CampaignResult, views: Sequence[DesignView], first: Sequence[Section] = ()) -> list[Page]:
    """Theorem 1 for every design shown, in every bounds mode (the spec's own mode first), and
    the designs compared on the study's scenario, under the ``first`` sections (the gains table
    when it did not fit under the set-up): one landscape page when they fit."""
    if not views:
        return []
    others = f" and {baselines_phrase(data.campaign.study)}" if any(f.baseline is not None for f in data.families) else ""
    title = f"Theorem 1 certificates of the best designs{others}, and their runs"
    if first:
        title = f"Best gains, certificates and runs of the best designs{others}"
    return section_pages("certificates", title, [*first, _certificate_section(views), _comparison_section(views),
                                                 *_limits_section(views)])


def _certificate_section(views: Sequence[DesignView]) -> Section:
    """The certificates' table and what its columns mean."""
    return section(
        "Certificates (Theorem 1, and the SDP ultimate bound)", list(CERTIFICATE_COLUMNS), _certificate_rows(views),
        notes=["margin > 0: the condition holds. r is the radius of the ball B(r) the errors converge to "
               "(rad and rad/s together); mu the guaranteed rate.",
               "SDP bound: the ultimate bound on each |q~_i| proved by the SDP certificate (docs/ultimate_bound.md) "
               "on the same model bounds and payload interval; its invariant set: 'holds q~(0)' when the design's "
               "own initial error lies in it (else the bound holds for errors that start inside it), 'in region' "
               "when it also lies in the operating region (then a regional certificate is proved).",
               "times: 'all t >= 0' when the reference is bounded for all time (its bounds over its whole range), "
               "'0 <= t <= T s' when it is known on the horizon only (a formula of t): nothing is claimed after it.",
               "verdict: proved = every condition holds and the conclusion is valid where it is claimed (global, or "
               "the confinement set inside the region); conditional = the conditions hold on the region but the "
               "region is not shown invariant, so the conclusion holds only while the errors stay in it; failed = a "
               "condition fails."],
        dashes=CERTIFICATE_COLUMNS)


COMPARISON_DASHES = {
    "certificate": "not certified (no [certificate] table)",
    "SDP bound |q~_i| [rad]": "not computed (no [certificate] table, or not in its bounds mode)",
}


def _comparison_section(views: Sequence[DesignView]) -> Section:
    """ISE, IAE, per-joint peak torque, tail error and time into the band, limits, the certificate's verdict."""
    columns, cells = comparison_cells(comparison_rows(list(views)))
    return section("Runs on the study's scenario", columns, cells, dashes=COMPARISON_DASHES,
                   notes=["tail max |error|: the largest |q~_i| over the tail window (an estimate of the ultimate "
                          "bound); into the band: when |q~_i| enters it for good ('never': not within the horizon)."])


def _limits_section(views: Sequence[DesignView]) -> list[Section]:
    """The limits beyond torque of the runs (peak velocity, torque rate, position range), when
    the scenario states them or the robot file has them."""
    table = motion_limit_cells(list(views))
    if table is None:
        return []
    return [section("Limits beyond torque on the study's scenario", *table, notes=motion_limit_notes(list(views)),
                    dashes=LIMIT_DASHES)]


def _certificate_rows(views: Sequence[DesignView]) -> list[list[str]]:
    rows = []
    for v in views:
        for mode, d in v.certificates.items():
            kpm = next((c for c in d["conditions"] if c["key"] == "kp_m_pd"), None)
            margin = d["k_d1"] - d["delta_C"] if finite(d["k_d1"]) and finite(d["delta_C"]) else None
            rows.append([v.label, mode, fmt(d["delta_C"]), fmt(d["k_d1"]), fmt(margin),
                         fmt(kpm["margin"] if kpm else None), d["scope"], d.get("time_scope") or "-", fmt(d["mu"]),
                         fmt(d["r"]),
                         *ultimate_cells(d.get("ultimate_bound")), fmt(d["region_invariant"]), d["verdict"]])
    return rows



def _figure1_page(data: CampaignResult, views: Sequence[DesignView], limits: Sequence[float] | None,
                  colours: Mapping[str, str]) -> list[Page]:
    """Tracking performance (the paper's Figure 1 for the paper's study) of every design shown:
    error norm, every joint's error (log scale, with its tail and SDP bounds) and torque."""
    if not views:
        return []
    title = ("Tracking performance (the paper's Figure 1)" if is_paper_study(data.campaign.study)
             else "Tracking performance")
    return plot_page("figure1", figure1([(v.label, v.series) for v in views], limits, colours, title=title,
                                        sdp_bounds=sdp_bounds(views)))


def _convergence_page(data: CampaignResult, colours: Mapping[str, str]) -> list[Page]:
    """The best objective of every seed against evaluations, and the spread across seeds."""
    baselines = {f.name: (f.baseline.objective if f.baseline is not None and f.baseline.feasible else None)
                 for f in data.families}
    seeds = {f.name: colours.get(_best_label(f.name)) for f in data.families}
    labels = {f.name: _baseline_of(data, f.name) for f in data.families}
    paper = {f.name: colours.get(labels[f.name]) for f in data.families}
    fig = convergence_figure({f.name: f.runs for f in data.families}, baselines,
                             {k: v for k, v in seeds.items() if v}, {k: v for k, v in paper.items() if v}, labels)
    return plot_page("convergence", fig)


def robustness_page(views: Sequence[DesignView], limits: Sequence[float] | None,
                    colours: Mapping[str, str]) -> list[Page]:
    """ISE, tail error and every joint's peak torque across the payload interval.

    Parameters
    ----------
    views : sequence of DesignView
        The designs shown, with their payload sweeps.
    limits : sequence of float or None
        The torque limits (N m) drawn on the peak-torque plots, or None.
    colours : mapping of str to str
        Design label to colour.

    Returns
    -------
    list of Page
        The robustness page (none when there is no design).
    """
    if not views:
        return []
    return plot_page("robustness", robustness_figure(views, limits, colours))


def _checks_page(data: CampaignResult) -> list[Page]:
    """The best designs and the baselines re-run on every [[check]] scenario, then on the study's
    scenario sampled at every [sweep] rate: one landscape page when both fit."""
    named = [c for c in data.campaign.checks if c.swept_rate is None]
    swept = [c for c in data.campaign.checks if c.swept_rate is not None]
    parts = []
    if named:
        parts.append(_checks_section("Re-checks on other scenarios (realism)", data, named))
    if swept:
        parts.append(_checks_section("Control-rate sweep: the study's scenario sampled at each rate", data, swept))
    title = "Re-checks on other scenarios" if not swept else (
        "Control-rate sweep" if not named else "Re-checks on other scenarios, and the control-rate sweep")
    return section_pages("checks", title, parts)


CHECK_COLUMNS = ("design", "scenario", "status", "ISE [rad^2 s]", "tail max |error| [rad]", "peak torque [N m]",
                 "feasible")
CHECK_DASHES = {
    "ISE [rad^2 s]": "no value (the run diverged or stopped)",
    "tail max |error| [rad]": "no value (the run diverged or stopped)",
    "peak torque [N m]": "no value (the run diverged or stopped)",
    "feasible": "not judged",
}


def _checks_section(heading: str, data: CampaignResult, checks: Sequence) -> Section:
    """One row per design and check that is stored, and one note per check."""
    wanted = {c.name for c in checks}
    rows = []
    for family, design, check, record in data.checks:
        if check not in wanted:
            continue
        m = record.metrics
        rows.append([_check_label(data, family, design), check, record.status, fmt(m.get("ise")), fmt(m.get("tail")),
                     ", ".join(f"{p:.1f}" for p in m.get("peak_torque", [])) or "-", fmt(record.feasible)])
    notes = [f"study scenario: {_scenario_text(data.campaign.study.scenario)}"]
    notes += [f"{c.name}: {_scenario_text(c.scenario)}" for c in checks]
    notes += [f"{_check_label(data, family, design)} not feasible on {check}: {'; '.join(infeasible_reasons(record))}"
              for family, design, check, record in data.checks if check in wanted and not record.feasible]
    return section(heading, CHECK_COLUMNS, rows, notes=notes, dashes=CHECK_DASHES, empty="no re-check is stored yet")


def _check_label(data: CampaignResult, family: str, design: str) -> str:
    """The label of a stored check's design ("best" or "baseline"), as on every other page."""
    if design == "best":
        return _best_label(family)
    return _baseline_of(data, family) if design == "baseline" else f"{design} {family}"


def _scenario_text(sc) -> str:
    parts = ["continuous control" if sc.sampling is None else
             f"sampled at {sc.sampling.rate:g} Hz" + (" with a one-sample delay" if sc.sampling.delay else "")
             + (", finite-difference velocity" if sc.sampling.velocity == "finite_difference" else "")]
    if sc.noise is not None and sc.noise.active:
        parts.append(f"noise q {list(sc.noise.position_std)} rad, q' {list(sc.noise.velocity_std)} rad/s")
    if sc.friction is not None:
        parts.append(f"friction viscous {list(sc.friction.viscous)}, Coulomb {list(sc.friction.coulomb)}")
    if sc.disturbance is not None:
        parts.append("disturbance")
    return "; ".join(parts)


def _rate_sweep_page(data: CampaignResult, colours: Mapping[str, str]) -> list[Page]:
    """ISE and tail error of every design against the [sweep] control rates."""
    swept = {c.name: c.swept_rate for c in data.campaign.checks if c.swept_rate is not None}
    sweep: dict[str, list] = {}
    for family, design, check, record in data.checks:
        m = record.metrics
        if check in swept and finite(m.get("ise")):
            sweep.setdefault(_check_label(data, family, design), []).append((swept[check], m["ise"], m.get("tail")))
    if not sweep:
        return []
    reference = {}
    for f in data.families:
        for label, record in ((_best_label(f.name), f.best.record if f.best else None),
                              (_baseline_of(data, f.name), f.baseline)):
            if record is not None and finite(record.metrics.get("ise")):
                reference[label] = (record.metrics["ise"], record.metrics.get("tail"))
    return plot_page("rate_sweep", rate_sweep_figure(sweep, {k: v for k, v in reference.items() if k in sweep}, colours))


def _pareto_page(data: CampaignResult, colours: Mapping[str, str]) -> list[Page]:
    """The best objective and tail error against the (scaled) torque limits, per family."""
    limits = data.campaign.study.scenario.torque_limits
    if not data.pareto or not limits:
        return []
    family_colours = {f: colours.get(_best_label(f)) for f in data.pareto if _best_label(f) in colours}
    return plot_page("pareto", pareto_figure(data.pareto, limits, family_colours))


def _provenance_page(data: CampaignResult) -> list[Page]:
    """Versions, store, evaluation counts by status, every main run and every Pareto run."""
    versions, counts = data.meta["versions"], data.status_counts
    flow = Flow("provenance", "Provenance")
    for heading, lines in (
        ("Versions", [f"{k}: {v}" for k, v in sorted(versions.items())]),
        ("Store", [f"config hash {data.meta['config_hash']}", f"backend {data.meta['backend']}",
                   f"campaign file {data.meta['campaign_file']}"]),
        ("Evaluations by status", [", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "none",
                                   f"diverged {counts.get('diverged', 0)}"
                                   + (f", failed (error, a store written before 0.3) {counts['error']}"
                                      if counts.get("error") else "")]),
    ):
        flow.heading(heading)
        for line in lines:
            flow.text(line, indent=0.2, mono=True, gap=2)
    kind = data.campaign.objective.kind
    _runs_table(flow, "Runs", [r for f in data.families for r in f.runs], "no run has started", objective_kind=kind)
    if data.campaign.pareto is not None or any(r.variant for r in data.runs):
        pareto = sorted((r for r in data.runs if r.variant), key=lambda r: (r.family, r.torque_scale, r.seed))
        _runs_table(flow, "Pareto runs (the search with the torque limits scaled by the factor)", pareto,
                    "no Pareto run has started", factor=True, objective_kind=kind)
    return flow.pages


OBJECTIVE_UNITS = {"ise": "rad^2 s", "iae": "rad s", "itae": "rad s^2", "tail": "rad"}
"""The unit of each [objective] kind (a weighted sum has none)."""


def _objective_unit(kind: str) -> str:
    """' [unit]' of an objective kind, '' for a weighted sum."""
    return f" [{OBJECTIVE_UNITS[kind]}]" if kind in OBJECTIVE_UNITS else ""


def _runs_table(flow: Flow, heading: str, runs: Sequence[RunSummary], empty: str, factor: bool = False,
                objective_kind: str = "") -> None:
    """One row per run (family, [limit factor,] seed, status, evaluations, best objective,
    wall time), and the message of every run that did not simply finish."""
    flow.heading(heading)
    if not runs:
        flow.text(empty, indent=0.2, mono=True)
        return
    objective = f"best objective{_objective_unit(objective_kind)}"
    columns = ["family", *(["torque-limit factor"] if factor else []), "seed", "status", "evaluations",
               objective, "wall [s]"]
    rows = [[r.family, *([f"{r.torque_scale:g}"] if factor else []), str(r.seed), r.status, str(r.evaluations),
             _best_objective(r), f"{r.wall_s:.1f}"] for r in runs]
    put_section(flow, section("", columns, rows, dashes={objective: "no feasible design in this run (yet)"}))
    for r in runs:
        if r.status != "done" and r.message:
            where = f" x{r.torque_scale:g}" if factor else ""
            flow.text(f"{r.family}{where} seed {r.seed}: {r.message}", size=8)


def _best_objective(r: RunSummary) -> str:
    return fmt(r.best.record.objective, 5) if r.best is not None and r.best.record.feasible else "-"


# -- the report -----------------------------------------------------------------------------

def report_pages(data: CampaignResult) -> list[Page]:
    """Every page of the report, in order.

    Parameters
    ----------
    data : CampaignResult
        The stored campaign.

    Returns
    -------
    list of Page
        The pages, title first and provenance last.
    """
    views = _design_views(data)
    colours = report_colours(data)
    limits = data.campaign.study.scenario.torque_limits
    setup, gains = _setup_and_gains(data, views)
    return [
        *_title_page(data, views),
        *setup,
        *_certificates_page(data, views, gains),
        *_figure1_page(data, views, limits, colours),
        *_convergence_page(data, colours),
        *robustness_page(views, limits, colours),
        *transient_pages(views),
        *_checks_page(data),
        *_rate_sweep_page(data, colours),
        *_pareto_page(data, colours),
        *_provenance_page(data),
    ]


@dataclass(frozen=True)
class Written:
    """What ``write_report`` wrote (the PDF, and the PNG files ``pngs`` in the folder
    ``figures``), and what it left out of a damaged store (``damage``)."""

    pdf: Path
    figures: Path | None
    store: Path
    damage: tuple[Damage, ...] = ()
    pngs: tuple[Path, ...] = ()


def write_report(folder: str | Path, output: str | Path | None = None, figures: str | Path | None = None) -> Written:
    """Build the report of the campaign stored in ``folder``. With ``figures``, also write the
    pages named in FIGURES there as PNG files. A damaged store's intact parts are reported, the
    damage listed first among the title page's notes. The output paths are checked before any
    page is drawn (ConfigError); a failure while writing is the machine's (EnvironmentFault).

    Parameters
    ----------
    folder : str or Path
        The campaign's run folder.
    output : str or Path or None
        The PDF to write (default FOLDER/report.pdf).
    figures : str or Path or None
        A folder for the PNG files, or None for none.

    Returns
    -------
    Written
        The PDF, the PNG folder (or None), the store read and the damage left out.
    """
    data = load_results(folder, partial=True)
    pdf = _pdf_path(output, data.folder)
    png_folder = _figures_folder(figures) if figures else None
    pages = report_pages(data)
    write_pdf(pages, pdf, {"Title": f"gainbench report: {data.campaign.name}", "Author": "gainbench",
                           "Subject": f"campaign {data.meta['config_hash']}"})
    pngs = _write_pngs(pages, png_folder, FIGURES) if png_folder is not None else []
    return Written(pdf, png_folder, data.folder / Store.FILE, data.damage, tuple(pngs))


def write_campaign_report(folder: str | Path, output: str | Path | None = None, figures: str | Path | None = None) -> Path:
    """``write_report``, returning the PDF's path.

    Parameters
    ----------
    folder : str or Path
        The campaign's run folder.
    output : str or Path or None
        The PDF to write (default FOLDER/report.pdf).
    figures : str or Path or None
        A folder for the PNG files, or None for none.

    Returns
    -------
    Path
        The PDF written.
    """
    return write_report(folder, output, figures).pdf


def _pdf_path(output: str | Path | None, folder: Path) -> Path:
    """The PDF to write (default FOLDER/report.pdf): a file, not a folder, never the campaign
    store, in a folder that exists or can be made and that this user can write to."""
    if output is None or str(output) == "":
        return _writable_file(folder / "report.pdf", "--output (default RUN_DIR/report.pdf; -o writes elsewhere)")
    text, path = str(output), Path(output)
    if text.endswith(("/", os.sep)) or path.is_dir():
        raise ConfigError("--output", "a PDF file path, not a folder", text)
    store = folder / Store.FILE
    if any(_same_file(path, Path(f"{store}{tail}")) for tail in ("", "-wal", "-shm", "-journal")):
        raise ConfigError("--output", f"a PDF file path other than the campaign store {store}", text)
    return _writable_file(path, "--output")


def _figures_folder(figures: str | Path) -> Path:
    """The folder the PNG files go to: a folder (made when missing) this user can write to,
    where no page's PNG name is taken by a folder."""
    path = Path(figures)
    if path.exists() and not path.is_dir():
        raise ConfigError("--figures", "a folder for the PNG files, not a file", str(figures))
    _writable_folder(path, "--figures", str(figures))
    for name in FIGURES:
        if (path / f"{name}.png").is_dir():
            raise ConfigError("--figures", f"a folder where {name}.png can be written ({name}.png is a folder there)",
                              str(figures))
    return path


def _same_file(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _writable_file(path: Path, option: str) -> Path:
    _writable_folder(path.parent, option, str(path))
    return path


def _writable_folder(folder: Path, option: str, shown: str) -> None:
    """Make ``folder`` if missing and see that a file can be created in it: a file in the way,
    or a folder this user cannot write to, is the argument's fault (ConfigError)."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(option, f"a path whose folders can be made ({existing} is a file)", shown)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".gainbench-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise ConfigError(option, "a folder this user can write to", f"{folder} ({exc.strerror})") from None
        raise EnvironmentFault(f"{folder}: cannot be written ({exc.strerror or exc})") from None


@contextlib.contextmanager
def _writing(path: Path):
    """An I/O failure while writing checked paths (disk full, device error) is the machine's."""
    try:
        yield
    except OSError as exc:
        raise EnvironmentFault(f"{path}: the report could not be written ({exc.strerror or exc})") from None


def write_pdf(pages: Sequence[Page], output: Path, metadata: dict) -> Path:
    """All pages into one PDF, written to a temporary file first so a reader never sees half of it.

    Parameters
    ----------
    pages : sequence of Page
        The pages, in order.
    output : Path
        The PDF file (its folder is made when missing).
    metadata : dict
        The PDF's metadata (Title, Author, ...).

    Returns
    -------
    Path
        ``output``.
    """
    from matplotlib.backends.backend_pdf import PdfPages

    tmp = output.with_name(output.name + ".tmp")
    with _writing(output):
        try:
            output.parent.mkdir(parents=True, exist_ok=True)
            with PdfPages(tmp, metadata=metadata) as pdf:
                for page in pages:
                    pdf.savefig(page.figure)
            tmp.replace(output)
        finally:
            tmp.unlink(missing_ok=True)
    return output


def _write_pngs(pages: Sequence[Page], folder: Path, names: Sequence[str]) -> list[Path]:
    """The pages with the given names as <name>.png (the first page of each name); the files written."""
    written: dict[str, Path] = {}
    with _writing(folder):
        folder.mkdir(parents=True, exist_ok=True)
        for page in pages:
            if page.name in names and page.name not in written:
                page.figure.savefig(folder / f"{page.name}.png", dpi=110)
                written[page.name] = folder / f"{page.name}.png"
    return list(written.values())

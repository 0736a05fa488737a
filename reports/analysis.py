"""What a report says about a design: its run, its certificates, its robustness to the payload."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np

from ..design.describe import ultimate_cells
from ..design.families import GainFamily
from ..design.files import CertificateSpec, Design
from ..optimize.certificates import REPORT_MODES, mode_certificates, report_modes
from ..sim.closed_loop import ClosedLoop
from ..sim.robot import RobotSpec
from ..sim.scenario import Scenario, limit_misses, shown_limits
from ..sim.simulator import SimResult, Simulator, TimeSeries
from ..sim.trajectory import Trajectory

__all__ = ["BAND", "COMPARISON_COLUMNS", "LIMIT_COLUMNS", "LIMIT_DASHES", "DesignView", "Views", "comparison_rows",
           "comparison_cells", "motion_limit_cells", "motion_limit_notes", "json_ready", "format_table", "finite", "fmt"]

BAND = 0.01  # rad: the band whose entry time the comparison reports


@dataclass(frozen=True)
class DesignView:
    """One design as a report shows it: its run on the scenario (error in rad, torque in N m),
    the time each joint enters the band (s), its certificates and its payload sweep (kg)."""

    label: str
    family: GainFamily
    theta: np.ndarray
    series: TimeSeries
    result: SimResult
    settle_time: tuple  # per joint: when |q~_i| enters the band for good (None: never)
    certificates: dict = field(default_factory=dict)  # mode -> certificate record (to_dict), the spec's first
    sweep: dict = field(default_factory=dict)  # payloads, ise, tail, peak (payloads x joints)
    primary_mode: str | None = None  # the bounds mode of the [certificate] table: the verdict that counts
    limit_sources: dict = field(default_factory=dict)  # velocity / position limits: "scenario", "robot" or None
    transient_runs: tuple = ()  # (label, payload, TimeSeries) at the payload interval's ends, when a tube is stored

    @property
    def tube(self) -> dict | None:
        """The validated transient's stored tube (``Transient.tube_dict``) in the spec's own
        bounds mode, when the transient ran and stored one."""
        transient = (self.certificate or {}).get("transient") or {}
        tube = transient.get("tube")
        return tube if tube and tube.get("start") else None

    @property
    def certificate(self) -> dict | None:
        """The certificate record (``Certificate.to_dict``) in the spec's own bounds mode."""
        return self.certificates.get(self.primary_mode) if self.primary_mode else None

    @property
    def sdp_position_bound(self) -> list[float] | None:
        """The SDP ultimate bound on each |q~_i| (rad) in the spec's own bounds mode, where proved."""
        sdp = (self.certificate or {}).get("ultimate_bound")
        if not sdp or not sdp.get("feasible") or sdp.get("position_bound") is None:
            return None
        return [float(b) for b in sdp["position_bound"]]

    @property
    def verdict(self) -> str | None:
        """proved / conditional / failed in the spec's own bounds mode (None: no [certificate])."""
        return None if self.certificate is None else self.certificate["verdict"]


def _settle_time(ts: TimeSeries, band: float = BAND) -> tuple:
    """Per joint, the time after which |q~_i| stays within the band (None if it never does; a
    non-finite error, as after a divergence, is outside every band)."""
    times = []
    for joint in range(ts.error.shape[1]):
        outside = ~(np.abs(ts.error[:, joint]) <= band)
        if outside[-1]:
            times.append(None)
        elif not outside.any():
            times.append(0.0)
        else:
            times.append(float(ts.t[int(np.nonzero(outside)[0][-1]) + 1]))
    return tuple(times)


def _band_text(times) -> str:
    return ", ".join("never" if t is None else f"{t:.2f} s" for t in times)


class Views:
    """Builds DesignViews, compiling one simulator per family (and reusing it)."""

    def __init__(self, robot: RobotSpec, trajectory: Trajectory, scenario: Scenario,
                 certificate: CertificateSpec | None = None, modes: tuple[str, ...] = REPORT_MODES):
        self.robot, self.trajectory, self.scenario = robot, trajectory, scenario
        self.certificate, self.modes = certificate, modes
        self._simulators: dict[str, Simulator] = {}
        # the runs report the robot file's velocity and position limits too (shown, not required)
        self._shown, self.limit_sources = shown_limits(scenario, robot)

    def simulator(self, family: GainFamily) -> Simulator:
        if family.name not in self._simulators:
            self._simulators[family.name] = Simulator(ClosedLoop(self.robot, self.trajectory, family, self._shown))
        return self._simulators[family.name]

    def view(self, label: str, family: GainFamily, theta, sweep_points: int = 11,
             stored: Mapping[str, dict] | None = None) -> DesignView:
        """The design simulated on the scenario and across the payload interval, and certified
        in every bounds mode of ``modes`` (the spec's own first, the SDP bound in it only):
        ``stored`` certificate records (bounds mode -> record, as a campaign stores them) are
        used when they cover every mode, else the design is certified here."""
        theta = np.asarray(theta, float)
        sim = self.simulator(family)
        ts = sim.series(theta)
        certificates: dict[str, dict] = {}
        primary = None
        if self.certificate is not None:
            spec = self.certificate
            primary = spec.mode
            modes = report_modes(spec, self.modes)
            if stored and all(mode in stored for mode in modes):
                certificates = {mode: stored[mode] for mode in modes}
            else:
                design = Design(label, self.robot, self.trajectory, self.scenario, family, theta)
                certificates = dict(mode_certificates(design, spec, self.modes))
            low, high = spec.uncertainty.payload_min, spec.uncertainty.payload_max
        else:
            low = high = self.scenario.payload
        payloads = np.linspace(low, high, sweep_points) if high > low else np.array([low])
        runs = sim.run_batch(np.repeat(theta[None, :], len(payloads), axis=0), payloads)
        sweep = {"payloads": payloads, "ise": np.array([r.ise for r in runs]),
                 "tail": np.array([max(r.tail_max_error) for r in runs]),
                 "peak": np.array([r.peak_torque for r in runs])}
        view = DesignView(label, family, theta, ts, ts.result, _settle_time(ts), certificates, sweep, primary,
                          dict(self.limit_sources))
        if view.tube is None:
            return view
        ends = dict.fromkeys((float(low), float(high)))
        return replace(view, transient_runs=tuple((f"payload {m:g} kg", m, sim.series(theta, payload=m))
                                                  for m in ends))


def _ultimate_cell(sdp: dict | None) -> str:
    bound, held = ultimate_cells(sdp)
    return bound if held == "-" else f"{bound} ({held})"


def comparison_rows(views: list[DesignView]) -> list[dict]:
    """ISE, IAE, peak torque per joint, tail error, time into the band, the certificate's verdict,
    rate and radius, and the limits beyond torque (peak velocity, peak torque rate, position
    range and first excursion, with whether their limits held): one dict per design.

    Parameters
    ----------
    views : list of DesignView
        The designs, in the order of the rows.

    Returns
    -------
    list of dict
        One row per design: torques in N m, errors in rad, times in s, ``None`` where never.
    """
    rows = []
    for v in views:
        r = v.result
        rows.append({
            "design": v.label, "family": v.family.name, "ise": r.ise, "iae": r.iae,
            "peak_torque": list(r.peak_torque), "tail_max_error": list(r.tail_max_error),
            "time_into_band": list(v.settle_time), "band": BAND, "torque_limits_ok": r.torque_limits_ok,
            "verdict": v.verdict, "diverged": r.diverged,
            "mu": _rate(v.certificate), "r": _radius(v.certificate),
            "ultimate_bound": v.certificate.get("ultimate_bound") if v.certificate else None,
            "transient": v.certificate.get("transient") if v.certificate else None,
            "peak_velocity": list(r.peak_velocity), "velocity_limits_ok": r.velocity_limits_ok,
            "peak_torque_rate": list(r.peak_torque_rate), "torque_rate_ok": r.torque_rate_ok,
            "position_min": list(r.position_min), "position_max": list(r.position_max),
            "position_limits_ok": r.position_limits_ok,
            "first_excursion": None if r.first_excursion is None else list(r.first_excursion),
        })
    return rows


def _rate(record: dict | None) -> float | None:
    """A certificate record's rate mu, as ``Certificate.mu`` gives it (0 without the theorem's constants)."""
    return None if record is None else record["mu"] if record.get("theorem") else 0.0


def _radius(record: dict | None) -> float | None:
    """A certificate record's radius r, as ``Certificate.r`` gives it (inf without the theorem's constants)."""
    return None if record is None else record["r"] if record.get("theorem") else math.inf


def json_ready(value):
    """``value`` (comparison rows, nested lists and dicts) with every non-finite number replaced
    by None: JSON has no NaN or Infinity, and a diverged design's ISE is not a number to print.

    Parameters
    ----------
    value : object
        A number, or dicts, lists and tuples of them (numpy scalars included).

    Returns
    -------
    object
        The same structure of plain Python values (tuples become lists).
    """
    if isinstance(value, dict):
        return {key: json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(item) for item in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def format_table(rows: list[dict]) -> str:
    """The comparison as a plain-text table for the terminal, each column as wide as its widest
    cell (a 7-joint arm's per-joint lists fit, headers stay over their columns).

    Parameters
    ----------
    rows : list of dict
        Comparison rows, as ``comparison_rows`` gives them.

    Returns
    -------
    str
        The table, one line per design below a header line.
    """
    header = ("design", "ISE", "IAE", "peak torque, N m", "tail error, rad", "into 0.01 rad", "limits", "verdict",
              "SDP bound, rad")
    cells = [[row["design"], f"{row['ise']:.4g}", f"{row['iae']:.4g}",
              ", ".join(f"{p:.1f}" for p in row["peak_torque"]),
              ", ".join(f"{t:.4f}" for t in row["tail_max_error"]), _band_text(row["time_into_band"]),
              "held" if row["torque_limits_ok"] else "EXCEED", row["verdict"] or "-",
              ultimate_cells(row.get("ultimate_bound"))[0]] for row in rows]
    widths = [max(len(line[i]) for line in [header, *cells]) for i in range(len(header))]
    align = lambda line: " ".join(c.ljust(w) if i == 0 else c.rjust(w)  # noqa: E731
                                  for i, (c, w) in enumerate(zip(line, widths))).rstrip()
    return "\n".join(align(line) for line in [header, *cells])


def finite(value) -> bool:
    """Whether ``value`` is a finite int or float (None, NaN, inf and non-numbers are not).

    Parameters
    ----------
    value : object
        Anything, e.g. a metric read from the store.

    Returns
    -------
    bool
        True for a finite int or float.
    """
    return isinstance(value, (int, float)) and math.isfinite(value)


def fmt(value, digits: int = 4) -> str:
    """A number for a table cell: 4 significant digits, yes/no for booleans, '-' for None.

    Parameters
    ----------
    value : object
        A number, a bool or None (anything else is shown with ``str``).
    digits : int
        Significant digits of a float.

    Returns
    -------
    str
        The cell text ('nan', 'inf' or '-inf' for a non-finite float).
    """
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


COMPARISON_COLUMNS = ("design", "ISE [rad^2 s]", "IAE [rad s]", "peak torque [N m]", "tail max |error| [rad]",
                      f"time into {BAND:g} rad [s]", "limits", "certificate", "SDP bound |q~_i| [rad]")


def comparison_cells(rows: list[dict], family: bool = False) -> tuple[list[str], list[list[str]]]:
    """The comparison rows as table columns and cells, every joint in the per-joint columns.

    Parameters
    ----------
    rows : list of dict
        Comparison rows, as ``comparison_rows`` gives them.
    family : bool
        Add a "family" column after the design's name.

    Returns
    -------
    columns : list of str
        The column headers.
    cells : list of list of str
        One list of cell texts per row.
    """
    columns = list(COMPARISON_COLUMNS)
    if family:
        columns.insert(1, "family")
    cells = []
    for r in rows:
        cell = [r["design"], fmt(r["ise"]), fmt(r["iae"]), ", ".join(f"{p:.1f}" for p in r["peak_torque"]),
                ", ".join(f"{t:.4f}" for t in r["tail_max_error"]), _band_text(r["time_into_band"]),
                "held" if r["torque_limits_ok"] else "EXCEEDED", r["verdict"] or "-",
                _ultimate_cell(r.get("ultimate_bound"))]
        if family:
            cell.insert(1, r["family"])
        cells.append(cell)
    return columns, cells


LIMIT_COLUMNS = ("design", "peak |q'_i| [rad/s]", "velocity limits", "peak torque rate [N m/s]", "torque rate limit",
                 "range of q_i [rad]", "position limits")
"""The columns of the limits beyond torque (``motion_limit_cells``)."""
LIMIT_DASHES = {"velocity limits": "no velocity limits (none in the scenario nor in the robot file)",
                "torque rate limit": "no torque-rate limit in the scenario",
                "position limits": "no position limits (none in the scenario nor in the robot file)"}
"""What a "-" cell of those columns means."""


def _held(ok: bool | None, misses) -> str:
    if ok is None:
        return "-"
    if ok:
        return "held"
    worst = max(misses, key=lambda m: m.relative, default=None)
    return "EXCEEDED" + ("" if worst is None else f" (joint {worst.joint + 1}: +{worst.relative * 100:.3g} %)")


def _position_held(r: SimResult) -> str:
    if r.position_limits_ok is None:
        return "-"
    if r.position_limits_ok:
        return "held"
    if r.first_excursion is None:
        return "EXCEEDED"
    return f"EXCEEDED (joint {r.first_excursion[0] + 1} first, t = {r.first_excursion[1]:.3g} s)"


def motion_limit_cells(views: list[DesignView]) -> tuple[list[str], list[list[str]]] | None:
    """The limits beyond torque of every design's run: peak |q'_i| and peak torque rate per
    joint, each joint's position range, and whether each limit held (the first excursion out
    of the position limits); None when no design has any such limit (the scenario states none
    and the robot file has none).

    Parameters
    ----------
    views : list of DesignView
        The designs, in the order of the rows.

    Returns
    -------
    tuple of (list of str, list of list of str) or None
        The column headers (LIMIT_COLUMNS) and one row of cells per design.
    """
    results = [v.result for v in views]
    if not any(r.velocity_limits or r.torque_rate_limit or r.position_limits for r in results):
        return None
    cells = []
    for v, r in zip(views, results):
        ranges = ", ".join(f"[{lo + 0.0:.3g}, {hi + 0.0:.3g}]" for lo, hi in zip(r.position_min, r.position_max))
        cells.append([v.label, ", ".join(f"{x:.3g}" for x in r.peak_velocity),
                      _held(r.velocity_limits_ok, limit_misses(r.peak_velocity, r.velocity_limits)),
                      ", ".join(f"{x:.4g}" for x in r.peak_torque_rate),
                      _held(r.torque_rate_ok, limit_misses(r.peak_torque_rate, r.torque_rate_limit)),
                      ranges, _position_held(r)])
    return list(LIMIT_COLUMNS), cells


def motion_limit_notes(views: list[DesignView]) -> list[str]:
    """The limits the table of ``motion_limit_cells`` holds the runs to, and where they come from.

    Parameters
    ----------
    views : list of DesignView
        The designs (their runs carry the limits; the first view's sources are shown).

    Returns
    -------
    list of str
        The limits there are (one line), then how the quantities are measured.
    """
    if not views:
        return []
    r, sources = views[0].result, views[0].limit_sources
    def whose(kind: str) -> str:
        return " (the robot file's: shown, not required)" if sources.get(kind) == "robot" else " (required)"
    kinds = []
    if r.velocity_limits:
        kinds.append(f"velocity {', '.join(f'{x:.4g}' for x in r.velocity_limits)} rad/s{whose('velocity')}")
    if r.torque_rate_limit:
        kinds.append(f"torque rate {', '.join(f'{x:.4g}' for x in r.torque_rate_limit)} N m/s (required)")
    if r.position_limits:
        pairs = ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in r.position_limits)
        kinds.append(f"position {pairs} rad{whose('position')}")
    lines = ["limits: " + "; ".join(kinds) + "."]
    lines.append("measured at every step (control period) and at t = 0; torque rate: the change of the applied "
                 "torque between consecutive commands over the step; EXCEEDED: the joint furthest past its limit "
                 "and by how much, or the joint that left its position limits first and when.")
    return lines

"""The SDP ultimate bound in words: one renderer for the command line, the certificate's notes and the reports.

``ultimate_lines`` is what ``gainbench certify`` prints beside Theorem 1's radius r,
``ultimate_notes`` what a certificate's notes say of it (and the verdict it proves),
``ultimate_cells`` the two table cells of a stored certificate record (``UltimateBound.to_dict``),
``time_scope_note`` what the notes say of the times a certificate covers,
``transient_note`` and ``transient_lines`` the validated transient (``design.transient``) in a
certificate's notes and on the command line.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

from .files import CertificateSpec
from .trajectory_bounds import TimeScope
from .transient import Transient
from .ultimate import UltimateBound

HEADLINE = "SDP ultimate bound"
"""How every rendering of the bound begins."""


def _none(notes) -> str:
    return f"{HEADLINE}: none ({'; '.join(notes)})"


def _vector(values, digits: int) -> str:
    return ", ".join(f"{v:.{digits}g}" for v in values)


def ultimate_lines(u: UltimateBound | None, r: float | None = None, indent: str = "  ") -> list[str]:
    """The SDP ultimate bound beside Theorem 1's radius r, as the command line shows it.

    Parameters
    ----------
    u : UltimateBound or None
        The SDP certificate (None: not computed, nothing to show).
    r : float, optional
        Theorem 1's radius, shown beside it.
    indent : str
        The first line's indentation; the second line's is twice it.

    Returns
    -------
    list of str
        No line, one (no bound proved) or two: the bound, then its invariant set.
    """
    if u is None:
        return []
    if not u.feasible:
        return [indent + _none(u.notes)]
    beside = f" (Theorem 1: ||(q~, q~')|| <= r = {r:.4g})" if r is not None else ""
    holds = "holds" if u.contains_initial_error else "does NOT hold"
    return [f"{indent}{HEADLINE}: |q~_i| <= [{_vector(u.position_bound, 4)}] rad, ||(q~, q~')|| <= "
            f"{u.state_bound:.4g}" + beside,
            f"{indent * 2}invariant set |q~_i| <= [{_vector(u.invariant_position_bound, 4)}] rad, |q~'_i| <= "
            f"[{_vector(u.invariant_velocity_bound, 4)}] rad/s {holds} the initial error and "
            f"{'lies' if u.invariant_set_inside else 'does NOT lie'} inside the region; settled by t = "
            f"{u.settling_time:.3g} s; {len(u.stages)} stages, {u.solves} SDP solves"
            + (" (read from the bounds store)" if u.from_cache else f" in {u.solve_time:.2f} s")]


def ultimate_notes(u: UltimateBound, certified: bool, invariant: bool, carried: bool = False) -> list[str]:
    """What the SDP certificate adds to a certificate's notes: its bound, and the verdict it proves.

    Parameters
    ----------
    u : UltimateBound
        The SDP certificate.
    certified : bool
        Whether Theorem 1's conditions hold.
    invariant : bool
        Whether Theorem 1 already shows the errors stay where its bounds hold (global, or the
        region invariant).
    carried : bool
        Whether a validated transient carries the design's own initial error into the SDP's
        invariant set (``design.transient``).

    Returns
    -------
    list of str
        The bound (or why there is none), and "PROVED by the SDP certificate" when it upgrades
        the verdict.
    """
    if not u.feasible:
        return [_none(u.notes)]
    out = [f"{HEADLINE}: |q~_i| <= ({_vector(u.position_bound, 3)}) rad"
           + ("" if u.contains_initial_error else
              " from the design's own initial error, which the validated transient carries into its invariant set"
              if carried else " for initial errors in its invariant set (which does not hold the design's own)")]
    if certified and not invariant and u.invariant_set_in_region:
        out.append("PROVED by the SDP certificate: its invariant set holds the initial error and lies inside the "
                   "operating region, so the errors never leave it and the regional bounds hold throughout")
    return out


def time_scope_note(scope: TimeScope) -> str:
    """What a certificate's notes say of the times it covers.

    Parameters
    ----------
    scope : TimeScope
        The times the bounds of the reference cover (``design.trajectory_bounds.time_scope``).

    Returns
    -------
    str
        The claim for all t >= 0, or the warning that it holds on [0, T] only.
    """
    if scope.all_time:
        return ("time scope: all t >= 0 (the reference is bounded for all time; its bounds are taken over its whole "
                "range)")
    return (f"time scope: {scope.text} only: the reference (a formula of t) is bounded on the horizon alone, so "
            "nothing is claimed after it")


def _cell(value) -> str:
    """A number of a stored record for a table cell: 3 significant digits, '-' for None."""
    if value is None:
        return "-"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def ultimate_cells(record: UltimateBound | Mapping | None) -> tuple[str, str]:
    """The SDP ultimate bound as two table cells: its per-joint bound and what its invariant set holds.

    Parameters
    ----------
    record : UltimateBound, mapping or None
        The SDP certificate, or its stored record (``UltimateBound.to_dict``); None when it was
        not computed.

    Returns
    -------
    tuple of str
        ('-', '-') when not computed, ('not proved', '-') when its LMIs failed, else the bound
        and "holds q~(0)" or "not q~(0)", with ", in region" when its set lies in the region.
    """
    sdp = record.to_dict() if isinstance(record, UltimateBound) else record
    if sdp is None:
        return "-", "-"
    if not sdp.get("feasible") or sdp.get("position_bound") is None:
        return "not proved", "-"
    bound = ", ".join(_cell(b) for b in sdp["position_bound"])
    held = "holds q~(0)" if sdp.get("contains_initial_error") else "not q~(0)"
    return bound, held + (", in region" if sdp.get("invariant_set_in_region") else "")


__all__ = ["HEADLINE", "time_scope_note", "transient_lines", "transient_note", "ultimate_cells", "ultimate_lines",
           "ultimate_notes"]


def transient_note(transient: Transient, spec: CertificateSpec) -> str:
    """The validated transient in one sentence of the certificate's notes.

    Parameters
    ----------
    transient : Transient
        The transient (``design.transient.validated_transient``).
    spec : CertificateSpec
        The certificate's spec (its payload interval).

    Returns
    -------
    str
        What was proved, or why not.
    """
    u = spec.uncertainty
    interval = f"payloads [{u.payload_min:g}, {u.payload_max:g}] kg"
    if transient.proved:
        widths = ", ".join(f"{w:.3g}" for w in transient.widths or ())
        return (f"validated transient: from the initial error, the enclosure of every motion over {interval} lies "
                f"inside the SDP invariant set by t = {transient.entry_time:.4g} s (widths at entry {widths}; "
                f"{transient.steps} steps of {transient.h:g} s, {transient.work} piece-steps); the set then holds "
                "the errors for all later time, and the SDP's settling times count from that entry: PROVED from "
                "where the design starts")
    return (f"validated transient: not proved ({transient.reason}; {transient.covered:.1%} of {interval} entered "
            f"the SDP invariant set in {transient.work} piece-steps)")


def transient_lines(transient: Transient | None, indent: str = "  ") -> list[str]:
    """The validated transient as the command line shows it, under the SDP bound.

    Parameters
    ----------
    transient : Transient or None
        The transient (None: not run, nothing to show).
    indent : str
        The line's indentation.

    Returns
    -------
    list of str
        No line or one.
    """
    if transient is None:
        return []
    work = (f"{transient.steps} steps of {transient.h:g} s, {transient.work} piece-steps, {transient.order1_steps} at "
            f"order 1, {transient.pieces} payload pieces ({transient.method})"
            + (", read from the bounds store" if transient.from_cache else ""))
    if transient.proved:
        widths = _vector(transient.widths or (), 3)
        return [f"{indent}validated transient: every payload inside the SDP invariant set by t = "
                f"{transient.entry_time:.4g} s (first {transient.first_entry:.4g} s); widths at entry [{widths}]; "
                + work]
    return [f"{indent}validated transient: NOT proved ({transient.reason}); {transient.covered:.1%} of the payload "
            f"interval entered; " + work]

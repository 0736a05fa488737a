"""The report's plots, in the style of the paper's Figure 1, for any number of joints, and the one
home of the designs' colours (``role_colours``: the same design, the same colour in the report
and in ``compare``).

Built with matplotlib's object API only (``Figure``, never pyplot), so importing or drawing
them changes no global state. Every function takes ``colours`` (design label -> colour, from
``design_colours``) so a design has the same colour on every page.
"""
from __future__ import annotations

import math
import warnings
import zlib
from typing import Mapping, Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import to_hex, to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

from ..design.families import FAMILIES
from ..sim.simulator import TimeSeries
from .layout import LANDSCAPE, new_figure

LIMIT_COLOUR = "0.45"
LIMIT_STYLE = "--"
TAIL_STYLE = ":"
SDP_STYLE = "-."
ERROR_FLOOR = 1e-12  # rad: |q~| drawn no lower on the log axes (an exact zero has no logarithm)
FALLBACK = "0.35"
FIGURE1_COLUMNS = {5: 3, 6: 3}
"""Panels per row of Figure 1's error and torque blocks by number of joints (default 4): two
rows of three for 5-6 joints, so each panel keeps a third of the page's width."""


def design_colours(labels: Sequence[str]) -> dict[str, str]:
    """One colour per design label, in the order given (tab10, repeating after ten).

    Parameters
    ----------
    labels : sequence of str
        Design labels (repeats take the first one's colour).

    Returns
    -------
    dict
        Label -> hex colour.
    """
    palette = colormaps["tab10"].colors
    return {label: to_hex(palette[i % len(palette)]) for i, label in enumerate(dict.fromkeys(labels))}


ROLES = ("best", "baseline")
"""The roles a design plays in a colour pair of its family: the best design found (the pair's
first colour), and a baseline or any other design file (its second)."""


def family_slot(family: str) -> int:
    """The colour pair of a family: its place among the known families (linear_pd first), or
    for a family not known by that name a fixed pair from its name (the same in every process).

    Parameters
    ----------
    family : str
        The family's name.

    Returns
    -------
    int
        The index of the family's pair of colours (0 to 4).
    """
    names = list(FAMILIES)
    index = names.index(family) if family in names else zlib.crc32(family.encode())
    return index % (len(colormaps["tab10"].colors) // 2)


def role_colours(designs: Sequence[tuple[str, str, str]]) -> dict[str, str]:
    """One colour per design, the same for the same design in every document (the report and
    ``compare``): the family picks a pair of tab10 colours, the role ("best" or "baseline") one
    of the pair. Two designs that would share a colour (two baselines of one family) take the
    next free one, in the order given.

    Parameters
    ----------
    designs : sequence of (str, str, str)
        (label, family name, role) per design; role "best" or anything else (a baseline).

    Returns
    -------
    dict
        Label -> hex colour.
    """
    palette = colormaps["tab10"].colors
    taken: set[int] = set()
    out: dict[str, str] = {}
    for label, family, role in designs:
        if label in out:
            continue
        index = 2 * family_slot(family) + (0 if role == ROLES[0] else 1)
        for step in range(len(palette)):
            if (index + step) % len(palette) not in taken:
                index = (index + step) % len(palette)
                break
        taken.add(index)
        out[label] = to_hex(palette[index % len(palette)])
    return out


def sdp_bounds(views) -> dict[str, list[float]]:
    """Design label -> its proved SDP ultimate bound on each |q~_i| (rad), what ``figure1`` draws.

    Parameters
    ----------
    views : sequence of DesignView
        The designs (each with ``label`` and ``sdp_position_bound``).

    Returns
    -------
    dict
        Label -> per-joint bound, for the designs that have one.
    """
    return {v.label: v.sdp_position_bound for v in views if v.sdp_position_bound is not None}


def _colour(colours: Mapping[str, str], label: str) -> str:
    return colours.get(label, FALLBACK)


def _shades(colour: str, count: int) -> list[str]:
    """count shades of one colour, dark to light (the seeds of one family's search)."""
    rgb = np.array(to_rgb(colour))
    return [to_hex(rgb + (1 - rgb) * (0.55 * i / max(count - 1, 1))) for i in range(count)]


def _letter(index: int) -> str:
    letters = "abcdefghijklmnopqrstuvwxyz"
    return letters[index] if index < 26 else letters[index // 26 - 1] + letters[index % 26]


def _grid(count: int, max_cols: int = 4) -> tuple[int, int]:
    """(rows, columns) of a grid holding count panels."""
    cols = max(1, min(count, max_cols))
    return math.ceil(count / cols), cols


def _finish(fig: Figure, title: str, handles: list) -> None:
    """Suptitle, one figure legend above the panels, light grids."""
    fig.suptitle(title, fontsize=14, weight="bold")
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 5), fontsize="small",
                   frameon=False)
    for ax in fig.axes:
        ax.grid(True, alpha=0.3, which="both")


def _design_handles(labels: Sequence[str], colours: Mapping[str, str], marker: str = "") -> list:
    return [Line2D([], [], color=_colour(colours, label), marker=marker, label=label) for label in labels]


def _limit_handle() -> Line2D:
    return Line2D([], [], color=LIMIT_COLOUR, ls=LIMIT_STYLE, lw=0.9, label="torque limit")


def figure1(series: Sequence[tuple[str, TimeSeries]], torque_limits: Sequence[float] | None = None,
            colours: Mapping[str, str] | None = None, title: str = "Tracking performance",
            sdp_bounds: Mapping[str, Sequence[float]] | None = None) -> Figure:
    """(a) ||q~|| on a log scale, then one panel per joint error |q~_i|, also on a log scale so
    the tail is as readable as the start, with its tail bound (dotted, over the tail window) and
    the SDP ultimate bound where proved (dash-dot), and one panel per joint torque with its limit
    (dashed grey); one colour per labelled time series. The grid grows with the number of joints.

    Parameters
    ----------
    series : sequence of (str, TimeSeries)
        The labelled time series, one per design.
    torque_limits : sequence of float or None
        The joints' torque limits (N m), or None for none drawn.
    colours : mapping or None
        Label -> colour; None for ``design_colours`` of the labels.
    title : str
        The figure's title (the paper's wording only for the paper's study).
    sdp_bounds : mapping or None
        Label -> the SDP ultimate bound on each |q~_i| (rad) of that design, where proved.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    colours = colours or design_colours([label for label, _ in series])
    sdp_bounds = sdp_bounds or {}
    n = max((ts.error.shape[1] for _, ts in series), default=1)
    rows, cols = _grid(n, FIGURE1_COLUMNS.get(n, 4))
    mosaic = [["norm"] * cols]
    mosaic += _block("e", n, rows, cols) + _block("u", n, rows, cols)
    fig = new_figure((LANDSCAPE[0], max(LANDSCAPE[1], 2.3 * len(mosaic) + 1.0)), layout="constrained")
    axes = fig.subplot_mosaic(mosaic, empty_sentinel=".")
    for label, ts in series:
        _plot_series(axes, label, ts, _colour(colours, label), sdp_bounds.get(label))
    for joint in range(n):
        _error_limits(axes[f"e{joint}"], joint, series, sdp_bounds)
    _norm_limits(axes["norm"], series)
    _label_figure1(axes, n, torque_limits)
    tail = next((ts.result.tail_start for _, ts in series), None)
    handles = _design_handles([label for label, _ in series], colours)
    handles.append(Line2D([], [], color="k", ls=TAIL_STYLE, lw=0.9,
                          label="tail bound max |q~i|" + (f", t ≥ {tail:g} s" if tail is not None else "")))
    if any(_positive(b) for b in sdp_bounds.values()):
        handles.append(Line2D([], [], color="k", ls=SDP_STYLE, lw=0.9, label="SDP ultimate bound on |q~i|"))
    if torque_limits is not None:
        handles.append(_limit_handle())
    _finish(fig, title, handles)
    return fig


def _positive(values) -> list[float]:
    return [float(v) for v in (values or []) if v is not None and np.isfinite(v) and v > 0]


def _block(prefix: str, n: int, rows: int, cols: int) -> list[list[str]]:
    keys = [f"{prefix}{j}" for j in range(n)] + ["."] * (rows * cols - n)
    return [keys[r * cols:(r + 1) * cols] for r in range(rows)]


def _plot_series(axes: dict, label: str, ts: TimeSeries, colour: str, sdp: Sequence[float] | None) -> None:
    e = ts.error
    axes["norm"].semilogy(ts.t, np.maximum(np.linalg.norm(e, axis=1), ERROR_FLOOR), color=colour, label=label)
    for joint in range(e.shape[1]):
        ax = axes[f"e{joint}"]
        ax.semilogy(ts.t, np.maximum(np.abs(e[:, joint]), ERROR_FLOOR), color=colour, lw=1.0, label=label)
        bound = ts.result.tail_max_error[joint]
        if np.isfinite(bound) and bound > 0:
            ax.hlines([bound], ts.result.tail_start, ts.t[-1], colors=colour, ls=TAIL_STYLE, lw=1.2)
        if sdp is not None and joint < len(sdp) and _positive([sdp[joint]]):
            ax.axhline(float(sdp[joint]), color=colour, ls=SDP_STYLE, lw=0.9)
        axes[f"u{joint}"].plot(ts.t, ts.u[:, joint], color=colour, lw=1.1, label=label)


def _error_limits(ax, joint: int, series: Sequence[tuple[str, TimeSeries]],
                  sdp_bounds: Mapping[str, Sequence[float]]) -> None:
    """The log axis of one joint's |q~_i| from a decade below its smallest tail bound (so the
    tail and its bounds are readable, the zero crossings not) to above its largest error."""
    tails = _positive(ts.result.tail_max_error[joint] for _, ts in series if joint < ts.error.shape[1])
    sdp = _positive(b[joint] for b in sdp_bounds.values() if b is not None and joint < len(b))
    peaks = _positive(np.nanmax(np.abs(ts.error[:, joint])) for _, ts in series if joint < ts.error.shape[1])
    top = max(peaks + tails + sdp, default=1.0) * 2.0
    low = min(tails, default=top * 1e-4) / 10.0
    ax.set_ylim(max(low, top * 1e-8, ERROR_FLOOR), top)


def _norm_limits(ax, series: Sequence[tuple[str, TimeSeries]]) -> None:
    """The log axis of ||q~|| from a decade below its smallest value over the tail window (an
    arm that starts on its reference starts at 0, which has no logarithm)."""
    tails, peaks = [], []
    for _, ts in series:
        norm = np.linalg.norm(ts.error, axis=1)
        window = norm[ts.t >= ts.result.tail_start]
        tails += _positive([np.nanmin(window)] if window.size else [])
        peaks += _positive([np.nanmax(norm)])
    if tails and peaks:
        ax.set_ylim(max(min(tails) / 10.0, ERROR_FLOOR), max(peaks) * 2.0)


def _label_figure1(axes: dict, n: int, torque_limits: Sequence[float] | None) -> None:
    axes["norm"].set(title="(a) position error norm", xlabel="t [s]", ylabel="||q~|| [rad]")
    note = " (dotted: tail bound)" if n <= 3 else ""  # beyond, the legend's entry says it (the panels are narrow)
    for joint in range(n):
        axes[f"e{joint}"].set(title=f"({_letter(1 + joint)}) joint {joint + 1} error{note}",
                              xlabel="t [s]", ylabel=f"|q~{joint + 1}| [rad], log")
        ax = axes[f"u{joint}"]
        ax.set(title=f"({_letter(1 + n + joint)}) joint {joint + 1} torque", xlabel="t [s]",
               ylabel=f"u{joint + 1} [N m]")
        if torque_limits is not None and joint < len(torque_limits):
            for sign in (1, -1):
                ax.axhline(sign * torque_limits[joint], color=LIMIT_COLOUR, lw=0.9, ls=LIMIT_STYLE)


def convergence_figure(histories: Mapping[str, Sequence], baselines: Mapping[str, float | None],
                       family_colours: Mapping[str, str] | None = None,
                       baseline_colours: Mapping[str, str] | None = None,
                       baseline_labels: Mapping[str, str] | None = None) -> Figure:
    """Best feasible objective against evaluations, one line per seed (shades of the family's
    best-design colour), the spread across seeds, and the baseline (its design colour).

    Parameters
    ----------
    histories : mapping
        Family name -> its runs (each with ``seed``, ``counts`` and ``best_so_far``).
    baselines : mapping
        Family name -> the baseline's objective, or None if it has none feasible.
    family_colours : mapping or None
        Family name -> the colour of its best design.
    baseline_colours : mapping or None
        Family name -> the colour of its baseline.
    baseline_labels : mapping or None
        Family name -> the label of its baseline (default "baseline").

    Returns
    -------
    matplotlib.figure.Figure
        One panel per family.
    """
    family_colours, baseline_colours = family_colours or {}, baseline_colours or {}
    baseline_labels = baseline_labels or {}
    fig = new_figure(LANDSCAPE, layout="constrained")
    axes = fig.subplots(1, max(1, len(histories)), squeeze=False)[0]
    for ax, (family, runs) in zip(axes, histories.items()):
        shades = _shades(family_colours.get(family, FALLBACK), len(runs))
        curves = []
        for run, shade in zip(runs, shades):
            if len(run.counts) == 0:
                continue
            y = np.where(np.isfinite(run.best_so_far), run.best_so_far, np.nan)
            ax.step(run.counts, y, where="post", lw=1.2, color=shade, label=f"seed {run.seed}")
            curves.append((run.counts, y))
        _spread(ax, curves)
        target = baselines.get(family)
        if target is not None:
            ax.axhline(target, color=baseline_colours.get(family, FALLBACK), lw=1.2, ls=":",
                       label=baseline_labels.get(family, "baseline"))
        ax.set(title=family, xlabel="evaluations", ylabel="best feasible objective")
        shown = [y[np.isfinite(y)] for _, y in curves] + ([np.array([target])] if target is not None else [])
        if any((values > 0).any() for values in shown):
            ax.set_yscale("log")
        else:  # no feasible design and no feasible baseline: nothing to put on a log axis
            ax.text(0.5, 0.5, "no feasible design yet", transform=ax.transAxes, ha="center", va="center",
                    color="0.35")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
    _finish(fig, "Optimiser convergence", [])
    return fig


def _spread(ax, curves: list) -> None:
    """The min-max band and the median across seeds, on the union of their evaluation counts."""
    if len(curves) < 2:
        return
    grid = np.unique(np.concatenate([c for c, _ in curves]))
    stacked = np.array([np.interp(grid, c, np.nan_to_num(y, nan=np.inf), left=np.inf) for c, y in curves])
    stacked[~np.isfinite(stacked)] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # columns before any feasible point
        low, high, mid = np.nanmin(stacked, 0), np.nanmax(stacked, 0), np.nanmedian(stacked, 0)
    ax.fill_between(grid, low, high, color="0.85", step="post", label="spread (min-max)")
    ax.step(grid, mid, where="post", color="k", lw=0.8, ls="--", label="median")


def robustness_figure(views, torque_limits: Sequence[float] | None, colours: Mapping[str, str] | None = None) -> Figure:
    """ISE, tail error and the peak torque of every joint across the payload interval, one line
    per design, the torque limits dashed grey.

    Parameters
    ----------
    views : sequence of DesignView
        The designs, each with a ``label`` and its payload ``sweep`` (payloads in kg).
    torque_limits : sequence of float or None
        The joints' torque limits (N m), or None for none drawn.
    colours : mapping or None
        Label -> colour; None for ``design_colours`` of the labels.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    colours = colours or design_colours([v.label for v in views])
    n = max((v.sweep["peak"].shape[1] for v in views), default=1)
    rows, cols = _grid(n + 2, 3 if n + 2 > 4 else 2)
    fig = new_figure(LANDSCAPE, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).flat
    a_ise, a_tail, *a_peak = axes
    for v in views:
        c, p = _colour(colours, v.label), v.sweep["payloads"]
        a_ise.plot(p, v.sweep["ise"], marker="o", ms=3, color=c, label=v.label)
        a_tail.plot(p, v.sweep["tail"], marker="o", ms=3, color=c, label=v.label)
        for joint in range(v.sweep["peak"].shape[1]):
            a_peak[joint].plot(p, v.sweep["peak"][:, joint], marker="o", ms=3, color=c, label=v.label)
    a_ise.set(title="ISE", xlabel="payload [kg]", ylabel="ISE [rad^2 s]")
    a_tail.set(title="tail max |error| (ultimate-bound estimate)", xlabel="payload [kg]", ylabel="[rad]")
    for joint in range(n):
        a_peak[joint].set(title=f"peak |u{joint + 1}| (joint {joint + 1})", xlabel="payload [kg]", ylabel="[N m]")
        if torque_limits is not None and joint < len(torque_limits):
            a_peak[joint].axhline(torque_limits[joint], color=LIMIT_COLOUR, lw=0.9, ls=LIMIT_STYLE)
    for ax in a_peak[n:]:
        ax.remove()
    handles = _design_handles([v.label for v in views], colours, marker="o")
    if torque_limits is not None:
        handles.append(_limit_handle())
    _finish(fig, "Robustness across the payload interval", handles)
    return fig


def rate_sweep_figure(series: Mapping[str, list[tuple[float, float, float]]],
                      reference: Mapping[str, tuple[float, float]], colours: Mapping[str, str] | None = None) -> Figure:
    """ISE and tail error against the control rate, one line per design; dashed: the design on
    the study's own scenario. The rate axis is ticked at the swept rates.

    Parameters
    ----------
    series : mapping
        Design label -> (control rate (Hz), ISE (rad^2 s), tail error (rad)) points.
    reference : mapping
        Design label -> (ISE, tail error) on the study's own scenario.
    colours : mapping or None
        Label -> colour; None for ``design_colours`` of the labels.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    colours = colours or design_colours(list(series))
    fig = new_figure(LANDSCAPE, layout="constrained")
    a_ise, a_tail = fig.subplots(1, 2)
    rates = sorted({p[0] for points in series.values() for p in points})
    for label, points in series.items():
        c, points = _colour(colours, label), sorted(points)
        a_ise.plot([p[0] for p in points], [p[1] for p in points], marker="o", color=c, label=label)
        a_tail.plot([p[0] for p in points], [p[2] for p in points], marker="o", color=c, label=label)
        if label in reference:
            a_ise.axhline(reference[label][0], color=c, ls="--", lw=0.8)
            a_tail.axhline(reference[label][1], color=c, ls="--", lw=0.8)
    a_ise.set(title="ISE against the control rate", xlabel="control rate [Hz]", ylabel="ISE [rad^2 s]")
    a_tail.set(title="tail max |error| against the control rate", xlabel="control rate [Hz]", ylabel="[rad]")
    for ax in (a_ise, a_tail):
        _rate_axis(ax, rates)
    handles = _design_handles(list(series), colours, marker="o")
    if reference:
        handles.append(Line2D([], [], color="k", ls="--", lw=0.8, label="on the study's own scenario"))
    _finish(fig, "Sampled-data control: accuracy as sampling slows", handles)
    return fig


def _rate_axis(ax, rates: Sequence[float]) -> None:
    """A log axis ticked and labelled at the rates themselves (125, 250, ... Hz)."""
    ax.set_xscale("log")
    if rates:
        ax.xaxis.set_major_locator(FixedLocator(list(rates)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xlim(min(rates) / 1.25, max(rates) * 1.25)


def pareto_figure(fronts: Mapping[str, list[tuple[float, object]]], limits: Sequence[float],
                  family_colours: Mapping[str, str] | None = None) -> Figure:
    """The trade-off between tracking error and the torque the actuators may use: the best
    objective found with the limits scaled by each factor, one front per family (in the colour
    of the family's best design).

    Parameters
    ----------
    fronts : mapping
        Family name -> (limit factor, best record or None) points.
    limits : sequence of float
        The study's torque limits (N m); the first scales the x axis.
    family_colours : mapping or None
        Family name -> colour; None for ``design_colours`` of the names.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    family_colours = family_colours or design_colours(list(fronts))
    fig = new_figure(LANDSCAPE, layout="constrained")
    a_obj, a_tail = fig.subplots(1, 2)
    shown = []
    for family, points in fronts.items():
        pts = [(s, r) for s, r in points if r is not None]
        if not pts:
            continue
        c, x = _colour(family_colours, family), [s * limits[0] for s, _ in pts]
        a_obj.plot(x, [r.objective for _, r in pts], marker="o", color=c)
        a_tail.plot(x, [r.metrics.get("tail", np.nan) for _, r in pts], marker="o", color=c)
        shown.append(family)
    a_obj.set(title="best objective against the torque limit", xlabel="limit of joint 1 [N m] (all joints scaled alike)",
              ylabel="best objective (ISE [rad^2 s])")
    a_tail.set(title="tail error of those designs", xlabel="limit of joint 1 [N m]", ylabel="tail max |error| [rad]")
    _finish(fig, "Pareto front: tracking error against torque (epsilon-constraint sweep)",
            _design_handles(shown, family_colours, marker="o"))
    return fig

__all__ = ["ROLES", "family_slot", "role_colours", "sdp_bounds", "design_colours", "figure1", "convergence_figure", "robustness_figure", "rate_sweep_figure",
           "pareto_figure"]

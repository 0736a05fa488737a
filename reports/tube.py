"""The validated transient drawn: its guaranteed enclosure tube over simulated runs.

One panel per error coordinate (q~_i, then q~'_i). Shaded: the tube a certificate stores
(``design.transient.Transient.tube_dict``), in each time window the hull of the enclosures of
the payload pieces still outside the SDP invariant set (it narrows as pieces enter). Drawn over
it: simulated runs at the payloads given (the interval's ends), solid until the piece holding
their payload entered the set (a dot), faint afterwards, when the set holds them. A solid run
leaving the tube would be a bug in the proof: the tests check that no simulated state does.
"""
from __future__ import annotations

import textwrap
from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..design.transient import entry_time_at
from ..sim.simulator import TimeSeries
from .analysis import DesignView
from .layout import LANDSCAPE, Page, new_figure, plot_page

__all__ = ["TUBE_COLOUR", "TransientRun", "transient_pages", "tube_figure"]

TUBE_COLOUR = "#9ecae1"

TransientRun = tuple[str, float, TimeSeries]
"""A simulated run drawn over the tube: its label, its payload (kg) and its time series."""


def _steps(tube: Mapping) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The windows as a step function: each window's hull from its start to the next's."""
    start, end = np.asarray(tube["start"], float), np.asarray(tube["end"], float)
    lo, hi = np.asarray(tube["lo"], float), np.asarray(tube["hi"], float)
    last = end[-1] if end[-1] > start[-1] else start[-1] + (start[-1] - start[-2] if len(start) > 1 else 1e-3)
    x = np.r_[start, last]
    return x, np.vstack([lo, lo[-1:]]), np.vstack([hi, hi[-1:]])


def tube_figure(tube: Mapping, entry_time: float | None, runs: Sequence[TransientRun],
                title: str = "Validated transient", subtitle: str = "") -> Figure:
    """The enclosure tube of the transient, with simulated runs over it.

    Parameters
    ----------
    tube : mapping
        A certificate's stored tube (``Transient.tube_dict``): start, end, lo, hi, entries.
    entry_time : float or None
        When every payload piece had entered the invariant set (s); None when not all did.
    runs : sequence of TransientRun
        Simulated runs (label, payload, series), e.g. at the payload interval's ends.
    title : str
        The figure's title.
    subtitle : str
        A line under it (wrapped), e.g. what the transient proved.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    lo0 = np.asarray(tube["lo"], float)
    n = (lo0.shape[1] if lo0.ndim == 2 and lo0.size else 2 * runs[0][2].error.shape[1]) // 2
    fig = new_figure((LANDSCAPE[0], max(LANDSCAPE[1], 2.4 * 2 + 1.2)), layout="constrained")
    axes = fig.subplots(2, n, squeeze=False)
    x, lo, hi = _steps(tube) if lo0.size else (np.zeros(0), None, None)
    end = float(x[-1]) if x.size else (entry_time or 1.0)
    colours = [f"C{k}" for k in range(len(runs))]
    for row, (name, unit) in enumerate((("q~", "rad"), ("q~'", "rad/s"))):
        for joint in range(n):
            ax = axes[row][joint]
            column = row * n + joint
            if x.size:
                ax.fill_between(x, lo[:, column], hi[:, column], color=TUBE_COLOUR, alpha=0.8, lw=0, step="post")
            for (label, payload, ts), colour in zip(runs, colours):
                values = ts.error if row == 0 else ts.velocity_error
                entered = entry_time_at(tube, payload)
                cut = entered if entered is not None else end
                before, after = ts.t <= cut, (ts.t >= cut) & (ts.t <= 1.08 * end)
                ax.plot(ts.t[before], values[before, joint], color=colour, lw=1.0)
                ax.plot(ts.t[after], values[after, joint], color=colour, lw=0.8, alpha=0.35)
                if entered is not None:
                    ax.plot([entered], [np.interp(entered, ts.t, values[:, joint])], "o", color=colour, ms=3)
            if entry_time is not None:
                ax.axvline(entry_time, color="k", ls="--", lw=0.8)
            ax.set_xlim(0.0, 1.08 * end)
            ax.set_title(f"{name}{joint + 1}, {unit}", fontsize="medium")
            ax.set_xlabel("t, s")
            ax.grid(True, alpha=0.3)
    handles: list = [Patch(color=TUBE_COLOUR, label="guaranteed enclosure of the pieces not yet inside the set")]
    handles += [Line2D([], [], color=colour, lw=1.0, marker="o", ms=3, label=f"{label} (dot: its piece enters)")
                for (label, _, _), colour in zip(runs, colours)]
    if entry_time is not None:
        handles.append(Line2D([], [], color="k", ls="--", lw=0.8,
                              label=f"every payload inside the SDP invariant set, t = {entry_time:.3g} s"))
    heading = title + ("\n" + "\n".join(textwrap.wrap(subtitle, 120)) if subtitle else "")
    fig.suptitle(heading, fontsize=12, weight="bold")
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 2), fontsize="small",
               frameon=False)
    return fig


def transient_pages(views: Sequence[DesignView]) -> list[Page]:
    """A page per design whose certificate stored a validated transient's tube: the tube over
    the design's runs at the payload interval's ends.

    Parameters
    ----------
    views : sequence of DesignView
        The designs shown (``DesignView.tube``, ``DesignView.transient_runs``).

    Returns
    -------
    list of Page
        One page per design with a tube, in the views' order (none without).
    """
    pages: list[Page] = []
    for view in views:
        tube = view.tube
        if tube is None:
            continue
        transient = view.certificate["transient"]
        state = (f"every payload inside the SDP invariant set by t = {transient['entry_time']:.3g} s"
                 if transient.get("proved") else f"not proved: {transient.get('reason')}")
        pages += plot_page("transient", tube_figure(
            tube, transient.get("entry_time") if transient.get("proved") else None, view.transient_runs,
            title=f"Validated transient of {view.label}", subtitle=state))
    return pages

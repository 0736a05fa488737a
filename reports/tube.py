"""The validated transient drawn: its guaranteed enclosure tube over simulated runs.

One panel per error coordinate (q~_i, then q~'_i): the tube (the hull, at every step time, of
the enclosures of the payload pieces still outside the SDP invariant set; it narrows as pieces
enter) shaded, the simulated runs at the payloads given drawn over it, and the time every piece
had entered marked. A run leaving the tube would be a bug in the proof: the tests check that no
simulated state does.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..sim.simulator import TimeSeries
from .layout import LANDSCAPE, new_figure

__all__ = ["TUBE_COLOUR", "tube_figure"]

TUBE_COLOUR = "#9ecae1"


def tube_figure(times: np.ndarray, lo: np.ndarray, hi: np.ndarray, entry_time: float | None,
                runs: Sequence[tuple[str, TimeSeries]], title: str = "Validated transient") -> Figure:
    """The enclosure tube of the transient, with simulated runs over it.

    Parameters
    ----------
    times : numpy.ndarray
        The step times of the tube (s), (k,).
    lo, hi : numpy.ndarray
        The tube's lower and upper bounds of (q~, q~') at those times, (k, 2n), rad and rad/s.
    entry_time : float or None
        When every payload piece had entered the invariant set (s); None when not all did.
    runs : sequence of (str, TimeSeries)
        Simulated runs (e.g. at the payload interval's ends), labelled.
    title : str
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    n = lo.shape[1] // 2
    fig = new_figure((LANDSCAPE[0], max(LANDSCAPE[1], 2.4 * 2 + 1.2)), layout="constrained")
    axes = fig.subplots(2, n, squeeze=False)
    end = float(times[-1]) if times.size else (entry_time or 1.0)
    colours = [f"C{k}" for k in range(len(runs))]
    for row, (name, unit) in enumerate((("q~", "rad"), ("q~'", "rad/s"))):
        for joint in range(n):
            ax = axes[row][joint]
            column = row * n + joint
            if times.size:
                ax.fill_between(times, lo[:, column], hi[:, column], color=TUBE_COLOUR, alpha=0.8, lw=0,
                                step="mid")
            for (label, ts), colour in zip(runs, colours):
                keep = ts.t <= 1.08 * end
                values = ts.error if row == 0 else ts.velocity_error
                ax.plot(ts.t[keep], values[keep, joint], color=colour, lw=0.9)
            if entry_time is not None:
                ax.axvline(entry_time, color="k", ls="--", lw=0.8)
            ax.set_xlim(0.0, 1.08 * end)
            ax.set_title(f"{name}{joint + 1}, {unit}", fontsize="medium")
            ax.set_xlabel("t, s")
            ax.grid(True, alpha=0.3)
    handles: list = [Patch(color=TUBE_COLOUR, label="guaranteed enclosure (pieces not yet inside the set)")]
    handles += [Line2D([], [], color=colour, lw=0.9, label=label) for (label, _), colour in zip(runs, colours)]
    if entry_time is not None:
        handles.append(Line2D([], [], color="k", ls="--", lw=0.8,
                              label=f"every payload inside the SDP invariant set, t = {entry_time:.3g} s"))
    fig.suptitle(title, fontsize=14, weight="bold")
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 3), fontsize="small",
               frameon=False)
    return fig

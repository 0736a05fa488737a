"""Figures in the style of the paper's Figure 1: error norm, joint errors, torques."""
from __future__ import annotations

from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.simulator import TimeSeries  # noqa: E402


def figure1(series: Sequence[tuple[str, TimeSeries]], torque_limits: Sequence[float] | None = None):
    """(a) ||q~|| on a log scale, (b) joint 1 error with its tail bound, (c) joint 2 error,
    (d) joint torques with the limit lines; one line per labelled time series."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    (ax_norm, ax_e1), (ax_e2, ax_u) = axes
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for index, (label, ts) in enumerate(series):
        c = colours[index % len(colours)]
        e = ts.error
        ax_norm.semilogy(ts.t, np.maximum(np.linalg.norm(e, axis=1), 1e-12), color=c, label=label)
        for ax, joint in ((ax_e1, 0), (ax_e2, 1)):
            if joint < e.shape[1]:
                ax.plot(ts.t, e[:, joint], color=c, label=label)
                bound = ts.result.tail_max_error[joint]
                if np.isfinite(bound):
                    ax.axhline(bound, color=c, ls=":", lw=0.8)
                    ax.axhline(-bound, color=c, ls=":", lw=0.8)
        for joint in range(ts.u.shape[1]):
            ax_u.plot(ts.t, ts.u[:, joint], color=c, ls=("-", "--", "-.", ":")[joint % 4],
                      label=f"{label}, u{joint + 1}")
    if torque_limits is not None:
        for joint, lim in enumerate(torque_limits):
            ax_u.axhline(lim, color="grey", lw=0.8, ls=("-", "--", "-.", ":")[joint % 4])
            ax_u.axhline(-lim, color="grey", lw=0.8, ls=("-", "--", "-.", ":")[joint % 4])
    ax_norm.set(title="(a) position error norm", xlabel="t [s]", ylabel="||q~|| [rad]")
    ax_e1.set(title="(b) joint 1 error (dotted: tail bound)", xlabel="t [s]", ylabel="q~1 [rad]")
    ax_e2.set(title="(c) joint 2 error (dotted: tail bound)", xlabel="t [s]", ylabel="q~2 [rad]")
    ax_u.set(title="(d) joint torques (grey: limits)", xlabel="t [s]", ylabel="u [N m]")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    return fig

"""The sampled-data closed loop: a digital controller with zero-order hold, optional one-sample
computation delay, measurement noise and finite-difference velocity, around the same plant.

One iteration of the compiled loop is one control period: the controller samples the (noisy)
state, computes u_k, the actuator holds the torque of this period (u_k, or u_(k-1) with the
delay) while the plant takes ``substeps`` RK4 steps. The noise of every period is an input of
the compiled function (2n rows, one column per period), generated from a seed in numpy, so a
run is reproducible and a batch can give every run its own noise.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .closed_loop import SERIES_FIELDS, ClosedLoop, Layout


@dataclass(frozen=True)
class SampledLoop:
    """A ClosedLoop whose scenario has a [sampling] table."""

    loop: ClosedLoop

    @property
    def n(self) -> int:
        return self.loop.n

    @cached_property
    def layout(self) -> Layout:
        return Layout(self.n, self.loop.law.n_params, extra=2 * self.n)

    @property
    def noisy(self) -> bool:
        noise = self.loop.scenario.noise
        return noise is not None and noise.active

    def _period(self, z, w):
        sc, lay, n = self.loop.scenario, self.layout, self.n
        Ts = 1.0 / sc.sampling.rate
        m = sc.substeps
        h = Ts / m
        y, k, p = z[lay.integrated()], z[lay.k()], z[lay.p()]
        extras = z[lay.extras()]
        u_prev, q_prev = extras[0:n], extras[n:2 * n]
        t = k * Ts
        q, v = y[0:n], y[n:2 * n]
        q_meas = q + w[0:n]
        if sc.sampling.velocity == "finite_difference":
            v_meas = (q_meas - q_prev) / Ts
        else:
            v_meas = v + w[n:2 * n]
        u_k, _ = self.loop.controller(t, q_meas, v_meas, p)
        u_cmd = u_prev if sc.sampling.delay else u_k
        umax = p[lay.torque_limits()]
        u_applied = ca.fmin(ca.fmax(u_cmd, -umax), umax) if sc.saturate else u_cmd
        running = z[lay.max_error()] <= sc.divergence_limit
        step = ca.if_else(running, h, 0.0)
        f = self.loop.plant
        for j in range(m):
            tj = t + j * h
            k1 = f(y, tj, u_applied, p)[0]
            k2 = f(y + step / 2 * k1, tj + h / 2, u_applied, p)[0]
            k3 = f(y + step / 2 * k2, tj + h / 2, u_applied, p)[0]
            k4 = f(y + step * k3, tj + h, u_applied, p)[0]
            y = y + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        abs_e = ca.fabs(self.loop.trajectory.function(t + Ts)[0] - y[0:n])
        tail = z[lay.tail()]
        in_tail = ca.logic_and(running, t + Ts >= p[lay.tail_start()] - 0.5 * Ts)
        z_next = ca.vertcat(
            y, k + 1, ca.fmax(z[lay.peak()], ca.fabs(u_cmd)),
            ca.if_else(in_tail, ca.fmax(tail, abs_e), tail),
            ca.fmax(z[lay.max_error()], ca.mmax(abs_e)), u_k, q_meas, p,
        )
        return z_next, u_cmd, u_applied, t

    def _step_function(self, with_series: bool) -> ca.Function:
        lay, n = self.layout, self.n
        z = ca.SX.sym("z", lay.z_size)
        w = ca.SX.sym("w", 2 * n)
        z_next, u_cmd, u_applied, t = self._period(z, w)
        inputs = [z, w] if self.noisy else [z]
        if not self.noisy:
            z_next, u_cmd, u_applied, t = (ca.substitute(x, w, ca.DM.zeros(2 * n)) for x in (z_next, u_cmd, u_applied, t))
        if not with_series:
            return ca.Function("period", inputs, [ca.cse(z_next)])
        y = z[lay.integrated()]
        q_d, v_d = self.loop.trajectory.function(t)[0:2]
        out = ca.vertcat(t, y[0:n], y[n:2 * n], q_d, v_d, u_cmd, u_applied)
        return ca.Function("period_series", inputs, [ca.cse(z_next), out])

    def _initial(self, x0, p):
        lay, n = self.layout, self.n
        zeros = ca.MX.zeros(5 * n + 2)  # integrals, k, peaks, tail maxima, max error
        return ca.vertcat(x0, zeros, ca.MX.zeros(n), x0[0:n], p)  # u held = 0, last sampled q = q0

    def _inputs(self):
        n, lay = self.n, self.layout
        x0 = ca.MX.sym("x0", 2 * n)
        p = ca.MX.sym("p", lay.p_size)
        W = ca.MX.sym("W", 2 * n, self.loop.scenario.periods)
        return x0, p, W

    def metrics_function(self) -> ca.Function:
        """(x0, p[, W]) -> the same metrics vector as the continuous loop (MetricsLayout)."""
        lay, n, sc = self.layout, self.n, self.loop.scenario
        x0, p, W = self._inputs()
        step = self._step_function(False)
        z0 = self._initial(x0, p)
        z_final = step.fold(sc.periods)(z0, W) if self.noisy else step.fold(sc.periods)(z0)
        u0, _ = self.loop.controller(0.0, x0[0:n], x0[n:2 * n], p)
        e0 = self.loop.trajectory.function(0.0)[0] - x0[0:n]
        k_final = z_final[lay.k()]
        e_final = self.loop.trajectory.function(k_final / sc.sampling.rate)[0] - z_final[0:n]
        metrics = ca.vertcat(
            z_final[lay.integrated()], z_final[lay.peak()], z_final[lay.tail()],
            ca.fmax(z_final[lay.max_error()], ca.mmax(ca.fabs(e0))), u0, ca.fabs(e_final), k_final * sc.substeps,
        )
        inputs = [x0, p, W] if self.noisy else [x0, p]
        return ca.Function("gainbench_sampled_metrics", inputs, [metrics])

    def series_function(self) -> ca.Function:
        n, sc = self.n, self.loop.scenario
        x0, p, W = self._inputs()
        step = self._step_function(True)
        z0 = self._initial(x0, p)
        Z, Y = step.mapaccum(sc.periods)(z0, W) if self.noisy else step.mapaccum(sc.periods)(z0)
        inputs = [x0, p, W] if self.noisy else [x0, p]
        return ca.Function("gainbench_sampled_series", inputs, [Z[0:2 * n, :], Y])


__all__ = ["SampledLoop", "SERIES_FIELDS", "np"]

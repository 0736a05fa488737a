"""The sampled-data closed loop: a digital controller with zero-order hold, optional one-sample
computation delay, measurement noise and finite-difference velocity, around the same plant.

One iteration of the compiled loop is one control period: the controller samples the (noisy)
state, computes u_k, the actuator holds the torque of this period (u_k, or u_(k-1) with the
delay) while the plant takes ``substeps`` RK4 steps (inlined up to INLINE_SUBSTEPS, folded
beyond, so the code does not grow with the period). The noise of every period is an input of
the compiled function (2n rows, one column per period), generated from a seed in numpy, so a
run is reproducible and a batch can give every run its own noise. Long runs are cut into
chunks of periods as the continuous loop's (closed_loop.py); ``NoiseStream`` gives each chunk
its columns of the same noise matrix without holding the matrix.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .closed_loop import (SERIES_CHUNK, SERIES_FIELDS, Blocks, ClosedLoop, Layout, advance_state, initial_state,
                          is_running, metrics_vector, repeat, rk4_step)
from .scenario import Scenario

INLINE_SUBSTEPS = 16  # plant steps per control period written out in the code; more are a fold
SKIP_PIECE = 1 << 16  # normals drawn at a time while a NoiseStream seeks a row's start


class NoiseStream:
    """The columns of ``Scenario.noise_matrix(n, seed)`` from the first on, ``take(width)`` at a
    time: the same numbers, in memory that does not grow with the horizon.

    The matrix is filled row by row from one generator, so the generator is first run through
    the rows (in pieces, discarding the numbers) to copy its state at the start of each row;
    each row then continues from its copy. That draws the numbers twice, about 10 ns each.
    """

    def __init__(self, scenario: Scenario, n: int, seed: int | None = None):
        noise = scenario.noise
        self.std = np.concatenate([noise.position_std, noise.velocity_std])[:, None]
        rng = np.random.default_rng(noise.seed if seed is None else seed)
        self._rows = []
        for row in range(2 * n):
            self._rows.append(copy.deepcopy(rng))
            if row < 2 * n - 1:
                for start in range(0, scenario.periods, SKIP_PIECE):
                    rng.standard_normal(min(SKIP_PIECE, scenario.periods - start))

    def take(self, width: int) -> np.ndarray:
        """The next ``width`` columns (2n x width, column-major)."""
        return np.asfortranarray(np.vstack([g.standard_normal(width) for g in self._rows]) * self.std)


@dataclass(frozen=True)
class SampledLoop:
    """A ClosedLoop whose scenario has a [sampling] table (it computes the loop's ``metrics``)."""

    loop: ClosedLoop

    @property
    def n(self) -> int:
        return self.loop.n

    @cached_property
    def layout(self) -> Layout:
        return Layout(self.n, self.loop.law.n_params, self.loop.metrics, extra=2 * self.n)

    @property
    def metrics_layout(self) -> Blocks:
        return self.layout.output

    @property
    def noisy(self) -> bool:
        noise = self.loop.scenario.noise
        return noise is not None and noise.active

    @property
    def chunk_periods(self) -> int:
        """Control periods in one chunk (about the loop's ``chunk_steps`` plant steps)."""
        return max(1, self.loop.chunk_steps // self.loop.scenario.substeps)

    @property
    def chunks(self) -> int:
        """Full chunks before the tail; 0 when the horizon fits in one chunk (metrics_function)."""
        periods, size = self.loop.scenario.periods, self.chunk_periods
        return 0 if periods <= size else periods // size

    @property
    def tail_periods(self) -> int:
        return self.loop.scenario.periods - self.chunks * self.chunk_periods

    def chunk_inputs(self, c: int, reference_at=None) -> list[np.ndarray]:
        """None: the sampled loop computes its reference in the loop (the noise is per run)."""
        return []

    def _measure(self, z, w, Ts: float):
        """What the controller sees at the sample: (q_meas, v_meas), noisy or finite-difference."""
        lay, n, sampling = self.layout, self.n, self.loop.scenario.sampling
        q, v = z[0:n], z[n:2 * n]
        q_prev = z[lay.state["extras"]][n:2 * n]
        q_meas = q + w[0:n]
        if sampling.velocity == "finite_difference":
            return q_meas, (q_meas - q_prev) / Ts
        return q_meas, v + w[n:2 * n]

    def _plant(self, y, t, u_applied, p):
        """The plant at time t, tracking the trajectory there."""
        return self.loop.plant(y, t, self.loop.trajectory.function(t)[0], u_applied, p)

    def constant_inputs(self) -> list[np.ndarray]:
        """None: the sampled loop computes its reference in the loop."""
        return []

    @property
    def _inline(self) -> bool:
        return self.loop.scenario.substeps <= INLINE_SUBSTEPS

    def _substep(self, y, t, j, u_applied, p, live):
        """y after substep j (a constant, or a number in the fold) of the period that starts at t."""
        sc = self.loop.scenario
        h = 1.0 / sc.sampling.rate / sc.substeps
        times = (t + (j * h + h / 2), t + (j + 1) * h)
        return rk4_step(self._plant, y, t + j * h, h, u_applied, p, live=live, times=times)[0]

    def _sample(self, z, w):
        """At the period's sample: (t, u_k, u_cmd, u_applied, q_meas, live)."""
        sc, lay, n = self.loop.scenario, self.layout, self.n
        Ts = 1.0 / sc.sampling.rate
        t = z[lay.state["k"]] * Ts
        q_meas, v_meas = self._measure(z, w, Ts)
        u_k, _ = self.loop.controller(t, q_meas, v_meas, z[lay.p()])
        u_cmd = z[lay.state["extras"]][0:n] if sc.sampling.delay else u_k
        return t, u_k, u_cmd, self._applied(z, u_cmd), q_meas, is_running(lay, z, sc.divergence_limit)

    def _applied(self, z, u_cmd):
        """The torque the actuator holds: u_cmd, clipped to the torque limits when the scenario saturates."""
        umax = self.layout.param(z, "torque_limits")
        return ca.fmin(ca.fmax(u_cmd, -umax), umax) if self.loop.scenario.saturate else u_cmd

    def _end(self, z, y, u_k, u_cmd, q_meas):
        """z at the end of the period, the plant having reached y: the limits beyond torque are
        measured at the period's end (the samples), the torque rate between consecutive
        periods' held torques over the period (``advance_state``)."""
        sc, lay, n = self.loop.scenario, self.layout, self.n
        Ts = 1.0 / sc.sampling.rate
        t = z[lay.state["k"]] * Ts
        abs_e = ca.fabs(self.loop.trajectory.function(t + Ts)[0] - y[0:n])
        live = is_running(lay, z, sc.divergence_limit)
        return advance_state(lay, z, y, u_cmd, abs_e, t + Ts, Ts, live, extras=ca.vertcat(u_k, q_meas),
                             u_applied=self._applied(z, u_cmd), first_command=int(sc.sampling.delay))

    def _series_out(self, z, t, u_cmd, u_applied):
        n = self.n
        q_d, v_d = self.loop.trajectory.function(t)[0:2]
        return ca.vertcat(t, z[0:n], z[n:2 * n], q_d, v_d, u_cmd, u_applied)

    def _period(self, z, w):
        """One control period: sample, compute u_k, hold u (u_k or u_(k-1)) over ``substeps``
        RK4 steps, all inlined: (z_next, u_cmd, u_applied, t)."""
        t, u_k, u_cmd, u_applied, q_meas, live = self._sample(z, w)
        y, p = z[self.layout.y()], z[self.layout.p()]
        for j in range(self.loop.scenario.substeps):  # times t + constant: a substep starts where the last one ended
            y = self._substep(y, t, j, u_applied, p, live)
        return self._end(z, y, u_k, u_cmd, q_meas), u_cmd, u_applied, t

    def _without_noise(self, outputs: list, w) -> list:
        """``outputs`` with the noise w set to zero, unless the loop is noisy."""
        return outputs if self.noisy else [ca.substitute(x, w, ca.DM.zeros(w.numel())) for x in outputs]

    def _substep_function(self) -> ca.Function:
        """v -> v, substep j of a period, v = [y; j; k; live; u; p] (k the period counter): the
        inlined arithmetic, with j a number rather than a constant."""
        lay, n, ny = self.layout, self.n, self.layout.y_size
        v = ca.SX.sym("v", ny + 3 + n + lay.p_size)
        y, j, k, live = v[0:ny], v[ny], v[ny + 1], v[ny + 2]
        u, p = v[ny + 3:ny + 3 + n], v[ny + 3 + n:]
        t = k * (1.0 / self.loop.scenario.sampling.rate)
        return ca.Function("substep", [v], [ca.vertcat(self._substep(y, t, j, u, p, live), j + 1, v[ny + 1:])])

    def _folded_step(self, with_series: bool) -> ca.Function:
        """The period with substeps 1, 2, ... as a fold: the sample and substep 0 in one SX
        function, the end of the period in another, so every expression is built as in the
        inlined period (CasADi rewrites products of constants, e.g. (k Ts) w into k (Ts w),
        so the same formula written otherwise would round otherwise)."""
        lay, n = self.layout, self.n
        z, w = ca.SX.sym("z", lay.z_size), ca.SX.sym("w", 2 * n)
        t, u_k, u_cmd, u_applied, q_meas, live = self._sample(z, w)
        p, k = z[lay.p()], z[lay.state["k"]]
        v = ca.vertcat(self._substep(z[lay.y()], t, 0, u_applied, p, live), 1, k, live, u_applied, p)
        v, u_k, u_cmd, q_meas, u_applied, t = self._without_noise([v, u_k, u_cmd, q_meas, u_applied, t], w)
        sampled = [v, u_k, u_cmd, q_meas, self._series_out(z, t, u_cmd, u_applied)]
        start = ca.Function("period_start", [z, w] if self.noisy else [z], [ca.cse(e) for e in sampled])
        zy, uk, uc, qm = (ca.SX.sym(name, size)
                          for name, size in (("y", lay.y_size), ("u_k", n), ("u_cmd", n), ("q_meas", n)))
        end = ca.Function("period_end", [z, zy, uk, uc, qm], [ca.cse(self._end(z, zy, uk, uc, qm))])
        Z, W = ca.MX.sym("z", lay.z_size), ca.MX.sym("w", 2 * n)
        v1, uk1, uc1, qm1, out = start.call([Z, W] if self.noisy else [Z])
        y_end = repeat(self._substep_function(), self.loop.scenario.substeps - 1)(v1)[0:lay.y_size]
        outputs = [end(Z, y_end, uk1, uc1, qm1)] + ([out] if with_series else [])
        return ca.Function("period_series" if with_series else "period", [Z, W] if self.noisy else [Z], outputs)

    def _step_function(self, with_series: bool) -> ca.Function:
        """(z[, w]) -> z (and what the period saw)."""
        if not self._inline:
            return self._folded_step(with_series)
        z, w = ca.SX.sym("z", self.layout.z_size), ca.SX.sym("w", 2 * self.n)
        z_next, u_cmd, u_applied, t = self._without_noise(list(self._period(z, w)), w)
        inputs = [z, w] if self.noisy else [z]
        if not with_series:
            return ca.Function("period", inputs, [ca.cse(z_next)])
        return ca.Function("period_series", inputs, [ca.cse(z_next), self._series_out(z, t, u_cmd, u_applied)])

    def _initial(self, x0, p):
        """u held = 0, last sampled q = q0."""
        return initial_state(self.layout, x0, p, extras=ca.vertcat(ca.MX.zeros(self.n), x0[0:self.n]))

    def _noise_input(self, periods: int) -> list[ca.MX]:
        return [ca.MX.sym("W", 2 * self.n, periods)] if self.noisy else []

    def _run_periods(self, z, W: list, periods: int):
        """z after ``periods`` control periods, W their noise (empty without noise)."""
        return repeat(self._step_function(False), periods)(z, *W) if periods else z

    def _metrics(self, x0, p, z_final):
        """The metrics vector, laid out as the continuous loop's (``metrics_layout``)."""
        lay, n, sc = self.layout, self.n, self.loop.scenario
        u0, _ = self.loop.controller(0.0, x0[0:n], x0[n:2 * n], p)
        e0 = self.loop.trajectory.function(0.0)[0] - x0[0:n]
        k_final = z_final[lay.state["k"]]
        e_final = self.loop.trajectory.function(k_final / sc.sampling.rate)[0] - z_final[0:n]
        return metrics_vector(lay, z_final, u0, e0, e_final, k_final * sc.substeps)

    def metrics_function(self) -> ca.Function:
        """(x0, p[, W]) -> the metrics vector over the whole horizon (Simulator: ``chunks`` 0)."""
        n, periods = self.n, self.loop.scenario.periods
        x0, p = ca.MX.sym("x0", 2 * n), ca.MX.sym("p", self.layout.p_size)
        W = self._noise_input(periods)
        z_final = self._run_periods(self._initial(x0, p), W, periods)
        return ca.Function("gainbench_sampled_metrics", [x0, p, *W], [self._metrics(x0, p, z_final)])

    def init_function(self) -> ca.Function:
        """(x0, p) -> z at t = 0."""
        x0, p = ca.MX.sym("x0", 2 * self.n), ca.MX.sym("p", self.layout.p_size)
        return ca.Function("gainbench_sampled_init", [x0, p], [self._initial(x0, p)])

    def chunk_function(self) -> ca.Function:
        """(z[, W]) -> z after ``chunk_periods`` periods, W their noise columns."""
        z = ca.MX.sym("z", self.layout.z_size)
        W = self._noise_input(self.chunk_periods)
        return ca.Function("gainbench_sampled_chunk", [z, *W], [self._run_periods(z, W, self.chunk_periods)])

    def tail_function(self) -> ca.Function:
        """(x0, z[, W]) -> the metrics vector: the periods after the full chunks, then the metrics."""
        lay = self.layout
        x0, z = ca.MX.sym("x0", 2 * self.n), ca.MX.sym("z", lay.z_size)
        W = self._noise_input(self.tail_periods)
        z_final = self._run_periods(z, W, self.tail_periods)
        return ca.Function("gainbench_sampled_tail", [x0, z, *W], [self._metrics(x0, z[lay.p()], z_final)])

    @property
    def series_steps(self) -> int:
        """Iterations of the series loop (control periods), and how many one compiled chunk takes."""
        return self.loop.scenario.periods

    @property
    def series_chunk(self) -> int:
        return min(self.series_steps, self.chunk_periods, SERIES_CHUNK)

    def series_function(self, count: int) -> ca.Function:
        """(z[, W]) -> (z, Y): ``count`` periods from z, and what each saw (SERIES_FIELDS)."""
        return repeat(self._step_function(True), count, "gainbench_sampled_series")


__all__ = ["NoiseStream", "SampledLoop"]

"""The closed loop of model (1), feedforward (9) and a feedback law, as CasADi functions.

u = u_ff + u_fb with u_ff = M_n(q) q_d'' + C_n(q, q') q_d' + g_n(q) from the nominal payload and
u_fb = law(q~, q~', theta). One fixed RK4 step advances an augmented state that also carries
the cost integrals (ISE, IAE, ITAE, integrated by the same RK4), the step counter (time is
k * dt, so no time grid is fed in), running peaks and the run-time parameters. ``fold`` over
the horizon gives one function from the initial state to the final one: a tight loop in C.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from .dynamics import Dynamics, build_dynamics
from .errors import ConfigError
from .linalg import spd_solve
from .robot import RobotSpec
from .scenario import Scenario, plant_friction
from .trajectory import Trajectory


@runtime_checkable
class FeedbackLaw(Protocol):
    """Any feedback u_fb(q~, q~', theta) written with CasADi operations on SX column vectors."""

    name: str
    n_params: int

    def feedback(self, e, ed, theta):
        """u_fb for position error e = q_d - q, velocity error ed = q_d' - q', parameters theta."""


@dataclass(frozen=True)
class Layout:
    """Index ranges of the augmented state z and of the run-time parameter vector p."""

    n: int
    n_params: int
    extra: int = 0  # extra states of the sampled-data loop (held torque, last sampled q)

    # augmented state: x | ise | iae | itae | k | peak |u| | tail max |e| | max |e| | extra | p
    def x(self) -> slice: return slice(0, 2 * self.n)
    def ise(self) -> slice: return slice(2 * self.n, 3 * self.n)
    def iae(self) -> slice: return slice(3 * self.n, 4 * self.n)
    def itae(self) -> slice: return slice(4 * self.n, 5 * self.n)
    def integrated(self) -> slice: return slice(0, 5 * self.n)
    def k(self) -> int: return 5 * self.n
    def peak(self) -> slice: return slice(5 * self.n + 1, 6 * self.n + 1)
    def tail(self) -> slice: return slice(6 * self.n + 1, 7 * self.n + 1)
    def max_error(self) -> int: return 7 * self.n + 1
    def extras(self) -> slice: return slice(7 * self.n + 2, 7 * self.n + 2 + self.extra)
    def p(self) -> slice: return slice(7 * self.n + 2 + self.extra, 7 * self.n + 2 + self.extra + self.p_size)

    @property
    def z_size(self) -> int:
        return 7 * self.n + 2 + self.extra + self.p_size

    # parameters: theta | payload | payload_nominal | tail_start | torque limits
    @property
    def p_size(self) -> int:
        return self.n_params + 3 + self.n

    def theta(self) -> slice: return slice(0, self.n_params)
    def payload(self) -> int: return self.n_params
    def payload_nominal(self) -> int: return self.n_params + 1
    def tail_start(self) -> int: return self.n_params + 2
    def torque_limits(self) -> slice: return slice(self.n_params + 3, self.n_params + 3 + self.n)


@dataclass(frozen=True)
class MetricsLayout:
    """Index ranges of the compiled metrics output vector."""

    n: int

    def x_final(self) -> slice: return slice(0, 2 * self.n)
    def ise(self) -> slice: return slice(2 * self.n, 3 * self.n)
    def iae(self) -> slice: return slice(3 * self.n, 4 * self.n)
    def itae(self) -> slice: return slice(4 * self.n, 5 * self.n)
    def peak(self) -> slice: return slice(5 * self.n, 6 * self.n)
    def tail(self) -> slice: return slice(6 * self.n, 7 * self.n)
    def max_error(self) -> int: return 7 * self.n
    def u0(self) -> slice: return slice(7 * self.n + 1, 8 * self.n + 1)
    def e_final(self) -> slice: return slice(8 * self.n + 1, 9 * self.n + 1)
    def steps_done(self) -> int: return 9 * self.n + 1

    @property
    def size(self) -> int:
        return 9 * self.n + 2


SERIES_FIELDS = ("t", "q", "v", "q_d", "v_d", "u", "u_applied")


@dataclass(frozen=True)
class ClosedLoop:
    """A robot, a reference, a feedback law and a scenario, turned into CasADi functions."""

    robot: RobotSpec
    trajectory: Trajectory
    law: FeedbackLaw
    scenario: Scenario
    block: int = 5  # RK4 steps inlined per iteration of the compiled loop (5 measured fastest)

    def __post_init__(self) -> None:
        n = self.robot.n
        if self.trajectory.n != n:
            raise ConfigError("trajectory", f"{n} joint trajectories for a {n}-link robot", self.trajectory.n)
        self.scenario.check_joints(n)
        if self.robot.payload is None and (self.scenario.payload or self.scenario.payload_nominal):
            raise ConfigError("robot.payload", "a payload mount when the scenario has a payload mass", None)

    @property
    def n(self) -> int:
        return self.robot.n

    @cached_property
    def layout(self) -> Layout:
        return Layout(self.n, self.law.n_params)

    @cached_property
    def dynamics(self) -> Dynamics:
        return build_dynamics(self.robot)

    def _friction(self, v):
        f = plant_friction(self.robot, self.scenario)
        if f is None:
            return ca.SX.zeros(self.n)
        coulomb = [ca.tanh(v[i] / f.smooth_velocity) if f.smooth_velocity > 0 else ca.sign(v[i]) for i in range(self.n)]
        return ca.vertcat(*[f.viscous[i] * v[i] + f.coulomb[i] * coulomb[i] for i in range(self.n)])

    def _disturbance(self, t):
        d = self.scenario.disturbance
        if d is None:
            return ca.SX.zeros(self.n)
        return ca.vertcat(*[d.bias[i] + d.amplitude[i] * ca.sin(d.frequency[i] * t + d.phase[i]) for i in range(self.n)])

    @cached_property
    def controller(self) -> ca.Function:
        """(t, q, v, p) -> (u_cmd, u_applied): feedforward (9) from the nominal model plus u_fb,
        evaluated at the state the controller sees."""
        n, lay = self.n, self.layout
        t = ca.SX.sym("t")
        q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
        p = ca.SX.sym("p", lay.p_size)
        mn = p[lay.payload_nominal()]
        qd, vd, ad = self.trajectory.function(t)
        e, ed = qd - q, vd - v
        dyn = self.dynamics
        u_ff = dyn.M(q, mn) @ ad + dyn.C(q, v, mn) @ vd + dyn.g(q, mn)
        u_fb = ca.vertcat(self.law.feedback(e, ed, p[lay.theta()]))
        if u_fb.shape != (n, 1):
            raise ConfigError("controller", f"a feedback law with {n} outputs", u_fb.shape)
        u = u_ff + u_fb
        umax = p[lay.torque_limits()]
        u_applied = ca.fmin(ca.fmax(u, -umax), umax) if self.scenario.saturate else u
        return ca.Function("controller", [t, q, v, p], [u, u_applied])

    @cached_property
    def plant(self) -> ca.Function:
        """(y, t, u_applied, p) -> (y', e): model (1) with the actual payload, friction and
        disturbance, and the cost integrands of the true error."""
        n, lay = self.n, self.layout
        y = ca.SX.sym("y", 5 * n)
        t = ca.SX.sym("t")
        u = ca.SX.sym("u", n)
        p = ca.SX.sym("p", lay.p_size)
        q, v = y[0:n], y[n:2 * n]
        m = p[lay.payload()]
        dyn = self.dynamics
        rest = u - dyn.C(q, v, m) @ v - dyn.g(q, m) - self._friction(v) - self._disturbance(t)
        accel = spd_solve(dyn.M(q, m), rest)
        e = self.trajectory.function(t)[0] - q
        abs_e = ca.fabs(e)
        return ca.Function("plant", [y, t, u, p], [ca.vertcat(v, accel, e**2, abs_e, t * abs_e), e])

    @cached_property
    def rhs(self) -> ca.Function:
        """(y, t, p) -> (y', u_cmd, u_applied, e): the continuous closed loop, y = [q, q', integrals]."""
        n, lay = self.n, self.layout
        y = ca.SX.sym("y", 5 * n)
        t = ca.SX.sym("t")
        p = ca.SX.sym("p", lay.p_size)
        u, u_applied = self.controller(t, y[0:n], y[n:2 * n], p)
        ydot, e = self.plant(y, t, u_applied, p)
        return ca.Function("rhs", [y, t, p], [ydot, u, u_applied, e], ["y", "t", "p"], ["ydot", "u", "u_applied", "e"])

    def _advance(self, z, t):
        """One RK4 step of the augmented state z at time t: (z_next, u, u_applied)."""
        lay, h, f = self.layout, self.scenario.dt, self.rhs
        y, k, p = z[lay.integrated()], z[lay.k()], z[lay.p()]
        # a run whose error passed the divergence limit stands still from then on (zero step)
        running = z[lay.max_error()] <= self.scenario.divergence_limit
        k1, u, u_applied, _ = f(y, t, p)
        k2 = f(y + h / 2 * k1, t + h / 2, p)[0]
        k3 = f(y + h / 2 * k2, t + h / 2, p)[0]
        k4 = f(y + h * k3, t + h, p)[0]
        y_next = y + ca.if_else(running, h / 6, 0.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        abs_e = ca.fabs(self.trajectory.function(t + h)[0] - y_next[0:self.n])
        tail = z[lay.tail()]
        in_tail = ca.logic_and(running, t + h >= p[lay.tail_start()] - 0.5 * h)
        z_next = ca.vertcat(
            y_next, k + 1, ca.fmax(z[lay.peak()], ca.fabs(u)),
            ca.if_else(in_tail, ca.fmax(tail, abs_e), tail),
            ca.fmax(z[lay.max_error()], ca.mmax(abs_e)), p,
        )
        return z_next, u, u_applied

    def block_function(self, steps: int) -> ca.Function:
        """``steps`` RK4 steps inlined into one function z -> z.

        Inside a block the stage times are t0 + constant, so the reference at the end of one
        step is the same expression as at the start of the next and is computed once; and the
        per-call cost of the outer loop is paid once per block rather than once per step.
        """
        h = self.scenario.dt
        z = ca.SX.sym("z", self.layout.z_size)
        t0 = z[self.layout.k()] * h
        state = z
        for j in range(steps):
            state = self._advance(state, t0 + j * h if j else t0)[0]
        return ca.Function(f"block{steps}", [z], [ca.cse(state)])

    def _series_step(self) -> ca.Function:
        z = ca.SX.sym("z", self.layout.z_size)
        t = z[self.layout.k()] * self.scenario.dt
        z_next, u, u_applied = self._advance(z, t)
        y, n = z[self.layout.integrated()], self.n
        q_d, v_d = self.trajectory.function(t)[0:2]
        out = ca.vertcat(t, y[0:n], y[n:2 * n], q_d, v_d, u, u_applied)
        return ca.Function("step_series", [z], [ca.cse(z_next), out])

    def _initial(self, x0, p):
        lay = self.layout
        zeros = ca.MX.zeros(lay.z_size - 2 * self.n - lay.p_size)
        return ca.vertcat(x0, zeros, p)

    def metrics_function(self) -> ca.Function:
        """(x0, p) -> metrics vector (see MetricsLayout), one loop over all steps."""
        lay, n = self.layout, self.n
        x0 = ca.MX.sym("x0", 2 * n)
        p = ca.MX.sym("p", lay.p_size)
        z = self._initial(x0, p)
        blocks, rest = divmod(self.scenario.steps, self.block)
        if blocks:
            z = self.block_function(self.block).fold(blocks)(z)
        if rest:
            z = self.block_function(1).fold(rest)(z)
        z_final = z
        y0 = ca.vertcat(x0, ca.MX.zeros(3 * n))
        _, u0, _, e0 = self.rhs(y0, 0.0, p)
        k_final = z_final[lay.k()]
        e_final = self.trajectory_mx(k_final * self.scenario.dt) - z_final[0:n]
        metrics = ca.vertcat(
            z_final[lay.integrated()], z_final[lay.peak()], z_final[lay.tail()],
            ca.fmax(z_final[lay.max_error()], ca.mmax(ca.fabs(e0))), u0, ca.fabs(e_final), k_final,
        )
        return ca.Function("gainbench_metrics", [x0, p], [metrics], ["x0", "p"], ["metrics"])

    def trajectory_mx(self, t):
        return self.trajectory.function(t)[0]

    def series_function(self) -> ca.Function:
        """(x0, p) -> (Z, Y): every augmented state after each step and what each step saw."""
        lay, n = self.layout, self.n
        x0 = ca.MX.sym("x0", 2 * n)
        p = ca.MX.sym("p", lay.p_size)
        Z, Y = self._series_step().mapaccum(self.scenario.steps)(self._initial(x0, p))
        return ca.Function("gainbench_series", [x0, p], [Z[0:2 * n, :], Y], ["x0", "p"], ["X", "Y"])

    def parameters(self, theta, payload: float, payload_nominal: float) -> np.ndarray:
        """The run-time parameter vector p for one run."""
        theta = np.asarray(theta, dtype=float).ravel()
        if theta.size != self.law.n_params:
            raise ConfigError("controller.gains", f"{self.law.n_params} parameters for {self.law.name}", theta.size)
        limits = self.scenario.torque_limits or (np.inf,) * self.n
        return np.concatenate([theta, [payload, payload_nominal, self.scenario.tail_time], limits])

    def initial_state(self) -> np.ndarray:
        sc = self.scenario
        q0 = np.zeros(self.n) if sc.q0 is None else np.asarray(sc.q0, float)
        v0 = np.zeros(self.n) if sc.v0 is None else np.asarray(sc.v0, float)
        return np.concatenate([q0, v0])

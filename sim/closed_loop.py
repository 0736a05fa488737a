"""The closed loop of model (1), feedforward (9) and a feedback law, as CasADi functions.

u = u_ff + u_fb with u_ff = M_n(q) q_d'' + C_n(q, q') q_d' + g_n(q) from the nominal payload and
u_fb = law(q~, q~', theta). One fixed RK4 step advances an augmented state that also carries
the cost integrals the caller asked for (ISE, IAE, ITAE, integrated by the same RK4), the step
counter (time is k * dt), running peaks and the run-time parameters. Folding the step gives a
function from one state to a later one: a tight loop in C. The reference q_d, q_d', q_d''
depends on time only, so it is tabulated (``table``) and read by the loop rather than
evaluated at every stage of every run.

Memory must not grow with the horizon, so a run is cut into chunks of about ``chunk_steps``
steps: ``chunk_function`` advances z over one chunk (the step counter in z keeps time, so one
compiled chunk serves every chunk of every horizon), ``tail_function`` takes the steps left
after the full chunks and returns the metrics; Simulator calls them in a loop. A horizon of
one chunk or less is one compiled call, ``metrics_function``. The sampled-data loop
(sampled.py) shares the RK4 step, the layouts, the chunking and the metrics bookkeeping.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Iterable, Mapping, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from .dynamics import Dynamics, build_dynamics
from .errors import ConfigError
from .linalg import spd_solve
from .robot import Robot
from .scenario import Scenario, plant_friction, starting_state, with_robot_defaults
from .trajectory import Trajectory

CHUNK_STEPS = 10_000
"""Plant steps per compiled chunk (about: whole blocks, whole control periods). To build a
loop CasADi needs memory in proportion to its iterations (about 10 kB an iteration of a plain
fold, 0.4 kB a number of a per-iteration input such as the reference table, which itself holds
0.1 kB a step), so the chunk, not the horizon, bounds the memory: about 30 MB to build a chunk
of 10^4 steps. A chunk runs in 1 to 2 ms, so the Python loop over chunks costs nothing, and
the paper's 10 s horizon is one compiled call."""
SERIES_CHUNK = 2_000
"""Iterations per compiled chunk of a time series: its outputs (1 + 6n numbers an iteration)
cost CasADi 0.4 kB a number to build, 10 MB for two joints."""
FOLD_BASE = 10  # calls unrolled per level of ``repeat``

METRICS = ("ise", "iae", "itae", "peak", "tail", "velocity", "torque_rate", "position")
"""What a caller may ask for ("all" is all of them): the cost integrals, the peak torque, the tail
error, and the limits a robot enforces beyond torque: the peak |q'_i| ("velocity"), the peak
torque rate ("torque_rate"), the position range and first excursion ("position")."""
INTEGRALS = ("ise", "iae", "itae")  # the metrics RK4 integrates along with the motion


def metric_names(metrics: str | Iterable[str] = "all") -> tuple[str, ...]:
    """The metrics to compile, in canonical order, from ``"all"``, one name or several.

    Parameters
    ----------
    metrics : str or iterable of str
        ``"all"``, a name of METRICS, or several; another raises ConfigError.

    Returns
    -------
    tuple of str
        The names, in the order of METRICS.
    """
    if isinstance(metrics, str):
        metrics = METRICS if metrics == "all" else (metrics,)
    names = tuple(metrics)
    unknown = [m for m in names if m not in METRICS]
    if unknown:
        raise ConfigError("metrics", f"'all' or names among {', '.join(METRICS)}", unknown)
    return tuple(m for m in METRICS if m in names)


@dataclass(frozen=True)
class Field:
    """A named block of ``size`` entries of the augmented state, of the metrics output, or both."""

    name: str
    size: int
    state: bool = True
    output: bool = True
    needs: str | None = None  # the metric the block serves when its name is none (None: its own name)

    @property
    def metric(self) -> str:
        """The metric whose request keeps the block (blocks of no metric are always kept)."""
        return self.needs or self.name


def fields(n: int, metrics: tuple[str, ...], extra: int, p_size: int) -> tuple[Field, ...]:
    """The one ordered list of blocks from which the state and the output layouts are cut.

    x and the integrals come first and together (RK4 advances them as one vector y). Metrics
    that were not asked for are left out of both, so their states are never compiled.

    Parameters
    ----------
    n : int
        The number of joints.
    metrics : tuple of str
        The metrics asked for.
    extra : int
        Extra states (the sampled-data loop's).
    p_size : int
        Entries of the run-time parameters p.

    Returns
    -------
    tuple of Field
        The blocks, in order, the empty ones left out.
    """
    every = (
        Field("x", 2 * n),
        *(Field(name, n) for name in INTEGRALS),
        Field("k", 1, output=False),  # step (continuous) or period (sampled) counter
        Field("peak", n),  # running max |u_i| of the commanded torque
        Field("tail", n),  # running max |q~_i| over [tail_start, horizon]
        Field("velocity", n),  # running max |q'_i| at the steps (and t = 0)
        Field("torque_rate", n),  # running max |u_i(t_k) - u_i(t_(k-1))| / h of the applied torque
        Field("u_prev", n, output=False, needs="torque_rate"),  # the applied torque of the last step
        Field("q_min", n, needs="position"),  # running min q_i at the steps (and t = 0)
        Field("q_max", n, needs="position"),  # running max q_i
        Field("excursion", 2, needs="position"),  # the first step out of the position limits: (joint + 1, t), 0: none
        Field("max_error", 1),  # running max |q~|: the divergence check
        Field("u0", n, state=False),  # the torque at t = 0
        Field("e_final", n, state=False),  # |q~| at the horizon
        Field("steps", 1, state=False),  # plant steps taken
        Field("extras", extra, output=False),  # sampled-data loop: held torque, last sampled q
        Field("p", p_size, output=False),  # run-time parameters
    )
    return tuple(f for f in every if f.size and (f.metric not in METRICS or f.metric in metrics))


class Blocks:
    """Named contiguous blocks of one vector, in order: slices by name, and packing by name."""

    def __init__(self, blocks: Iterable[tuple[str, int]]):
        self.slices: dict[str, slice] = {}
        start = 0
        for name, size in blocks:
            self.slices[name] = slice(start, start + size)
            start += size
        self.size = start

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.slices)

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def index(self, name: str) -> int:
        """The position of a one-entry block."""
        s = self.slices[name]
        if s.stop - s.start != 1:
            raise KeyError(f"{name} has {s.stop - s.start} entries, not one")
        return s.start

    def pack(self, values: Mapping[str, object]):
        """The vector of every block's value, in order (CasADi expressions)."""
        return ca.vertcat(*[values[name] for name in self.slices])


@dataclass(frozen=True)
class Layout:
    """The blocks of the augmented state z, of the metrics output and of the parameters p."""

    n: int
    n_params: int
    metrics: tuple[str, ...] = METRICS
    extra: int = 0  # extra states of the sampled-data loop (held torque, last sampled q)

    @cached_property
    def params(self) -> Blocks:
        """p = theta | payload | payload_nominal | tail_start | [position lower | upper] | torque limits;
        the position limits (rad, infinite for none) only when "position" is computed."""
        position = (("position_lower", self.n), ("position_upper", self.n)) if "position" in self.metrics else ()
        return Blocks((("theta", self.n_params), ("payload", 1), ("payload_nominal", 1),
                       ("tail_start", 1), *position, ("torque_limits", self.n)))

    @cached_property
    def state(self) -> Blocks:
        """z, the state the compiled loop carries from step to step."""
        return Blocks((f.name, f.size) for f in self._fields if f.state)

    @cached_property
    def output(self) -> Blocks:
        """The metrics vector the compiled function returns (the metrics layout)."""
        return Blocks((f.name, f.size) for f in self._fields if f.output)

    @cached_property
    def _fields(self) -> tuple[Field, ...]:
        return fields(self.n, self.metrics, self.extra, self.params.size)

    @property
    def p_size(self) -> int:
        return self.params.size

    @property
    def z_size(self) -> int:
        return self.state.size

    @property
    def integrals(self) -> tuple[str, ...]:
        return tuple(m for m in INTEGRALS if m in self.metrics)

    @property
    def y_size(self) -> int:
        """Entries RK4 advances: x and the integrals."""
        return (2 + len(self.integrals)) * self.n

    def y(self) -> slice:
        """x and the integrals, the head of z (see ``fields``)."""
        return slice(0, self.y_size)

    def p(self) -> slice:
        return self.state["p"]

    def param(self, z, name: str):
        """Block ``name`` of the parameters carried in z."""
        return z[self.p()][self.params[name]]


def rk4_step(f: Callable, y, t, h: float, *args, live=None, times: tuple | None = None):
    """One classic RK4 step of y' = f(y, t, *args)[0] from t to t + h.

    ``live`` (a symbolic 0/1 flag, optional) stops a run that diverged: every multiple of h
    that moves y is multiplied by it, which is exact and needs no branch. ``times`` are what
    f takes at t + h/2 and t + h when the caller has better expressions than those sums, or
    something else than a time: the continuous loop passes (time, reference) pairs.
    Returns (y_next, the other outputs of f at the first stage).

    Parameters
    ----------
    f : callable
        ``f(y, t, *args)`` returning (y', *other outputs).
    y : casadi.MX or casadi.SX
        The state at t.
    t : casadi.MX or float
        The time (s), or what ``f`` takes in its place.
    h : float
        The step (s).
    *args
        Passed on to ``f``.
    live : casadi.MX or None
        The running flag (1 or 0).
    times : tuple or None
        What ``f`` takes at t + h/2 and at t + h.

    Returns
    -------
    y_next : casadi.MX or casadi.SX
        The state at t + h.
    first : list
        The other outputs of ``f`` at (y, t).
    """
    def move(c: float):
        return c if live is None else c * live
    t_mid, t_end = times or (t + h / 2, t + h)
    half, whole, sixth = move(h / 2), move(h), move(h / 6)
    k1, *first = f(y, t, *args)
    k2 = f(y + half * k1, t_mid, *args)[0]
    k3 = f(y + half * k2, t_mid, *args)[0]
    k4 = f(y + whole * k3, t_end, *args)[0]
    return y + sixth * (k1 + 2 * k2 + 2 * k3 + k4), first


def repeat(f: ca.Function, count: int, name: str | None = None) -> ca.Function:
    """``f`` applied ``count`` times, as ``f.fold(count)``: f maps (z, *u) to (z, *y), the
    result (z, U) to (z, Y) with U and Y the per-iteration columns side by side.

    It is built as a tower of folds of at most FOLD_BASE calls (count in base FOLD_BASE, the
    highest digit first): CasADi's own fold needs memory in proportion to ``count`` to build
    (1 GB for 10^5 iterations of a step without per-iteration inputs), the tower what one level
    holds (1 MB), plus what the per-iteration inputs take. The calls, and so the results, are
    the same.

    Parameters
    ----------
    f : casadi.Function
        One iteration, (z, *u) -> (z, *y).
    count : int
        Iterations.
    name : str or None
        The name of the function built.

    Returns
    -------
    casadi.Function
        ``count`` iterations, (z, U) -> (z, Y).
    """
    levels = [f]
    while FOLD_BASE ** len(levels) <= count:
        levels.append(levels[-1].fold(FOLD_BASE))
    pieces = []  # (function, iterations), in order
    for level in reversed(range(len(levels))):
        digit = count // FOLD_BASE ** level % FOLD_BASE
        if digit:
            pieces.append((levels[level] if digit == 1 else levels[level].fold(digit), digit * FOLD_BASE ** level))
    inputs = [ca.MX.sym(f.name_in(i), f.size1_in(i), f.size2_in(i) * (count if i else 1)) for i in range(f.n_in())]
    ends = np.cumsum([0] + [iterations for _, iterations in pieces]).tolist()
    columns = [ca.horzsplit(u, [e * f.size2_in(i + 1) for e in ends]) for i, u in enumerate(inputs[1:])]
    z, stacked = inputs[0], []
    for j, (g, _) in enumerate(pieces):
        out = g.call([z, *[c[j] for c in columns]])
        z = out[0]
        stacked.append(out[1:])
    outputs = [z] + [ca.horzcat(*[ys[i] for ys in stacked]) for i in range(f.n_out() - 1)]
    return ca.Function(name or f"repeat{count}_{f.name()}", inputs, outputs)


def running_max(peak, value):
    """max(peak, value) for a running maximum ``peak`` (never NaN): ``value`` when it is larger,
    else ``peak``, so a NaN value is ignored, as by fmax. A select, not a libm call: it keeps
    the loop free of calls to fmax, which gcc may not inline.

    Parameters
    ----------
    peak : casadi.MX
        The maximum so far.
    value : casadi.MX
        The new value.

    Returns
    -------
    casadi.MX
        The new maximum.
    """
    return ca.if_else(value > peak, value, peak)


def vector_max(peak, values):
    """running_max over the entries of ``values``.

    Parameters
    ----------
    peak : casadi.MX
        The maximum so far.
    values : casadi.MX
        The new values.

    Returns
    -------
    casadi.MX
        The new maximum.
    """
    for i in range(values.numel()):
        peak = running_max(peak, values[i])
    return peak


def is_running(lay: Layout, z, divergence_limit: float):
    """1 while the error stayed within the divergence limit, else 0 (the run is stopped).

    Parameters
    ----------
    lay : Layout
        The layout of z.
    z : casadi.MX
        The augmented state.
    divergence_limit : float
        The largest joint error allowed (rad).

    Returns
    -------
    casadi.MX
        The running flag, 1 or 0.
    """
    return z[lay.state["max_error"]] <= divergence_limit


def first_excursion(first, q, t, lower, upper):
    """The record (joint + 1, time) of the first excursion out of the position limits, after
    the positions q at time t: ``first`` if it holds one (joint > 0), else the lowest joint out
    of its limits at t (0 for none) and t. Selects, not branches; a NaN position is never out
    (a run that went non-finite is diverged anyway).

    Parameters
    ----------
    first : casadi.MX
        The record so far (2 entries: z's ``excursion`` block).
    q : casadi.MX
        The joint positions at t (rad).
    t : casadi.MX or float
        The time (s).
    lower, upper : casadi.MX
        The position limits (rad; infinite for none).

    Returns
    -------
    casadi.MX
        The record after t.
    """
    joint = 0
    for i in reversed(range(q.numel())):
        joint = ca.if_else(ca.logic_or(q[i] < lower[i], q[i] > upper[i]), i + 1, joint)
    fresh = ca.logic_and(first[0] == 0, joint > 0)
    return ca.vertcat(ca.if_else(fresh, joint, first[0]), ca.if_else(fresh, t, first[1]))


def advance_state(lay: Layout, z, y_next, u, abs_e, t_next, h: float, live, extras=None, u_applied=None,
                  first_command: int = 0):
    """z after one step (or control period) of length h ending at t_next: the one place where
    the running metrics are updated.

    ``u`` is the commanded torque of the step (for the peak), ``abs_e`` = |q~(t_next)|,
    ``live`` the running flag of the step. The tail window opens at tail_start, to half a step.

    The limits beyond torque are measured at the steps' ends (and at t = 0, ``initial_state``):
    the peak |q'_i|, the range of q_i and its first excursion out of the position limits (the
    parameters ``position_lower`` / ``position_upper``). The torque rate is that of
    ``u_applied``, the torque sent to the robot (after clipping when the scenario saturates):
    |u_i(t_k) - u_i(t_(k-1))| / h between consecutive steps (control periods of the sampled
    loop, h its period) from the controller's first command on (step ``first_command``: 1 for
    a loop with a one-sample delay, whose actuator holds zero before it; the zero is no
    command, and neither is whatever the robot held before t = 0), since a robot checks each
    command it receives against the one before (libfranka rejects a change faster than
    1000 N m/s per joint); the last torque of a run is that of its last step (none is sent at
    the horizon).

    Parameters
    ----------
    lay : Layout
        The layout of z.
    z : casadi.MX
        The augmented state before the step.
    y_next : casadi.MX
        x and the integrals after the step.
    u : casadi.MX
        The commanded torque of the step (N m).
    abs_e : casadi.MX
        |q~| at the step's end (rad).
    t_next : casadi.MX
        The time at the step's end (s).
    h : float
        The step's length (s).
    live : casadi.MX
        The running flag of the step.
    extras : casadi.MX or None
        The sampled-data loop's extra states after the step.
    u_applied : casadi.MX or None
        The torque applied during the step (N m); needed when the torque rate is computed.
    first_command : int
        The step (period) whose torque is the controller's first command.

    Returns
    -------
    casadi.MX
        z after the step.
    """
    st, n = lay.state, lay.n
    values = {name: y_next[st[name]] for name in ("x", *lay.integrals)}  # y is the head of z
    values.update(k=z[st["k"]] + 1, p=z[st["p"]], extras=extras, max_error=vector_max(z[st["max_error"]], abs_e))
    if "peak" in st:
        values["peak"] = running_max(z[st["peak"]], ca.fabs(u))
    if "tail" in st:
        # outside the window |e| counts as 0, which never raises the maximum: a factor, not a branch
        in_tail = live * (t_next >= lay.param(z, "tail_start") - 0.5 * h)
        values["tail"] = running_max(z[st["tail"]], in_tail * abs_e)
    q, v = y_next[0:n], y_next[n:2 * n]
    if "velocity" in st:
        values["velocity"] = running_max(z[st["velocity"]], ca.fabs(v))
    if "torque_rate" in st:
        # the first command has no predecessor: a factor 0, not a branch
        rate = (z[st["k"]] >= first_command + 1) * ca.fabs(u_applied - z[st["u_prev"]]) / h
        values.update(torque_rate=running_max(z[st["torque_rate"]], rate), u_prev=u_applied)
    if "q_min" in st:
        excursion = first_excursion(z[st["excursion"]], q, t_next, lay.param(z, "position_lower"),
                                    lay.param(z, "position_upper"))
        values.update(q_min=-running_max(-z[st["q_min"]], -q), q_max=running_max(z[st["q_max"]], q),
                      excursion=excursion)
    return st.pack(values)


def initial_state(lay: Layout, x0, p, extras=None):
    """z at t = 0: the state x0, zero integrals, counter and maxima, the parameters p; the
    velocity peak, the position range and the first excursion start from x0 (measured at t = 0).

    Parameters
    ----------
    lay : Layout
        The layout of z.
    x0 : casadi.MX
        The initial state (q, q') (rad, rad/s).
    p : casadi.MX
        The run-time parameters.
    extras : casadi.MX or None
        The sampled-data loop's extra states at t = 0.

    Returns
    -------
    casadi.MX
        z at t = 0.
    """
    n, st = lay.n, lay.state
    values = {name: ca.MX.zeros(s.stop - s.start) for name, s in st.slices.items()}
    values.update(x=x0, p=p)
    if extras is not None:
        values["extras"] = extras
    if "velocity" in st:
        values["velocity"] = ca.fabs(x0[n:2 * n])
    if "q_min" in st:
        params = lay.params
        values.update(q_min=x0[0:n], q_max=x0[0:n],
                      excursion=first_excursion(ca.MX.zeros(2), x0[0:n], 0.0, p[params["position_lower"]],
                                                p[params["position_upper"]]))
    return st.pack(values)


def metrics_vector(lay: Layout, z_final, u0, e0, e_final, steps):
    """The output vector (``lay.output``) from the final state and the t = 0 and end values.

    Parameters
    ----------
    lay : Layout
        The layouts of z and of the output.
    z_final : casadi.MX
        The augmented state at the horizon.
    u0 : casadi.MX
        The torque at t = 0 (N m).
    e0 : casadi.MX
        The joint error at t = 0 (rad).
    e_final : casadi.MX
        The joint error at the horizon (rad).
    steps : casadi.MX
        The plant steps taken.

    Returns
    -------
    casadi.MX
        The metrics output.
    """
    st = lay.state
    values = {name: z_final[st[name]] for name in lay.output.names if name in st}
    values.update(max_error=ca.fmax(values["max_error"], ca.mmax(ca.fabs(e0))), u0=u0,
                  e_final=ca.fabs(e_final), steps=steps)
    return lay.output.pack(values)


@runtime_checkable
class FeedbackLaw(Protocol):
    """Any feedback u_fb(q~, q~', theta) written with CasADi operations on SX column vectors."""

    name: str
    n_params: int

    def feedback(self, e, ed, theta):
        """u_fb for position error e = q_d - q, velocity error ed = q_d' - q', parameters theta."""


SERIES_FIELDS = ("t", "q", "v", "q_d", "v_d", "u", "u_applied")
INLINED_JOINTS = 3
"""Arms of up to this many joints inline 5 RK4 steps per loop iteration, larger ones 1."""


def default_block(n: int) -> int:
    """RK4 steps inlined per iteration for an n-joint arm: for 2 or 3 joints 5 to 16 run alike
    and 5 compiles fastest; gcc's time grows faster than the code, so a 6-joint arm's step is
    not inlined (UR5: 25 s to compile 5 steps, 3.5 s for 1, which runs as fast).

    Parameters
    ----------
    n : int
        The number of joints.

    Returns
    -------
    int
        RK4 steps per iteration.
    """
    return 5 if n <= INLINED_JOINTS else 1


@dataclass(frozen=True)
class ClosedLoopField:
    """The closed loop's vector field as SX expressions (``ClosedLoop.field``): x' = f(t, x, m)."""

    t: ca.SX  # time (s)
    x: ca.SX  # the state (q, q'), 2n
    m: ca.SX  # the payload (kg)
    f: ca.SX  # x', 2n
    u: ca.SX  # the commanded torque (N m)
    u_applied: ca.SX  # the applied torque (clipped when the scenario saturates)
    r: ca.SX  # the reference [q_d; q_d'; q_d''] at t


@dataclass(frozen=True)
class ClosedLoop:
    """A robot, a reference, a feedback law and a scenario, turned into CasADi functions.

    ``metrics`` names what the compiled loop computes (see METRICS; ``"all"`` by default): an
    ISE campaign compiles ``("ise", "peak")`` and carries no IAE/ITAE states and no tail maxima.
    The final state, the initial torque, the final error and the divergence check are always
    computed.
    """

    robot: Robot
    trajectory: Trajectory
    law: FeedbackLaw
    scenario: Scenario
    block: int | None = None  # RK4 steps inlined per iteration of the compiled loop; None: ``default_block``
    metrics: str | tuple[str, ...] = "all"
    chunk_steps: int = CHUNK_STEPS  # steps per compiled chunk (see the module's docstring)

    def __post_init__(self) -> None:
        n = self.robot.n
        object.__setattr__(self, "scenario", with_robot_defaults(self.scenario, self.robot))
        if self.block is None:
            object.__setattr__(self, "block", default_block(n))
        if self.trajectory.n != n:
            raise ConfigError("trajectory", f"{n} joint trajectories for a {n}-link robot", self.trajectory.n)
        self.scenario.check_joints(n)
        if self.robot.payload is None and (self.scenario.payload or self.scenario.payload_nominal):
            raise ConfigError("robot.payload", "a payload mount when the scenario has a payload mass", None)
        object.__setattr__(self, "metrics", metric_names(self.metrics))
        for key in ("block", "chunk_steps"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(key, "a whole number of steps >= 1", value)

    @property
    def n(self) -> int:
        return self.robot.n

    @cached_property
    def layout(self) -> Layout:
        return Layout(self.n, self.law.n_params, self.metrics)

    @property
    def metrics_layout(self) -> Blocks:
        return self.layout.output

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

    def reference(self, t):
        """r(t) = [q_d; q_d'; q_d''] (3n entries) of the trajectory at time t."""
        return ca.vertcat(*self.trajectory.function(t))

    def controller_expressions(self, q, v, r, p, ops=None):
        """(u_cmd, u_applied) as SX expressions of the state the controller sees, the reference r =
        [q_d; q_d'; q_d''] and the parameters p: feedforward (9) from the nominal model plus u_fb.

        ``ops`` is the math namespace the law's gains are written with (``design.families``'s
        ``CASADI_OPS`` by default): a caller that needs the law's |.| as symbols of its own (the
        validated transient lifts them) passes its namespace; the law must then take ``ops``.

        Parameters
        ----------
        q, v : casadi.SX
            The joint positions (rad) and velocities (rad/s), n entries each.
        r : casadi.SX
            The reference, 3n entries.
        p : casadi.SX
            The run-time parameters (``Layout.params``).
        ops : SimpleNamespace or None
            The law's math namespace (None: the law's default).

        Returns
        -------
        u : casadi.SX
            The commanded torque (N m).
        u_applied : casadi.SX
            The torque applied (clipped to the limits when the scenario saturates).
        """
        n, params = self.n, self.layout.params
        mn = p[params["payload_nominal"]]
        qd, vd, ad = r[0:n], r[n:2 * n], r[2 * n:3 * n]
        e, ed = qd - q, vd - v
        dyn = self.dynamics
        u_ff = dyn.M(q, mn) @ ad + dyn.Cw(q, v, vd, mn) + dyn.g(q, mn)
        theta = p[params["theta"]]
        if ops is None:
            u_fb = ca.vertcat(self.law.feedback(e, ed, theta))
        else:
            try:
                u_fb = ca.vertcat(self.law.feedback(e, ed, theta, ops=ops))
            except TypeError as error:
                raise ConfigError("controller", "a feedback law that takes ops= (its math namespace)",
                                  f"{self.law.name}: {error}") from None
        if u_fb.shape != (n, 1):
            raise ConfigError("controller", f"a feedback law with {n} outputs", u_fb.shape)
        u = u_ff + u_fb
        umax = p[params["torque_limits"]]
        u_applied = ca.fmin(ca.fmax(u, -umax), umax) if self.scenario.saturate else u
        return u, u_applied

    @cached_property
    def tracking_controller(self) -> ca.Function:
        """(q, v, r, p) -> (u_cmd, u_applied): feedforward (9) from the nominal model plus u_fb,
        at the state the controller sees and the reference r = [q_d; q_d'; q_d''] (see
        ``controller_expressions``)."""
        n, params = self.n, self.layout.params
        q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
        r = ca.SX.sym("r", 3 * n)
        p = ca.SX.sym("p", params.size)
        return ca.Function("tracking_controller", [q, v, r, p], list(self.controller_expressions(q, v, r, p)))

    @cached_property
    def controller(self) -> ca.Function:
        """(t, q, v, p) -> (u_cmd, u_applied): the tracking controller at the reference of time t."""
        n = self.n
        t = ca.SX.sym("t")
        q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
        p = ca.SX.sym("p", self.layout.p_size)
        return ca.Function("controller", [t, q, v, p], self.tracking_controller(q, v, self.reference(t), p))

    def integrands(self, t, e):
        """The integrands of the integrals asked for, in layout order."""
        abs_e = ca.fabs(e)
        every = {"ise": e**2, "iae": abs_e, "itae": t * abs_e}
        return [every[name] for name in self.layout.integrals]

    @cached_property
    def plant(self) -> ca.Function:
        """(y, t, q_d, u_applied, p) -> (y', e): model (1) with the actual payload, friction and
        disturbance, and the cost integrands of the true error e = q_d - q."""
        n, lay = self.n, self.layout
        y = ca.SX.sym("y", lay.y_size)
        t = ca.SX.sym("t")
        qd = ca.SX.sym("qd", n)
        u = ca.SX.sym("u", n)
        p = ca.SX.sym("p", lay.p_size)
        q, v = y[0:n], y[n:2 * n]
        m = p[lay.params["payload"]]
        dyn = self.dynamics
        rest = u - dyn.h(q, v, m) - dyn.g(q, m) - self._friction(v) - self._disturbance(t)
        accel = spd_solve(dyn.M(q, m), rest)
        e = qd - q
        return ca.Function("plant", [y, t, qd, u, p], [ca.vertcat(v, accel, *self.integrands(t, e)), e])

    @cached_property
    def rhs(self) -> ca.Function:
        """(y, t, r, p) -> (y', u_cmd, u_applied, e): the continuous closed loop, y = [q, q',
        integrals], at time t and reference r = [q_d; q_d'; q_d''] (see ``reference``)."""
        n, lay = self.n, self.layout
        y = ca.SX.sym("y", lay.y_size)
        t = ca.SX.sym("t")
        r = ca.SX.sym("r", 3 * n)
        p = ca.SX.sym("p", lay.p_size)
        u, u_applied = self.tracking_controller(y[0:n], y[n:2 * n], r, p)
        ydot, e = self.plant(y, t, r[0:n], u_applied, p)
        return ca.Function("rhs", [y, t, r, p], [ydot, u, u_applied, e], ["y", "t", "r", "p"],
                           ["ydot", "u", "u_applied", "e"])

    def field(self, theta, ops=None) -> "ClosedLoopField":
        """The continuous closed loop x' = f(t, x, m) as SX expressions of the time, the state
        x = (q, q') and the payload m, for the gains ``theta``: ``controller_expressions`` and
        ``plant``, the simulator's own two pieces (``rhs``), so there is no second model.

        Parameters
        ----------
        theta : array_like
            The law's parameters.
        ops : SimpleNamespace or None
            The law's math namespace (see ``controller_expressions``).

        Returns
        -------
        ClosedLoopField
            The symbols t, x, m, and f, the torques and the reference as expressions of them.
        """
        n, lay = self.n, self.layout
        t, x, m = ca.SX.sym("t"), ca.SX.sym("x", 2 * n), ca.SX.sym("m")
        p = ca.SX(ca.DM(self.parameters(theta, 0.0, self.scenario.payload_nominal)))
        p[lay.params.index("payload")] = m
        r = self.reference(t)
        u, u_applied = self.controller_expressions(x[0:n], x[n:2 * n], r, p, ops)
        y = ca.vertcat(x, ca.SX.zeros(lay.y_size - 2 * n))
        ydot = self.plant(y, t, r[0:n], u_applied, p)[0]
        return ClosedLoopField(t, x, m, ydot[0:2 * n], u, u_applied, r)

    def _advance(self, z, stages: tuple):
        """One RK4 step of the augmented state z: (z_next, u, u_applied). ``stages`` are the
        (time, reference) pairs at the start, the middle and the end of the step."""
        lay, h = self.layout, self.scenario.dt
        live = is_running(lay, z, self.scenario.divergence_limit)

        def f(y, stage, p):
            return self.rhs(y, stage[0], stage[1], p)
        # a run whose error passed the divergence limit stands still from then on
        y_next, (u, u_applied, _) = rk4_step(f, z[lay.y()], stages[0], h, z[lay.p()], live=live, times=stages[1:])
        t_end, r_end = stages[2]
        abs_e = ca.fabs(r_end[0:self.n] - y_next[0:self.n])
        return advance_state(lay, z, y_next, u, abs_e, t_end, h, live, u_applied=u_applied), u, u_applied

    def _symbolic_stages(self, t) -> tuple:
        h = self.scenario.dt
        return tuple((s, self.reference(s)) for s in (t, t + h / 2, t + h))

    def block_times(self, t0, steps: int) -> list:
        """The 2 steps + 1 times of a block that starts at t0 = k h: step j starts at t0 + j h,
        has its middle at t0 + (j h + h/2) and ends at t0 + (j + 1) h, where step j + 1 starts.
        ``t0`` may be symbolic or a numpy array: the arithmetic is the same."""
        h = self.scenario.dt
        times = []
        for j in range(steps):
            times += [t0 + j * h if j else t0, t0 + (j * h + h / 2)]
        return times + [t0 + steps * h]

    def block_function(self, steps: int) -> ca.Function:
        """(z, R) -> z: ``steps`` RK4 steps inlined into one function.

        The reference is an input: column i of R is r at block_times(t0)[i] (``table``). It
        depends on time only, the same for every run, so it is computed once per Simulator
        rather than at every stage of every run (for the paper's trajectory that was a third of
        the trigonometry of a step). Inside a block the per-call cost of the outer loop is paid
        once per block rather than once per step.
        """
        h, n = self.scenario.dt, self.n
        z = ca.SX.sym("z", self.layout.z_size)
        R = ca.SX.sym("R", 3 * n, 2 * steps + 1)
        times = self.block_times(z[self.layout.state["k"]] * h, steps)
        stages = [(t, R[:, i]) for i, t in enumerate(times)]
        state = z
        for j in range(steps):
            state = self._advance(state, tuple(stages[2 * j:2 * j + 3]))[0]
        return ca.Function(f"block{steps}", [z, R], [ca.cse(state)])

    def _plan(self, steps: int) -> list[tuple[int, int]]:
        """(steps per block, number of blocks) for ``steps`` steps: ``block`` then single steps."""
        blocks, rest = divmod(steps, self.block)
        return [(size, count) for size, count in ((self.block, blocks), (1, rest)) if count]

    def _blocks(self) -> list[tuple[int, int]]:
        """The plan of the whole horizon (``metrics_function``)."""
        return self._plan(self.scenario.steps)

    @property
    def chunk_blocks(self) -> int:
        """Blocks of ``block`` steps in one chunk."""
        return max(1, self.chunk_steps // self.block)

    @property
    def chunks(self) -> int:
        """Full chunks a run takes before its tail; 0 when the horizon fits in one chunk, which
        is then one call of ``metrics_function``."""
        steps, size = self.scenario.steps, self.chunk_blocks * self.block
        return 0 if steps <= size else steps // size

    def _tail_start(self) -> int:
        """The step at which the tail starts."""
        return self.chunks * self.chunk_blocks * self.block

    def _tail_blocks(self) -> list[tuple[int, int]]:
        return self._plan(self.scenario.steps - self._tail_start())

    def table(self, k: int, blocks: list[tuple[int, int]], reference_at: Callable | None = None) -> np.ndarray:
        """R of ``blocks`` (a plan) that start at step k: the reference at every block's times,
        in order, in CasADi's column-major order (passed without a copy). ``reference_at``
        evaluates the trajectory at an array of times (default: CasADi's virtual machine)."""
        h, times = self.scenario.dt, []
        for size, count in blocks:
            t0 = (k + size * np.arange(count, dtype=float)) * h
            times.append(np.column_stack(self.block_times(t0, size)).ravel())
            k += size * count
        return (reference_at or self._reference_at)(np.concatenate(times) if times else np.zeros(0))

    @cached_property
    def _trajectory_maps(self) -> dict[int, ca.Function]:
        return {}

    def _reference_at(self, t: np.ndarray) -> np.ndarray:
        """[q_d; q_d'; q_d''] at the times t (3n x len(t), column-major), through CasADi's
        buffers: building the map and converting its outputs took 4 of every 5 ms."""
        if not t.size:
            return np.zeros((3 * self.n, 0), order="F")
        maps = self._trajectory_maps
        if t.size not in maps:
            maps[t.size] = self.trajectory.function.map(t.size)
        buffer, evaluate = maps[t.size].buffer()
        outs = [np.empty((self.n, t.size), order="F") for _ in range(3)]
        buffer.set_arg(0, memoryview(np.ascontiguousarray(t, dtype=float)))
        for i, out in enumerate(outs):
            buffer.set_res(i, memoryview(out.reshape(-1, order="F")))
        evaluate()
        return np.asfortranarray(np.vstack(outs))

    @cached_property
    def reference_table(self) -> np.ndarray:
        """The R input of metrics_function: the whole horizon's table (one chunk at most when a
        Simulator uses it)."""
        return self.table(0, self._blocks())

    @property
    def chunk_columns(self) -> int:
        """Columns of a full chunk's table."""
        return (2 * self.block + 1) * self.chunk_blocks

    def reference_function(self) -> ca.Function:
        """t (1 x chunk_columns) -> (q_d, q_d', q_d''), the trajectory at a full chunk's table
        times, to compile: 0.7 ms for 10^4 steps of the paper's trajectory, against 5 ms on
        CasADi's virtual machine (2 to 3 times the simulation of the chunk)."""
        return self.trajectory.function.map(self.chunk_columns)

    def chunk_inputs(self, c: int, reference_at: Callable | None = None) -> list[np.ndarray]:
        """The inputs after z of chunk c (c = ``chunks``: the tail, whose times
        ``reference_at``, made for a full chunk's, does not fit), the same for every run."""
        if c == self.chunks:
            return [self.table(self._tail_start(), self._tail_blocks())]
        return [self.table(c * self.chunk_blocks * self.block, [(self.block, self.chunk_blocks)], reference_at)]

    def constant_inputs(self) -> list[np.ndarray]:
        """Inputs of metrics_function after (x0, p) that are the same for every run."""
        return [self.reference_table]

    def _series_step(self) -> ca.Function:
        lay, n = self.layout, self.n
        z = ca.SX.sym("z", lay.z_size)
        t = z[lay.state["k"]] * self.scenario.dt
        z_next, u, u_applied = self._advance(z, self._symbolic_stages(t))
        q_d, v_d = self.trajectory.function(t)[0:2]
        out = ca.vertcat(t, z[0:n], z[n:2 * n], q_d, v_d, u, u_applied)
        return ca.Function("step_series", [z], [ca.cse(z_next), out])

    def _inputs(self) -> tuple[ca.MX, ca.MX]:
        return ca.MX.sym("x0", 2 * self.n), ca.MX.sym("p", self.layout.p_size)

    def _run_blocks(self, z, R, blocks: list[tuple[int, int]]):
        """z after the steps of ``blocks`` (a plan), R their table."""
        widths = [(2 * size + 1) * count for size, count in blocks]
        pieces = ca.horzsplit(R, np.cumsum([0] + widths).tolist())
        for (size, count), piece in zip(blocks, pieces):
            z = repeat(self.block_function(size), count)(z, piece)
        return z

    def _metrics(self, x0, p, z):
        """The metrics vector of a run from x0 (parameters p) that ended in z."""
        lay, n = self.layout, self.n
        _, u0, _, e0 = self.rhs(ca.vertcat(x0, ca.MX.zeros(lay.y_size - 2 * n)), 0.0, self.reference(0.0), p)
        k_final = z[lay.state["k"]]
        e_final = self.trajectory.function(k_final * self.scenario.dt)[0] - z[0:n]
        return metrics_vector(lay, z, u0, e0, e_final, k_final)

    def _table_symbol(self, blocks: list[tuple[int, int]]) -> ca.MX:
        return ca.MX.sym("R", 3 * self.n, sum((2 * size + 1) * count for size, count in blocks))

    def metrics_function(self) -> ca.Function:
        """(x0, p, R) -> metrics vector (see ``metrics_layout``), one loop over the whole
        horizon; R is ``reference_table``. Simulator uses it when ``chunks`` is 0."""
        x0, p = self._inputs()
        R = self._table_symbol(self._blocks())
        z = self._run_blocks(initial_state(self.layout, x0, p), R, self._blocks())
        return ca.Function("gainbench_metrics", [x0, p, R], [self._metrics(x0, p, z)], ["x0", "p", "R"], ["metrics"])

    def init_function(self) -> ca.Function:
        """(x0, p) -> z at t = 0."""
        x0, p = self._inputs()
        return ca.Function("gainbench_init", [x0, p], [initial_state(self.layout, x0, p)], ["x0", "p"], ["z"])

    def chunk_function(self) -> ca.Function:
        """(z, R) -> z after one chunk (``chunk_blocks`` blocks); R is ``chunk_inputs(c)``. It
        does not depend on the horizon: the step counter in z says where the chunk starts."""
        z = ca.MX.sym("z", self.layout.z_size)
        plan = [(self.block, self.chunk_blocks)]
        R = self._table_symbol(plan)
        return ca.Function("gainbench_chunk", [z, R], [self._run_blocks(z, R, plan)], ["z", "R"], ["z_next"])

    def tail_function(self) -> ca.Function:
        """(x0, z, R) -> metrics vector: the steps after the full chunks from z, then the
        metrics (as metrics_function's); R is ``chunk_inputs(chunks)``."""
        lay = self.layout
        x0, z = ca.MX.sym("x0", 2 * self.n), ca.MX.sym("z", lay.z_size)
        plan = self._tail_blocks()
        R = self._table_symbol(plan)
        z_end = self._run_blocks(z, R, plan)
        return ca.Function("gainbench_tail", [x0, z, R], [self._metrics(x0, z[lay.p()], z_end)], ["x0", "z", "R"],
                           ["metrics"])

    @property
    def series_steps(self) -> int:
        """Iterations of the series loop (plant steps), and how many one compiled chunk takes."""
        return self.scenario.steps

    @property
    def series_chunk(self) -> int:
        return min(self.series_steps, self.chunk_steps, SERIES_CHUNK)

    def series_function(self, count: int) -> ca.Function:
        """z -> (z, Y): ``count`` steps from z, and what each step saw (columns of
        SERIES_FIELDS at its start)."""
        return repeat(self._series_step(), count, "gainbench_series")

    def parameters(self, theta, payload: float, payload_nominal: float) -> np.ndarray:
        """The run-time parameter vector p for one run."""
        theta = np.asarray(theta, dtype=float).ravel()
        if theta.size != self.law.n_params:
            raise ConfigError("controller.gains", f"{self.law.n_params} parameters for {self.law.name}", theta.size)
        limits = self.scenario.torque_limits or (np.inf,) * self.n
        position = []
        if "position" in self.metrics:
            pairs = self.scenario.position_limits or ((-np.inf, np.inf),) * self.n
            position = [[lo for lo, _ in pairs], [hi for _, hi in pairs]]
        return np.concatenate([theta, [payload, payload_nominal, self.scenario.tail_time], *position, limits])

    def initial_state(self) -> np.ndarray:
        return np.concatenate(starting_state(self.scenario, self.n))


__all__ = ["SERIES_CHUNK", "METRICS", "metric_names", "Field", "fields", "Blocks", "Layout", "rk4_step", "repeat",
           "running_max", "vector_max", "is_running", "first_excursion", "advance_state", "initial_state", "metrics_vector",
           "FeedbackLaw", "SERIES_FIELDS", "default_block", "ClosedLoopField", "ClosedLoop"]

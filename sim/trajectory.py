"""Reference trajectories q_d(t) with exact first and second derivatives.

A trajectory only states its position as a CasADi expression of time; velocity and
acceleration come from algorithmic differentiation, so they are exact (no finite differences)
for every kind, including ones users write themselves.
"""
from __future__ import annotations

import ast
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property

import casadi as ca
import numpy as np

from .errors import ConfigError
from .schema import MAGNITUDE, Positive, require


class Trajectory(ABC):
    """Base: subclasses give ``n`` and ``position(t)`` for a scalar CasADi symbol ``t``."""

    n: int

    @abstractmethod
    def position(self, t):
        """q_d(t) as a CasADi expression (n entries) of the scalar symbol ``t``."""

    def symbolic(self, t):
        """(q_d, q_d', q_d'') as CasADi column vectors of the scalar symbol ``t``."""
        q = ca.vertcat(self.position(t))
        qd = ca.jacobian(q, t)
        qdd = ca.jacobian(qd, t)
        return q, qd, qdd

    @property
    def bounded_for_all_time(self) -> bool:
        """Whether q_d, q_d' and q_d'' are known to be bounded for all t >= 0 by a closed form or
        by their values over ``covering_time`` (sinusoids, the paper's (58), moves held after
        their last point); False for user formulas and Python functions, whose bounds hold on
        the simulated horizon only."""
        return False

    @property
    def covering_time(self) -> float | None:
        """A time tau such that (q_d, q_d', q_d'') over [0, tau] take every value they take over all
        t >= 0, so that bounds over [0, max(T, tau)] hold for all time; None when no such time is
        known."""
        return None

    @cached_property
    def function(self) -> ca.Function:
        t = ca.SX.sym("t")
        return ca.Function("trajectory", [t], list(self.symbolic(t)), ["t"], ["q", "qd", "qdd"])

    def evaluate(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Numeric (q, qd, qdd), each of shape (len(times), n)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        q, qd, qdd = self.function.map(len(times))(times[None, :])
        return np.array(q).T, np.array(qd).T, np.array(qdd).T


@dataclass(frozen=True, eq=False)
class Sinusoids(Trajectory):
    """q_d,i(t) = offset_i + sum_k amplitude_ik cos(frequency_ik t + phase_ik); rad, rad/s."""

    offset: tuple[float, ...]
    amplitude: tuple[tuple[float, ...], ...]
    frequency: tuple[tuple[float, ...], ...]
    phase: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        n = len(self.offset)
        for key in ("amplitude", "frequency", "phase"):
            rows = getattr(self, key)
            if len(rows) != n:
                raise ConfigError(f"trajectory.{key}", f"{n} rows (one per joint)", len(rows))
            for i, row in enumerate(rows):
                if len(row) != len(self.amplitude[i]):
                    raise ConfigError(f"trajectory.{key}[{i + 1}]", f"{len(self.amplitude[i])} terms (as many as amplitude)",
                                      len(row))

    @property
    def n(self) -> int:
        return len(self.offset)

    @property
    def bounded_for_all_time(self) -> bool:
        return True

    @property
    def covering_time(self) -> float | None:
        """One common period 2 pi / w of every term (w the largest frequency of which each
        |frequency_ik| is a whole multiple), when the frequencies are commensurate: their ratios to
        the smallest nonzero one rationals with denominators up to COMMENSURATE_DENOMINATOR, to
        within COMMENSURATE_TOLERANCE (the file's 0.8 and 1.2 are 4/5 and 6/5); 0 for a constant
        reference; None when they are not (the reference is still bounded for all time: see
        ``design.trajectory_bounds``)."""
        return common_period([abs(w) for row in self.frequency for w in row])

    def position(self, t):
        return ca.vertcat(*[
            self.offset[i]
            + sum(a * ca.cos(w * t + p) for a, w, p in zip(self.amplitude[i], self.frequency[i], self.phase[i]))
            for i in range(self.n)
        ])


COMMENSURATE_DENOMINATOR = 1000
"""The largest denominator of a frequency ratio taken as rational (``common_period``)."""
COMMENSURATE_TOLERANCE = 1e-12
"""How close (relatively) a frequency ratio must be to a rational to be taken as one."""


def common_period(frequencies: list[float]) -> float | None:
    """The smallest common period 2 pi / w of cosines of the given frequencies (rad/s), w the
    largest frequency of which each is a whole multiple, when their ratios to the smallest
    nonzero one are rationals (denominators up to COMMENSURATE_DENOMINATOR, to within
    COMMENSURATE_TOLERANCE).

    Parameters
    ----------
    frequencies : list of float
        Nonnegative frequencies, rad/s; zeros are constants.

    Returns
    -------
    float or None
        The period, s (0 when every frequency is 0), or None when they are not commensurate.
    """
    nonzero = [float(w) for w in frequencies if w != 0]
    if not nonzero:
        return 0.0
    if not all(math.isfinite(w) and w > 0 for w in nonzero):
        return None
    base = min(nonzero)
    ratios = []
    for w in nonzero:
        ratio = Fraction(w / base).limit_denominator(COMMENSURATE_DENOMINATOR)
        if abs(float(ratio) - w / base) > COMMENSURATE_TOLERANCE * (w / base):
            return None
        ratios.append(ratio)
    lcm = math.lcm(*(r.denominator for r in ratios))
    gcd = math.gcd(*(r.numerator * (lcm // r.denominator) for r in ratios))
    return 2.0 * math.pi * lcm / (base * gcd)


def paper_trajectory() -> Sinusoids:
    """Eq. (58): q_d1 = pi/4 + 0.5 (1 - cos(pi t / 2)), q_d2 = pi/2 + 0.25 (1 - cos(pi t)).

    Returns
    -------
    Sinusoids
        The reference (rad).
    """
    return Sinusoids(
        offset=(0.25 * math.pi + 0.5, 0.5 * math.pi + 0.25),
        amplitude=((-0.5,), (-0.25,)),
        frequency=((0.5 * math.pi,), (math.pi,)),
        phase=((0.0,), (0.0,)),
    )


@dataclass(frozen=True, eq=False)
class Quintic(Trajectory):
    """Rest-to-rest quintic from ``start`` to ``goal`` over [t0, t0 + duration], held after."""

    start: tuple[float, ...]
    goal: tuple[float, ...]
    duration: float
    t0: float = 0.0

    def __post_init__(self) -> None:
        if len(self.goal) != len(self.start):
            raise ConfigError("trajectory.goal", f"{len(self.start)} values (as many as start)", list(self.goal))
        require("trajectory.duration", Positive, self.duration)

    @property
    def n(self) -> int:
        return len(self.start)

    @property
    def bounded_for_all_time(self) -> bool:
        return True

    @property
    def covering_time(self) -> float | None:
        """The end of the move: held at ``start`` before it and at ``goal`` after it."""
        return max(self.t0 + self.duration, 0.0)

    def position(self, t):
        s = ca.fmin(ca.fmax((t - self.t0) / self.duration, 0.0), 1.0)
        blend = s**3 * (10 - 15 * s + 6 * s**2)
        return ca.vertcat(*[a + (b - a) * blend for a, b in zip(self.start, self.goal)])


MAX_WAYPOINTS = 50
"""The most waypoints a trajectory may have. Theorem 1's bounds on q_d' and q_d'' are in closed
form for waypoints (design.trajectory_bounds), but the SDP ultimate bound refines over (t, q~) through the
whole reference, whose size grows with the number of moves: 49 moves of a 2-joint arm spend its
20 s budget and 3 GB (10 moves of the UR5: 13 s). A longer programme is several designs."""


@dataclass(frozen=True, eq=False)
class Waypoints(Trajectory):
    """Point to point through joint-space waypoints, as a robot cell runs: waypoint k is reached
    at ``times[k]`` at rest, each move a rest-to-rest quintic blend s^3 (10 - 15 s + 6 s^2) (the
    arm stops at every waypoint; two equal waypoints in a row are a dwell), held after the last.
    Velocity and acceleration are continuous; the jerk jumps at the waypoints."""

    points: tuple[tuple[float, ...], ...]
    times: tuple[float, ...]

    def __post_init__(self) -> None:
        if not 2 <= len(self.points) <= MAX_WAYPOINTS:
            raise ConfigError("trajectory.points", f"2 to {MAX_WAYPOINTS} waypoints", len(self.points))
        if len(self.times) != len(self.points):
            raise ConfigError("trajectory.times", f"{len(self.points)} times (one per waypoint)", list(self.times))
        for k, point in enumerate(self.points):
            if len(point) != len(self.points[0]):
                raise ConfigError(f"trajectory.points[{k}]", f"{len(self.points[0])} joint angles (as the first)",
                                  list(point))
        for k in range(1, len(self.times)):
            if not self.times[k] > self.times[k - 1]:
                raise ConfigError(f"trajectory.times[{k}]", f"a time after times[{k - 1}] = {self.times[k - 1]}",
                                  self.times[k])

    @property
    def n(self) -> int:
        return len(self.points[0])

    @property
    def bounded_for_all_time(self) -> bool:
        return True

    @property
    def covering_time(self) -> float | None:
        """The last waypoint's time: at rest at the first waypoint before its time, held at the last after."""
        return max(float(self.times[-1]), 0.0)

    def position(self, t):
        q = [ca.SX(a) for a in self.points[0]]
        for k in range(1, len(self.points)):
            t0, duration = self.times[k - 1], self.times[k] - self.times[k - 1]
            s = ca.fmin(ca.fmax((t - t0) / duration, 0.0), 1.0)
            blend = s**3 * (10 - 15 * s + 6 * s**2)
            for i, (a, b) in enumerate(zip(self.points[k - 1], self.points[k])):
                if b != a:
                    q[i] = q[i] + (b - a) * blend
        return ca.vertcat(*q)


_FUNCTIONS = {
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log,
    "sqrt": ca.sqrt, "tanh": ca.tanh, "atan": ca.atan, "abs": ca.fabs,
    "min": ca.fmin, "max": ca.fmax,
}
_VARIADIC = ("min", "max")  # two or more arguments; every other function takes one
_CONSTANTS = {"pi": math.pi, "e": math.e}
_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a**b}
_CHAINS = ((ast.Add, ast.Sub), (ast.Mult, ast.Div))  # a + b - c + ... is one level, not one per term

MAX_FORMULA_LENGTH = 2000
"""Characters of one formula, at most."""
MAX_FORMULA_DEPTH = 50
"""Levels of nesting of one formula, at most: each function call, power, sign or parenthesised
operand is a level; a sum or a product of many terms is one level whatever its length."""
_NAMES = f"only t, {', '.join(_CONSTANTS)} and functions {', '.join(_FUNCTIONS)}"


def _chain(node) -> tuple[ast.AST, list[tuple[type, ast.AST]]]:
    """A left-nested run of + and - (or of * and /) as its first operand and the (operator,
    operand) pairs that follow, found without recursion (a long sum is one flat chain)."""
    group = next((g for g in _CHAINS if isinstance(node.op, g)), None)
    rest = []
    while group and isinstance(node, ast.BinOp) and isinstance(node.op, group):
        rest.append((type(node.op), node.right))
        node = node.left
    return node, rest[::-1]


def _depth(tree: ast.AST) -> int:
    """The nesting depth of a parsed formula (see MAX_FORMULA_DEPTH), without recursion."""
    deepest, stack = 0, [(tree, 0)]
    while stack:
        node, level = stack.pop()
        deepest = max(deepest, level)
        if isinstance(node, ast.BinOp) and any(isinstance(node.op, g) for g in _CHAINS):
            first, rest = _chain(node)
            stack += [(first, level + 1)] + [(operand, level + 1) for _, operand in rest]
        else:
            stack += [(child, level + 1) for child in ast.iter_child_nodes(node)]
    return deepest


def _number(node: ast.Constant, key: str) -> ca.SX:
    """A constant of a formula as a CasADi number, so arithmetic on constants never raises
    (1/0 is inf, refused where the reference is checked for finite values)."""
    value = node.value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, "an arithmetic expression of t", ast.unparse(node))
    try:
        return ca.SX(float(value))
    except OverflowError:
        raise ConfigError(key, "numbers that fit a 64-bit float", ast.unparse(node)) from None


def _call(node: ast.Call, t, key: str):
    name = node.func.id
    args = [_evaluate(a, t, key) for a in node.args]
    if name in _VARIADIC and len(args) >= 2:
        result = args[0]
        for arg in args[1:]:
            result = _FUNCTIONS[name](result, arg)
        return result
    if name not in _VARIADIC and len(args) == 1:
        return _FUNCTIONS[name](args[0])
    wanted = "two or more arguments" if name in _VARIADIC else "one argument"
    raise ConfigError(key, f"{name}(...) with {wanted}", ast.unparse(node))


def _evaluate(node, t, key: str):
    if isinstance(node, ast.Expression):
        return _evaluate(node.body, t, key)
    if isinstance(node, ast.Constant):
        return _number(node, key)
    if isinstance(node, ast.Name):
        if node.id == "t":
            return t
        if node.id in _CONSTANTS:
            return ca.SX(_CONSTANTS[node.id])
        raise ConfigError(key, _NAMES, node.id)
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        first, rest = _chain(node)
        if not rest:  # a power: its own level
            return _BINARY[type(node.op)](_evaluate(node.left, t, key), _evaluate(node.right, t, key))
        value = _evaluate(first, t, key)
        for op, operand in rest:
            value = _BINARY[op](value, _evaluate(operand, t, key))
        return value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        value = _evaluate(node.operand, t, key)
        return -value if isinstance(node.op, ast.USub) else value
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCTIONS and not node.keywords:
        return _call(node, t, key)
    raise ConfigError(key, "an arithmetic expression of t", ast.unparse(node))


def parse_formula(text: str, key: str) -> ast.Expression:
    """A formula of t parsed and checked for length and depth (MAX_FORMULA_LENGTH characters,
    MAX_FORMULA_DEPTH levels), before anything recurses into it.

    Parameters
    ----------
    text : str
        The formula.
    key : str
        Its key path, for the message of the ConfigError raised.

    Returns
    -------
    ast.Expression
        The parsed formula.
    """
    if len(text) > MAX_FORMULA_LENGTH:
        raise ConfigError(key, f"a formula of at most {MAX_FORMULA_LENGTH} characters", text)
    deep = f"a formula nested at most {MAX_FORMULA_DEPTH} levels deep (calls, powers, signs, parenthesised operands)"
    if _parentheses(text) > MAX_FORMULA_DEPTH:
        raise ConfigError(key, deep, text)
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError:
        raise ConfigError(key, "a formula in t", text) from None
    except (RecursionError, MemoryError):
        raise ConfigError(key, deep, text) from None
    if _depth(tree) > MAX_FORMULA_DEPTH:
        raise ConfigError(key, deep, text)
    return tree


def _parentheses(text: str) -> int:
    """The deepest nesting of parentheses in ``text`` (redundant ones count: they are levels too)."""
    level = deepest = 0
    for char in text:
        level += (char == "(") - (char == ")")
        deepest = max(deepest, level)
    return deepest


@dataclass(frozen=True, eq=False)
class Expression(Trajectory):
    """User-written formulas of t, one per joint, e.g. ``"0.25*pi + 0.5*(1 - cos(0.5*pi*t))"``:
    arithmetic (+ - * / **), t, pi, e and the functions sin, cos, tan, exp, log, sqrt, tanh,
    atan, abs (one argument) and min, max (two or more). A formula has at most
    MAX_FORMULA_LENGTH (2000) characters and MAX_FORMULA_DEPTH (50) levels of nesting; files
    also require q, q' and q'' finite on the simulated grid (``check_finite``)."""

    formulas: tuple[str, ...]

    def __post_init__(self) -> None:
        t = ca.SX.sym("t")
        for i, text in enumerate(self.formulas, start=1):
            key = f"trajectory.q[{i}]"
            _evaluate(parse_formula(text, key), t, key)

    @property
    def n(self) -> int:
        return len(self.formulas)

    def position(self, t):
        return ca.vertcat(*[_evaluate(parse_formula(f, key), t, key) + 0 * t
                            for key, f in ((f"trajectory.q[{i}]", f) for i, f in enumerate(self.formulas, start=1))])


CHECK_POINTS = 200_000
"""The most reference samples ``check_finite`` evaluates: the simulated grid up to this size,
else this many evenly spaced times."""
_CHUNK = 50_000


def check_finite(trajectory: Trajectory, horizon: float, step: float, key: str = "trajectory") -> None:
    """Refuse a reference whose q, q' or q'' is not finite, or exceeds MAGNITUDE, at any time the
    simulator evaluates it on [0, horizon] with steps ``step`` (the RK4 stage times t, t + step/2;
    a dense sample of CHECK_POINTS times for very long runs): a pole, a logarithm of a negative
    number, an overflow. The error names the formula (``key.q[i]``) of an Expression.

    Parameters
    ----------
    trajectory : Trajectory
        The reference.
    horizon : float
        The simulated time (s).
    step : float
        The integration step (s).
    key : str
        The trajectory's key path, for the message of the ConfigError raised.
    """
    stages = 2 * max(1, round(horizon / step)) + 1
    times = np.arange(stages) * (step / 2) if stages <= CHECK_POINTS else np.linspace(0.0, horizon, CHECK_POINTS)
    for start in range(0, times.size, _CHUNK):
        chunk = times[start:start + _CHUNK]
        with np.errstate(invalid="ignore"):
            values = np.stack(trajectory.evaluate(chunk))  # (3, len(chunk), n)
            bad = ~(np.abs(values) <= MAGNITUDE)
        if bad.any():
            sample = int(np.nonzero(bad.any(axis=(0, 2)))[0][0])  # the earliest time
            which, joint = (int(i[0]) for i in np.nonzero(bad[:, sample, :]))
            _refuse(trajectory, key, which, joint, float(chunk[sample]), float(values[which, sample, joint]), horizon)


def _refuse(trajectory: Trajectory, key: str, which: int, joint: int, t: float, value: float, horizon: float):
    name = ("q", "q'", "q''")[which]
    expected = (f"a reference whose q, q' and q'' are finite (magnitude at most {MAGNITUDE:g}) at every time "
                f"simulated in [0, {horizon:g}] s")
    found = f"{name} = {value:.4g} at t = {t:.6g} s"
    if isinstance(trajectory, Expression):
        raise ConfigError(f"{key}.q[{joint + 1}]", expected, f"{trajectory.formulas[joint]}: {found}")
    raise ConfigError(key, expected, f"joint {joint + 1}: {found}")


@dataclass(frozen=True, eq=False)
class FunctionTrajectory(Trajectory):
    """A trajectory from Python: ``fn(t)`` returns n CasADi expressions of ``t`` (use casadi math)."""

    n_joints: int
    fn: object

    @property
    def n(self) -> int:
        return self.n_joints

    def position(self, t):
        value = self.fn(t)
        q = ca.vertcat(*value) if isinstance(value, (list, tuple)) else ca.vertcat(value)
        if q.shape[0] != self.n_joints:
            raise ConfigError("trajectory", f"{self.n_joints} expressions", q.shape[0])
        return q

__all__ = ["COMMENSURATE_DENOMINATOR", "COMMENSURATE_TOLERANCE", "Trajectory", "Sinusoids", "common_period",
           "paper_trajectory", "Quintic", "Waypoints", "parse_formula", "Expression",
           "check_finite", "FunctionTrajectory"]

"""What a simulation run looks like: horizon, step, initial state, payloads, limits, disturbance."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal, Sequence

import numpy as np

from .errors import ConfigError
from .robot import Friction
from .schema import Fraction, NonNegative, NonNegativeInt, Positive, check_length, require

MAX_STEPS = 10**8  # plant steps of one run: 10^8 take about 15 s, and a chunked run needs no more memory
MAX_SUBSTEPS = 10**5  # plant steps per control period
MAX_PERIODS = 10**8  # control periods of one run

SampledVelocity = Literal["measured", "finite_difference"]
"""What the sampled controller uses as velocity: the measured signal or a finite difference."""
FROM_ROBOT = "robot"
"""The value of ``velocity_limits`` / ``position_limits`` that takes them from the robot file
(``with_robot_defaults`` resolves it)."""


@dataclass(frozen=True)
class Disturbance:
    """Bounded disturbance u_d,i(t) = bias_i + amplitude_i sin(frequency_i t + phase_i), N m."""

    bias: tuple[float, ...]
    amplitude: tuple[float, ...]
    frequency: tuple[float, ...]
    phase: tuple[float, ...]

    @property
    def n(self) -> int:
        return len(self.bias)


@dataclass(frozen=True)
class Sampling:
    """A digital controller: it samples at ``rate`` Hz and holds its torque (zero-order hold)
    until the next sample, while the plant integrates at the scenario's ``dt``.

    ``delay``: the torque computed at one sample is applied at the next (one-sample computation
    delay; zero torque before the first). ``velocity``: "measured" (the velocity signal, with its
    noise) or "finite_difference" of the sampled (noisy) positions.
    """

    rate: float
    delay: bool = False
    velocity: SampledVelocity = "measured"

    def __post_init__(self) -> None:
        require("scenario.sampling.rate", Positive, self.rate)
        require("scenario.sampling.velocity", SampledVelocity, self.velocity)


@dataclass(frozen=True)
class Noise:
    """White Gaussian measurement noise at every sample (standard deviations per joint), seeded."""

    position_std: tuple[float, ...]
    velocity_std: tuple[float, ...]
    seed: int = 0

    def __post_init__(self) -> None:
        for key in ("position_std", "velocity_std"):
            require(f"scenario.noise.{key}", list[NonNegative], list(getattr(self, key)))
        require("scenario.noise.seed", NonNegativeInt, self.seed)

    @property
    def active(self) -> bool:
        return any(v > 0 for v in self.position_std + self.velocity_std)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment.

    ``payload`` and ``payload_nominal`` are defaults: both are run-time inputs of the compiled
    simulator, so a payload sweep never recompiles. The limits hold when every peak |u_i| is
    at most ``torque_limits_i * (1 + torque_tolerance)``; a campaign holds the designs it searches
    to ``torque_limits_i * (1 - torque_margin)`` instead (headroom kept free), see
    ``allowed_torque``. ``tail_start`` (default: half the horizon)
    opens the window over which the ultimate bound is estimated. A run whose position error
    exceeds ``divergence_limit`` rad is stopped there and reported as diverged.

    The limits a robot enforces beyond torque are requirements when stated (None: none):
    ``velocity_limits`` (rad/s per joint: every |q'_i| at the steps at most its limit),
    ``torque_rate_limit`` (N m/s per joint: the applied torque's change between consecutive
    steps over the step, see ``sim.closed_loop.advance_state``) and ``position_limits``
    ((lower, upper) rad per joint, infinite for none: q_i within them at every step).
    ``velocity_limits`` and ``position_limits`` may be ``"robot"`` (FROM_ROBOT): the robot
    file's, resolved by ``with_robot_defaults``. They are held exactly: the torque's
    tolerance and margin (which forgive a published design's rounded gains, and keep headroom
    for a searched one's) do not apply to them.
    """

    horizon: float = 10.0
    dt: float = 1e-3
    q0: tuple[float, ...] | None = None
    v0: tuple[float, ...] | None = None
    payload: float = 1.0
    payload_nominal: float = 0.5
    torque_limits: tuple[float, ...] | None = None
    torque_tolerance: float = 0.0
    torque_margin: float = 0.0
    saturate: bool = False
    tail_start: float | None = None
    disturbance: Disturbance | None = None
    divergence_limit: float = 100.0
    sampling: Sampling | None = None
    noise: Noise | None = None
    friction: Friction | None = None  # the plant's friction, overriding the robot data's
    velocity_limits: tuple[float, ...] | Literal["robot"] | None = None
    torque_rate_limit: tuple[float, ...] | None = None
    position_limits: tuple[tuple[float, float], ...] | Literal["robot"] | None = None

    def __post_init__(self) -> None:
        for key in ("horizon", "dt", "divergence_limit"):
            require(f"scenario.{key}", Positive, getattr(self, key))
        for key in ("payload", "payload_nominal"):
            require(f"scenario.{key}", NonNegative, getattr(self, key))
        require("scenario.torque_tolerance", Fraction, self.torque_tolerance)
        require("scenario.torque_margin", Fraction, self.torque_margin)
        if not self.torque_margin < 1:
            raise ConfigError("scenario.torque_margin", "a fraction in [0, 1) of each limit kept free", self.torque_margin)
        if self.torque_limits is not None:
            require("scenario.torque_limits", list[Positive], list(self.torque_limits))
        if self.dt > self.horizon:
            raise ConfigError("scenario.dt", f"a step no longer than the horizon {self.horizon}", self.dt)
        if self.tail_start is not None:
            require("scenario.tail_start", NonNegative, self.tail_start)
            if not self.tail_start < self.horizon:
                raise ConfigError("scenario.tail_start", f"a time in [0, {self.horizon})", self.tail_start)
        if self.saturate and self.torque_limits is None:
            raise ConfigError("scenario.saturate", "torque_limits to saturate at", None)
        if self.noise is not None and self.noise.active and self.sampling is None:
            raise ConfigError("scenario.noise", "a [scenario.sampling] table: noise enters at the controller's samples")
        if self.sampling is not None:
            self._check_sampling()
        self._check_steps()
        self._check_motion_limits()

    def _check_motion_limits(self) -> None:
        """Positive velocity and torque-rate limits; position limits lower < upper (not NaN)."""
        if self.velocity_limits is not None and self.velocity_limits != FROM_ROBOT:
            require("scenario.velocity_limits", list[Positive], list(self.velocity_limits),
                    '"robot" or a list of positive rad/s, one per joint')
        if self.torque_rate_limit is not None:
            require("scenario.torque_rate_limit", list[Positive], list(self.torque_rate_limit),
                    "a list of positive N m/s, one per joint")
        if self.position_limits is not None and self.position_limits != FROM_ROBOT:
            expected = '"robot" or a list of [lower, upper] pairs in rad (lower < upper), one per joint'
            if isinstance(self.position_limits, str):
                raise ConfigError("scenario.position_limits", expected, self.position_limits)
            for i, pair in enumerate(self.position_limits, 1):
                if (isinstance(pair, str) or len(pair) != 2 or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                                    for v in pair) or not pair[0] < pair[1]):
                    raise ConfigError(f"scenario.position_limits[{i}]", "[lower, upper] in rad with lower < upper",
                                      list(pair) if not isinstance(pair, str) else pair)

    def required_limits(self) -> tuple[str, ...]:
        """The limits beyond torque the scenario requires, by metric name (``sim.closed_loop.METRICS``):
        "velocity", "torque_rate", "position".

        Returns
        -------
        tuple of str
            The metrics the requirements need computed.
        """
        stated = (("velocity", self.velocity_limits), ("torque_rate", self.torque_rate_limit),
                  ("position", self.position_limits))
        return tuple(name for name, value in stated if value is not None)

    def allowed_torque(self, searched: bool = False) -> tuple[float, ...] | None:
        """The largest peak |u_i| each joint may reach: its limit times (1 + torque_tolerance) for
        a given design (simulated, certified, or a campaign's baseline, whose rounded digits the
        tolerance forgives), times (1 - torque_margin) for a design a campaign searched.

        Parameters
        ----------
        searched : bool
            Whether the design is one a campaign searched.

        Returns
        -------
        tuple of float or None
            N m per joint; None without torque limits.
        """
        if self.torque_limits is None:
            return None
        factor = 1.0 - self.torque_margin if searched else 1.0 + self.torque_tolerance
        return tuple(limit * factor for limit in self.torque_limits)

    def _check_sampling(self) -> None:
        """A control period of whole plant steps, at least one and at most MAX_SUBSTEPS."""
        period = 1.0 / self.sampling.rate  # inf for a subnormal rate
        ratio = period / self.dt
        if not ratio >= 1 - 1e-9:
            raise ConfigError("scenario.sampling.rate", f"a control period no shorter than scenario.dt = "
                              f"{self.dt:g} s, i.e. at most {1 / self.dt:g} Hz", self.sampling.rate)
        if not ratio <= MAX_SUBSTEPS + 0.5:
            raise ConfigError("scenario.sampling.rate", f"at most {MAX_SUBSTEPS:g} plant steps of scenario.dt = "
                              f"{self.dt:g} s per control period, i.e. at least {1 / (MAX_SUBSTEPS * self.dt):g} Hz",
                              self.sampling.rate)
        if abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ConfigError("scenario.dt", f"a whole fraction of the control period {period:g} s "
                              "(the plant integrates in whole steps between samples)", self.dt)

    def _check_steps(self) -> None:
        """At most MAX_STEPS plant steps (and MAX_PERIODS control periods): the arithmetic of
        ``steps`` stays exact, and a run ends in reasonable time."""
        steps = self.horizon / self.dt  # inf (or an overflow) for absurd values
        if not steps <= MAX_STEPS:
            raise ConfigError("scenario.horizon", f"at most {MAX_STEPS:g} plant steps of scenario.dt = {self.dt:g} s, "
                              f"i.e. a horizon of at most {MAX_STEPS * self.dt:g} s", self.horizon)
        if self.sampling is None:
            return
        if not self.horizon * self.sampling.rate <= MAX_PERIODS:
            raise ConfigError("scenario.horizon", f"at most {MAX_PERIODS:g} control periods of "
                              f"{1 / self.sampling.rate:g} s, i.e. a horizon of at most "
                              f"{MAX_PERIODS / self.sampling.rate:g} s", self.horizon)
        if self.periods * self.substeps > MAX_STEPS:  # a horizon shorter than one long period is one period
            raise ConfigError("scenario.horizon", f"at most {MAX_STEPS:g} plant steps: {self.periods} control "
                              f"period(s) of {self.substeps} steps of scenario.dt = {self.dt:g} s", self.horizon)

    @property
    def steps(self) -> int:
        """Number of fixed plant steps; the horizon is rounded to a whole number of steps."""
        if self.sampling is not None:
            return self.periods * self.substeps
        return max(1, round(self.horizon / self.dt))

    @property
    def periods(self) -> int:
        """Number of control periods (sampled-data scenarios)."""
        return max(1, round(self.horizon * self.sampling.rate))

    @property
    def substeps(self) -> int:
        """Plant steps per control period (sampled-data scenarios)."""
        return max(1, round(1.0 / (self.sampling.rate * self.dt)))

    @property
    def plant_dt(self) -> float:
        return 1.0 / (self.sampling.rate * self.substeps) if self.sampling is not None else self.dt

    @property
    def realistic(self) -> bool:
        """True when the controller is sampled (the sampled-data simulator is used)."""
        return self.sampling is not None

    def noise_matrix(self, n: int, seed: int | None = None) -> np.ndarray:
        """The (2n x periods) measurement noise of one run: row i < n on q_i, row n + i on q_i'."""
        if self.noise is None or not self.noise.active:
            return np.zeros((2 * n, self.periods))
        rng = np.random.default_rng(self.noise.seed if seed is None else seed)
        std = np.concatenate([self.noise.position_std, self.noise.velocity_std])[:, None]
        return rng.standard_normal((2 * n, self.periods)) * std

    @property
    def tail_time(self) -> float:
        return 0.5 * self.horizon if self.tail_start is None else self.tail_start

    def check_joints(self, n: int) -> None:
        """Check every per-joint vector has n entries (the one place this is checked)."""
        vectors = [(key, getattr(self, key)) for key in ("q0", "v0", "torque_limits", "torque_rate_limit")]
        for key in ("velocity_limits", "position_limits"):
            if getattr(self, key) != FROM_ROBOT:
                vectors.append((key, getattr(self, key)))
        for table, keys in (("noise", ("position_std", "velocity_std")), ("friction", ("viscous", "coulomb")),
                            ("disturbance", ("bias", "amplitude", "frequency", "phase"))):
            part = getattr(self, table)
            if part is not None:
                vectors += [(f"{table}.{key}", getattr(part, key)) for key in keys]
        for key, value in vectors:
            if value is not None:
                check_length(f"scenario.{key}", value, n)


def plant_friction(robot, scenario: Scenario) -> Friction | None:
    """The friction the plant has: the scenario's when it states one, else the robot's.

    Parameters
    ----------
    robot : Robot
        The robot, with its ``friction`` (or None).
    scenario : Scenario
        The scenario, with its ``friction`` (or None).

    Returns
    -------
    Friction or None
        The plant's friction; None for none.
    """
    return scenario.friction if scenario.friction is not None else robot.friction


def with_robot_defaults(scenario: Scenario, robot) -> Scenario:
    """The scenario with the torque limits it leaves out taken from the robot (a URDF arm's
    effort limits), and ``velocity_limits`` / ``position_limits = "robot"`` replaced by the
    robot file's; the friction is the robot's unless the scenario states one (plant_friction).

    Parameters
    ----------
    scenario : Scenario
        The scenario as read.
    robot : Robot
        The robot; a URDF or MJCF arm has ``effort_limits`` (N m), ``velocity_limits``
        (rad/s) and ``position_limits`` ((lower, upper) rad per joint).

    Returns
    -------
    Scenario
        The scenario, with the robot's torque limits when it states none and the robot's
        velocity and position limits where it asks for them; a robot without the limits asked
        for is a ConfigError naming the key.
    """
    changes: dict = {}
    limits = getattr(robot, "effort_limits", None)
    if scenario.torque_limits is None and limits is not None:
        changes["torque_limits"] = tuple(limits)
    name = getattr(robot, "name", "the robot")
    if scenario.velocity_limits == FROM_ROBOT:
        velocity = getattr(robot, "velocity_limits", None)
        if velocity is None:
            raise ConfigError("scenario.velocity_limits", f"a list of rad/s per joint: {name} has no joint velocity "
                              'limits to take ("robot" reads a URDF\'s <limit velocity> on every joint)', FROM_ROBOT)
        changes["velocity_limits"] = tuple(float(v) for v in velocity)
    if scenario.position_limits == FROM_ROBOT:
        position = getattr(robot, "position_limits", None)
        if not position:
            raise ConfigError("scenario.position_limits", f"a list of [lower, upper] pairs in rad: {name} has no "
                              'joint position limits to take ("robot" reads a URDF\'s or MJCF\'s joint ranges)',
                              FROM_ROBOT)
        changes["position_limits"] = tuple((float(lo), float(hi)) for lo, hi in position)
    return replace(scenario, **changes) if changes else scenario


def shown_limits(scenario: Scenario, robot) -> tuple[Scenario, dict[str, str | None]]:
    """The scenario with the velocity and position limits it leaves out taken from the robot
    file (a URDF's velocity limits, a URDF's or MJCF's joint ranges when one is finite), so a
    run reports them (``gainbench simulate``), and where each comes from: informational, for a
    single run; a campaign requires only what its scenario states.

    Parameters
    ----------
    scenario : Scenario
        The scenario as read (its "robot" values resolved).
    robot : Robot
        The robot.

    Returns
    -------
    scenario : Scenario
        With the robot's limits where it states none.
    sources : dict
        "velocity" and "position": "scenario", "robot" or None (no limits).
    """
    scenario = with_robot_defaults(scenario, robot)
    changes: dict = {}
    sources: dict[str, str | None] = {"velocity": "scenario", "position": "scenario"}
    if scenario.velocity_limits is None:
        velocity = getattr(robot, "velocity_limits", None)
        sources["velocity"] = None if velocity is None else "robot"
        if velocity is not None:
            changes["velocity_limits"] = tuple(float(v) for v in velocity)
    if scenario.position_limits is None:
        position = tuple(getattr(robot, "position_limits", None) or ())
        finite = any(math.isfinite(bound) for pair in position for bound in pair)
        sources["position"] = "robot" if finite else None
        if finite:
            changes["position_limits"] = tuple((float(lo), float(hi)) for lo, hi in position)
    return (replace(scenario, **changes) if changes else scenario), sources


@dataclass(frozen=True)
class LimitMiss:
    """A joint past its limit: ``joint`` counted from 0, the value it reached, the limit, and the
    relative miss (0.42: 42 % past it)."""

    joint: int
    value: float
    limit: float
    relative: float


def limit_misses(values: Sequence[float], limits: Sequence[float] | None) -> tuple[LimitMiss, ...]:
    """The joints whose peak passes its limit (a peak that is not a number is no proof the
    limit held: a miss whose relative size is inf): the one rule for velocity, torque rate
    and torque alike.

    Parameters
    ----------
    values : sequence of float
        The peaks per joint (|q'_i| in rad/s, |u_i'| in N m/s, ...).
    limits : sequence of float or None
        The limit per joint; None for none.

    Returns
    -------
    tuple of LimitMiss
        Empty when every joint held (or there are no limits).
    """
    if limits is None:
        return ()
    out = []
    for joint, (value, limit) in enumerate(zip(values, limits)):
        if math.isnan(value):
            out.append(LimitMiss(joint, value, limit, math.inf))
        elif value > limit:
            out.append(LimitMiss(joint, value, limit, value / limit - 1.0))
    return tuple(out)


def position_misses(lowest: Sequence[float], highest: Sequence[float],
                    limits: Sequence[tuple[float, float]] | None) -> tuple[LimitMiss, ...]:
    """The joints whose range [lowest, highest] leaves its position limits: the value is the
    one past its bound, the relative miss the distance past it over the range's width (over
    1 rad when a bound is infinite); a NaN range is a miss of relative size inf.

    Parameters
    ----------
    lowest, highest : sequence of float
        min q_i and max q_i over the run (rad).
    limits : sequence of (float, float) or None
        (lower, upper) per joint, rad; None for none.

    Returns
    -------
    tuple of LimitMiss
        One per joint out of range (the larger of its two misses); empty when none is.
    """
    if limits is None:
        return ()
    out = []
    for joint, (low, high, (lower, upper)) in enumerate(zip(lowest, highest, limits)):
        width = upper - lower if math.isfinite(upper - lower) else 1.0
        if math.isnan(low) or math.isnan(high):
            out.append(LimitMiss(joint, math.nan, lower, math.inf))
            continue
        below, above = lower - low, high - upper
        if below > 0 or above > 0:
            out.append(LimitMiss(joint, low, lower, below / width) if below >= above else
                       LimitMiss(joint, high, upper, above / width))
    return tuple(out)

def starting_state(scenario: Scenario, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Where a run starts: the scenario's q0 and v0, each at rest at 0 when it leaves them out.

    The one home of this default: the simulator, the numpy reference and every certificate
    (through ``initial_error``) start from it.

    Parameters
    ----------
    scenario : Scenario
        The run.
    n : int
        The number of joints.

    Returns
    -------
    tuple of numpy.ndarray
        (q(0), q'(0)), each of length n, in rad and rad/s.
    """
    q0 = np.zeros(n) if scenario.q0 is None else np.asarray(scenario.q0, float)
    v0 = np.zeros(n) if scenario.v0 is None else np.asarray(scenario.v0, float)
    return q0, v0


def initial_error(trajectory, scenario: Scenario, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The tracking error at t = 0: the reference at 0 minus ``starting_state``.

    Parameters
    ----------
    trajectory : sim.trajectory.Trajectory
        The reference (anything with ``evaluate(times) -> (q_d, q_d', q_d'')``).
    scenario : Scenario
        The run.
    n : int
        The number of joints.

    Returns
    -------
    tuple of numpy.ndarray
        (q~(0), q~'(0)) = (q_d(0) - q(0), q_d'(0) - q'(0)).
    """
    qd0, vd0, _ = trajectory.evaluate([0.0])
    q0, v0 = starting_state(scenario, n)
    return qd0[0] - q0, vd0[0] - v0


__all__ = ["MAX_STEPS", "SampledVelocity", "FROM_ROBOT", "Disturbance", "Sampling", "Noise", "Scenario",
           "plant_friction", "with_robot_defaults", "shown_limits", "LimitMiss", "limit_misses", "position_misses", "starting_state",
           "initial_error"]

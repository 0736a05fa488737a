"""What a simulation run looks like: horizon, step, initial state, payloads, limits, disturbance."""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ConfigError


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
class Scenario:
    """One closed-loop experiment.

    ``payload`` and ``payload_nominal`` are defaults: both are run-time inputs of the compiled
    simulator, so a payload sweep never recompiles. The limits hold when every peak |u_i| is
    at most ``torque_limits_i * (1 + torque_tolerance)``. ``tail_start`` (default: half the horizon)
    opens the window over which the ultimate bound is estimated. A run whose position error
    exceeds ``divergence_limit`` rad is stopped there and reported as diverged.
    """

    horizon: float = 10.0
    dt: float = 1e-3
    q0: tuple[float, ...] | None = None
    v0: tuple[float, ...] | None = None
    payload: float = 1.0
    payload_nominal: float = 0.5
    torque_limits: tuple[float, ...] | None = None
    torque_tolerance: float = 0.0
    saturate: bool = False
    tail_start: float | None = None
    disturbance: Disturbance | None = None
    divergence_limit: float = 100.0

    def __post_init__(self) -> None:
        for key in ("horizon", "dt", "divergence_limit"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"scenario.{key}", "a positive number", value)
        if self.dt > self.horizon:
            raise ConfigError("scenario.dt", f"a step no longer than the horizon {self.horizon}", self.dt)
        for key in ("payload", "payload_nominal"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"scenario.{key}", "a non-negative mass in kg", value)
        if self.tail_start is not None and not 0 <= self.tail_start < self.horizon:
            raise ConfigError("scenario.tail_start", f"a time in [0, {self.horizon})", self.tail_start)
        if self.torque_limits is not None and any(not (u > 0) for u in self.torque_limits):
            raise ConfigError("scenario.torque_limits", "positive torques in N m", list(self.torque_limits))
        if not (isinstance(self.torque_tolerance, (int, float)) and 0 <= self.torque_tolerance < 1):
            raise ConfigError("scenario.torque_tolerance", "a relative tolerance in [0, 1)", self.torque_tolerance)
        if self.saturate and self.torque_limits is None:
            raise ConfigError("scenario.saturate", "torque_limits to saturate at", None)

    @property
    def steps(self) -> int:
        """Number of fixed steps; the horizon is rounded to a whole number of steps."""
        return max(1, round(self.horizon / self.dt))

    @property
    def tail_time(self) -> float:
        return 0.5 * self.horizon if self.tail_start is None else self.tail_start

    def check_joints(self, n: int) -> None:
        """Check every per-joint vector has n entries."""
        for key in ("q0", "v0", "torque_limits"):
            value = getattr(self, key)
            if value is not None and len(value) != n:
                raise ConfigError(f"scenario.{key}", f"{n} values (one per joint)", list(value))
        if self.disturbance is not None:
            for key in ("bias", "amplitude", "frequency", "phase"):
                value = getattr(self.disturbance, key)
                if len(value) != n:
                    raise ConfigError(f"scenario.disturbance.{key}", f"{n} values (one per joint)", list(value))

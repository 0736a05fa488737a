"""Strict readers for the robot, trajectory and scenario tables of a TOML file.

Every missing key, unknown key or wrong value raises a ConfigError naming the key path and
what was expected; the caller adds the file name.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from .errors import ConfigError
from .robot import BUILTIN_ROBOTS, Friction, Link, PayloadMount, PointMass, RobotSpec, builtin_robot
from .scenario import Disturbance, Noise, Sampling, Scenario
from .trajectory import Expression, Quintic, Sinusoids, Trajectory, paper_trajectory

_REQUIRED = object()


class Table:
    """Reads one TOML table, remembering which keys were used, so unknown ones can be refused."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, Mapping):
            raise ConfigError(path, "a table", data)
        self.data, self.path, self.used = data, path, set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = _REQUIRED) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is _REQUIRED:
                raise ConfigError(self.key(name), "a value (the key is missing)")
            return default
        return self.data[name]

    def table(self, name: str, default: Any = _REQUIRED) -> "Table | None":
        value = self.raw(name, default)
        return None if value is None else Table(value, self.key(name))

    def tables(self, name: str) -> list["Table"]:
        value = self.raw(name, [])
        if not isinstance(value, list):
            raise ConfigError(self.key(name), "an array of tables", value)
        return [Table(item, f"{self.key(name)}[{i}]") for i, item in enumerate(value)]

    def number(self, name: str, default: Any = _REQUIRED, minimum: float | None = None, positive: bool = False) -> float:
        value = self.raw(name, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(self.key(name), "a finite number", value)
        if positive and not value > 0:
            raise ConfigError(self.key(name), "a positive number", value)
        if minimum is not None and value < minimum:
            raise ConfigError(self.key(name), f"a number >= {minimum}", value)
        return float(value)

    def integer(self, name: str, default: Any = _REQUIRED, minimum: int = 1) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ConfigError(self.key(name), f"a whole number >= {minimum}", value)
        return value

    def boolean(self, name: str, default: Any = _REQUIRED) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise ConfigError(self.key(name), "true or false", value)
        return value

    def string(self, name: str, default: Any = _REQUIRED, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str) or (choices is not None and value not in choices):
            raise ConfigError(self.key(name), f"one of {list(choices)}" if choices else "a string", value)
        return value

    def vector(self, name: str, length: int | None = None, default: Any = _REQUIRED, minimum: float | None = None) -> tuple[float, ...] | None:
        value = self.raw(name, default)
        if value is None:
            return None
        what = f"a list of {length} numbers" if length is not None else "a list of numbers"
        if not isinstance(value, list) or (length is not None and len(value) != length):
            raise ConfigError(self.key(name), what + (" (one per joint)" if length else ""), value)
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (minimum is not None and v < minimum):
                raise ConfigError(self.key(name), what + (f", each >= {minimum}" if minimum is not None else ""), value)
        return tuple(float(v) for v in value)

    def matrix(self, name: str, rows: int) -> tuple[tuple[float, ...], ...]:
        value = self.raw(name)
        if not isinstance(value, list) or len(value) != rows or not all(isinstance(r, list) for r in value):
            raise ConfigError(self.key(name), f"{rows} lists of numbers (one per joint)", value)
        for i, row in enumerate(value):
            for v in row:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"{self.key(name)}[{i}]", "finite numbers", row)
        return tuple(tuple(float(v) for v in row) for row in value)

    def finish(self) -> None:
        """Refuse keys nobody asked for (typos must not pass silently)."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ConfigError(self.key(unknown[0]), f"no such key here; known keys are {sorted(self.used)}", unknown[0])


def _link_number(table: Table, name: str, n: int) -> int:
    value = table.integer(name)
    if not 1 <= value <= n:
        raise ConfigError(table.key(name), f"a link number 1..{n}", value)
    return value - 1


def parse_friction(ft: Table | None, n: int) -> Friction | None:
    """A friction table (viscous, coulomb, smooth_velocity), of the robot or of a scenario."""
    if ft is None:
        return None
    friction = Friction(viscous=ft.vector("viscous", n, minimum=0.0), coulomb=ft.vector("coulomb", n, minimum=0.0),
                        smooth_velocity=ft.number("smooth_velocity", 0.0, minimum=0.0))
    ft.finish()
    return friction


def parse_robot(t: Table) -> RobotSpec:
    """``builtin = "paper_two_link"`` or explicit ``[[robot.links]]`` and friends."""
    if t.has("builtin"):
        name = t.string("builtin", choices=tuple(BUILTIN_ROBOTS))
        t.finish()
        return builtin_robot(name)
    links = []
    for lt in t.tables("links"):
        links.append(Link(length=lt.number("length", positive=True), mass=lt.number("mass", minimum=0.0),
                          com=lt.number("com", minimum=0.0), inertia=lt.number("inertia", minimum=0.0)))
        lt.finish()
    if not links:
        raise ConfigError(t.key("links"), "at least one [[robot.links]] table (or builtin = ...)")
    n = len(links)
    masses = []
    for pt in t.tables("point_masses"):
        masses.append(PointMass(link=_link_number(pt, "link", n), position=pt.number("position", minimum=0.0),
                                mass=pt.number("mass", minimum=0.0), name=pt.string("name", "")))
        pt.finish()
    payload = None
    pl = t.table("payload", None)
    if pl is not None:
        payload = PayloadMount(link=_link_number(pl, "link", n), position=pl.number("position", minimum=0.0))
        pl.finish()
    friction = parse_friction(t.table("friction", None), n)
    spec = RobotSpec(name=t.string("name", "custom"), links=tuple(links), point_masses=tuple(masses),
                     payload=payload, gravity=t.number("gravity", 9.81, minimum=0.0), friction=friction)
    t.finish()
    return spec


def parse_trajectory(t: Table, n: int) -> Trajectory:
    kind = t.string("kind", choices=("paper", "sinusoids", "quintic", "expression"))
    if kind == "paper":
        traj = paper_trajectory()
    elif kind == "sinusoids":
        traj = Sinusoids(offset=t.vector("offset", n), amplitude=t.matrix("amplitude", n),
                         frequency=t.matrix("frequency", n), phase=t.matrix("phase", n))
    elif kind == "quintic":
        traj = Quintic(start=t.vector("start", n), goal=t.vector("goal", n),
                       duration=t.number("duration", positive=True), t0=t.number("t0", 0.0, minimum=0.0))
    else:
        formulas = t.raw("q")
        if not isinstance(formulas, list) or len(formulas) != n or not all(isinstance(f, str) for f in formulas):
            raise ConfigError(t.key("q"), f"{n} formula strings in t (one per joint)", formulas)
        traj = Expression(tuple(formulas))
    t.finish()
    if traj.n != n:
        raise ConfigError(t.key("kind"), f"a trajectory for {n} joints", f"{kind} with {traj.n}")
    return traj


def parse_scenario(t: Table, n: int) -> Scenario:
    disturbance = None
    dt_ = t.table("disturbance", None)
    if dt_ is not None:
        zeros = [0.0] * n
        disturbance = Disturbance(bias=dt_.vector("bias", n, zeros), amplitude=dt_.vector("amplitude", n, zeros),
                                  frequency=dt_.vector("frequency", n, zeros), phase=dt_.vector("phase", n, zeros))
        dt_.finish()
    sampling = None
    st = t.table("sampling", None)
    if st is not None:
        sampling = Sampling(rate=st.number("rate", positive=True), delay=st.boolean("delay", False),
                            velocity=st.string("velocity", "measured", choices=("measured", "finite_difference")))
        st.finish()
    noise = None
    nt = t.table("noise", None)
    if nt is not None:
        noise = Noise(position_std=nt.vector("position_std", n, [0.0] * n, minimum=0.0),
                      velocity_std=nt.vector("velocity_std", n, [0.0] * n, minimum=0.0),
                      seed=nt.integer("seed", 0, minimum=0))
        nt.finish()
    friction = parse_friction(t.table("friction", None), n)
    scenario = Scenario(
        horizon=t.number("horizon", 10.0, positive=True), dt=t.number("dt", 1e-3, positive=True),
        q0=t.vector("q0", n, None), v0=t.vector("v0", n, None),
        payload=t.number("payload", 1.0, minimum=0.0), payload_nominal=t.number("payload_nominal", 0.5, minimum=0.0),
        torque_limits=t.vector("torque_limits", n, None), torque_tolerance=t.number("torque_tolerance", 0.0, minimum=0.0),
        saturate=t.boolean("saturate", False), tail_start=t.number("tail_start", None, minimum=0.0),
        disturbance=disturbance, divergence_limit=t.number("divergence_limit", 100.0, positive=True),
        sampling=sampling, noise=noise, friction=friction,
    )
    t.finish()
    return scenario

"""Planar serial arms described by data: links, point masses, a payload, gravity, friction.

Joint angles are relative (q_i is link i against link i-1), q_1 is measured from the horizontal
x axis and gravity acts along -y: the convention of the paper's Section V, where the arm at
q = 0 lies stretched out horizontally.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ConfigError


@dataclass(frozen=True)
class Link:
    """A rigid link: length, mass, centre-of-mass distance from its joint, inertia about the COM."""

    length: float
    mass: float
    com: float
    inertia: float


@dataclass(frozen=True)
class PointMass:
    """A lumped mass (motor, tool) fixed on a link at ``position`` metres from that link's joint."""

    link: int  # 0-based link index
    position: float
    mass: float
    name: str = ""


@dataclass(frozen=True)
class PayloadMount:
    """Where the payload sits; its mass is a run-time input (actual and nominal separately)."""

    link: int  # 0-based
    position: float


@dataclass(frozen=True)
class Friction:
    """Viscous F_d (diagonal) and Coulomb f_s terms of model (1).

    Coulomb friction is ``coulomb_i * sign(v_i)``, or ``coulomb_i * tanh(v_i / smooth_velocity)``
    when ``smooth_velocity > 0`` (a smooth option that keeps the right-hand side Lipschitz).
    """

    viscous: tuple[float, ...]
    coulomb: tuple[float, ...]
    smooth_velocity: float = 0.0


@dataclass(frozen=True)
class RobotSpec:
    """A planar n-link revolute arm in a vertical plane."""

    name: str
    links: tuple[Link, ...]
    point_masses: tuple[PointMass, ...] = ()
    payload: PayloadMount | None = None
    gravity: float = 9.81
    friction: Friction | None = None

    @property
    def n(self) -> int:
        return len(self.links)

    def bodies(self, payload_mass):
        """(mass, link index, distance along link, inertia) of every body, the payload included
        with the given mass (a number or a CasADi symbol)."""
        out = [(link.mass, i, link.com, link.inertia) for i, link in enumerate(self.links)]
        out += [(pm.mass, pm.link, pm.position, 0.0) for pm in self.point_masses]
        if self.payload is not None:
            out.append((payload_mass, self.payload.link, self.payload.position, 0.0))
        return out

    def __post_init__(self) -> None:
        validate_robot(self)


def _positive(key: str, value: float, allow_zero: bool = False) -> None:
    ok = isinstance(value, (int, float)) and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ConfigError(key, "a non-negative number" if allow_zero else "a positive number", value)


def validate_robot(robot: RobotSpec) -> None:
    """Check physical sense: positive lengths and masses, masses on existing links."""
    if len(robot.links) == 0:
        raise ConfigError("robot.links", "at least one link", 0)
    for i, link in enumerate(robot.links):
        _positive(f"robot.links[{i}].length", link.length)
        _positive(f"robot.links[{i}].mass", link.mass, allow_zero=True)
        _positive(f"robot.links[{i}].inertia", link.inertia, allow_zero=True)
        if not (isinstance(link.com, (int, float)) and 0 <= link.com <= link.length):
            raise ConfigError(f"robot.links[{i}].com", f"a distance in [0, {link.length}]", link.com)
    for j, pm in enumerate(robot.point_masses):
        if not (isinstance(pm.link, int) and 0 <= pm.link < robot.n):
            raise ConfigError(f"robot.point_masses[{j}].link", f"a link number 1..{robot.n}", pm.link + 1)
        _positive(f"robot.point_masses[{j}].mass", pm.mass, allow_zero=True)
        if not 0 <= pm.position <= robot.links[pm.link].length:
            raise ConfigError(f"robot.point_masses[{j}].position", "a distance along its link", pm.position)
    if robot.payload is not None:
        if not (isinstance(robot.payload.link, int) and 0 <= robot.payload.link < robot.n):
            raise ConfigError("robot.payload.link", f"a link number 1..{robot.n}", robot.payload.link + 1)
        if not 0 <= robot.payload.position <= robot.links[robot.payload.link].length:
            raise ConfigError("robot.payload.position", "a distance along its link", robot.payload.position)
    _positive("robot.gravity", robot.gravity, allow_zero=True)
    if robot.friction is not None:
        f = robot.friction
        for key, vec in (("viscous", f.viscous), ("coulomb", f.coulomb)):
            if len(vec) != robot.n:
                raise ConfigError(f"robot.friction.{key}", f"{robot.n} values (one per joint)", list(vec))
            for i, v in enumerate(vec):
                _positive(f"robot.friction.{key}[{i}]", v, allow_zero=True)
        _positive("robot.friction.smooth_velocity", f.smooth_velocity, allow_zero=True)


def paper_two_link() -> RobotSpec:
    """The planar elbow manipulator of the paper's Section V.

    l1 = l2 = 1 m, m1 = m2 = 1 kg at mid-links, I1 = I2 = 0.0833 kg m^2, motor 2 of 0.5 kg at
    the elbow, payload at the distal end of link 2, g = 9.81 m/s^2, no friction.
    """
    link = Link(length=1.0, mass=1.0, com=0.5, inertia=0.0833)
    return RobotSpec(
        name="paper_two_link",
        links=(link, link),
        point_masses=(PointMass(link=0, position=1.0, mass=0.5, name="motor 2"),),
        payload=PayloadMount(link=1, position=1.0),
        gravity=9.81,
    )


BUILTIN_ROBOTS = {"paper_two_link": paper_two_link}


def builtin_robot(name: str) -> RobotSpec:
    """A named built-in robot."""
    try:
        return BUILTIN_ROBOTS[name]()
    except KeyError:
        raise ConfigError("robot.builtin", f"one of {sorted(BUILTIN_ROBOTS)}", name) from None

"""Planar serial arms described by data: links, point masses, a payload, gravity, friction.

Joint angles are relative (q_i is link i against link i-1), q_1 is measured from the horizontal
x axis and gravity acts along -y: the convention of the paper's Section V, where the arm at
q = 0 lies stretched out horizontally.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .errors import ConfigError
from .schema import NonNegative, Positive, at_most, check_length, require

# Physical plausibility: generous limits no planar arm comes near, which keep every product of
# the model (M(q), g(q), their bounds) many orders of magnitude from overflowing.
LENGTH_MAX = 100.0
"""m: the longest link, and the farthest a body sits along one."""
MASS_MAX = 1e5
"""kg: the heaviest body (link, point mass, payload): 100 t."""
INERTIA_MAX = 1e8
"""kg m^2: the largest link inertia about its centre of mass (a 100 m, 100 t rod has 8.3e7)."""
GRAVITY_MAX = 1e3
"""m/s^2: about 100 g."""
Length = at_most(Positive, LENGTH_MAX)
Distance = at_most(NonNegative, LENGTH_MAX)
Mass = at_most(NonNegative, MASS_MAX)
Inertia = at_most(NonNegative, INERTIA_MAX)
Gravity = at_most(NonNegative, GRAVITY_MAX)
Armature = at_most(NonNegative, INERTIA_MAX)
"""kg m^2: a joint's reflected rotor inertia (armature), added to M's diagonal."""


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
    """A planar n-link revolute arm in a vertical plane.

    ``armature``: the reflected rotor inertia of each joint (kg m^2), added to M's diagonal in
    the plant and the nominal model alike; None for none.
    """

    name: str
    links: tuple[Link, ...]
    point_masses: tuple[PointMass, ...] = ()
    payload: PayloadMount | None = None
    gravity: float = 9.81
    friction: Friction | None = None
    armature: tuple[float, ...] | None = None

    @property
    def n(self) -> int:
        return len(self.links)

    @property
    def effort_limits(self) -> None:
        """A planar arm's data has no actuator limits: the scenario states them."""
        return None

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


@runtime_checkable
class Robot(Protocol):
    """What every robot type offers the simulator and the certificate: a planar RobotSpec and a
    URDF arm (sim.urdf.UrdfArm) alike. Its dynamics come from ``sim.dynamics.build_dynamics``,
    which dispatches on the type (``sim.dynamics.model_terms``)."""

    name: str

    @property
    def n(self) -> int:
        """Number of joints."""

    @property
    def payload(self) -> object | None:
        """Where the payload sits (None: no payload mount); its mass is a run-time input."""

    @property
    def friction(self) -> Friction | None:
        """The plant's joint friction, unless the scenario states its own."""

    @property
    def effort_limits(self) -> tuple[float, ...] | None:
        """Torque limits per joint (N m) when the robot's data states them."""

    @property
    def armature(self) -> tuple[float, ...] | None:
        """Reflected rotor inertia per joint (kg m^2) added to M's diagonal; None for none."""


def validate_robot(robot: RobotSpec) -> None:
    """Check physical sense: finite non-negative data within the plausibility limits (LENGTH_MAX,
    MASS_MAX, INERTIA_MAX, GRAVITY_MAX), positive lengths, every mass on an existing link and
    within its length, one friction value per joint. Link numbers in messages count from 1, as in
    the files.

    Parameters
    ----------
    robot : RobotSpec
        The robot to check; raises ConfigError on the first bad value.
    """
    if len(robot.links) == 0:
        raise ConfigError("robot.links", "at least one link", 0)
    for i, link in enumerate(robot.links, start=1):
        require(f"robot.links[{i}].length", Length, link.length)
        require(f"robot.links[{i}].mass", Mass, link.mass)
        require(f"robot.links[{i}].inertia", Inertia, link.inertia)
        require(f"robot.links[{i}].com", Distance, link.com)
        if not link.com <= link.length:
            raise ConfigError(f"robot.links[{i}].com", f"a distance in [0, {link.length}]", link.com)
    for j, pm in enumerate(robot.point_masses, start=1):
        _on_a_link(robot, f"robot.point_masses[{j}]", pm.link, pm.position)
        require(f"robot.point_masses[{j}].mass", Mass, pm.mass)
    if robot.payload is not None:
        _on_a_link(robot, "robot.payload", robot.payload.link, robot.payload.position)
    require("robot.gravity", Gravity, robot.gravity)
    if robot.friction is not None:
        check_friction(robot.friction, robot.n)
    check_armature(robot.armature, robot.n)


def check_armature(armature: tuple[float, ...] | None, n: int) -> None:
    """None, or one finite rotor inertia per joint in [0, INERTIA_MAX] kg m^2.

    Parameters
    ----------
    armature : tuple of float or None
        The reflected rotor inertias (kg m^2); raises ConfigError on a wrong length or value.
    n : int
        The number of joints.
    """
    if armature is None:
        return
    check_length("robot.armature", armature, n, "rotor inertias (kg m^2, one per joint)")
    require("robot.armature", list[Armature], list(armature))


def check_friction(friction: Friction, n: int) -> None:
    """One non-negative viscous and Coulomb value per joint, a non-negative smoothing velocity.

    Parameters
    ----------
    friction : Friction
        The friction to check; raises ConfigError on the first bad value.
    n : int
        The number of joints.
    """
    for key, vec in (("viscous", friction.viscous), ("coulomb", friction.coulomb)):
        check_length(f"robot.friction.{key}", vec, n)
        require(f"robot.friction.{key}", list[NonNegative], list(vec))
    require("robot.friction.smooth_velocity", NonNegative, friction.smooth_velocity)


def armature_line(armature: tuple[float, ...]) -> str:
    """The line a robot's description gives its armature (the report's set-up page).

    Parameters
    ----------
    armature : tuple of float
        The rotor inertias, kg m^2 per joint.

    Returns
    -------
    str
        The indented line.
    """
    return f"  armature (rotor inertia on M's diagonal): {list(armature)} kg m^2"


def _on_a_link(robot: RobotSpec, key: str, link: int, position: float) -> None:
    """A body on link ``link`` (0-based) at ``position``: the link exists and is long enough."""
    if not (isinstance(link, int) and 0 <= link < robot.n):
        raise ConfigError(f"{key}.link", f"a link number 1..{robot.n}", link + 1 if isinstance(link, int) else link)
    require(f"{key}.position", Distance, position)
    if not position <= robot.links[link].length:
        raise ConfigError(f"{key}.position", f"a distance along its link, in [0, {robot.links[link].length}]", position)


def paper_two_link() -> RobotSpec:
    """The planar elbow manipulator of the paper's Section V.

    l1 = l2 = 1 m, m1 = m2 = 1 kg at mid-links, I1 = I2 = 0.0833 kg m^2, motor 2 of 0.5 kg at
    the elbow, payload at the distal end of link 2, g = 9.81 m/s^2, no friction.

    Returns
    -------
    RobotSpec
        The two-link arm.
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
    """A named built-in robot.

    Parameters
    ----------
    name : str
        A key of ``BUILTIN_ROBOTS``; another raises ConfigError.

    Returns
    -------
    RobotSpec
        The robot.
    """
    try:
        return BUILTIN_ROBOTS[name]()
    except KeyError:
        raise ConfigError("robot.builtin", f"one of {sorted(BUILTIN_ROBOTS)}", name) from None

__all__ = ["LENGTH_MAX", "MASS_MAX", "INERTIA_MAX", "GRAVITY_MAX", "Length", "Distance", "Mass", "Inertia",
           "Gravity", "Armature", "Link", "PointMass", "PayloadMount", "Friction", "RobotSpec", "Robot",
           "validate_robot", "check_friction", "check_armature", "armature_line", "paper_two_link", "BUILTIN_ROBOTS",
           "builtin_robot"]

"""The robot, trajectory and scenario tables of a TOML file, declared once as pydantic models.

Every model refuses unknown keys and wrong values (``sim.schema.validate`` turns the first
problem into a ConfigError naming the key path) and builds the frozen domain object it describes
(``build``). The physical checks a schema cannot state (a centre of mass within its link, a mass
on an existing link, one value per joint, ...) live once, with those objects: ``validate_robot``,
``Scenario`` and the trajectories.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import AfterValidator, Discriminator, Field, Tag, model_serializer, model_validator

from .robot import (BUILTIN_ROBOTS, Armature, Distance, Friction, Gravity, Inertia, Length, Link, Mass, PayloadMount,
                    PointMass, Robot, RobotSpec, builtin_robot)
from .scenario import FROM_ROBOT, Disturbance, Noise, SampledVelocity, Sampling, Scenario, with_robot_defaults
from .schema import INT_MAX, Finite, Fraction, Label, NonNegative, Pair, Positive, Seed, Strict
from .mjcf import load_mjcf_arm
from .urdf import URDF_BUILTINS, UrdfArm, builtin_arm, load_urdf_arm
from .trajectory import Expression, Quintic, Sinusoids, Trajectory, Waypoints, paper_trajectory

PerJoint = list[Finite]
LinkNumber = Annotated[int, Field(ge=1, le=INT_MAX, description="link number, counted from 1 at the base")]


class ArmatureKey(Strict):
    """The ``armature`` key every [robot] table has. Left out of the table's data when absent, so
    a file without it means (and hashes: a campaign's config_hash, a baseline's content) what it
    did before the key existed."""

    armature: list[Armature] | None = Field(
        None, description="reflected rotor inertia per joint, kg m^2 (>= 0, one per joint, at most 1e8): added to "
        "M's diagonal in the plant and the nominal model alike (MuJoCo's joint armature; default none)")

    def rotor_inertias(self) -> tuple[float, ...] | None:
        """The armature as the robot records it.

        Returns
        -------
        tuple of float or None
            kg m^2 per joint; None when the key is absent.
        """
        return None if self.armature is None else tuple(self.armature)

    @model_serializer(mode="wrap")
    def _without_absent_armature(self, handler):
        data = handler(self)
        if self.armature is None and isinstance(data, dict):
            data.pop("armature", None)
        return data


# ----- robot -----------------------------------------------------------------------------------

class LinkTable(Strict):
    """One [[robot.links]] table: a rigid link."""

    length: Length = Field(description="joint to joint, m (at most 100)")
    mass: Mass = Field(description="kg (at most 1e5)")
    com: Distance = Field(description="distance of the centre of mass from the link's joint, m")
    inertia: Inertia = Field(description="about the centre of mass, kg m^2 (at most 1e8)")

    def build(self) -> Link:
        return Link(self.length, self.mass, self.com, self.inertia)


class PointMassTable(Strict):
    """One [[robot.point_masses]] table: a lumped mass (motor, tool) fixed on a link."""

    link: LinkNumber
    position: Distance = Field(description="distance along the link from its joint, m")
    mass: Mass = Field(description="kg (at most 1e5)")
    name: str = ""

    def build(self) -> PointMass:
        return PointMass(link=self.link - 1, position=self.position, mass=self.mass, name=self.name)


class PayloadTable(Strict):
    """[robot.payload]: where the payload sits (its mass is the scenario's)."""

    link: LinkNumber
    position: Distance = Field(description="distance along the link from its joint, m")

    def build(self) -> PayloadMount:
        return PayloadMount(link=self.link - 1, position=self.position)


class FrictionTable(Strict):
    """Viscous and Coulomb joint friction, of the robot or of a scenario's plant."""

    viscous: list[NonNegative] = Field(description="F_d per joint, N m s/rad")
    coulomb: list[NonNegative] = Field(description="f_s per joint, N m")
    smooth_velocity: NonNegative = Field(0.0, description="rad/s: tanh(v / smooth_velocity) instead of sign(v); 0 = sign")

    def build(self) -> Friction:
        return Friction(tuple(self.viscous), tuple(self.coulomb), self.smooth_velocity)


def _planar_builtin(name: str) -> str:
    if name not in BUILTIN_ROBOTS:
        raise ValueError(f"one of {sorted(BUILTIN_ROBOTS)} (planar arms) or {sorted(URDF_BUILTINS)} (URDF arms of "
                         "example-robot-data)")  # its text is what was expected
    return name


class BuiltinRobotTable(ArmatureKey):
    """A planar robot by name: ``builtin = "paper_two_link"``, and optionally its armature."""

    builtin: Annotated[str, AfterValidator(_planar_builtin), Field(json_schema_extra={"enum": sorted(BUILTIN_ROBOTS)})]

    def build(self, folder: Path | None = None) -> RobotSpec:
        robot = builtin_robot(self.builtin)
        return robot if self.armature is None else replace(robot, armature=self.rotor_inertias())


class RobotDataTable(ArmatureKey):
    """A planar arm as data: links, point masses, payload mount, gravity, friction, armature."""

    name: str = "custom"
    gravity: Gravity = Field(9.81, description="m/s^2, acting along -y (at most 1e3)")
    links: list[LinkTable] = Field(description="from the base out", json_schema_extra={"minItems": 1})
    point_masses: list[PointMassTable] = []
    payload: PayloadTable | None = None
    friction: FrictionTable | None = None

    def build(self, folder: Path | None = None) -> RobotSpec:
        return RobotSpec(name=self.name, links=tuple(link.build() for link in self.links),
                         point_masses=tuple(pm.build() for pm in self.point_masses),
                         payload=self.payload.build() if self.payload else None, gravity=self.gravity,
                         friction=self.friction.build() if self.friction else None,
                         armature=self.rotor_inertias())


Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class UrdfPayloadTable(Strict):
    """[robot.payload] of a URDF or MJCF arm: a point mass on a link (its mass is the scenario's)."""

    link: str = Field(description="a link of the URDF (a body of the MJCF) that the arm's joints move, e.g. tool0")
    offset: Vector3 = Field([0.0, 0.0, 0.0], description="m, in that link's frame")


def _beside(file: str, folder: Path | None) -> Path:
    """A robot file's path: a relative one is taken from ``folder`` (the TOML file's)."""
    path = Path(file)
    return path if path.is_absolute() or folder is None else Path(folder) / path


class SerialArmTable(ArmatureKey):
    """The keys every [robot] table of a serial arm read from a robot file has (URDF, MJCF): the
    chain from base_link to tip_link, the joints held at 0, the payload mount, the friction and
    the armature."""

    name: Label | None = Field(None, description="default: the robot file's robot (model) name (the built-in arm's "
                               "name)")
    base_link: str | None = Field(None, description="the fixed link the chain starts at (default: the root link)")
    tip_link: str | None = Field(None, description="the link the chain ends at (default: the end of the only chain)")
    locked_joints: list[str] = Field([], description="movable joints held at 0 and merged (a gripper's fingers)")
    payload: UrdfPayloadTable | None = None
    friction: FrictionTable | None = Field(None, description="replaces the robot file's joint damping and friction")

    def arm_options(self) -> dict:
        """The keyword options of the arm readers (sim.urdf's arm_from_model) these keys give.

        Returns
        -------
        dict
            name, base_link, tip_link, locked, payload, friction and armature.
        """
        return dict(name=self.name, base_link=self.base_link, tip_link=self.tip_link,
                    locked=tuple(self.locked_joints),
                    payload=None if self.payload is None else (self.payload.link, tuple(self.payload.offset)),
                    friction=self.friction.build() if self.friction else None, armature=self.rotor_inertias())


def _one_source(table: "UrdfRobotTable") -> "UrdfRobotTable":
    if (table.builtin is None) == (table.urdf is None):
        raise ValueError("exactly one of builtin (a URDF arm of example-robot-data) and urdf (a URDF file)")
    return table


def _exactly_one_source(schema: dict) -> None:
    schema["oneOf"] = [{"required": ["builtin"]}, {"required": ["urdf"]}]


class UrdfRobotTable(SerialArmTable):
    """A serial arm from URDF: revolute and continuous joints from base_link to tip_link, fixed
    joints merged; ``builtin`` names an arm of the example-robot-data package (extra
    ``gainbench[robots]``), ``urdf`` a file (relative to this file)."""

    model_config = {**Strict.model_config, "json_schema_extra": _exactly_one_source}

    builtin: Literal[tuple(URDF_BUILTINS)] | None = None  # type: ignore[valid-type]
    urdf: str | None = Field(None, description="a URDF file, relative to the TOML file that names it")
    gravity: Vector3 = Field([0.0, 0.0, -9.81], description="m/s^2, a vector in the base link's frame")

    _source = model_validator(mode="after")(_one_source)

    def build(self, folder: Path | None = None) -> UrdfArm:
        """The arm; a relative ``urdf`` path is taken from ``folder`` (the TOML file's; default:
        the working directory)."""
        options = dict(self.arm_options(), gravity=tuple(self.gravity))
        if self.builtin is not None:
            return builtin_arm(self.builtin, **options)
        return load_urdf_arm(_beside(self.urdf, folder), **options)


class MjcfRobotTable(SerialArmTable):
    """A serial arm from MJCF (MuJoCo's format, compiled by the ``mujoco`` package: extra
    ``gainbench[mujoco]``): the hinge joints of the bodies from base_link (a body, default the
    world) to tip_link, bodies without a joint merged; the joints' damping and frictionloss are
    the plant's friction, their armature the robot's armature, the actuators' forcerange the
    torque limits (sim/mjcf.py)."""

    mjcf: str = Field(description="an MJCF file, relative to the TOML file that names it")
    gravity: Vector3 | None = Field(None, description="m/s^2, a vector in the base body's frame (default: the MJCF's "
                                    "option gravity)")
    armature: list[Armature] | None = Field(
        None, description="reflected rotor inertia per joint, kg m^2 (>= 0, one per joint, at most 1e8), added to "
        "M's diagonal in the plant and the nominal model alike: replaces the MJCF's joint armature only if given "
        "(default: the MJCF's)")

    def build(self, folder: Path | None = None) -> UrdfArm:
        """The arm; a relative ``mjcf`` path is taken from ``folder`` (the TOML file's; default:
        the working directory).

        Parameters
        ----------
        folder : Path or None
            Where a relative ``mjcf`` path lies.

        Returns
        -------
        UrdfArm
            The arm read from the file.
        """
        gravity = None if self.gravity is None else tuple(self.gravity)
        return load_mjcf_arm(_beside(self.mjcf, folder), gravity=gravity, **self.arm_options())


def _robot_kind(value: object) -> str:
    """The member of RobotTable a table (when read) or a model (when written out) belongs to."""
    tables = {BuiltinRobotTable: "builtin", UrdfRobotTable: "urdf", MjcfRobotTable: "mjcf", RobotDataTable: "data"}
    if type(value) in tables:
        return tables[type(value)]
    if isinstance(value, dict) and "mjcf" in value:
        return "mjcf"
    builtin = value.get("builtin") if isinstance(value, dict) else None
    if isinstance(value, dict) and ("urdf" in value or (isinstance(builtin, str) and builtin in URDF_BUILTINS)):
        return "urdf"
    return "builtin" if isinstance(value, dict) and "builtin" in value else "data"


RobotTable = Annotated[Union[Annotated[BuiltinRobotTable, Tag("builtin")], Annotated[UrdfRobotTable, Tag("urdf")],
                             Annotated[MjcfRobotTable, Tag("mjcf")], Annotated[RobotDataTable, Tag("data")]],
                       Discriminator(_robot_kind)]
"""[robot]: a built-in planar robot by name, a URDF arm (built in or a file), an MJCF arm (a file), or a
planar one as data."""


# ----- trajectory ------------------------------------------------------------------------------

class PaperTrajectory(Strict):
    """Eq. (58) of the paper (two joints)."""

    kind: Literal["paper"]

    def build(self) -> Trajectory:
        return paper_trajectory()


class SinusoidsTrajectory(Strict):
    """q_d,i = offset_i + sum_k amplitude_ik cos(frequency_ik t + phase_ik); rad, rad/s."""

    kind: Literal["sinusoids"]
    offset: PerJoint
    amplitude: list[list[Finite]] = Field(description="one list of terms per joint")
    frequency: list[list[Finite]]
    phase: list[list[Finite]]

    def build(self) -> Trajectory:
        rows = lambda m: tuple(tuple(r) for r in m)  # noqa: E731
        return Sinusoids(tuple(self.offset), rows(self.amplitude), rows(self.frequency), rows(self.phase))


class QuinticTrajectory(Strict):
    """Rest to rest from ``start`` to ``goal`` over [t0, t0 + duration], held after."""

    kind: Literal["quintic"]
    start: PerJoint
    goal: PerJoint
    duration: Positive = Field(description="s")
    t0: NonNegative = Field(0.0, description="s")

    def build(self) -> Trajectory:
        return Quintic(tuple(self.start), tuple(self.goal), self.duration, self.t0)


class WaypointsTrajectory(Strict):
    """Point to point: the arm reaches ``points[k]`` (one angle per joint, rad) at rest at
    ``times[k]`` (s, increasing), moving by rest-to-rest quintic blends; two equal points in a row
    are a dwell; held after the last point."""

    kind: Literal["waypoints"]
    points: list[PerJoint] = Field(description="joint angles of each waypoint, rad (2 to 50 waypoints)")
    times: list[NonNegative] = Field(description="when each waypoint is reached, s")

    def build(self) -> Trajectory:
        return Waypoints(tuple(tuple(p) for p in self.points), tuple(self.times))


class ExpressionTrajectory(Strict):
    """Formulas of t, one per joint: arithmetic (+ - * / **), t, pi, e, sin, cos, tan, exp, log,
    sqrt, tanh, atan, abs (one argument), min, max (two or more). Each formula has at most 2000
    characters and 50 levels of nesting, and q, q', q'' must be finite (magnitude at most 1e12) at
    every time simulated in [0, horizon]."""

    kind: Literal["expression"]
    q: list[Annotated[str, Field(description="a formula of t, at most 2000 characters, nested at most 50 levels")]]

    def build(self) -> Trajectory:
        return Expression(tuple(self.q))


TrajectoryTable = Annotated[Union[PaperTrajectory, SinusoidsTrajectory, QuinticTrajectory, WaypointsTrajectory,
                                  ExpressionTrajectory],
                            Field(discriminator="kind")]
"""[trajectory]: the reference, by ``kind``."""


# ----- scenario --------------------------------------------------------------------------------

class DisturbanceTable(Strict):
    """u_d,i(t) = bias_i + amplitude_i sin(frequency_i t + phase_i), N m; absent vectors are zero."""

    bias: PerJoint | None = None
    amplitude: PerJoint | None = None
    frequency: PerJoint | None = None
    phase: PerJoint | None = None

    def build(self, n: int) -> Disturbance:
        vec = lambda v: tuple(v) if v is not None else (0.0,) * n  # noqa: E731
        return Disturbance(vec(self.bias), vec(self.amplitude), vec(self.frequency), vec(self.phase))


class SamplingTable(Strict):
    """A digital controller sampling at ``rate`` Hz with a zero-order hold."""

    rate: Positive = Field(description="Hz; the plant still integrates at scenario.dt")
    delay: bool = Field(False, description="one-sample computation delay")
    velocity: SampledVelocity = "measured"

    def build(self) -> Sampling:
        return Sampling(self.rate, self.delay, self.velocity)


class NoiseTable(Strict):
    """White Gaussian measurement noise at each sample; absent vectors are zero."""

    position_std: list[NonNegative] | None = Field(None, description="rad, per joint")
    velocity_std: list[NonNegative] | None = Field(None, description="rad/s, per joint")
    seed: Seed = 0

    def build(self, n: int) -> Noise:
        vec = lambda v: tuple(v) if v is not None else (0.0,) * n  # noqa: E731
        return Noise(vec(self.position_std), vec(self.velocity_std), self.seed)


def _or_robot(kind):
    """``kind`` or the string "robot" (the robot file's limits): a string is read as the latter,
    so a bad list is reported entry by entry and a bad string as not "robot"."""
    return Annotated[Union[Annotated[Literal["robot"], Tag("robot")], Annotated[kind, Tag("value")]],
                     Discriminator(lambda v: "robot" if isinstance(v, str) else "value")]


MOTION_LIMIT_KEYS = ("velocity_limits", "torque_rate_limit", "position_limits")
"""[scenario] keys of the limits beyond torque: left out of a table's data when absent, so a file
without them means (and hashes: a campaign's config_hash) what it did before they existed."""


class ScenarioTable(Strict):
    """[scenario]: horizon, step, initial state, payloads, limits, disturbance, realism."""

    horizon: Positive = Field(10.0, description="simulated time, s (rounded to whole steps)")
    dt: Positive = Field(1e-3, description="s, fixed-step RK4")
    q0: PerJoint | None = Field(None, description="initial positions, rad (default 0)")
    v0: PerJoint | None = Field(None, description="initial velocities, rad/s (default 0)")
    payload: Mass = Field(1.0, description="actual payload, kg (at most 1e5)")
    payload_nominal: Mass = Field(0.5, description="payload the feedforward assumes, kg (at most 1e5)")
    torque_limits: list[Positive] | None = Field(None, description="N m, per joint (default: a URDF arm's effort "
                                                 "limits, an MJCF arm's actuator forceranges)")
    torque_tolerance: Fraction = Field(0.0, description="relative slack on the torque limits for given designs "
                                       "(simulated, certified, a campaign's baselines)")
    torque_margin: Fraction = Field(0.0, description="the fraction of each torque limit a campaign's searched designs "
                                    "keep free (their peaks at most limit * (1 - torque_margin)); below 1")
    saturate: bool = Field(False, description="clip the applied torque at the limits")
    tail_start: NonNegative | None = Field(None, description="s, start of the ultimate-bound window (default horizon/2)")
    divergence_limit: Positive = Field(100.0, description="rad; a larger error stops the run as diverged")
    disturbance: DisturbanceTable | None = None
    sampling: SamplingTable | None = None
    noise: NoiseTable | None = None
    friction: FrictionTable | None = Field(None, description="the plant's friction, replacing the robot's")
    velocity_limits: _or_robot(list[Positive]) | None = Field(
        None, description='rad/s per joint, or "robot": the URDF\'s joint velocity limits; a run whose |q\'_i| passes '
        "one at a step breaks it (a campaign's candidate is then infeasible); default none")
    torque_rate_limit: list[Positive] | None = Field(
        None, description="N m/s per joint: the largest change of the applied torque between consecutive steps (control "
        "periods) over the step (libfranka: 1000); default none")
    position_limits: _or_robot(list[Pair]) | None = Field(
        None, description='[lower, upper] rad per joint, or "robot": the URDF\'s or MJCF\'s joint ranges (infinite '
        "for a continuous joint); a run whose q_i leaves them at a step breaks them; default none")

    @model_serializer(mode="wrap")
    def _without_absent_motion_limits(self, handler):
        data = handler(self)
        if isinstance(data, dict):
            for key in MOTION_LIMIT_KEYS:
                if getattr(self, key) is None:
                    data.pop(key, None)
        return data

    def build(self, n: int, robot: Robot | None = None) -> Scenario:
        """The Scenario for an n-joint robot (absent per-joint vectors of sub-tables are zero);
        absent torque limits are the robot's effort limits when it has them (a URDF arm), and
        ``"robot"`` velocity or position limits the robot file's (``with_robot_defaults``)."""
        vec = lambda v: tuple(v) if v is not None else None  # noqa: E731
        position = self.position_limits
        if position is not None and position != FROM_ROBOT:
            position = tuple((float(lo), float(hi)) for lo, hi in position)
        velocity = self.velocity_limits if self.velocity_limits == FROM_ROBOT else vec(self.velocity_limits)
        # the effort limits before the Scenario checks ``saturate`` against them
        limits = vec(self.torque_limits) if self.torque_limits is not None or robot is None else robot.effort_limits
        scenario = Scenario(
            horizon=self.horizon, dt=self.dt, q0=vec(self.q0), v0=vec(self.v0), payload=self.payload,
            payload_nominal=self.payload_nominal, torque_limits=limits,
            torque_tolerance=self.torque_tolerance, torque_margin=self.torque_margin, saturate=self.saturate, tail_start=self.tail_start,
            disturbance=self.disturbance.build(n) if self.disturbance else None,
            divergence_limit=self.divergence_limit, sampling=self.sampling.build() if self.sampling else None,
            noise=self.noise.build(n) if self.noise else None,
            friction=self.friction.build() if self.friction else None,
            velocity_limits=velocity, torque_rate_limit=vec(self.torque_rate_limit), position_limits=position,
        )
        return scenario if robot is None else with_robot_defaults(scenario, robot)

__all__ = ["ArmatureKey", "LinkTable", "PointMassTable", "PayloadTable", "FrictionTable", "BuiltinRobotTable",
           "RobotDataTable", "UrdfPayloadTable", "SerialArmTable", "UrdfRobotTable", "MjcfRobotTable",
           "RobotTable", "PaperTrajectory",
           "SinusoidsTrajectory", "QuinticTrajectory", "WaypointsTrajectory", "ExpressionTrajectory", "TrajectoryTable",
           "DisturbanceTable", "SamplingTable", "NoiseTable", "MOTION_LIMIT_KEYS", "ScenarioTable"]

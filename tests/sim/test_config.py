"""The robot, trajectory and scenario models: they build the domain objects, and every bad value is
one ConfigError line naming its 1-based key path and what was expected."""
from __future__ import annotations

import math

import pytest

from gainbench.sim.config import RobotTable, ScenarioTable, TrajectoryTable
from gainbench.sim.errors import ConfigError
from gainbench.sim.robot import Link, RobotSpec, paper_two_link
from gainbench.sim.schema import validate
from gainbench.sim.trajectory import Expression, Quintic, Sinusoids

LINK = {"length": 1.0, "mass": 1.0, "com": 0.5, "inertia": 0.0833}
PAPER_ARM = {"name": "paper_two_link", "links": [LINK, LINK],
             "point_masses": [{"link": 1, "position": 1.0, "mass": 0.5, "name": "motor 2"}],
             "payload": {"link": 2, "position": 1.0}}


def _robot(**change) -> dict:
    return {**PAPER_ARM, **change}


def test_a_robot_as_data_is_the_builtin_one():
    assert validate(RobotTable, PAPER_ARM, "robot").build() == paper_two_link()
    assert validate(RobotTable, {"builtin": "paper_two_link"}, "robot").build() == paper_two_link()


def test_robot_defaults_and_friction():
    robot = validate(RobotTable, {"links": [LINK], "friction": {"viscous": [0.1], "coulomb": [0]}}, "robot").build()
    assert robot.name == "custom" and robot.gravity == 9.81 and robot.payload is None and robot.point_masses == ()
    assert robot.friction.viscous == (0.1,) and robot.friction.coulomb == (0.0,) and robot.friction.smooth_velocity == 0.0


@pytest.mark.parametrize("kind, data", [
    ("paper", {}),
    ("sinusoids", {"offset": [0.1, 0], "amplitude": [[0.3, 0.1], [0.2]], "frequency": [[1.0, 3.0], [2.0]],
                   "phase": [[0.0, 1.0], [0.5]]}),
    ("quintic", {"start": [0, 1], "goal": [1.0, -0.5], "duration": 2}),
    ("expression", {"q": ["0.25*pi + 0.5*(1 - cos(0.5*pi*t))", "sin(t)"]}),
])
def test_every_trajectory_kind_builds(kind, data):
    traj = validate(TrajectoryTable, {"kind": kind, **data}, "trajectory").build()
    assert traj.n == 2
    assert isinstance(traj, {"paper": Sinusoids, "sinusoids": Sinusoids, "quintic": Quintic,
                             "expression": Expression}[kind])


def test_scenario_defaults_match_the_readme():
    sc = validate(ScenarioTable, {}, "scenario").build(2)
    assert (sc.horizon, sc.dt, sc.payload, sc.payload_nominal, sc.divergence_limit) == (10.0, 1e-3, 1.0, 0.5, 100.0)
    assert sc.q0 is sc.v0 is sc.torque_limits is sc.tail_start is sc.sampling is sc.noise is None
    assert sc.torque_tolerance == 0.0 and sc.saturate is False
    sub = validate(ScenarioTable, {"disturbance": {"bias": [1, 2]}, "sampling": {"rate": 250},
                                   "noise": {"velocity_std": [0.1, 0.1]}}, "scenario").build(2)
    assert sub.disturbance.amplitude == (0.0, 0.0) and sub.disturbance.bias == (1.0, 2.0)
    assert sub.sampling.delay is False and sub.sampling.velocity == "measured"
    assert sub.noise.position_std == (0.0, 0.0) and sub.noise.seed == 0


BAD_ROBOTS = {
    "unknown key (robot)": (_robot(gravty=9.8), "robot.gravty", "no such key here"),
    "unknown key (builtin)": ({"builtin": "paper_two_link", "name": "x"}, "robot.name",
                              "known keys are ['armature', 'builtin']"),
    "unknown key (link)": (_robot(links=[LINK, {**LINK, "mas": 1.0}]), "robot.links[2].mas", "known keys are"),
    "unknown key (point mass)": (_robot(point_masses=[{"link": 1, "position": 1.0, "mass": 0.5, "pos": 1}]),
                                 "robot.point_masses[1].pos", "no such key"),
    "unknown key (payload)": (_robot(payload={"link": 2, "position": 1.0, "mass": 1.0}), "robot.payload.mass",
                              "no such key"),
    "unknown key (friction)": (_robot(friction={"viscous": [0, 0], "coulomb": [0, 0], "stiction": 1}),
                               "robot.friction.stiction", "no such key"),
    "unknown builtin": ({"builtin": "scara"}, "robot.builtin", "one of ['paper_two_link']"),
    "wrong type": (_robot(links=[LINK, {**LINK, "mass": "1.0"}]), "robot.links[2].mass", "a number"),
    "boolean is no number": (_robot(gravity=True), "robot.gravity", "a number"),
    "not finite": (_robot(links=[{**LINK, "inertia": math.inf}, LINK]), "robot.links[1].inertia", "a finite number"),
    "nan": (_robot(links=[LINK, {**LINK, "length": math.nan}]), "robot.links[2].length", "a finite number"),
    "negative mass": (_robot(links=[LINK, {**LINK, "mass": -1.0}]), "robot.links[2].mass", "a number >= 0.0"),
    "zero length": (_robot(links=[{**LINK, "length": 0.0}, LINK]), "robot.links[1].length", "a positive number"),
    "com outside its link": (_robot(links=[LINK, {**LINK, "com": 1.5}]), "robot.links[2].com", "a distance in [0, 1.0]"),
    "payload on a missing link": (_robot(payload={"link": 3, "position": 1.0}), "robot.payload.link",
                                  "a link number 1..2"),
    "point mass on link 0": (_robot(point_masses=[{"link": 0, "position": 1.0, "mass": 0.5}]),
                             "robot.point_masses[1].link", "a whole number >= 1"),
    "point mass beyond its link": (_robot(point_masses=[{"link": 1, "position": 2.0, "mass": 0.5}]),
                                   "robot.point_masses[1].position", "a distance along its link"),
    "friction vector length": (_robot(friction={"viscous": [0.1], "coulomb": [0.1, 0.2]}), "robot.friction.viscous",
                               "a list of 2 numbers (one per joint)"),
    "negative friction": (_robot(friction={"viscous": [0.1, 0.1], "coulomb": [0.1, -0.2]}), "robot.friction.coulomb[2]",
                          "a number >= 0.0"),
    "no links": ({"name": "x"}, "robot.links", "the key is missing"),
    "empty links": (_robot(links=[]), "robot.links", "at least one link"),
    "not a table": (3, "robot", "a table"),
}


@pytest.mark.parametrize("case", BAD_ROBOTS)
def test_bad_robot_tables(case):
    data, key, needle = BAD_ROBOTS[case]
    with pytest.raises(ConfigError) as info:
        validate(RobotTable, data, "robot").build()
    assert info.value.key == key and needle in str(info.value) and "expected" in str(info.value)
    assert "\n" not in str(info.value)


BAD_TRAJECTORIES = {
    "unknown kind": ({"kind": "spline"}, "trajectory.kind", "one of ['paper', 'sinusoids', 'quintic', 'waypoints', 'expression']"),
    "missing kind": ({"start": [0.0]}, "trajectory.kind", "the key is missing"),
    "unknown key": ({"kind": "paper", "period": 2.0}, "trajectory.period", "known keys are ['kind']"),
    "unknown key (quintic)": ({"kind": "quintic", "start": [0.0], "goal": [1.0], "duration": 1.0, "t1": 2.0},
                              "trajectory.t1", "no such key"),
    "not finite": ({"kind": "quintic", "start": [0.0, math.nan], "goal": [1.0, 1.0], "duration": 1.0},
                   "trajectory.start[2]", "a finite number"),
    "zero duration": ({"kind": "quintic", "start": [0.0], "goal": [1.0], "duration": 0.0}, "trajectory.duration",
                      "a positive number"),
    "goal length": ({"kind": "quintic", "start": [0.0, 0.0], "goal": [1.0], "duration": 1.0}, "trajectory.goal",
                    "as many as start"),
    "rows": ({"kind": "sinusoids", "offset": [0.0, 0.0], "amplitude": [[1.0], [1.0, 2.0]], "frequency": [[1.0], [1.0]],
              "phase": [[0.0], [0.0]]}, "trajectory.frequency[2]", "as many as amplitude"),
    "a formula that is none": ({"kind": "expression", "q": ["t", "x * t"]}, "trajectory.q[2]", "only t"),
    "a formula that is no string": ({"kind": "expression", "q": ["t", 1.0]}, "trajectory.q[2]", "a string"),
}


@pytest.mark.parametrize("case", BAD_TRAJECTORIES)
def test_bad_trajectory_tables(case):
    data, key, needle = BAD_TRAJECTORIES[case]
    with pytest.raises(ConfigError) as info:
        validate(TrajectoryTable, data, "trajectory").build()
    assert info.value.key == key and needle in str(info.value) and "expected" in str(info.value)


BAD_SCENARIOS = {
    "unknown key": ({"horizn": 3.0}, "scenario.horizn", "no such key here"),
    "unknown key (sampling)": ({"sampling": {"rate": 250.0, "hold": True}}, "scenario.sampling.hold", "known keys"),
    "unknown key (noise)": ({"noise": {"seed": 1, "std": 1.0}}, "scenario.noise.std", "no such key"),
    "unknown key (disturbance)": ({"disturbance": {"offset": [1.0, 1.0]}}, "scenario.disturbance.offset", "no such key"),
    "negative step": ({"dt": -0.001}, "scenario.dt", "a positive number"),
    "infinite horizon": ({"horizon": math.inf}, "scenario.horizon", "a finite number"),
    "string step": ({"dt": "0.001"}, "scenario.dt", "a number"),
    "q0 length": ({"q0": [0.0]}, "scenario.q0", "a list of 2 numbers (one per joint)"),
    "q0 entry": ({"q0": [0.0, "a"]}, "scenario.q0[2]", "a number"),
    "noise length": ({"sampling": {"rate": 250.0}, "noise": {"position_std": [1e-4]}}, "scenario.noise.position_std",
                     "a list of 2 numbers"),
    "negative noise": ({"sampling": {"rate": 250.0}, "noise": {"position_std": [1e-4, -1.0]}},
                       "scenario.noise.position_std[2]", "a number >= 0.0"),
    "noise seed": ({"sampling": {"rate": 250.0}, "noise": {"seed": 1.5}}, "scenario.noise.seed", "a whole number"),
    "tolerance": ({"torque_tolerance": 1.5}, "scenario.torque_tolerance", "a number < 1.0"),
    "limits": ({"torque_limits": [200.0, 0.0]}, "scenario.torque_limits[2]", "a positive number"),
    "tail after the horizon": ({"tail_start": 20.0}, "scenario.tail_start", "a time in [0, 10.0)"),
    "velocity": ({"sampling": {"rate": 250.0, "velocity": "estimated"}}, "scenario.sampling.velocity",
                 "one of ['measured', 'finite_difference']"),
    "noise without sampling": ({"noise": {"position_std": [1e-3, 1e-3]}}, "scenario.noise", "[scenario.sampling]"),
    "rate and step": ({"sampling": {"rate": 300.0}}, "scenario.dt", "a whole fraction of the control period"),
    "saturate without limits": ({"saturate": True}, "scenario.saturate", "torque_limits"),
    "sub-table not a table": ({"sampling": 250.0}, "scenario.sampling", "a table"),
}


@pytest.mark.parametrize("case", BAD_SCENARIOS)
def test_bad_scenario_tables(case):
    data, key, needle = BAD_SCENARIOS[case]
    with pytest.raises(ConfigError) as info:
        validate(ScenarioTable, data, "scenario").build(2).check_joints(2)
    assert info.value.key == key and needle in str(info.value) and "expected" in str(info.value)


def test_long_values_are_shortened():
    with pytest.raises(ConfigError) as info:
        validate(TrajectoryTable, {"kind": "x" * 10_000}, "trajectory")
    assert len(str(info.value)) < 400 and str(info.value).endswith("...")
    assert len(str(ConfigError("k", "a number", list(range(10_000))))) < 400


def test_only_the_first_error_is_reported():
    with pytest.raises(ConfigError) as info:
        validate(ScenarioTable, {"horizon": -1.0, "dt": -1.0, "horizn": 1}, "scenario")
    assert str(info.value).count("expected") == 1 and info.value.key == "scenario.horizon"


def test_python_objects_are_checked_like_files():
    """A negative mass built in Python is refused with the same words as one read from a file."""
    with pytest.raises(ConfigError) as from_python:
        RobotSpec("bad", (Link(1.0, 1.0, 0.5, 0.1), Link(1.0, -1.0, 0.5, 0.1)))
    with pytest.raises(ConfigError) as from_file:
        validate(RobotTable, {"links": [LINK, {**LINK, "mass": -1.0}]}, "robot")
    assert str(from_python.value) == str(from_file.value) == "robot.links[2].mass: expected a number >= 0.0, got -1.0"


NUMBERS_BEYOND_LIMITS = {
    "horizon 1e308": ({"horizon": 1e308}, "scenario.horizon", "a number <= 1e+12"),
    "horizon 2**63 (an integer literal)": ({"horizon": 2**63}, "scenario.horizon", "a number <= 1e+12"),
    "a 400-digit horizon": ({"horizon": 10**400}, "scenario.horizon", "does not even fit a 64-bit float"),
    "a 400-digit negative start": ({"q0": [-(10**400), 0.0]}, "scenario.q0[1]", "does not even fit a 64-bit float"),
    "q0 beyond 1e12": ({"q0": [0.0, -1e13]}, "scenario.q0[2]", "a number >= -1e+12"),
    "payload of 1e6 kg": ({"payload": 1e6}, "scenario.payload", "a number <= 100000.0"),
    "noise seed 2**32": ({"sampling": {"rate": 250.0}, "noise": {"seed": 2**32}}, "scenario.noise.seed",
                         "a whole number <= 4294967295"),
    "noise seed 2**64": ({"sampling": {"rate": 250.0}, "noise": {"seed": 2**64}}, "scenario.noise.seed",
                         "a whole number <= 4294967295"),
}


@pytest.mark.parametrize("case", NUMBERS_BEYOND_LIMITS)
def test_numbers_beyond_the_limits_are_refused_with_their_key(case):
    data, key, needle = NUMBERS_BEYOND_LIMITS[case]
    with pytest.raises(ConfigError) as info:
        validate(ScenarioTable, data, "scenario")
    assert info.value.key == key and needle in str(info.value), str(info.value)


IMPLAUSIBLE_ROBOTS = {
    "gravity 1e308": (_robot(gravity=1e308), "robot.gravity", "a number <= 1000.0"),
    "a 1 km link": (_robot(links=[LINK, {**LINK, "length": 1e3}]), "robot.links[2].length", "a number <= 100.0"),
    "a 1e6 kg link": (_robot(links=[{**LINK, "mass": 1e6}, LINK]), "robot.links[1].mass", "a number <= 100000.0"),
    "an inertia of 1e9": (_robot(links=[{**LINK, "inertia": 1e9}, LINK]), "robot.links[1].inertia",
                          "a number <= 1e+08"),
    "a 1e6 kg motor": (_robot(point_masses=[{"link": 1, "position": 1.0, "mass": 1e6}]),
                       "robot.point_masses[1].mass", "a number <= 100000.0"),
    "a link number 2**63": (_robot(payload={"link": 2**63, "position": 1.0}), "robot.payload.link",
                            "a whole number <= 9223372036854775807"),
}


@pytest.mark.parametrize("case", IMPLAUSIBLE_ROBOTS)
def test_robots_beyond_physical_plausibility_are_refused(case):
    data, key, needle = IMPLAUSIBLE_ROBOTS[case]
    with pytest.raises(ConfigError) as info:
        validate(RobotTable, data, "robot").build()
    assert info.value.key == key and needle in str(info.value), str(info.value)


def test_the_plausibility_limits_hold_for_robots_built_in_python_and_the_largest_arm_is_accepted():
    from gainbench.sim.robot import GRAVITY_MAX, INERTIA_MAX, LENGTH_MAX, MASS_MAX

    big = Link(LENGTH_MAX, MASS_MAX, LENGTH_MAX / 2, INERTIA_MAX)
    assert RobotSpec("largest", (big, big), gravity=GRAVITY_MAX).n == 2
    with pytest.raises(ConfigError) as info:
        RobotSpec("too heavy", (Link(1.0, 2 * MASS_MAX, 0.5, 0.1),))
    assert info.value.key == "robot.links[1].mass"


def test_the_schema_states_the_limits():
    from gainbench.design.files import design_schema

    defs = design_schema()["$defs"]
    assert defs["RobotDataTable"]["properties"]["gravity"]["maximum"] == 1e3
    assert defs["LinkTable"]["properties"]["length"]["maximum"] == 100.0
    assert defs["ScenarioTable"]["properties"]["horizon"]["maximum"] == 1e12
    assert defs["NoiseTable"]["properties"]["seed"]["maximum"] == 2**32 - 1

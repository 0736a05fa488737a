"""The limits a robot enforces beyond torque: peak velocity, torque rate and position range with
its first excursion, measured by the compiled loops (continuous and sampled) exactly as a numpy
recomputation from ``Simulator.series`` finds them; the scenario keys; "robot" resolved from the
robot file (a clear error without one); only what is asked is compiled."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gainbench.design.files import load_design
from gainbench.sim.closed_loop import ClosedLoop, Layout
from gainbench.sim.config import ScenarioTable
from gainbench.sim.errors import ConfigError
from gainbench.sim.robot import paper_two_link
from gainbench.sim.scenario import Sampling, Scenario, limit_misses, position_misses, shown_limits, with_robot_defaults
from gainbench.sim.schema import validate
from gainbench.sim.simulator import Simulator
from gainbench.sim.urdf import load_urdf_arm

from support.optional import needs_robots

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
SHORT = dict(horizon=2.0, tail_start=1.0)  # seconds enough for both joints to move far, few enough to stay fast
# joint 1 rises from 0 towards pi/4 + ..., so it leaves [-1, 1] early; joint 2 stays within [-0.5, 4]
POSITION = ((-1.0, 1.0), (-0.5, 4.0))


def _close(got, want, tol=1e-12):
    np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float), rtol=tol, atol=tol)


def _recomputed(ts, step: float, limits, first_command: int = 0) -> dict:
    """The limits' quantities from the time series (what each step saw, and the horizon); the
    torque rate from the controller's first command (row ``first_command``) on."""
    q, v, u = ts.q, ts.v, ts.u_applied[first_command:]
    outside = (q < np.array([lo for lo, _ in limits])) | (q > np.array([hi for _, hi in limits]))
    rows = np.nonzero(outside.any(axis=1))[0]
    first = None
    if rows.size:
        k = int(rows[0])
        first = (int(np.nonzero(outside[k])[0][0]), float(ts.t[k]))
    return {"velocity": np.abs(v).max(axis=0), "rate": np.abs(np.diff(u, axis=0)).max(axis=0) / step,
            "low": q.min(axis=0), "high": q.max(axis=0), "first": first}


def _check(result, want: dict) -> None:
    _close(result.peak_velocity, want["velocity"])
    _close(result.peak_torque_rate, want["rate"])
    _close(result.position_min, want["low"])
    _close(result.position_max, want["high"])
    assert (result.first_excursion is None) == (want["first"] is None)
    if want["first"] is not None:
        assert result.first_excursion[0] == want["first"][0]
        assert result.first_excursion[1] == pytest.approx(want["first"][1], abs=1e-12)


@pytest.fixture(scope="module")
def design():
    return load_design(EXAMPLES / "paper_linear.toml")


@pytest.mark.parametrize("saturate", [False, True])
def test_the_continuous_loop_measures_what_the_series_shows(design, saturate):
    sc = replace(design.scenario, **SHORT, saturate=saturate, torque_limits=(150.0, 60.0), position_limits=POSITION)
    ts = Simulator(design.closed_loop(sc)).series(design.theta)
    want = _recomputed(ts, sc.dt, POSITION)
    _check(ts.result, want)
    assert want["first"][0] == 0 and 0 < want["first"][1] < sc.horizon  # joint 1 leaves, during the run
    if saturate:  # the rate is that of the clipped torque the robot receives, not of the command
        assert np.abs(ts.u_applied).max(axis=0) == pytest.approx([150.0, 60.0])
        assert np.abs(np.diff(ts.u, axis=0)).max() > 0


@pytest.mark.parametrize("delay", [False, True])
def test_the_sampled_loop_measures_at_its_control_periods(design, delay):
    sc = replace(design.scenario, **SHORT, sampling=Sampling(250.0, delay=delay), position_limits=POSITION)
    ts = Simulator(design.closed_loop(sc)).series(design.theta)
    assert len(ts.t) == sc.periods + 1
    _check(ts.result, _recomputed(ts, 1.0 / 250.0, POSITION, first_command=int(delay)))
    if delay:  # the actuator holds zero in the first period: the step to the first command is no rate
        assert np.all(ts.u_applied[0] == 0) and ts.result.peak_torque_rate[0] < np.abs(ts.u_applied[1]).max() * 250.0


def test_a_chunked_run_measures_what_one_call_does(design):
    sc = replace(design.scenario, **SHORT, position_limits=POSITION, velocity_limits=(5.0, 5.0))
    whole = Simulator(design.closed_loop(sc)).run(design.theta)
    chunked = Simulator(replace(design.closed_loop(sc), chunk_steps=300)).run(design.theta)
    assert Simulator(replace(design.closed_loop(sc), chunk_steps=300)).chunks > 1
    for key in ("peak_velocity", "peak_torque_rate", "position_min", "position_max"):
        _close(getattr(chunked, key), getattr(whole, key))
    assert chunked.first_excursion[0] == whole.first_excursion[0]
    assert chunked.first_excursion[1] == pytest.approx(whole.first_excursion[1], abs=1e-12)


def test_a_run_that_breaks_each_limit_is_reported_with_the_joint(design):
    loop = design.closed_loop(replace(design.scenario, **SHORT))
    base = Simulator(loop).run(design.theta)
    velocity = (base.peak_velocity[0] * 2, base.peak_velocity[1] * 0.9)  # joint 2 over
    rate = (base.peak_torque_rate[0] * 0.5, base.peak_torque_rate[1] * 2)  # joint 1 over
    sc = replace(loop.scenario, velocity_limits=velocity, torque_rate_limit=rate, position_limits=POSITION)
    r = Simulator(replace(loop, scenario=sc)).run(design.theta)
    assert r.velocity_limits_ok is False and r.torque_rate_ok is False and r.position_limits_ok is False
    assert [m.joint for m in limit_misses(r.peak_velocity, r.velocity_limits)] == [1]
    assert [m.joint for m in limit_misses(r.peak_torque_rate, r.torque_rate_limit)] == [0]
    assert r.first_excursion[0] == 0
    held = replace(sc, velocity_limits=tuple(2 * x for x in velocity), torque_rate_limit=tuple(2 * x for x in rate),
                   position_limits=((-2.0, 3.0), (-0.5, 4.0)))
    ok = Simulator(replace(loop, scenario=held)).run(design.theta)
    assert ok.velocity_limits_ok is ok.torque_rate_ok is ok.position_limits_ok is True
    assert ok.first_excursion is None
    # the same peaks: the limits are run-time parameters, not part of the compiled loop
    _close(ok.peak_velocity, r.peak_velocity)


def test_a_start_outside_the_position_limits_is_an_excursion_at_t_0(design):
    sc = replace(design.scenario, horizon=0.1, tail_start=0.05, q0=(0.0, -1.0), position_limits=POSITION)
    r = Simulator(design.closed_loop(sc)).run(design.theta)
    assert r.first_excursion == (1, 0.0) and r.position_limits_ok is False
    assert r.position_min[1] == -1.0


def test_nothing_asked_is_none_and_nothing_asked_is_compiled(design):
    r = Simulator(design.closed_loop(replace(design.scenario, **SHORT))).run(design.theta)
    assert r.velocity_limits is r.torque_rate_limit is r.position_limits is None
    assert r.velocity_limits_ok is r.torque_rate_ok is r.position_limits_ok is None
    assert r.first_excursion is None and min(r.peak_velocity) > 0
    part = Simulator(design.closed_loop(replace(design.scenario, **SHORT, velocity_limits=(1.0, 1.0))),
                     metrics=("ise", "peak")).run(design.theta)
    assert part.velocity_limits_ok is None and all(math.isnan(x) for x in part.peak_velocity)  # not computed
    lay = Layout(2, 4, ("ise", "peak"))
    assert lay.state.names == ("x", "ise", "k", "peak", "max_error", "p")
    assert lay.params.names == ("theta", "payload", "payload_nominal", "tail_start", "torque_limits")
    assert Layout(2, 4, ("ise", "position")).params.names == (
        "theta", "payload", "payload_nominal", "tail_start", "position_lower", "position_upper", "torque_limits")
    assert Layout(2, 4, ("torque_rate",)).state.names == ("x", "k", "torque_rate", "u_prev", "max_error", "p")


def test_a_diverged_run_holds_no_limit(design):
    sc = replace(design.scenario, **SHORT, divergence_limit=1e-3, velocity_limits=(1e3, 1e3),
                 torque_rate_limit=(1e9, 1e9), position_limits=((-10.0, 10.0),) * 2)
    r = Simulator(design.closed_loop(sc)).run(design.theta)
    assert r.diverged and r.velocity_limits_ok is r.torque_rate_ok is r.position_limits_ok is False


# ----- the rules ---------------------------------------------------------------------------

def test_the_rules_name_the_joint_and_the_relative_miss():
    assert limit_misses([1.0, 3.1], None) == ()
    (miss,) = limit_misses([1.0, 3.1], [2.0, 2.175])
    assert miss.joint == 1 and miss.value == 3.1 and miss.relative == pytest.approx(3.1 / 2.175 - 1)
    assert limit_misses([2.0], [2.0]) == ()  # at the limit holds
    assert limit_misses([math.nan], [1.0])[0].relative == math.inf  # no proof it held
    (low, high) = position_misses([-1.5, 0.0], [0.5, 2.5], [(-1.0, 1.0), (0.0, 2.0)])
    assert (low.joint, low.value, low.limit, low.relative) == (0, -1.5, -1.0, pytest.approx(0.25))
    assert (high.joint, high.value, high.limit, high.relative) == (1, 2.5, 2.0, pytest.approx(0.25))
    assert position_misses([-5.0], [0.0], [(-math.inf, math.inf)]) == ()
    assert position_misses([-5.0], [0.0], [(-1.0, math.inf)])[0].relative == pytest.approx(4.0)  # over 1 rad


# ----- the scenario keys -------------------------------------------------------------------

def _scenario(table: dict, robot=None):
    return validate(ScenarioTable, table, "scenario").build(2, robot)


def test_the_keys_are_read_and_checked():
    sc = _scenario({"velocity_limits": [2.0, 3.0], "torque_rate_limit": [1000.0, 1000.0],
                    "position_limits": [[-1.0, 1.0], [-2.0, 2.0]]})
    assert sc.velocity_limits == (2.0, 3.0) and sc.torque_rate_limit == (1000.0, 1000.0)
    assert sc.position_limits == ((-1.0, 1.0), (-2.0, 2.0))
    assert sc.required_limits() == ("velocity", "torque_rate", "position")
    assert _scenario({}).required_limits() == ()
    for table, key in (({"velocity_limits": [2.0, -3.0]}, "scenario.velocity_limits[2]"),
                       ({"velocity_limits": "urdf"}, "scenario.velocity_limits"),
                       ({"torque_rate_limit": [0.0, 1.0]}, "scenario.torque_rate_limit[1]"),
                       ({"position_limits": [[1.0, -1.0], [0.0, 1.0]]}, "scenario.position_limits[1]"),
                       ({"position_limits": [[0.0, 1.0, 2.0]]}, "scenario.position_limits[1]")):
        with pytest.raises(ConfigError) as info:
            _scenario(table)
        assert info.value.key == key, (table, info.value)
    with pytest.raises(ConfigError, match="scenario.torque_rate_limit: expected a list of 2"):
        Scenario(torque_rate_limit=(1.0,)).check_joints(2)
    with pytest.raises(ConfigError, match=r"scenario.position_limits\[1\]: expected \[lower, upper\]"):
        Scenario(position_limits=((1.0, 1.0),))


@pytest.mark.parametrize("key", ["velocity_limits", "position_limits"])
def test_robot_on_the_papers_planar_arm_is_a_clear_error(key):
    with pytest.raises(ConfigError) as info:
        _scenario({key: "robot"}, paper_two_link())
    assert info.value.key == f"scenario.{key}" and "paper_two_link has no joint" in str(info.value)
    with pytest.raises(ConfigError) as info:  # the simulator resolves it in the same place
        from gainbench.design.families import linear_pd
        from gainbench.sim.trajectory import paper_trajectory
        ClosedLoop(paper_two_link(), paper_trajectory(), linear_pd(2), Scenario(**{key: "robot"}))
    assert info.value.key == f"scenario.{key}"


def test_robot_takes_a_urdfs_limits():
    arm = load_urdf_arm(EXAMPLES / "planar_two_link.urdf", payload=("tip", (0.0, 0.0, 0.0)))
    sc = _scenario({"velocity_limits": "robot", "position_limits": "robot"}, arm)
    assert sc.velocity_limits == (10.0, 10.0)
    assert sc.position_limits == ((-math.inf, math.inf),) * 2  # the planar URDF's joints have no range
    assert with_robot_defaults(Scenario(velocity_limits=(1.0, 2.0)), arm).velocity_limits == (1.0, 2.0)
    shown, sources = shown_limits(Scenario(), arm)
    assert shown.velocity_limits == (10.0, 10.0) and sources == {"velocity": "robot", "position": None}
    assert shown.position_limits is None  # no finite range to show
    assert shown_limits(Scenario(), paper_two_link())[1] == {"velocity": None, "position": None}


@needs_robots
@pytest.mark.parametrize("name, velocity", [("ur5_linear", (3.15,) * 3 + (3.2,) * 3),
                                            ("panda_linear", (2.175,) * 4 + (2.61,) * 3)])
def test_a_ur5_or_panda_design_gets_the_urdfs_velocity_limits(name, velocity):
    design = load_design(EXAMPLES / f"{name}.toml")
    assert design.scenario.velocity_limits is None  # not required: the file does not ask
    shown, sources = shown_limits(design.scenario, design.robot)
    assert shown.velocity_limits == velocity and sources["velocity"] == "robot"
    assert sources["position"] == "robot" and len(shown.position_limits) == design.robot.n
    required = with_robot_defaults(replace(design.scenario, velocity_limits="robot"), design.robot)
    assert required.velocity_limits == velocity

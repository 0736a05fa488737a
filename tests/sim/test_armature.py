"""Armature (reflected rotor inertia on M's diagonal) against Pinocchio's ``model.armature``: M,
C and its products, g and a PD+ closed loop of the UR5 and the Panda, and the planar arm; the
[robot] armature key and its refusals."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gainbench.sim.config import RobotTable
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.errors import ConfigError
from gainbench.sim.robot import paper_two_link
from gainbench.sim.schema import validate
from gainbench.sim.urdf import builtin_arm, builtin_arm_path, load_urdf_arm

from support.plants import pd_plus_pinocchio_run, pin_model, pin_q
from test_urdf import OFFSET, PLANAR, STATES, TIPS, needs_robots, relative  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
ARMATURE = {"ur5": (0.1, 0.2, 0.15, 0.05, 0.03, 0.01), "panda": (0.1,) * 7}
"""Unequal per joint for the UR5, so a value on the wrong joint shows."""


@pytest.fixture(scope="module")
def pin():
    return pytest.importorskip("pinocchio")


def _worst_against_pinocchio(pin, arm, model, payload: float, seed: int) -> dict:
    dyn = build_dynamics(arm)
    data = model.createData()
    rng = np.random.default_rng(seed)
    worst = {"M": 0.0, "C": 0.0, "g": 0.0, "h": 0.0, "Cw": 0.0}
    for _ in range(STATES):
        q, v, w = rng.uniform(-np.pi, np.pi, arm.n), rng.uniform(-2, 2, arm.n), rng.uniform(-2, 2, arm.n)
        pq = pin_q(model, q)
        C = pin.computeCoriolisMatrix(model, data, pq, v)
        M = pin.crba(model, data, pq)
        want = {"M": np.triu(M) + np.triu(M, 1).T, "C": C, "g": pin.computeGeneralizedGravity(model, data, pq),
                "h": C @ v, "Cw": C @ w}
        got = {"M": dyn.M(q, payload), "C": dyn.C(q, v, payload), "g": dyn.g(q, payload), "h": dyn.h(q, v, payload),
               "Cw": dyn.Cw(q, v, w, payload)}
        for key in worst:
            worst[key] = max(worst[key], relative(got[key], want[key]))
    return worst


@needs_robots
@pytest.mark.parametrize("name", ["ur5", "panda"])
@pytest.mark.parametrize("payload", [0.0, 2.5])
def test_armature_matches_pinocchio(pin, name, payload):
    arm = builtin_arm(name, payload=(TIPS[name], OFFSET), armature=ARMATURE[name])
    model = pin_model(pin, arm, builtin_arm_path(name), payload)
    worst = _worst_against_pinocchio(pin, arm, model, payload, 17)
    assert max(worst.values()) < 1e-10, worst
    # and the check can fail: Pinocchio without the armature is another M
    model.armature = np.zeros(arm.n)
    assert _worst_against_pinocchio(pin, arm, model, payload, 17)["M"] > 1e-3


def test_the_planar_arm_with_armature_matches_pinocchio(pin):
    armature = (0.3, 0.07)
    planar = replace(paper_two_link(), armature=armature)
    as_urdf = load_urdf_arm(PLANAR, payload=("tip", (0.0, 0.0, 0.0)), armature=armature)
    for payload in (0.0, 1.5):
        model = pin_model(pin, as_urdf, PLANAR, payload)
        for arm in (planar, as_urdf):
            worst = _worst_against_pinocchio(pin, arm, model, payload, 3)
            assert max(worst.values()) < 1e-10, (arm.name, worst)


def test_armature_adds_its_diagonal_and_leaves_c_and_g_alone():
    rigid, geared = paper_two_link(), replace(paper_two_link(), armature=(0.25, 0.5))
    a, b = build_dynamics(rigid), build_dynamics(geared)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, v, m = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2), rng.uniform(0, 2)
        np.testing.assert_allclose(np.array(b.M(q, m)) - np.array(a.M(q, m)), np.diag([0.25, 0.5]), atol=1e-14)
        for name, args in (("C", (q, v, m)), ("g", (q, m)), ("christoffel", (q, m)), ("h", (q, v, m))):
            np.testing.assert_array_equal(np.array(getattr(b, name)(*args)), np.array(getattr(a, name)(*args)))


def test_the_numpy_reference_has_the_armature_too():
    from gainbench.sim import reference

    geared = replace(paper_two_link(), armature=(0.25, 0.5))
    dyn = build_dynamics(geared)
    q = np.array([0.3, -1.1])
    M, _, _ = reference.model(geared, q, 0.7)
    np.testing.assert_allclose(M, np.array(dyn.M(q, 0.7)), atol=1e-14)


# ----- a PD+ run with armature against Pinocchio ------------------------------------------------

@needs_robots
@pytest.mark.parametrize("name, example", [("ur5", "ur5_linear_armature.toml"), ("panda", "panda_linear.toml")])
def test_a_pd_plus_run_with_armature_matches_a_pinocchio_rk4_loop(pin, name, example):
    """3 s of each example (the Panda's with 0.1 kg m^2 per joint added), feedforward and plant alike."""
    from gainbench.design.files import load_design
    from gainbench.sim.simulator import Simulator

    design = load_design(EXAMPLES / example)
    if design.robot.armature is None:
        design = replace(design, robot=replace(design.robot, armature=ARMATURE[name]))
    assert design.robot.armature is not None
    scenario = replace(design.scenario, horizon=3.0)
    design = replace(design, scenario=scenario)
    result = Simulator(design.closed_loop()).run(design.theta)
    want = pd_plus_pinocchio_run(pin, design, builtin_arm_path(name), scenario.horizon)
    assert np.abs(np.array(result.final_state) - want).max() < 1e-8
    rigid = pd_plus_pinocchio_run(pin, replace(design, robot=replace(design.robot, armature=None)),
                           builtin_arm_path(name), scenario.horizon)
    assert np.abs(np.array(result.final_state) - rigid).max() > 1e-7  # the armature shows (2e-6 and 4e-6 here)


# ----- the [robot] key --------------------------------------------------------------------------

PLANAR_DATA = {"links": [{"length": 1.0, "mass": 1.0, "com": 0.5, "inertia": 0.1}] * 2}


@pytest.mark.parametrize("table", [{"builtin": "paper_two_link", "armature": [0.1, 0.2]},
                                   {**PLANAR_DATA, "armature": [0.1, 0.2]}])
def test_the_armature_key_builds_planar_arms(table):
    robot = validate(RobotTable, table, "robot").build()
    assert robot.armature == (0.1, 0.2)


@needs_robots
def test_the_armature_key_builds_a_urdf_arm_and_its_fingerprint():
    plain = validate(RobotTable, {"builtin": "ur5"}, "robot").build()
    geared = validate(RobotTable, {"builtin": "ur5", "armature": [0.1] * 6}, "robot").build()
    assert plain.armature is None and geared.armature == (0.1,) * 6
    assert plain.fingerprint() != geared.fingerprint()
    assert "  armature (rotor inertia on M's diagonal): [0.1, 0.1, 0.1, 0.1, 0.1, 0.1] kg m^2" in geared.describe()


@pytest.mark.parametrize("armature, key, words", [
    ([0.1], "robot.armature", "a list of 2 rotor inertias"),
    ([], "robot.armature", "a list of 2 rotor inertias"),
    ([0.1, 0.2, 0.3], "robot.armature", "a list of 2 rotor inertias"),
    ([0.1, -0.5], "robot.armature[2]", ">= 0"),
    ([float("nan"), 0.1], "robot.armature[1]", "finite"),
    ([0.1, float("inf")], "robot.armature[2]", "finite"),
    ([0.1, 1e9], "robot.armature[2]", "<= 1e+08"),
    ("0.1", "robot.armature", "a list"),
])
@pytest.mark.parametrize("base", [{"builtin": "paper_two_link"}, PLANAR_DATA])
def test_a_bad_armature_is_one_clear_error(base, armature, key, words):
    with pytest.raises(ConfigError) as err:
        validate(RobotTable, {**base, "armature": armature}, "robot").build()
    assert err.value.key == key and words in err.value.expected, str(err.value)


def test_a_bad_armature_in_python_is_refused_too():
    with pytest.raises(ConfigError, match=r"robot.armature\[1\]: expected a number >= 0"):
        replace(paper_two_link(), armature=(-1.0, 0.0))


@needs_robots
def test_a_bad_armature_in_a_design_file_exits_2_with_one_line(tmp_path):
    text = (EXAMPLES / "ur5_linear_armature.toml").read_text()
    for bad, words in (("[0.1, 0.1, 0.1, 0.1, 0.1]", "a list of 6 rotor inertias"),
                       ("[0.1, 0.1, -0.1, 0.1, 0.1, 0.1]", "robot.armature[3]: expected a number >= 0"),
                       ("[0.1, 0.1, nan, 0.1, 0.1, 0.1]", "robot.armature[3]: expected a finite number")):
        path = tmp_path / "bad.toml"
        path.write_text(text.replace("armature = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]", f"armature = {bad}"))
        done = subprocess.run([sys.executable, "-m", "gainbench", "simulate", str(path)], capture_output=True,
                              text=True, cwd=ROOT)
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0] and words in lines[0], done.stderr


def test_a_file_without_armature_means_what_it_did_before_the_key():
    """The key is left out of a table's data when absent (a campaign's config_hash and a
    baseline's content are unchanged), and kept when present (it changes the plant)."""
    plain = validate(RobotTable, {"builtin": "paper_two_link"}, "robot")
    geared = validate(RobotTable, {"builtin": "paper_two_link", "armature": [0.1, 0.2]}, "robot")
    assert plain.model_dump(mode="json") == {"builtin": "paper_two_link"}
    assert geared.model_dump(mode="json") == {"builtin": "paper_two_link", "armature": [0.1, 0.2]}
    data = validate(RobotTable, PLANAR_DATA, "robot").model_dump(mode="json")
    assert "armature" not in data and "links" in data

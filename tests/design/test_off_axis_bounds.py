"""Wrists that are not symmetric (the Panda's last body is 2.2 mm off joint 7's axis): the last joint
is dropped from the bounds by bounding models whose perturbation bound covers the off-axis centre
of mass, the Coriolis split's asymmetric part is bounded analytically, m1 is the armature floor
when refining could gain only a few per cent, and both Panda examples are proved with the
defaults."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gainbench.design.bound_types import UncertaintySet
from gainbench.design.bounding_models import (MAX_ANGLES_KEPT, NEAR_AXIS, asymmetry_coriolis_bound, bounding_model,
                                              near_axis, reach, split_last_body)
from gainbench.design.model_bounds import FLOOR_TOLERANCES, model_bounds
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.scenario import Scenario
from gainbench.sim.trajectory import Sinusoids

from support.optional import needs_mujoco, needs_robots, no_bounds_store  # noqa: F401 - a fixture

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


@pytest.fixture(autouse=True)
def _fresh_bounds(no_bounds_store):
    yield


def _panda(armature=(0.1,) * 7):
    from gainbench.sim.urdf import builtin_arm
    return builtin_arm("panda", payload=("panda_hand", (0.0, 0.0, 0.1034)), armature=armature)


def _moved_last_body(arm, offset):
    """The arm with its last body's centre of mass moved by ``offset`` (m), mass unchanged."""
    last = arm.chain[-1]
    h = np.asarray(last.first_moment, float) + last.mass * np.asarray(offset, float)
    return replace(arm, chain=arm.chain[:-1] + (replace(last, first_moment=tuple(float(v) for v in h)),))


@needs_robots
def test_the_panda_wrist_is_near_its_axis_and_its_last_joint_is_dropped():
    arm = _panda()
    last = arm.chain[-1]
    u = np.asarray(last.axis, float) / np.linalg.norm(last.axis)
    h = np.asarray(last.first_moment, float)
    off = np.linalg.norm(h - (h @ u) * u) / last.mass
    assert 1e-3 < off < NEAR_AXIS * reach(arm)  # 2.2 mm off the axis: not a round-off, but near it
    assert near_axis(arm)
    for side in (-1, 0, 1):
        model = bounding_model(arm, side)
        assert model.pinned == (arm.n - 1,)
        assert (model.eps_fixed > 0) == (side != 0)  # the payload's terms see no body
    assert split_last_body(arm) is not None
    # 10 cm off the axis (9 % of the reach) is not near it: the joint stays, and so does the body
    normal = np.cross(u, [1.0, 0.0, 0.0]) / np.linalg.norm(np.cross(u, [1.0, 0.0, 0.0]))
    assert 0.05 < NEAR_AXIS * reach(arm) < 0.1
    far = _moved_last_body(arm, 0.1 * normal)
    assert not near_axis(far) and bounding_model(far, 1).pinned == () and split_last_body(far) is None
    assert bounding_model(far, 0).pinned == (arm.n - 1,)  # the payload alone is still on the axis


def test_an_arm_with_few_angles_keeps_its_last_joint_unless_the_body_is_on_the_axis():
    """A 2-joint URDF arm (one angle to refine over, at most MAX_ANGLES_KEPT) is refined as it is
    when its last body is off the axis, however little: dropping the joint would only add the
    perturbation bound to a refinement that converges anyway."""
    from gainbench.sim.urdf import load_urdf_arm

    arm = load_urdf_arm(EXAMPLES / "planar_two_link.urdf", payload=("tip", (0.0, 0.0, 0.0)))
    assert arm.n - 1 <= MAX_ANGLES_KEPT
    last = arm.chain[-1]
    u = np.asarray(last.axis, float) / np.linalg.norm(last.axis)
    h = np.asarray(last.first_moment, float)
    if np.linalg.norm(h - (h @ u) * u) <= 1e-9:  # on its axis: dropped exactly, no perturbation
        assert near_axis(arm) and bounding_model(arm, 1).eps_fixed == 0.0
    normal = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
    nudged = _moved_last_body(arm, 1e-4 * normal / np.linalg.norm(normal))
    assert not near_axis(nudged, payload=False) and bounding_model(nudged, 1).pinned == ()


@needs_robots
def test_the_bounding_models_sandwich_the_panda_mass_matrix():
    """M_low - eps I <= M(q, m) <= M_high + eps I at random configurations and payloads, and
    the payload model's B is the arm's own: the perturbation bound covers the off-axis wrist."""
    arm = _panda()
    dyn = build_dynamics(arm)
    low, high, payload = (bounding_model(arm, side) for side in (-1, 1, 0))
    rng = np.random.default_rng(7)
    for _ in range(60):
        q = rng.uniform(-np.pi, np.pi, arm.n)
        pinned = q.copy()
        pinned[-1] = 0.0
        for m in (0.0, 2.0):
            M = np.array(dyn.M(q, m))
            below = M - np.array(low.dynamics.M(pinned, m)) + low.eps(m) * np.eye(arm.n)
            above = np.array(high.dynamics.M(pinned, m)) + high.eps(m) * np.eye(arm.n) - M
            assert np.linalg.eigvalsh(below)[0] >= -1e-12
            assert np.linalg.eigvalsh(above)[0] >= -1e-12
        B = np.array(dyn.M(q, 1.0)) - np.array(dyn.M(q, 0.0))
        B_model = np.array(payload.dynamics.M(pinned, 1.0)) - np.array(payload.dynamics.M(pinned, 0.0))
        np.testing.assert_allclose(B_model, B, atol=1e-12)
    # and the gap is small: about 0.05 kg m^2 against lambda_max(M) of about 7
    assert 0.0 < high.eps(2.0) < 0.1


@needs_robots
def test_the_asymmetric_coriolis_part_is_bounded():
    """M = M_sym + M_delta exactly; M_sym does not depend on q7, and ||C_delta(q, y) z|| for unit
    y, z never exceeds asymmetry_coriolis_bound at random points."""
    arm = _panda()
    sym, delta = split_last_body(arm)
    d_arm, d_sym, d_delta = build_dynamics(arm), build_dynamics(sym), build_dynamics(delta)
    bound = asymmetry_coriolis_bound(arm, delta)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, arm.n)
        y, z = rng.normal(size=arm.n), rng.normal(size=arm.n)
        y, z = y / np.linalg.norm(y), z / np.linalg.norm(z)
        np.testing.assert_allclose(np.array(d_sym.M(q, 0.0)) + np.array(d_delta.M(q, 0.0)), np.array(d_arm.M(q, 0.0)),
                                   atol=1e-12)
        turned = q.copy()
        turned[-1] += 1.0
        np.testing.assert_allclose(np.array(d_sym.M(turned, 0.0)), np.array(d_sym.M(q, 0.0)), atol=1e-12)
        worst = max(worst, float(np.linalg.norm(np.array(d_delta.C(q, y, 0.0)) @ z)))
    assert 0.0 < worst < bound


def _slow_panda_scenario():
    trajectory = Sinusoids(offset=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
                           amplitude=((0.5,), (0.3,), (0.4,), (0.4,), (0.5,), (0.4,), (0.6,)),
                           frequency=((0.4,), (0.5,), (0.55,), (0.6,), (0.65,), (0.7,), (0.75,)),
                           phase=((0.0,),) * 7)
    return trajectory, Scenario(horizon=10.0, dt=0.001, payload=2.0, payload_nominal=1.0)


@needs_robots
def test_m1_is_the_armature_floor_when_refining_would_gain_a_few_per_cent():
    """The Panda's armature (0.1) lies within FLOOR_TOLERANCES tolerances of lambda_min(M)
    (0.104): m1 is the floor, no cell is spent on it; without armature it is refined."""
    trajectory, scenario = _slow_panda_scenario()
    uncertainty = UncertaintySet(0.0, 2.0, 1.0)
    b = model_bounds(_panda(), trajectory, scenario, uncertainty, "tight", 0.01, refine_cells=2000)
    record = b.refinement["m1"]
    assert b.m1 == 0.1 and record.cells == 0 and "not refined" in b.methods["m1"]
    assert 0.1 <= record.sampled <= 0.1 / (1 - FLOOR_TOLERANCES * 0.01)
    plain = model_bounds(_panda(None), trajectory, scenario, uncertainty, "tight", 0.01, refine_cells=2000)
    assert plain.refinement["m1"].cells > 0 and "armature" not in plain.methods["m1"]


def _certify(example: str) -> dict:
    """certify --json of an example, with the bounds store (the Panda campaign's test reuses it)."""
    env = {k: v for k, v in os.environ.items() if k != "GAINBENCH_BOUNDS_STORE"}
    done = subprocess.run([sys.executable, "-m", "gainbench", "certify", str(EXAMPLES / example), "--json"],
                          capture_output=True, text=True, cwd=ROOT, env=env)
    assert done.returncode == 0, done.stderr + done.stdout[-2000:]
    return json.loads(done.stdout)


@pytest.mark.slow
@needs_mujoco
def test_the_mjcf_panda_on_a_slow_cycle_is_proved_with_the_defaults():
    """About 110 s of CPU cold: four bounds over q2..q6 use their whole budget."""
    out = _certify("panda_mjcf_slow.toml")
    assert out["verdict"] == "proved" and out["scope"] == "global"
    assert out["m1"] == pytest.approx(0.1) and out["k_d1"] > out["delta_C"]
    for name, record in out["refinement"].items():  # every bound guaranteed against its best found value
        if name in ("m1",):
            assert record["bound"] <= record["sampled"]
        elif record["sampled"] > 0 and name in ("m2", "delta_M", "k_C", "k_C_delta"):
            assert record["bound"] >= record["sampled"] * (1 - 1e-9)


@pytest.mark.slow
@needs_robots
def test_the_urdf_panda_with_armature_on_a_slow_cycle_is_proved_with_the_defaults():
    out = _certify("panda_armature_slow.toml")
    assert out["verdict"] == "proved" and out["m1"] == pytest.approx(0.1)


@needs_mujoco
@needs_robots
def test_the_mjcf_and_urdf_pandas_carry_the_payload_at_the_same_point():
    """The MJCF example's payload (10.34 cm along the hand body's z, borrowed from the URDF's
    panda_hand_tcp) sits where the URDF's does: the same point on the last body, the same
    B = dM/dm, and M alike (both with armature 0.1) to 1e-10."""
    from gainbench.design.files import load_design

    mjcf = load_design(EXAMPLES / "panda_mjcf_slow.toml").robot
    urdf = load_design(EXAMPLES / "panda_armature_slow.toml").robot
    assert mjcf.payload.load.body == urdf.payload.load.body == 6
    np.testing.assert_allclose(mjcf.payload.load.point, urdf.payload.load.point, atol=1e-12)
    d_mjcf, d_urdf = build_dynamics(mjcf), build_dynamics(urdf)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 7)
        B_mjcf = np.array(d_mjcf.M(q, 1.0)) - np.array(d_mjcf.M(q, 0.0))
        B_urdf = np.array(d_urdf.M(q, 1.0)) - np.array(d_urdf.M(q, 0.0))
        np.testing.assert_allclose(B_mjcf, B_urdf, atol=1e-12)
        M_urdf = np.array(d_urdf.M(q, 2.0))
        assert np.abs(np.array(d_mjcf.M(q, 2.0)) - M_urdf).max() <= 1e-10 * np.abs(M_urdf).max()


def test_a_near_singular_m1_failure_points_to_the_armature():
    """m1 fails and the best found lambda_min(M) is below NEAR_SINGULAR of m2: the condition's
    detail names [robot] armature; with the armature floor already in m1 it does not."""
    from gainbench.design.certificate import NEAR_SINGULAR, model_conditions
    from gainbench.design.refine import RefinedBound
    from gainbench.sim.robot import paper_two_link
    from gainbench.sim.trajectory import paper_trajectory

    b = model_bounds(paper_two_link(), paper_trajectory(), Scenario(horizon=10.0, dt=0.001),
                     UncertaintySet(0.0, 1.0, 0.5), "tight")
    near = 0.5 * NEAR_SINGULAR * b.m2
    failing = replace(b, m1=-1.0, refinement={**b.refinement, "m1": RefinedBound(-1.0, near, 10, False, 10)})
    (m1,) = [c for c in model_conditions(failing) if c.key == "m1_positive"]
    assert not m1.holds and "[robot] armature" in m1.detail
    geared = replace(failing, methods={**b.methods, "m1": "the armature floor 0.001 kg m^2 ..."})
    (m1,) = [c for c in model_conditions(geared) if c.key == "m1_positive"]
    assert not m1.holds and "[robot] armature" not in m1.detail
    roomy = replace(failing, refinement={**b.refinement, "m1": RefinedBound(-1.0, 2 * NEAR_SINGULAR * b.m2, 10,
                                                                              False, 10)})
    (m1,) = [c for c in model_conditions(roomy) if c.key == "m1_positive"]
    assert "[robot] armature" not in m1.detail

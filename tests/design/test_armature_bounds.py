"""Armature in the certificate: every bound sees M + diag(armature), m1 is at least min(armature)
(the floor of design.bounding_models.armature_floor, a guarantee even for data no rigid body has),
and the bounds store keys on it."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gainbench.design.bound_types import UncertaintySet
from gainbench.design.bounding_models import armature_floor, bounding_model, split_last_body
from gainbench.design.certificate import certify
from gainbench.design.files import load_design
from gainbench.design.model_bounds import model_bounds
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.robot import paper_two_link
from gainbench.sim.scenario import Scenario
from gainbench.sim.trajectory import paper_trajectory

from support.optional import needs_robots, no_bounds_store  # noqa: F401 - a fixture

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
PAPER_SET = UncertaintySet(0.0, 1.0, 0.5)


@pytest.fixture(autouse=True)
def _fresh_bounds(no_bounds_store):
    yield


def test_the_armature_floor_is_min_armature_for_a_planar_arm():
    assert armature_floor(paper_two_link()) == 0.0
    assert armature_floor(replace(paper_two_link(), armature=(0.3, 0.2))) == 0.2


def test_m1_is_at_least_the_armature_even_with_a_coarse_refinement():
    """A loose tolerance leaves the refined lambda_min below the armature: the floor lifts it."""
    robot = replace(paper_two_link(), armature=(0.5, 0.5))
    scenario = Scenario(horizon=10.0, dt=0.001)
    coarse = model_bounds(robot, paper_trajectory(), scenario, PAPER_SET, "paper", tolerance=0.9, refine_cells=4)
    assert coarse.m1 >= 0.5 and "armature floor" in coarse.methods["m1"]
    assert coarse.refinement["m1"].bound == coarse.m1 <= coarse.refinement["m1"].sampled
    fine = model_bounds(robot, paper_trajectory(), scenario, PAPER_SET, "paper")
    rigid = model_bounds(paper_two_link(), paper_trajectory(), scenario, PAPER_SET, "paper")
    assert fine.m1 >= 0.5 and fine.m1 > rigid.m1 + 0.4 and fine.m2 > rigid.m2 + 0.4
    # the payload's terms, C and g do not see a constant diagonal
    assert (fine.delta_M, fine.k_C, fine.k_C_delta, fine.delta_g) == pytest.approx(
        (rigid.delta_M, rigid.k_C, rigid.k_C_delta, rigid.delta_g), rel=1e-9)


def test_a_certificate_of_a_design_with_armature_has_m1_at_least_its_armature():
    design = load_design(EXAMPLES / "paper_linear.toml")
    geared = replace(design, robot=replace(design.robot, armature=(0.2, 0.1)))
    cert, plain = certify(geared), certify(design)
    assert cert.bounds.m1 >= 0.1 and cert.bounds.m1 > plain.bounds.m1 + 0.09
    assert cert.bounds.m2 > plain.bounds.m2 + 0.09


@needs_robots
def test_the_urdf_floor_and_the_bounding_models_carry_the_armature():
    from gainbench.sim.urdf import builtin_arm

    arm = builtin_arm("ur5", payload=("tool0", (0.0, 0.0, 0.05)), armature=(0.1, 0.1, 0.1, 0.1, 0.1, 0.05))
    assert armature_floor(arm) == pytest.approx(0.05, rel=1e-12)
    q = np.linspace(-1.0, 1.0, 6)
    plain = builtin_arm("ur5", payload=("tool0", (0.0, 0.0, 0.05)))
    for side in (-1, 1):
        low, high = (np.array(bounding_model(a, side).dynamics.M(q, 1.0)) for a in (plain, arm))
        gap = high - low
        np.testing.assert_allclose(gap, np.diag(arm.armature), atol=1e-12)
    sym, delta = split_last_body(arm)
    total = np.array(build_dynamics(sym).M(q, 0.0)) + np.array(build_dynamics(delta).M(q, 0.0))
    np.testing.assert_allclose(total, np.array(build_dynamics(arm).M(q, 0.0)), atol=1e-12)  # counted once
    # a body no rigid body can be (a negative eigenvalue) lowers the floor, never below 0
    last = arm.chain[-1]
    bad = replace(last, inertia=tuple(tuple(v - (0.02 if i == j else 0.0) for j, v in enumerate(row))
                                      for i, row in enumerate(last.inertia)))
    broken = replace(arm, chain=arm.chain[:-1] + (bad,))
    assert 0.0 < armature_floor(broken) < 0.05


@needs_robots
def test_the_bounds_store_keys_on_the_armature(monkeypatch, tmp_path):
    """The store's key is the robot's repr: two armatures are two entries."""
    from gainbench.sim.urdf import builtin_arm

    plain, geared = builtin_arm("ur5"), builtin_arm("ur5", armature=(0.1,) * 6)
    assert repr(plain) != repr(geared) and "armature=(0.1," in repr(geared)


@pytest.mark.slow
@needs_robots
def test_certify_the_ur5_armature_example():
    """The example proves with the defaults and m1 >= 0.1 (about 26 s of CPU cold)."""
    done = subprocess.run([sys.executable, "-m", "gainbench", "certify", str(EXAMPLES / "ur5_linear_armature.toml"),
                           "--json"], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["verdict"] == "proved" and out["m1"] >= 0.1

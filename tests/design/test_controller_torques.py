"""The exported gb_torque equals the simulator's own compiled controller (issue 22, item 2): at seeded
random states and references, for every gain family on the paper's arm and for URDF and MJCF arms,
to 1e-12 (relative to the torque's largest entry); gb_reference equals the design's trajectory;
a non-finite input, or a torque that overflows, gives -1 and zeros."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gainbench.design.families import FAMILIES, get_family
from gainbench.design.files import load_design
from gainbench.sim.compile import load_compiled

from support.c_controller import EXAMPLE_DESIGNS, SATURATING, compile_controller, design_variant, export_folder
from support.optional import has_package, needs_mujoco, needs_robots

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
AGREEMENT = 1e-12
STATES = 200


def _seeded_gains(family_name: str, n: int, seed: int) -> dict:
    """A [controller] table of the family with gains drawn in its bounds (seeded)."""
    family = get_family(family_name, n)
    rng = np.random.default_rng(seed)
    theta = rng.uniform(family.lower_bounds(), family.upper_bounds())
    return {"family": family_name, "gains": family.as_dict(theta)}


def _exported_and_compiled(tmp_path, example: str, label: str, scenario: dict | None = None,
                           family: str | None = None):
    """(design, the compiled export, the simulator's compiled tracking controller, its p)."""
    n = load_design(design_variant(example, tmp_path / f"{label}_probe.toml")).robot.n
    controller = _seeded_gains(family, n, 7) if family else None
    path = design_variant(example, tmp_path / f"{label}.toml", scenario, controller)
    design = load_design(path)
    loop = design.closed_loop()
    sc = loop.scenario
    simulator = load_compiled(loop.tracking_controller, require_compiler=True).function
    p = loop.parameters(design.theta, sc.payload, sc.payload_nominal)
    return design, compile_controller(export_folder(path, tmp_path / f"{label}_export"), n), simulator, p


def _random_states(design, rng, count: int):
    """(t, q, v, q_d, v_d, a_d): half near the reference, half anywhere (errors of a radian and more)."""
    n = design.robot.n
    horizon = design.scenario.horizon
    for i in range(count):
        t = float(rng.uniform(0.0, horizon))
        q_d, v_d, a_d = (np.asarray(x, float).ravel() for x in design.trajectory.evaluate(np.array([t])))
        if i % 2:
            q, v = q_d + rng.normal(0.0, 0.05, n), v_d + rng.normal(0.0, 0.5, n)
        else:
            q, v = rng.uniform(-math.pi, math.pi, n), rng.uniform(-4.0, 4.0, n)
        yield t, q, v, q_d, v_d, a_d


def _worst_torque_difference(design, controller, simulator, p, seed: int = 11) -> tuple[float, set[int]]:
    """The largest relative difference of gb_torque from the simulator's applied torque over the
    random states, and the statuses gb_torque returned (each checked against the limits)."""
    sc = design.closed_loop().scenario
    limits = None if sc.torque_limits is None else np.asarray(sc.torque_limits, float)
    rng = np.random.default_rng(seed)
    worst, statuses = 0.0, set()
    for t, q, v, q_d, v_d, a_d in _random_states(design, rng, STATES):
        u, u_applied = (np.asarray(x, float).ravel() for x in simulator(q, v, np.concatenate([q_d, v_d, a_d]), p))
        status, tau = controller.torque(q, v, q_d, v_d, a_d, fill=np.nan)
        clipped = bool(sc.saturate and (np.abs(u) > limits).any())
        assert status == (1 if clipped else 0), (status, u, limits)
        statuses.add(status)
        worst = max(worst, float(np.abs(tau - u_applied).max() / np.abs(u_applied).max()))
    return worst, statuses


PLANAR = [("paper_linear", None, None), ("paper_nonlinear", None, None), ("paper_linear", None, "paper_coupled"),
          ("paper_linear", None, "floored_nonlinear"), ("paper_nonlinear", SATURATING, None)]


def test_every_family_is_covered():
    assert {family or load_design(EXAMPLES / EXAMPLE_DESIGNS[example]).family.name
            for example, _, family in PLANAR} == set(FAMILIES)


@pytest.mark.parametrize("example, scenario, family", PLANAR,
                         ids=["linear_pd", "paper_nonlinear", "paper_coupled", "floored_nonlinear", "saturating"])
def test_the_planar_export_is_the_simulators_controller(tmp_path, example, scenario, family):
    design, controller, simulator, p = _exported_and_compiled(tmp_path, example, "planar", scenario, family)
    worst, statuses = _worst_torque_difference(design, controller, simulator, p)
    print({"design": f"planar {family or design.family.name}", "torque": worst})
    assert worst < AGREEMENT
    assert statuses == ({0, 1} if scenario else {0})


@needs_robots
@pytest.mark.parametrize("example, family", [("ur5", None), ("ur5", "floored_nonlinear"), ("panda", None)])
def test_the_urdf_export_is_the_simulators_controller(tmp_path, example, family):
    design, controller, simulator, p = _exported_and_compiled(tmp_path, example, example, None, family)
    worst, _ = _worst_torque_difference(design, controller, simulator, p)
    print({"design": f"{example} {family or design.family.name}", "torque": worst})
    assert worst < AGREEMENT


@needs_mujoco
@pytest.mark.parametrize("family", [None, "paper_coupled"])
def test_the_mjcf_export_is_the_simulators_controller(tmp_path, family):
    design, controller, simulator, p = _exported_and_compiled(tmp_path, "panda_mjcf", "panda_mjcf", None, family)
    worst, _ = _worst_torque_difference(design, controller, simulator, p)
    print({"design": f"panda_mjcf {family or design.family.name}", "torque": worst})
    assert worst < AGREEMENT


def test_the_comparison_can_fail(tmp_path):
    """Another design's controller (the nominal payload changed) is told apart."""
    design, controller, simulator, p = _exported_and_compiled(tmp_path, "paper_linear", "other",
                                                             {"payload_nominal": 0.6})
    p_other = design.closed_loop().parameters(design.theta, 1.0, 0.5)
    assert _worst_torque_difference(design, controller, simulator, p_other)[0] > 1e-6


def test_gb_reference_is_the_design_files_trajectory(tmp_path):
    for example in ("paper_nonlinear", "ur5"):
        if example == "ur5" and not has_package("example-robot-data"):
            continue
        path = design_variant(example, tmp_path / f"ref_{example}.toml")
        design = load_design(path)
        controller = compile_controller(export_folder(path, tmp_path / f"ref_{example}_export"), design.robot.n)
        times = np.linspace(0.0, 2 * design.scenario.horizon, 97)
        want = design.trajectory.evaluate(times)
        for i, t in enumerate(times):
            for got, expected in zip(controller.reference(float(t)), want):
                expected = np.asarray(expected, float)[i] if np.ndim(expected) > 1 else expected
                assert np.abs(got - expected).max() <= AGREEMENT * max(1.0, np.abs(expected).max())


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_input_gives_minus_one_and_zeros(tmp_path, bad):
    design, controller, _, _ = _exported_and_compiled(tmp_path, "paper_nonlinear", "nonfinite", SATURATING)
    good = [np.array([0.3, 1.1]), np.array([0.2, -0.4]), np.array([0.35, 1.0]), np.array([0.1, 0.0]),
            np.array([1.0, -2.0])]
    assert controller.torque(*good, fill=np.nan)[0] in (0, 1)
    for which in range(5):
        for joint in range(2):
            inputs = [x.copy() for x in good]
            inputs[which][joint] = bad
            status, tau = controller.torque(*inputs, fill=7.0)
            assert status == -1 and (tau == 0.0).all(), (which, joint, status, tau)


def test_a_torque_that_overflows_gives_minus_one_and_zeros(tmp_path):
    """Finite inputs whose torque is not finite (C q' q_d' overflows) are refused too."""
    _, controller, _, _ = _exported_and_compiled(tmp_path, "paper_linear", "overflow")
    status, tau = controller.torque([0.3, 1.1], [1e200, 1e200], [0.3, 1.1], [1e200, 1e200], [0.0, 0.0], fill=7.0)
    assert status == -1 and (tau == 0.0).all(), (status, tau)

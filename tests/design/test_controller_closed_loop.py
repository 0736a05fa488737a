"""The exported controller as a robot runs it (issue 22, item 2): compiled with gcc's strictest C99
flags, called through ctypes at the design's rate (gb_reference at the stage or sample times,
gb_torque on the plant's state), it drives a plant that owes nothing to gainbench's CasADi model
(tests/support/plants.py: the paper's arm in closed form, Pinocchio's ABA for a URDF arm, MuJoCo for
an MJCF arm) and reproduces ``gainbench simulate``: the final state, the ISE per joint and the peak
torque per joint to 1e-9 (relative).

The simulator's peak is of the commanded torque (before the clipping of a saturating design); the
controller returns the clipped one, whose peak is min(peak, limit) joint by joint, exactly.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from gainbench.design.controller_c import HEADER_NAME
from gainbench.design.files import load_design
from gainbench.sim.scenario import starting_state
from gainbench.sim.simulator import Simulator

from support.c_controller import SATURATING, compile_controller, design_variant, export_folder
from support.optional import has_package, needs_mujoco, needs_robots
from support.plants import MujocoArm, PaperArm, PinocchioArm, continuous_run, sampled_run

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
AGREEMENT = 1e-9
"""Issue 22: the largest relative difference allowed from ``gainbench simulate``."""


def _plant_of(example: str, design, payload: float):
    """The independent plant of the example's robot, carrying ``payload`` kg."""
    if example.startswith("paper"):
        return PaperArm(design, payload)
    if example == "panda_mjcf":
        pytest.importorskip("mujoco")
        return MujocoArm(design, EXAMPLES / "menagerie_panda" / "panda.xml", payload)
    pin = pytest.importorskip("pinocchio")
    from gainbench.sim.urdf import builtin_arm_path

    return PinocchioArm(pin, design, builtin_arm_path(example), payload)


def _relative(got, want) -> np.ndarray:
    """|got - want| / |want| entry by entry (a zero wanted: the absolute difference)."""
    got, want = np.asarray(got, float), np.asarray(want, float)
    scale = np.where(want == 0.0, 1.0, np.abs(want))
    return np.abs(got - want) / scale


def _closed_loop_against_simulate(tmp_path: Path, example: str, label: str, scenario: dict) -> dict:
    """Export the variant, drive the independent plant with it as ``gainbench simulate`` integrates,
    and return the largest relative differences of the final state (against its largest entry),
    the ISE per joint and the peak torque per joint, with the run and the simulator's result."""
    path = design_variant(example, tmp_path / f"{label}.toml", scenario)
    design = load_design(path)
    folder = export_folder(path, tmp_path / f"{label}_export")
    controller = compile_controller(folder, design.robot.n)
    sc = design.closed_loop().scenario  # with the robot's defaults (the URDF's torque limits)
    rate = sc.sampling.rate if sc.sampling is not None else 1.0 / sc.dt
    assert f"#define GB_SAMPLE_RATE_HZ {float(rate)!r}\n" in (folder / HEADER_NAME).read_text()  # the rate it runs at
    want = Simulator(design.closed_loop()).run(design.theta)
    assert not want.diverged
    plant = _plant_of(example, design, sc.payload)
    x0 = np.concatenate(starting_state(sc, design.robot.n))
    if sc.sampling is None:
        run = continuous_run(plant, controller.torque, controller.reference, x0, sc.dt, sc.steps)
    else:
        run = sampled_run(plant, controller.torque, controller.reference, x0, sc.sampling.rate, sc.substeps,
                          sc.periods, sc.sampling.delay)
    peak = np.asarray(want.peak_torque, float)
    if sc.saturate:
        peak = np.minimum(peak, np.asarray(sc.torque_limits, float))
    final = np.asarray(want.final_state, float)
    return {"final_state": float(np.abs(run.final_state - final).max() / np.abs(final).max()),
            "ise": float(_relative(run.ise, want.ise_per_joint).max()),
            "peak_torque": float(_relative(run.peak, peak).max()),
            "run": run, "result": want}


def _assert_agrees(worst: dict) -> None:
    figures = {key: worst[key] for key in ("final_state", "ise", "peak_torque")}
    print(figures)  # the agreement figures (pytest -s shows them)
    assert max(figures.values()) < AGREEMENT, figures


# ----- continuous designs ---------------------------------------------------------------------

@pytest.mark.parametrize("example, horizon", [("paper_linear", 3.0), ("paper_nonlinear", 3.0)])
def test_the_paper_designs_run_by_the_export_reproduce_simulate(tmp_path, example, horizon):
    worst = _closed_loop_against_simulate(tmp_path, example, example, {"horizon": horizon})
    assert set(worst["run"].statuses) == {0}
    _assert_agrees(worst)


def test_a_saturating_design_clips_in_the_export_and_still_reproduces_simulate(tmp_path):
    worst = _closed_loop_against_simulate(tmp_path, "paper_linear", "saturating", {**SATURATING, "horizon": 2.0})
    statuses = worst["run"].statuses
    assert 1 in statuses and 0 in statuses, sorted(set(statuses))  # it clipped, and not always
    assert max(worst["result"].peak_torque[0] / 150.0, worst["result"].peak_torque[1] / 40.0) > 1.0
    _assert_agrees(worst)


@needs_robots
def test_the_ur5_run_by_the_export_under_pinocchio_reproduces_simulate(tmp_path):
    worst = _closed_loop_against_simulate(tmp_path, "ur5", "ur5", {"horizon": 1.0})
    _assert_agrees(worst)


@needs_robots
def test_the_panda_urdf_run_by_the_export_under_pinocchio_reproduces_simulate(tmp_path):
    worst = _closed_loop_against_simulate(tmp_path, "panda", "panda", {"horizon": 0.3})
    _assert_agrees(worst)


@needs_mujoco
def test_the_panda_mjcf_run_by_the_export_under_mujoco_reproduces_simulate(tmp_path):
    worst = _closed_loop_against_simulate(tmp_path, "panda_mjcf", "panda_mjcf", {"horizon": 0.3})
    _assert_agrees(worst)


def test_the_comparison_can_fail(tmp_path):
    """Another plant (the actual payload taken for the nominal one) is seen at once."""
    path = design_variant("paper_linear", tmp_path / "wrong_plant.toml", {"horizon": 0.5})
    design = load_design(path)
    controller = compile_controller(export_folder(path, tmp_path / "export"), 2)
    want = Simulator(design.closed_loop()).run(design.theta)
    run = continuous_run(PaperArm(design, design.scenario.payload_nominal), controller.torque, controller.reference,
                         np.zeros(4), design.scenario.dt, design.scenario.steps)
    assert _relative(run.ise, want.ise_per_joint).max() > 1e-3


# ----- sampled designs ------------------------------------------------------------------------

@pytest.mark.parametrize("delay", [False, True])
def test_a_sampled_paper_design_run_by_the_export_reproduces_simulate(tmp_path, delay):
    scenario = {"horizon": 2.0, "sampling": {"rate": 250.0, "delay": delay}}
    worst = _closed_loop_against_simulate(tmp_path, "paper_nonlinear", f"sampled_{delay}", scenario)
    _assert_agrees(worst)


def test_a_sampled_saturating_design_reproduces_simulate(tmp_path):
    scenario = {**SATURATING, "horizon": 1.0, "sampling": {"rate": 500.0, "delay": True}}
    worst = _closed_loop_against_simulate(tmp_path, "paper_linear", "sampled_saturating", scenario)
    assert 1 in worst["run"].statuses
    _assert_agrees(worst)


@needs_robots
def test_a_sampled_ur5_design_at_500_hz_reproduces_simulate(tmp_path):
    scenario = {"horizon": 0.5, "sampling": {"rate": 500.0, "delay": True}}
    _assert_agrees(_closed_loop_against_simulate(tmp_path, "ur5", "ur5_500hz", scenario))


# ----- through the command line, and the full horizons (slow) -----------------------------------

def test_the_export_reproduces_gainbench_simulate_json(tmp_path, capsys):
    from gainbench.cli import main

    path = design_variant("paper_nonlinear", tmp_path / "cli.toml", {"horizon": 1.0})
    assert main(["simulate", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    design = load_design(path)
    controller = compile_controller(export_folder(path, tmp_path / "export"), 2)
    run = continuous_run(PaperArm(design, 1.0), controller.torque, controller.reference, np.zeros(4), 1e-3, 1000)
    final = np.asarray(out["final_state"], float)
    assert np.abs(run.final_state - final).max() / np.abs(final).max() < AGREEMENT
    assert _relative(run.ise, out["ise_per_joint"]).max() < AGREEMENT
    assert _relative(run.peak, out["peak_torque"]).max() < AGREEMENT


@pytest.mark.slow
@pytest.mark.parametrize("example, scenario", [
    ("paper_linear", {}), ("paper_nonlinear", {}), ("paper_linear", SATURATING),
    ("paper_nonlinear", {"sampling": {"rate": 250.0, "delay": True}}),
    ("ur5", {}), ("panda", {"horizon": 3.0}), ("panda_mjcf", {"horizon": 3.0}),
])
def test_the_full_horizons_reproduce_simulate(tmp_path, example, scenario):
    if example == "panda_mjcf":
        pytest.importorskip("mujoco")
    elif not example.startswith("paper") and not has_package("example-robot-data"):
        pytest.skip("example-robot-data (gainbench[robots]) not installed")
    _assert_agrees(_closed_loop_against_simulate(tmp_path, example, "full", scenario))

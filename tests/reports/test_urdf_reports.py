"""Reports of arms with 6 and 7 joints: every joint's panel in Figure 1 and the robustness page
with no text overlapping, a URDF arm's description and effort limits on the set-up page, long
trajectory formulas shortened."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gainbench.reports.campaign_report import FORMULA_SHOWN, _robot_lines, _torque_limit_text, _trajectory_lines
from gainbench.reports.figures import figure1, robustness_figure
from gainbench.sim.errors import ConfigError
from gainbench.sim.scenario import Scenario

from test_pages import _overlaps, _texts  # noqa: E402 - the overlap check of the report's pages

ROOT = Path(__file__).resolve().parents[2]


def _series(n: int, seed: int) -> SimpleNamespace:
    """A time series of n joints shaped like the simulator's (errors decaying, torques)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 9.0, 901)
    error = 0.01 * rng.normal(size=(1, n)) * np.exp(-t)[:, None] * np.cos(3 * t)[:, None]
    u = 20 * rng.normal(size=(1, n)) * np.sin(t)[:, None]
    result = SimpleNamespace(tail_start=8.3, tail_max_error=np.abs(error[-90:]).max(axis=0))
    return SimpleNamespace(t=t, error=error, u=u, result=result)


def _view(label: str, n: int, seed: int) -> SimpleNamespace:
    payloads = np.linspace(0.0, 3.0, 5)
    rng = np.random.default_rng(seed)
    return SimpleNamespace(label=label, sweep={"payloads": payloads, "ise": 1e-4 * (1 + payloads),
                                               "tail": 1e-3 * (1 + payloads), "peak": rng.uniform(1, 100, (5, n))})


@pytest.mark.parametrize("n", [6, 7])
def test_figure1_has_a_panel_per_joint_and_no_text_overlaps(n):
    limits = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0, 28.0][:n]
    fig = figure1([("best linear_pd", _series(n, 1)), ("best paper_nonlinear", _series(n, 2))], limits)
    titles = [t for t in _texts(fig) if "joint" in t]
    assert sum("error" in t for t in titles) == n and sum("torque" in t for t in titles) == n
    assert _overlaps(fig) == []


@pytest.mark.parametrize("n", [6, 7])
def test_the_robustness_page_has_every_joint_and_no_text_overlaps(n):
    fig = robustness_figure([_view("best linear_pd", n, 1), _view("best paper_nonlinear", n, 2)], [28.0] * n)
    assert sum(t.startswith("peak |u") for t in _texts(fig)) == n
    assert _overlaps(fig) == []


def test_a_urdf_arm_is_described_by_its_own_lines_with_its_effort_limits():
    from gainbench.design.files import load_design

    try:
        robot = load_design(ROOT / "examples" / "ur5_linear.toml").robot
    except ConfigError as exc:
        pytest.skip(f"no built-in UR5: {exc}")
    lines = _robot_lines(robot)
    assert lines == robot.describe()
    assert any("effort 150 N m" in line for line in lines) and any("payload on tool0" in line for line in lines)
    no_limits = Scenario(horizon=1.0, dt=1e-3)
    assert _torque_limit_text(no_limits, robot) == (
        "torque limits (the robot's effort limits) [150.0, 150.0, 150.0, 28.0, 28.0, 28.0] N m")


def test_long_trajectory_formulas_are_shortened_one_line_per_joint():
    formula = "0.5*sin(t)" + " + 0.1*cos(3*t)" * 40
    lines = _trajectory_lines({"kind": "expression", "q": [formula, "t"]})
    assert lines[0] == "kind = expression"
    assert lines[1].startswith("q_d,1(t) = 0.5*sin(t)") and f"({len(formula)} characters)" in lines[1]
    assert len(lines[1]) < FORMULA_SHOWN + 40 and lines[2] == "q_d,2(t) = t"

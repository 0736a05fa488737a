"""Design files: a robot, a trajectory, a scenario and a controller (family + gains) in TOML.

``gainbench simulate`` and ``gainbench certify`` read them; campaigns export their best
designs in the same format.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from sim.closed_loop import ClosedLoop
from sim.config import Table, parse_robot, parse_scenario, parse_trajectory
from sim.errors import ConfigError
from sim.robot import RobotSpec
from sim.scenario import Scenario
from sim.trajectory import Trajectory

from .families import GainFamily, get_family


@dataclass(frozen=True)
class Design:
    """Everything needed to simulate (and certify) one controller on one robot."""

    name: str
    robot: RobotSpec
    trajectory: Trajectory
    scenario: Scenario
    family: GainFamily
    theta: np.ndarray
    description: str = ""
    extra: Mapping[str, Any] | None = None  # tables other packages read (e.g. [certificate])

    def closed_loop(self, scenario: Scenario | None = None) -> ClosedLoop:
        return ClosedLoop(self.robot, self.trajectory, self.family, scenario or self.scenario)


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file; a missing or malformed file is a ConfigError naming it."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError("(file)", "a readable TOML file", exc.strerror, file=str(path)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("(syntax)", "valid TOML", str(exc), file=str(path)) from None


def parse_design(data: Mapping[str, Any], extra_tables: tuple[str, ...] = ("certificate",)) -> Design:
    """Build a Design from parsed TOML; errors name the key path."""
    top = Table(data, "")
    name = top.string("name", "design")
    description = top.string("description", "")
    robot = parse_robot(top.table("robot"))
    trajectory = parse_trajectory(top.table("trajectory"), robot.n)
    scenario = parse_scenario(top.table("scenario", {}), robot.n)
    ct = top.table("controller")
    family = get_family(ct.string("family"), robot.n)
    gains = ct.raw("gains")
    if not isinstance(gains, Mapping):
        raise ConfigError("controller.gains", "a table of per-joint parameter lists", gains)
    theta = family.theta(gains)
    ct.finish()
    extra = {key: top.raw(key) for key in extra_tables if top.has(key)}
    top.finish()
    design = Design(name, robot, trajectory, scenario, family, theta, description, extra)
    design.closed_loop()  # cross-checks joint counts and the payload mount
    return design


def load_design(path: str | Path) -> Design:
    """Read and validate a design file."""
    data = read_toml(path)
    try:
        return parse_design(data)
    except ConfigError as exc:
        raise exc.in_file(str(path)) from None

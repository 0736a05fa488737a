"""What travels with an exported controller: ``manifest.json`` and, for linear PD+, ros2_control
parameters.

The manifest says what the C code was designed for and what was proved about it: the joints in
the order of the C arrays, units, the rate, the limits (torque, velocity, position), the nominal
payload and the interval the certificate covers, the certificate's verdict, mu, r and SDP bound,
and the design's hash. The ros2_control file configures ``joint_trajectory_controller`` on the
effort interface with the design's diagonal K_p and K_d; that controller has no model, so the
feedforward (9) must come from elsewhere (the comment at its top says so).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..sim.scenario import shown_limits
from ..sim.version import GAINBENCH_VERSION
from .certificate import Certificate
from .controller_c import HEADER_NAME, SOURCE_NAME
from .describe import ultimate_lines
from .files import Design

__all__ = ["MANIFEST_NAME", "ROS2_PARAMS_NAME", "ROS2_HEADER", "MANIFEST_FORMAT", "CertificateSummary", "certificate_summary", "joint_names",
           "manifest", "ros2_params"]

MANIFEST_NAME = "manifest.json"
ROS2_PARAMS_NAME = "ros2_control_params.yaml"
ROS2_HEADER = "# ros2_control parameters of design "
"""How the ros2_control file gainbench writes begins: an export recognises its own earlier file by it."""
MANIFEST_FORMAT = 1
"""The manifest's layout version: raised when a key changes meaning or goes."""


@dataclass(frozen=True)
class CertificateSummary:
    """What the manifest states of a certificate (``certificate_summary``), or why there is none."""

    verdict: str | None
    mu: float | None
    r: float | None
    sdp_position_bound: tuple[float, ...] | None
    sdp_set_holds_initial_error: bool | None
    bounds_mode: str | None
    payload_interval: tuple[float, float]
    note: str

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "mu_per_s": self.mu, "r": self.r,
                "sdp_position_bound_rad": None if self.sdp_position_bound is None else list(self.sdp_position_bound),
                "sdp_set_holds_initial_error": self.sdp_set_holds_initial_error, "bounds_mode": self.bounds_mode,
                "payload_interval_kg": list(self.payload_interval), "note": self.note}


def joint_names(robot) -> tuple[str, ...]:
    """The joints' names in the order of the C arrays: a robot file's, else joint1, joint2, ...
    (a planar arm's data names none).

    Parameters
    ----------
    robot : sim.robot.Robot
        The robot.

    Returns
    -------
    tuple of str
        One name per joint.
    """
    names = getattr(robot, "joints", None)
    return tuple(names) if names else tuple(f"joint{i + 1}" for i in range(robot.n))


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def certificate_summary(cert: Certificate | None, payload_interval: tuple[float, float],
                        note: str = "") -> CertificateSummary:
    """The manifest's view of a certificate: verdict, mu, r, the SDP ultimate bound per joint.

    Parameters
    ----------
    cert : Certificate or None
        The design's certificate; None when it was not computed (``note`` says why).
    payload_interval : tuple of float
        (payload_min, payload_max), kg: the interval the certificate covers.
    note : str
        Why there is no certificate, or a remark on it.

    Returns
    -------
    CertificateSummary
        The summary.
    """
    if cert is None:
        return CertificateSummary(None, None, None, None, None, None, payload_interval, note or "not computed")
    ult = cert.ultimate
    proved = ult is not None and ult.feasible and ult.position_bound is not None
    return CertificateSummary(
        cert.verdict, _finite(cert.mu) if cert.constants else None, _finite(cert.r) if cert.constants else None,
        tuple(float(b) for b in ult.position_bound) if proved else None,
        bool(ult.contains_initial_error) if proved else None, cert.bounds.mode, payload_interval,
        note or ("" if proved else ultimate_lines(ult, None)[0].strip() if ult is not None else
                 "the SDP ultimate bound was not computed"))


def manifest(design: Design, design_file: str, sha256: str, summary: CertificateSummary,
             ros2: bool) -> dict[str, Any]:
    """The manifest of one exported controller (JSON-ready: no NaN or infinity, null instead).

    Parameters
    ----------
    design : Design
        The design exported.
    design_file : str
        The design file's name, as given.
    sha256 : str
        The design's hash (``design.files.design_sha256``).
    summary : CertificateSummary
        Its certificate, or why there is none.
    ros2 : bool
        Whether ros2_control parameters were written beside it.

    Returns
    -------
    dict
        The manifest.
    """
    robot = design.robot
    scenario, sources = shown_limits(design.scenario, robot)  # required ones, else the robot file's (shown)
    n = robot.n
    sampling = scenario.sampling
    rate = sampling.rate if sampling is not None else 1.0 / scenario.dt
    positions = scenario.position_limits or ((-math.inf, math.inf),) * n
    joints = []
    for i, name in enumerate(joint_names(robot)):
        joints.append({"index": i, "name": name,
                       "torque_limit_nm": None if scenario.torque_limits is None else scenario.torque_limits[i],
                       "velocity_limit_rad_s": (None if scenario.velocity_limits is None
                                                else _finite(scenario.velocity_limits[i])),
                       "torque_rate_limit_nm_s": (None if scenario.torque_rate_limit is None
                                                  else scenario.torque_rate_limit[i]),
                       "position_limits_rad": [_finite(positions[i][0]), _finite(positions[i][1])]})
    required = set(design.scenario.required_limits())
    limits = {"torque_held_as": ("clipped by gb_torque (the design saturates)" if scenario.saturate else
                                 "not clipped by gb_torque (the design does not saturate)"),
              **{f"{kind}_from": sources[kind] for kind in ("velocity", "position")},
              "torque_rate_from": "scenario" if scenario.torque_rate_limit is not None else None,
              "required_in_the_design": sorted(required),
              "note": "limits from the robot file are shown, not required by the design; gb_torque enforces "
                      "none but torque (and that only when the design saturates)"}
    return {
        "format": MANIFEST_FORMAT,
        "gainbench_version": GAINBENCH_VERSION,
        "design": {"name": design.name, "file": design_file, "sha256": sha256, "family": design.family.name,
                   "description": design.description, "law": design.family.description,
                   "gains": {k: np.asarray(v, float).tolist() for k, v in design.family.as_dict(design.theta).items()}},
        "robot": {"name": robot.name, "joints": n, "source": getattr(robot, "source", None) or "a planar arm (builtin or the design file's [robot] table)"},
        "files": {"header": HEADER_NAME, "source": SOURCE_NAME, "ros2_control": ROS2_PARAMS_NAME if ros2 else None},
        "api": {"gb_reference": "int gb_reference(double t, double q_d[], double v_d[], double a_d[])",
                "gb_torque": "int gb_torque(const double q[], const double v[], const double q_d[], "
                             "const double v_d[], const double a_d[], double tau[])",
                "returns": {"0": "torque computed", "1": "a torque was clipped to its limit (the design saturates)",
                            "-1": "an input (or the torque) was not finite; tau is all zeros"},
                "array_order": "joints[].index"},
        "units": {"time": "s", "position": "rad", "velocity": "rad/s", "acceleration": "rad/s^2", "torque": "N m",
                  "payload": "kg"},
        "control": {"sample_rate_hz": rate, "sampled": sampling is not None,
                    "designed_as": ("a sampled-data controller (zero-order hold) at sample_rate_hz"
                                    + (", torque applied one sample late" if sampling and sampling.delay else "")
                                    if sampling is not None else
                                    "a continuous-time controller, simulated with RK4 steps of 1/sample_rate_hz s "
                                    "(the controller at every stage): run it at least this fast"),
                    "velocity_input": sampling.velocity if sampling is not None else "measured",
                    "saturates": bool(scenario.saturate), "simulation_step_s": scenario.plant_dt},
        "joints": joints,
        "limits": limits,
        "payload": {"nominal_kg": scenario.payload_nominal, "simulated_kg": scenario.payload,
                    "certified_interval_kg": list(summary.payload_interval),
                    "note": "the feedforward uses the nominal payload; the certificate covers the interval"},
        "certificate": summary.to_dict(),
    }


def ros2_params(design: Design, sha256: str, rate: float) -> str | None:
    """ros2_control parameters for ``joint_trajectory_controller`` on the effort interface with
    the design's gains, or None when the family is not linear PD (its gains are not constants).

    Parameters
    ----------
    design : Design
        The design.
    sha256 : str
        Its hash, for the header comment.
    rate : float
        The controller manager's update rate (Hz).

    Returns
    -------
    str or None
        The YAML text.
    """
    if design.family.name != "linear_pd":
        return None
    gains = design.family.as_dict(design.theta)
    kp, kd = np.asarray(gains["kp"], float), np.asarray(gains["kd"], float)
    names = joint_names(design.robot)
    lines = [
        f"{ROS2_HEADER}{design.name} (linear_pd), exported by gainbench {GAINBENCH_VERSION}",
        f"# design sha256 {sha256}",
        "# joint_trajectory_controller on the effort interface computes",
        "#   u = p (q_d - q) + d (q_d' - q')   (i = 0, ff_velocity_scale = 0: the design has no integral term)",
        "# It has no model: the feedforward (9), M_n(q) q_d'' + C_n(q, q') q_d' + g_n(q) on the nominal payload,",
        "# must come from the model: the hardware interface (or a controller chained before it) adds it.",
        "# gainbench_controller.c computes the whole design, feedforward included, for a loop that calls C.",
        "# Without the feedforward these gains are not the design that was certified.",
        "controller_manager:",
        "  ros__parameters:",
        f"    update_rate: {round(rate):d}  # Hz, the rate the design was made for",
        "    joint_trajectory_controller:",
        "      type: joint_trajectory_controller/JointTrajectoryController",
        "",
        "joint_trajectory_controller:",
        "  ros__parameters:",
        "    joints:",
        *(f"      - {name}" for name in names),
        "    command_interfaces:",
        "      - effort",
        "    state_interfaces:",
        "      - position",
        "      - velocity",
        "    gains:",
    ]
    for name, p, d in zip(names, kp, kd):
        lines.append(f"      {name}: {{p: {float(p)!r}, d: {float(d)!r}, i: 0.0, i_clamp: 0.0, ff_velocity_scale: 0.0}}")
    return "\n".join(lines) + "\n"

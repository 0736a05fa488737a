"""The times a certificate covers: all t >= 0 for a reference bounded for all time (its bounds
taken over its whole range, in Theorem 1 and in the SDP), 0 <= t <= T for user formulas, said in
the certificate's text and JSON."""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gainbench.design.trajectory_bounds import ALL_TIME, sinusoid_envelope, time_scope, trajectory_bounds
from gainbench.sim.trajectory import Expression, Quintic, Sinusoids, Waypoints, paper_trajectory

ROOT = Path(__file__).resolve().parents[2]
HORIZON = 2.0

KINDS = {
    "paper": paper_trajectory(),
    "sinusoids, one period longer than the horizon": Sinusoids(
        (0.2, -0.1), ((0.5, 0.2), (0.3,)), ((1.0, 2.5), (1.5,)), ((0.1, 0.0), (1.0,))),
    "sinusoids, incommensurate": Sinusoids((0.0, 0.5), ((0.5, 0.4), (0.3,)), ((1.0, math.sqrt(2.0)), (0.7,)),
                                           ((0.0, 0.3), (0.0,))),
    "quintic, ending after the horizon": Quintic((0.0, 1.0), (1.0, -0.5), 1.5, t0=1.5),
    "waypoints, ending after the horizon": Waypoints(((0.0, 0.0), (1.0, 0.5), (0.2, 0.5), (0.9, -0.4)),
                                                     (0.5, 1.5, 2.5, 3.0)),
}


def _sampled(traj, times):
    _, qd, qdd = traj.evaluate(times)
    return {"velocity_componentwise": np.linalg.norm(np.abs(qd).max(axis=0)),
            "velocity_norm": np.linalg.norm(qd, axis=1).max(),
            "acceleration_componentwise": np.linalg.norm(np.abs(qdd).max(axis=0)),
            "acceleration_norm": np.linalg.norm(qdd, axis=1).max()}


@pytest.mark.parametrize("kind", list(KINDS))
def test_all_time_bounds_hold_far_past_the_horizon(kind):
    traj = KINDS[kind]
    scope = time_scope(traj, HORIZON)
    assert scope.all_time and scope.text == ALL_TIME and scope.span >= HORIZON
    bounds = trajectory_bounds(traj, HORIZON, cells=4000)
    seen = _sampled(traj, np.linspace(0.0, 100 * HORIZON, 200_001))
    for key, value in seen.items():
        assert value <= bounds[key] * (1 + 1e-9), (kind, key, value, bounds[key])


def test_bounds_on_the_horizon_alone_would_miss_what_comes_after_it():
    """The cases above can fail: over [0, T] alone the later moves and phases are missed."""
    for kind in ("quintic, ending after the horizon", "waypoints, ending after the horizon",
                 "sinusoids, one period longer than the horizon"):
        traj = KINDS[kind]
        seen = _sampled(traj, np.linspace(0.0, 100 * HORIZON, 200_001))
        early = _sampled(traj, np.linspace(0.0, HORIZON, 20_001))
        assert seen["velocity_norm"] > 1.01 * early["velocity_norm"], kind


def test_incommensurate_sinusoids_are_bounded_by_every_phase_at_once():
    traj = KINDS["sinusoids, incommensurate"]
    assert math.isinf(time_scope(traj, HORIZON).span)
    envelope = sinusoid_envelope(traj)
    assert envelope["velocity"] == pytest.approx([0.5 + 0.4 * math.sqrt(2.0), 0.21])
    assert envelope["acceleration"] == pytest.approx([0.5 + 0.8, 0.147])
    q, _, _ = traj.evaluate(np.linspace(0.0, 100 * HORIZON, 100_001))
    assert np.all(q >= envelope["lower"]) and np.all(q <= envelope["upper"])


def test_a_formula_is_claimed_on_the_horizon_only():
    traj = Expression(("0.1 * t**2", "sin(t)"))
    scope = time_scope(traj, HORIZON)
    assert not scope.all_time and scope.span == HORIZON and scope.text == "0 <= t <= 2 s"
    bounds = trajectory_bounds(traj, HORIZON, cells=4000)
    assert bounds["velocity_componentwise"] == pytest.approx(math.hypot(0.4, 1.0), rel=1e-3)


@pytest.mark.parametrize("kind", list(KINDS))
def test_the_sdp_reference_hull_is_guaranteed_over_all_time(kind):
    from gainbench.design import ultimate

    traj = KINDS[kind]
    hull, speed = ultimate._reference_hull(traj, HORIZON)
    q, qd, _ = traj.evaluate(np.linspace(0.0, 100 * HORIZON, 200_001))
    assert np.all(q >= hull[0] - 1e-12) and np.all(q <= hull[1] + 1e-12)
    assert np.all(np.abs(qd) <= speed + 1e-12)


def test_the_sdp_hull_of_a_formula_covers_the_horizon_only():
    from gainbench.design import ultimate

    traj = Expression(("0.1 * t**2",))
    hull, speed = ultimate._reference_hull(traj, HORIZON)
    assert hull[1][0] == pytest.approx(0.4, rel=1e-2) and speed[0] == pytest.approx(0.4, rel=1e-2)


def _paper_as_formulas(design):
    formulas = ("0.25*pi + 0.5*(1 - cos(0.5*pi*t))", "0.5*pi + 0.25*(1 - cos(pi*t))")
    return replace(design, trajectory=Expression(formulas))


def test_certificates_state_their_time_scope_in_text_and_json():
    from gainbench.cli import _certificate_text
    from gainbench.design.certificate import certify
    from gainbench.design.files import load_design

    design = load_design(ROOT / "examples" / "paper_linear.toml")
    cert = certify(design, ultimate=False)
    assert cert.verdict == "proved" and cert.time_scope == ALL_TIME
    assert cert.to_dict()["time_scope"] == ALL_TIME
    assert f"for {ALL_TIME}" in _certificate_text(design.name, design.family.name, cert).splitlines()[0]

    formula = certify(_paper_as_formulas(design), ultimate=False)
    assert formula.verdict == "proved" and formula.time_scope == "0 <= t <= 10 s"
    data = json.loads(json.dumps(formula.to_dict()))
    assert data["time_scope"] == "0 <= t <= 10 s"
    assert any(note.startswith("time scope: 0 <= t <= 10 s only") for note in formula.notes)
    first = _certificate_text(design.name, design.family.name, formula).splitlines()[0]
    assert first.endswith("for 0 <= t <= 10 s") and "PROVED" in first

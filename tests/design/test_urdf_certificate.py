"""Certificates of spatial arms: affine enclosures hold, the refinement proves what it claims,
the bounding models bound M and drop the last joint, each of the UR5's bounds is guaranteed and
close to its sampled value, the Gram bound bounds C, gains of 6 joints are bounded in
milliseconds, the bounds kept on disk are reused and refused when unsafe, and (slow) the UR5
example certifies."""
from __future__ import annotations

import math
import os
import tracemalloc
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gainbench.design import bounding_models, bounds_store
from gainbench.design import model_bounds as bounds
from gainbench.design.affine import affine_enclose
from gainbench.design.bound_types import UncertaintySet, Region
from gainbench.design.gain_bounds import gain_bounds_population
from gainbench.design.trajectory_bounds import trajectory_bounds
from gainbench.design.families import paper_nonlinear
from gainbench.design.refine import SymmetricMatrixFunction, extreme_eigenvalue
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.errors import ConfigError, EnvironmentFault
from gainbench.sim.trajectory import Quintic

ROOT = Path(__file__).resolve().parents[2]
UR5_SET = UncertaintySet(0.0, 3.0, 1.5)


@pytest.fixture(scope="module")
def ur5():
    from gainbench.design.files import load_design

    try:
        return load_design(ROOT / "examples" / "ur5_linear.toml")
    except ConfigError as exc:  # example-robot-data is an optional extra
        pytest.skip(f"no built-in UR5: {exc}")


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """Bounds computed here, not read from the disk store or this process's caches."""
    monkeypatch.setenv(bounds_store.STORE_ENV, "0")
    bounds.clear_caches()
    yield
    bounds.clear_caches()


def _mass_matrix_function(robot, payload: float) -> ca.Function:
    dyn = build_dynamics(robot)
    q = ca.SX.sym("q", robot.n)
    return ca.Function("M", [q], [ca.vec(dyn.M(q, payload))])


# -- affine arithmetic ------------------------------------------------------------------------

def test_affine_enclosures_hold_and_beat_intervals_on_a_six_joint_inertia_matrix(ur5):
    from gainbench.design.interval import evaluate

    fn = _mass_matrix_function(ur5.robot, 3.0)
    rng = np.random.default_rng(0)
    centre = rng.uniform(-math.pi, math.pi, (256, 6))
    lo, hi = centre - 0.05, centre + 0.05
    enc = affine_enclose(fn, lo, hi)
    a_lo, a_hi = enc.interval()
    for _ in range(20):
        eps = rng.uniform(-1, 1, lo.shape)
        values = np.array(fn.map(len(lo))((centre + 0.05 * eps).T)).T
        affine = enc.centre + np.einsum("bd,bdo->bo", eps, enc.coefficients)
        assert np.all(np.abs(values - affine) <= enc.radius)
    i_lo, i_hi = evaluate(fn, lo, hi)
    assert np.median((a_hi - a_lo).sum(axis=1) / (i_hi - i_lo).sum(axis=1)) < 0.5  # about 1/3 here


def test_an_uncertain_sign_used_twice_cancels():
    """A clamped quintic's velocity at the kink: an interval enclosure is 8 times its maximum."""
    result = trajectory_bounds(Quintic((0.0,), (1.0,), 0.8), 1.0)
    assert result["velocity_norm"] == pytest.approx(1.875 / 0.8, rel=1e-6)
    assert 5.7735 / 0.64 <= result["acceleration_norm"] < 2 * 5.7735 / 0.64


# -- the refinement ---------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["min", "max"])
def test_the_refinement_proves_a_known_extreme(which):
    """S(x) = diag(1 + 0.5 cos x1, 2 + cos(x1 - x2)) + 0.3 (off-diagonal sin x2): lambda_min
    over the torus is at most its sampled minimum and within the tolerance of it."""
    def build(x):
        return ca.vertcat(ca.horzcat(1 + 0.5 * ca.cos(x[0]), 0.3 * ca.sin(x[1])),
                          ca.horzcat(0.3 * ca.sin(x[1]), 2 + ca.cos(x[0] - x[1])))
    fn = SymmetricMatrixFunction(build, 2)
    box = (np.full(2, -math.pi), np.full(2, math.pi))
    result = extreme_eigenvalue(fn, [box], which, tolerance=0.01, max_cells=400_000)
    grid = np.stack(np.meshgrid(np.linspace(-math.pi, math.pi, 301), np.linspace(-math.pi, math.pi, 301)), -1)
    eig = np.linalg.eigvalsh(fn.matrices(grid.reshape(-1, 2)))
    truth = eig[:, 0].min() if which == "min" else eig[:, -1].max()
    assert result.converged
    assert (result.bound <= truth) if which == "min" else (result.bound >= truth)
    assert abs(result.bound - truth) <= 0.011 * abs(truth)


def test_no_cells_still_gives_a_guaranteed_bound():
    fn = SymmetricMatrixFunction(lambda x: ca.vertcat(ca.horzcat(2 + ca.cos(x[0]), 0), ca.horzcat(0, 3)), 1)
    result = extreme_eigenvalue(fn, [(np.array([-math.pi]), np.array([math.pi]))], "min", 1e-6, 0)
    assert result.bound <= 1.0 and result.cells == 2  # the first cells only, whatever they prove


# -- the bounding models ----------------------------------------------------------------------

@pytest.mark.parametrize("side", [-1, 1])
def test_bounding_models_bound_m_and_do_not_depend_on_the_last_joint(ur5, side):
    robot = ur5.robot
    model = bounding_models.bounding_model(robot, side)
    assert model.pinned == (5,) and model.eps_per_kg < 1e-10  # the payload was 2.4e-13 m off the axis
    rng = np.random.default_rng(side + 5)
    q = rng.uniform(-math.pi, math.pi, (200, 6))
    exact = np.array(_mass_matrix_function(robot, 3.0).map(200)(q.T)).T.reshape(-1, 6, 6)
    bound = np.array(_mass_matrix_function(model.dynamics.robot, 3.0).map(200)(q.T)).T.reshape(-1, 6, 6)
    gap = side * (bound - exact)  # M_high - M >= 0, M - M_low >= 0
    assert np.linalg.eigvalsh(gap)[:, 0].min() >= -1e-11
    turned = q.copy()
    turned[:, 5] = rng.uniform(-math.pi, math.pi, 200)
    again = np.array(_mass_matrix_function(model.dynamics.robot, 3.0).map(200)(turned.T)).T.reshape(-1, 6, 6)
    assert np.abs(again - bound).max() < 1e-12


def test_the_gram_bound_bounds_every_coriolis_product(ur5):
    robot, dyn = ur5.robot, build_dynamics(ur5.robot)
    q = ca.SX.sym("q", 6)
    gram = ca.Function("G", [q], [bounds._gram(lambda x: dyn.M(x, 3.0), 6)(q)])
    rng = np.random.default_rng(3)
    for _ in range(50):
        point, y, z = rng.uniform(-math.pi, math.pi, 6), rng.normal(size=6), rng.normal(size=6)
        y, z = y / np.linalg.norm(y), z / np.linalg.norm(z)
        value = np.linalg.norm(np.array(dyn.C(point, y, 3.0)) @ z)
        assert value <= math.sqrt(np.linalg.eigvalsh(np.array(gram(point)))[-1]) * (1 + 1e-12)


# -- the UR5's bounds ---------------------------------------------------------------------------

def test_the_ur5_upper_bounds_converge_over_four_angles(ur5, fresh):
    """m2 and delta_M of the UR5 converge to 5 % within 400 000 cells each over 4 angles (the last joint
    dropped), and are never below a sample; delta_g through B is within 6 % of its sample."""
    robot = ur5.robot
    high, payload = bounding_models.bounding_model(robot, 1), bounding_models.bounding_model(robot, 0)
    refinement: dict = {}
    refined = bounds._refiner(0.05, 400_000, refinement)
    m2 = refined("m2", lambda q: high.dynamics.M(high.q(q), 3.0), bounds._over_q(6), "max", 6, shift=high.eps(3.0))
    per_kg = refined("delta_M", lambda q: bounds.payload_matrix(payload.dynamics, payload.q(q)), bounds._over_q(6),
                     "max", 6, shift=payload.eps_per_kg)
    assert refinement["m2"].converged and refinement["delta_M"].converged
    dyn = build_dynamics(robot)
    rng = np.random.default_rng(7)
    q = rng.uniform(-math.pi, math.pi, (20000, 6))
    M = lambda m: np.array(dyn.M.map(len(q))(q.T, m)).T.reshape(-1, 6, 6)  # noqa: E731
    g_B = np.array(dyn.g.map(len(q))(q.T, 1.0)) - np.array(dyn.g.map(len(q))(q.T, 0.0))
    sampled_m2 = np.linalg.eigvalsh(M(3.0))[:, -1].max()
    sampled_B = np.linalg.eigvalsh(M(1.0) - M(0.0))[:, -1].max()
    assert sampled_m2 <= m2 <= 1.06 * sampled_m2
    assert sampled_B <= per_kg <= 1.06 * sampled_B
    via_B, sampled_g = 9.81 * math.sqrt(per_kg), np.linalg.norm(g_B, axis=0).max()
    assert sampled_g <= via_B <= 1.06 * sampled_g


def test_gains_of_six_joints_are_bounded_per_joint_in_small_grids():
    """The paper's nonlinear gains on 6 joints: each k_pii depends on e_i, each k_dii on (e_i,
    e'_i), so 12 small grids, not one of 4^12 cells (37.5 GiB for a population of 10): the
    bounding allocates well under what one array over 4^12 cells would take (128 MiB)."""
    family = paper_nonlinear(6)
    theta = family.theta({"kp_num": [100.0] * 6, "kp_off": [0.2] * 6, "kd_num": [10.0] * 6,
                          "kd_off": [0.1] * 6, "kd_vel": [0.3] * 6})
    region = Region((0.05,) * 6, (0.5,) * 6)
    tracemalloc.start()
    try:
        (g,) = gain_bounds_population(family, theta[None, :], region)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20
    assert g.kp_min == pytest.approx((100 / 0.25,) * 6, rel=1e-9)
    assert g.k_d1 == pytest.approx(10 / (0.15 * 1.15), rel=1e-6)


# -- the disk store -----------------------------------------------------------------------------

def _small_robot():
    from gainbench.sim.robot import paper_two_link

    return paper_two_link()


def test_stored_bounds_are_reused_and_damaged_ones_recomputed(monkeypatch, tmp_path):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(bounds_store.STORE_ENV, raising=False)
    bounds.clear_caches()
    robot, uncertainty = _small_robot(), UncertaintySet(0.0, 1.0, 0.5)
    first = bounds._inertia_part(robot, uncertainty, 0.01, 4096)
    bounds.clear_caches()
    with monkeypatch.context() as m:
        m.setattr(bounds, "_inertia_bounds", lambda *a: pytest.fail("recomputed a stored bound"))
        assert bounds._inertia_part(robot, uncertainty, 0.01, 4096).values == first.values
    (stored,) = tmp_path.glob("bounds-*.json")
    os.chmod(stored, 0o644)
    stored.write_text("{ not json")
    os.chmod(stored, 0o444)
    bounds.clear_caches()
    assert bounds._inertia_part(robot, uncertainty, 0.01, 4096).values == pytest.approx(first.values, rel=0.01)
    bounds.clear_caches()


def test_a_planted_link_in_the_store_is_refused(monkeypatch, tmp_path):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(bounds_store.STORE_ENV, raising=False)
    bounds.clear_caches()
    robot, uncertainty = _small_robot(), UncertaintySet(0.0, 1.0, 0.5)
    bounds._inertia_part(robot, uncertainty, 0.01, 4096)
    (stored,) = tmp_path.glob("bounds-*.json")
    forged = tmp_path / "forged.json"
    forged.write_text(stored.read_text())
    stored.unlink()
    stored.symlink_to(forged)
    bounds.clear_caches()
    with pytest.raises(EnvironmentFault, match="symbolic link"):
        bounds._inertia_part(robot, uncertainty, 0.01, 4096)
    bounds.clear_caches()


# -- the UR5 example ----------------------------------------------------------------------------

@pytest.mark.slow
def test_the_ur5_example_is_proved_with_the_default_budget(ur5, fresh):
    """examples/ur5_linear.toml with the default refine_cells: proved (global) on any machine,
    under any load (the budget is cells, not seconds); m1 converged, every bound within its
    refinement's reach of the sampled value."""
    from gainbench.design.certificate import certify

    cert = certify(ur5, ur5.certificate_spec())
    assert cert.verdict == "proved" and cert.scope == "global", cert.notes
    b = cert.bounds
    m1 = b.refinement["m1"]
    assert m1.converged and m1.max_cells == ur5.certificate_spec().refine_cells
    assert 0 < b.m1 <= m1.sampled <= 1.25 * b.m1
    assert b.delta_C < cert.gains.k_d1
    for name, refined in b.refinement.items():
        assert refined.tightness < 2.5, name


@pytest.mark.slow
def test_too_short_a_budget_fails_the_ur5_on_m1_and_says_which_option(ur5, fresh):
    """20 000 cells per bound: m1 is not proved positive, and the failure says so, with the
    sampled minimum and the options that would refine it."""
    from gainbench.design.certificate import certify

    cert = certify(ur5, replace(ur5.certificate_spec(), refine_cells=20_000))
    assert cert.verdict == "failed"
    detail = next(c.detail for c in cert.conditions if c.key == "m1_positive" and not c.holds)
    assert "sampled minimum" in detail and "tolerance" in detail and "refine_cells" in detail

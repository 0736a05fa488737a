"""The ask/tell adapters: they minimise, they are deterministic, and DE's thread always ends."""
from __future__ import annotations

import numpy as np
import pytest

from gainbench.optimize.optimizers import NotAsked, make_optimizer
from gainbench.optimize.spec import OptimizerSpec


def _minimise(name, seed, generations=60, dim=4):
    opt = make_optimizer(OptimizerSpec(name=name, popsize=12, restarts=1), dim, seed)
    target = np.linspace(0.2, 0.8, dim)
    best, history = np.inf, []
    for _ in range(generations):
        if opt.stop():
            break
        X = opt.ask()
        f = ((X - target) ** 2).sum(axis=1)
        opt.tell(X, f)
        history.append(X.copy())
        best = min(best, f.min())
    opt.close()
    return best, history


@pytest.mark.parametrize("name", ["cmaes", "de"])
def test_minimises_a_sphere_in_the_unit_cube(name):
    best, history = _minimise(name, seed=3)
    assert best < 1e-4
    assert all(np.all((X >= 0) & (X <= 1)) for X in history)


@pytest.mark.parametrize("name", ["cmaes", "de"])
def test_same_seed_same_points(name):
    a, ha = _minimise(name, seed=5, generations=10)
    b, hb = _minimise(name, seed=5, generations=10)
    c, hc = _minimise(name, seed=6, generations=10)
    assert all(np.array_equal(x, y) for x, y in zip(ha, hb))
    assert not np.array_equal(ha[0], hc[0])


def test_de_can_be_abandoned_mid_run():
    opt = make_optimizer(OptimizerSpec(name="de", popsize=8), 3, 1)
    X = opt.ask()
    opt.tell(X, np.zeros(len(X)))
    opt.ask()  # asked, never told
    opt.close()
    assert not opt._thread.is_alive()


def test_cma_restarts_double_the_population():
    opt = make_optimizer(OptimizerSpec(name="cmaes", popsize=6, restarts=2, refine="none"), 2, 1)
    sizes = []
    while not opt.stop() and len(sizes) < 2000:
        X = opt.ask()
        sizes.append(len(X))
        opt.tell(X, np.zeros(len(X)))  # flat fitness: every start stops at once
    assert sorted(set(sizes)) == [6, 12, 24]


@pytest.mark.parametrize("name", ["cmaes", "de"])
def test_tell_takes_only_the_population_ask_returned(name):
    """As pycma's tell: the fitness of another population (a changed, reordered or shorter one,
    or none asked at all) is refused, never credited to the asked points."""
    opt = make_optimizer(OptimizerSpec(name=name, popsize=12, restarts=1), 3, 7)
    try:
        with pytest.raises(NotAsked, match="call ask"):
            opt.tell(np.full((12, 3), 0.5), np.zeros(12))
        X = opt.ask()
        f = ((X - 0.3) ** 2).sum(axis=1)
        moved = X.copy()
        moved[0, 0] += 1e-9
        for wrong in (moved, X[::-1], X[1:], np.zeros((0, 3))):
            with pytest.raises(NotAsked, match="not the one ask"):
                opt.tell(wrong, f[: len(wrong)])
        with pytest.raises(NotAsked, match="fitness values"):
            opt.tell(X, f[1:])
        X[:] = 0.0  # the caller's copy: changing it changes nothing asked
        opt.tell(opt_asked := _asked_again(name, 3, 7), f)
        with pytest.raises(NotAsked, match="call ask"):
            opt.tell(opt_asked, f)  # told once
        assert len(opt.ask()) == 12
    finally:
        opt.close()


def _asked_again(name: str, dim: int, seed: int) -> np.ndarray:
    """The first population a fresh optimiser of the same seed asks (they are deterministic)."""
    twin = make_optimizer(OptimizerSpec(name=name, popsize=12, restarts=1), dim, seed)
    try:
        return twin.ask()
    finally:
        twin.close()

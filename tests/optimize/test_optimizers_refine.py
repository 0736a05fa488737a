"""CMA-ES's local refinement (``[optimizer] refine = "local"``): deterministic, replayable from
the told fitness values, within the run's budget, and better than plain CMA-ES where CMA-ES
stalls (an optimum on a bound and an active constraint)."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from gainbench.optimize.optimizers import CMAES, CompassSearch, make_optimizer
from gainbench.optimize.spec import OptimizerSpec

TARGET = np.array([1.3, -0.2, 0.4, 1.1, 0.7, -0.3])  # partly outside the cube
BEST = 0.35 / 1.35  # x = (1, 0.2, 0.4, 1, 0.7, 0): on two bounds and on x_1 + x_2 = 1.2


def _fitness(X: np.ndarray) -> np.ndarray:
    """Feasibility-first like a campaign's: objective / (1 + objective), or 1 + violation."""
    objective = ((X - TARGET) ** 2).sum(axis=1)
    violation = np.maximum(0.0, 1.2 - X[:, 0] - X[:, 1])
    return np.where(violation > 0, 1.0 + violation, objective / (1.0 + objective))


def _run(refine: str, seed: int, budget: int = 480, stop_after: int | None = None, replay=()):
    """A campaign's loop (whole generations within the budget): the populations, the best fitness
    and the evaluations used. ``replay`` feeds stored fitness values first, as a resume does."""
    opt = make_optimizer(OptimizerSpec(popsize=16, sigma0=0.25, restarts=3, refine=refine), 6, seed, budget=budget)
    asked, used, best = [], 0, np.inf
    stored = list(replay)
    while not opt.stop() and (stop_after is None or len(asked) < stop_after):
        X = opt.ask()
        if len(X) == 0 or used + len(X) > budget:
            break
        if stored:
            assert np.array_equal(X, stored[0][0]), "the replay asked for other points"
            f = stored.pop(0)[1]
        else:
            f = _fitness(X)
        opt.tell(X, f)
        asked.append((X, f))
        used += len(X)
        best = min(best, float(f.min()))
    opt.close()
    return asked, best, used


def test_refinement_is_deterministic_and_a_resume_continues_it():
    whole, best, used = _run("local", seed=4)
    again, best_again, _ = _run("local", seed=4)
    assert len(whole) == len(again) and all(np.array_equal(a[0], b[0]) for a, b in zip(whole, again))
    assert best_again == best
    # stopped in the refinement, resumed by replaying the stored generations from the seed
    first = _run("local", seed=4, stop_after=len(whole) - 5)[0]
    assert sum(len(X) for X, _ in first) > 0.8 * 480  # the stop fell in the refinement
    resumed, best_resumed, used_resumed = _run("local", seed=4, replay=first)
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(whole, resumed))
    assert (best_resumed, used_resumed) == (best, used)


@pytest.mark.parametrize("budget", [240, 480, 1500])
def test_refinement_keeps_to_the_budget_and_begins_at_its_share(budget):
    opt = CMAES(6, 2, OptimizerSpec(popsize=16, restarts=3, refine="local"), budget=budget)
    used, began = 0, None
    while not opt.stop():
        X = opt.ask()
        if used + len(X) > budget:
            break
        assert np.all((X >= 0) & (X <= 1))
        if opt.local is not None and began is None:
            began = used
        opt.tell(X, _fitness(X))
        used += len(X)
    share = budget - round(CMAES.REFINE_SHARE * budget)
    assert began is not None and share - 16 < began <= share  # the global search used its share, no more
    assert used == budget  # the last poll is cut to what is left: not one evaluation unused


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_refinement_improves_where_plain_cmaes_stalls(seed):
    _, plain, plain_used = _run("none", seed)
    _, refined, refined_used = _run("local", seed)
    assert refined_used <= 480 and plain_used <= 480
    assert refined - BEST < 0.8 * (plain - BEST)


def test_refine_none_is_plain_cmaes():
    """The previous search, kept selectable: no refinement ever, IPOP restarts to the end."""
    opt = CMAES(2, 1, OptimizerSpec(popsize=6, restarts=2, refine="none"), budget=10**6)
    sizes = []
    while not opt.stop() and len(sizes) < 2000:
        X = opt.ask()
        sizes.append(len(X))
        opt.tell(X, np.zeros(len(X)))
    assert opt.local is None and sorted(set(sizes)) == [6, 12, 24]


def test_compass_search_walks_to_a_corner_exactly_and_stops():
    search = CompassSearch(np.full(3, 0.5), 1.5**2 + 1.5**2 + 0.25**2, np.full(3, 0.1), restarts=1)
    while not search.stop():
        X = search.ask()
        search.tell(X, ((X - np.array([2.0, -1.0, 0.25])) ** 2).sum(axis=1))
    assert np.allclose(search.x, [1.0, 0.0, 0.25], rtol=0, atol=1e-9)


@pytest.mark.slow
def test_the_paper_campaign_s_search_comes_within_3_percent_of_the_best_known(tmp_path):
    """benchmarks/search_quality.py's new search, seeds 1 and 2 (seed 1's runs start at the
    baseline, seed 2's at the centre, the one whose nonlinear run is certified from there, as in
    the campaign): under the paper designs' own Theorem 1 certificates, the best over the seeds
    within 3 % of the best designs known, linear 0.895 and nonlinear 0.549, at the campaign's
    budget of 1500."""
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "search_quality.py"
    spec = importlib.util.spec_from_file_location("search_quality", script)
    bench = importlib.util.module_from_spec(spec)
    sys.modules["search_quality"] = bench
    try:
        spec.loader.exec_module(bench)
        file = tmp_path / "paper_campaign.toml"
        file.write_text(bench.campaign_text(None, "none"))
        requirements = bench.paper_requirements(file)
        result = bench.measure(bench.campaign_text(requirements, "local", seeds=[1, 2]), workers=1)
    finally:
        sys.modules.pop("search_quality", None)
    for family, known in bench.BEST_KNOWN.items():
        assert result[family]["best"] <= 1.03 * known, (family, result[family])
        assert all(run["evaluations"] == 1500 for run in result[family]["seeds"].values()), result[family]


@pytest.mark.parametrize("value, needle", [('"polish"', "got 'polish'"), ("true", "got True"), ('"Local"', "got 'Local'")])
def test_a_bad_refine_is_a_config_error_naming_the_key(tmp_path, value, needle):
    from gainbench.optimize.spec import load_campaign
    from gainbench.sim.errors import ConfigError
    from support.campaign_files import small_campaign_text

    path = tmp_path / "bad.toml"
    path.write_text(small_campaign_text().replace("popsize = 8", f"popsize = 8\nrefine = {value}", 1))
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    message = str(info.value)
    assert info.value.key == "optimizer.refine" and "expected one of ['local', 'none']" in message and needle in message


def test_refine_defaults_to_local_and_none_is_read(tmp_path):
    from gainbench.optimize.spec import load_campaign
    from support.campaign_files import small_campaign_text

    path = tmp_path / "c.toml"
    path.write_text(small_campaign_text())
    assert load_campaign(path).optimizer.refine == "local"
    path.write_text(small_campaign_text().replace("popsize = 8", 'popsize = 8\nrefine = "none"', 1))
    assert load_campaign(path).optimizer.refine == "none"


def test_a_quick_try_s_few_generations_all_go_to_the_global_search():
    """With a budget of two generations (run --budget 32) the refinement never takes over: it
    would poll around the one incumbent the first generation found instead of sampling."""
    asked, _, used = _run("local", seed=1, budget=32)
    plain, _, _ = _run("none", seed=1, budget=32)
    assert used == 32 and len(asked) == 2
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(asked, plain))


def test_no_refinement_from_an_infeasible_incumbent():
    """A run that has found no feasible design (every fitness >= 1, as a campaign scores them)
    when its global share is used (384 of 480) keeps sampling globally to the end of its
    budget, even when it finds feasible designs later: plain CMA-ES's points, exactly."""
    def fitness(X, generation):
        distance = np.abs(X - 0.9).sum(axis=1)
        return distance / (1 + distance) if generation >= 26 else 1.0 + distance

    refined = CMAES(6, 3, OptimizerSpec(popsize=16, restarts=3, refine="local"), budget=480)
    plain = CMAES(6, 3, OptimizerSpec(popsize=16, restarts=3, refine="none"), budget=480)
    for generation in range(30):
        X, Y = refined.ask(), plain.ask()
        assert np.array_equal(X, Y), generation
        refined.tell(X, fitness(X, generation))
        plain.tell(Y, fitness(Y, generation))
    assert refined.local is None


def test_refinement_from_a_feasible_incumbent_at_the_share():
    """The same run, feasible from its 20th generation on: refined from the share on."""
    refined = CMAES(6, 3, OptimizerSpec(popsize=16, restarts=3, refine="local"), budget=480)
    for generation in range(30):
        X = refined.ask()
        distance = np.abs(X - 0.9).sum(axis=1)
        refined.tell(X, distance / (1 + distance) if generation >= 20 else 1.0 + distance)
    assert refined.local is not None

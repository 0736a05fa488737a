"""Optimisers behind one ask/tell interface, working in the unit cube of a family's parameters.

- ``CMAES``: pycma's CMAEvolutionStrategy with IPOP restarts (the population doubles at each
  restart, as in Auger and Hansen 2005), bounded to [0, 1] by pycma's own boundary handling;
  with ``refine = "local"`` (the default) the last fifth of a run's budget goes to a
  ``CompassSearch`` from the best point found (CMA-ES closes in slowly on an optimum that sits
  on bounds and active constraints, where the campaigns' optima sit).
- ``DifferentialEvolution``: scipy's ``differential_evolution`` with ``vectorized=True`` (one
  call per generation for the whole population). scipy drives its own loop, so it runs in a
  background thread and its objective hands each population over to ``ask`` and waits for
  ``tell``; nothing of the algorithm is rewritten here.

Both are deterministic for a given seed and sequence of fitness values, which is what makes a
stopped campaign resumable by replaying its stored generations. ``tell(X, fitness)`` takes the
fitness of the population ``ask`` returned last, and refuses any other ``X`` (as pycma does).
"""
from __future__ import annotations

import queue
import threading
import warnings
from typing import Protocol

import cma
import numpy as np
from scipy.optimize import differential_evolution

from .spec import OptimizerSpec

__all__ = ["AskTell", "CMAES", "CompassSearch", "DifferentialEvolution", "NotAsked", "make_optimizer"]


class NotAsked(ValueError):
    """``tell`` got a population that is not the one ``ask`` returned last."""


def _told(asked: np.ndarray | None, X: np.ndarray, fitness: np.ndarray) -> np.ndarray:
    """``fitness`` as floats, once ``X`` is known to be exactly the population ``asked``."""
    if asked is None:
        raise NotAsked("tell() without a population to answer: call ask() first, then tell() its fitness once")
    X = np.asarray(X, float)
    if X.shape != asked.shape or not np.array_equal(X, asked, equal_nan=True):
        raise NotAsked(f"tell() got a population of shape {X.shape} that is not the one ask() returned (shape "
                       f"{asked.shape}): tell the fitness of the asked population, rows in the asked order")
    fitness = np.asarray(fitness, float)
    if fitness.shape != (len(asked),):
        raise NotAsked(f"tell() got {fitness.shape} fitness values for a population of {len(asked)}: one per row")
    return fitness


class AskTell(Protocol):
    """What a campaign's run needs of an optimiser."""

    def ask(self) -> np.ndarray:
        """The next population, rows in the unit cube."""

    def tell(self, X: np.ndarray, fitness: np.ndarray) -> None:
        """Fitness of the population ``X`` that ``ask`` returned (lower is better); raises
        ``NotAsked`` for any other ``X``."""

    def stop(self) -> bool:
        """True when the optimiser has nothing more to try."""

    def close(self) -> None:
        """Release threads or other resources."""


class CompassSearch:
    """A bounded pattern search in the unit cube (compass polls with Hooke-Jeeves moves).

    Each generation polls up to three pattern points first (the centre moved once and twice by
    the last successful move, and moved along every coordinate whose poll improved, at once),
    then the centre's neighbours one step along each coordinate, both ways (clipped to [0, 1];
    a point that clipping puts on the centre, or on another point, is left out). The best point that beats
    the centre becomes the new centre, and the step of each coordinate it moved along doubles;
    when none does, every step halves. When every step is below ``min_step`` the steps start
    over from ``steps`` halved, from the centre reached, at most ``restarts`` times. It is
    deterministic: no random numbers at all.

    Parameters
    ----------
    x0 : ndarray
        The centre to start from, in the unit cube.
    f0 : float
        Its fitness (lower is better).
    steps : ndarray
        The first step along each coordinate.
    min_step : float
        A step below this counts as converged.
    restarts : int
        How often the steps start over once converged.
    """

    def __init__(self, x0: np.ndarray, f0: float, steps: np.ndarray, min_step: float = 1e-5, restarts: int = 8):
        self.x, self.fx = np.clip(np.asarray(x0, float), 0.0, 1.0), float(f0)
        self.first_steps = np.maximum(np.asarray(steps, float), min_step)
        self.steps = self.first_steps.copy()
        self.min_step, self.restarts, self.restarts_done = min_step, restarts, 0
        self.move = np.zeros_like(self.x)  # the last successful move
        self.improving = np.zeros_like(self.x)  # per coordinate: the step that improved in the last poll
        self._population: np.ndarray | None = None

    def _converged(self) -> bool:
        return bool(np.all(self.steps < self.min_step))

    def ask(self, limit: int | None = None) -> np.ndarray:
        """The next poll: the pattern points first, then the centre's neighbours.

        Parameters
        ----------
        limit : int or None
            At most this many points (the first ones of the poll), e.g. what is left of a budget.

        Returns
        -------
        ndarray
            The points, one per row, in the unit cube.
        """
        while self._converged() and self.restarts_done < self.restarts:
            self.restarts_done += 1
            self.steps = self.first_steps * 0.5 ** self.restarts_done
        points = [self.x + d for d in (self.move, 2.0 * self.move, self.improving) if np.any(d)]
        for i in range(len(self.x)):
            for sign in (1.0, -1.0):
                y = self.x.copy()
                y[i] += sign * self.steps[i]
                points.append(y)
        unique = []
        for y in np.clip(points, 0.0, 1.0):
            if not np.array_equal(y, self.x) and not any(np.array_equal(y, u) for u in unique):
                unique.append(y)
        self._population = np.array(unique[:limit]).reshape(-1, len(self.x))
        return self._population.copy()

    def tell(self, X: np.ndarray, fitness: np.ndarray) -> None:
        """The poll's fitness: move to its best point if that beats the centre, else shrink."""
        fitness = _told(self._population, X, fitness)
        population, self._population = self._population, None
        self.improving = np.zeros_like(self.x)
        for y, f in zip(population, fitness):
            d = y - self.x
            if f < self.fx and np.count_nonzero(d) == 1:
                i = int(np.flatnonzero(d)[0])
                self.improving[i] = d[i]
        i = int(np.argmin(fitness)) if len(fitness) else -1
        if i >= 0 and fitness[i] < self.fx:
            self.move = population[i] - self.x
            self.x, self.fx = population[i].copy(), float(fitness[i])
            moved = self.move != 0
            self.steps[moved] = np.minimum(0.5, 2.0 * self.steps[moved])
        else:
            self.move = np.zeros_like(self.x)
            self.improving = np.zeros_like(self.x)
            self.steps = self.steps * 0.5

    def stop(self) -> bool:
        """True when converged after its last restart."""
        return self._converged() and self.restarts_done >= self.restarts


class CMAES:
    """CMA-ES (pycma) with IPOP restarts, then (``refine = "local"``) a local refinement.

    The refinement is a ``CompassSearch`` from the best point told so far (the incumbent),
    its first steps the global search's last step sizes per coordinate; its last poll is cut to
    what is left of the budget, so a run uses its budget to the last evaluation. It starts when the
    global search has used its share of the budget (all but ``REFINE_SHARE`` of it, once it
    has had ``GLOBAL_GENERATIONS`` generations: a quick try's budget all goes to it) or has
    stopped after its restarts, and only from a feasible incumbent (a fitness below
    ``FEASIBLE_BELOW``, as a campaign scores feasible designs): a run that has found none by
    then keeps sampling globally to its end, where a local search could only polish an
    infeasible point or the first feasible one it comes upon late. Every choice depends on the seed, the spec, the budget and the
    fitness values told only, so a replay from the seed with the stored fitness values asks
    for the same points.
    """

    REFINE_SHARE = 0.2  # of a run's budget, kept for the refinement
    GLOBAL_GENERATIONS = 10  # the global search's generations at least, before its share can end it
    FEASIBLE_BELOW = 1.0  # a campaign's fitness of a feasible design (evaluate.Evaluation.fitness: [0, 1))

    def __init__(self, dim: int, seed: int, spec: OptimizerSpec, x0: np.ndarray | None = None,
                 budget: int | None = None):
        self.dim, self.seed, self.spec, self.budget = dim, seed, spec, budget
        self.x0 = np.full(dim, 0.5) if x0 is None else np.clip(np.asarray(x0, float), 0.0, 1.0)
        self.restarts_done = 0
        self.popsize = spec.popsize
        self.told = 0  # evaluations told
        self.generations = 0  # generations of the global search told
        self.local: CompassSearch | None = None  # the refinement, once begun
        self._global_only = False  # True once the refinement is ruled out (no feasible incumbent at its time)
        self._best: tuple[float, np.ndarray] | None = None  # (fitness, point) of the incumbent
        self._population: np.ndarray | None = None  # the last one asked, until it is told
        self._start()
        self._first = None if x0 is None else self.x0.copy()  # a given start is the first candidate itself

    def _start(self) -> None:
        # pycma draws from numpy's global generator unless given its own: runs that advance side
        # by side in one process would then disturb each other's samples.
        rng = np.random.default_rng([self.seed, self.restarts_done])
        options = {
            "randn": lambda *shape: rng.standard_normal(shape),
            "bounds": [0.0, 1.0], "popsize": self.popsize,
            "seed": (self.seed + 7919 * self.restarts_done) % (2**32 - 1) + 1,
            "verbose": -9, "verb_log": 0, "verb_disp": 0, "tolfun": 1e-12, "tolx": 1e-8,
            "tolflatfitness": 10, "maxiter": 10**9,
        }
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.es = cma.CMAEvolutionStrategy(self.x0, self.spec.sigma0, options)

    def _global_done(self) -> bool:
        """Whether the global search is over: its restarts are done, or (with a budget) its
        next generation would not fit in its share of the budget."""
        if self.es.stop() and self.restarts_done >= self.spec.restarts:
            return True
        if self.budget is None or self.generations < self.GLOBAL_GENERATIONS:
            return False  # a quick try's few generations all go to the global search
        return self.told + self.popsize > self.budget - int(round(self.REFINE_SHARE * self.budget))

    def ask(self) -> np.ndarray:
        if self.local is None and self.spec.refine == "local" and not self._global_only and self._global_done():
            # decided once, when the global search's share is used: from a feasible incumbent only
            if self._best is None or self._best[0] >= self.FEASIBLE_BELOW:
                self._global_only = True
            else:
                steps = np.asarray(self.es.sigma * np.sqrt(np.diag(self.es.C)), float)
                self.local = CompassSearch(self._best[1], self._best[0], np.clip(steps, 1e-4, self.spec.sigma0))
        if self.local is not None:
            self._population = self.local.ask(None if self.budget is None else max(1, self.budget - self.told))
            return self._population.copy()
        if self.es.stop() and self.restarts_done < self.spec.restarts:
            self.restarts_done += 1
            self.popsize *= 2
            self._start()
        self._asked = self.es.ask()
        if self._first is not None:
            # the start is evaluated exactly (pycma takes a told point that it did not sample)
            self._asked[0], self._first = self._first, None
        self._population = np.array(self._asked)
        return self._population.copy()

    def tell(self, X: np.ndarray, fitness: np.ndarray) -> None:
        fitness = _told(self._population, X, fitness)
        population, self._population = self._population, None
        self.told += len(fitness)
        if self.local is not None:
            self.local.tell(population, fitness)
            return
        self.generations += 1
        i = int(np.argmin(fitness))  # the first of equals: ties keep the earliest
        if self._best is None or fitness[i] < self._best[0]:
            self._best = (float(fitness[i]), population[i].copy())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.es.tell(self._asked, list(map(float, fitness)))

    def stop(self) -> bool:
        if self.local is not None:
            return self.local.stop()
        if self.spec.refine == "local" and not self._global_only and self._best is not None:
            return False  # the refinement is still to come
        return bool(self.es.stop()) and self.restarts_done >= self.spec.restarts

    def close(self) -> None:
        pass


class _Abandoned(Exception):
    """Raised inside scipy's loop when the campaign stops asking."""


class DifferentialEvolution:
    """scipy.optimize.differential_evolution, generation by generation."""

    def __init__(self, dim: int, seed: int, spec: OptimizerSpec, x0: np.ndarray | None = None):
        self._asks: queue.Queue = queue.Queue()
        self._tells: queue.Queue = queue.Queue()
        self._finished = threading.Event()
        self.dim, self.seed, self.spec = dim, seed, spec
        self._population: np.ndarray | None = None  # the last one asked, until it is told
        multiplier = max(1, int(np.ceil(spec.popsize / dim)))
        self._thread = threading.Thread(target=self._run, args=(multiplier, x0), daemon=True)
        self._thread.start()

    def _objective(self, X: np.ndarray) -> np.ndarray:
        self._asks.put(np.array(X.T))
        answer = self._tells.get()
        if answer is None:
            raise _Abandoned()
        return answer

    def _run(self, multiplier: int, x0) -> None:
        try:
            differential_evolution(
                self._objective, [(0.0, 1.0)] * self.dim, popsize=multiplier, maxiter=10**6, tol=1e-10, atol=0,
                mutation=tuple(self.spec.mutation), recombination=self.spec.recombination, polish=False,
                vectorized=True, updating="deferred", rng=np.random.default_rng(self.seed), x0=x0,
            )
        except _Abandoned:
            pass
        finally:
            self._finished.set()
            self._asks.put(None)

    def ask(self) -> np.ndarray:
        X = self._asks.get()
        if X is None:
            self._finished.set()
            self._population = None
            return np.zeros((0, self.dim))
        self._population = X
        return X.copy()

    def tell(self, X: np.ndarray, fitness: np.ndarray) -> None:
        fitness = _told(self._population, X, fitness)
        self._population = None
        self._tells.put(fitness)

    def stop(self) -> bool:
        return self._finished.is_set() and self._asks.empty()

    def close(self) -> None:
        if self._thread.is_alive():
            self._tells.put(None)  # queued after any fitness not yet taken: scipy's next request ends it
            self._thread.join(timeout=30)


def make_optimizer(spec: OptimizerSpec, dim: int, seed: int, x0: np.ndarray | None = None,
                   budget: int | None = None) -> AskTell:
    """The optimiser a campaign names, in the unit cube of ``dim`` parameters.

    Parameters
    ----------
    spec : OptimizerSpec
        The campaign's [optimizer] table: "cmaes" or "de", population size and settings.
    dim : int
        The number of parameters.
    seed : int
        The run's seed: the same seed and fitness values give the same populations.
    x0 : ndarray or None
        Where to start (a point of the unit cube), or None for the optimiser's default.
    budget : int or None
        The evaluations the run may use: CMA-ES keeps the last part of them for its local
        refinement (None: it refines once its restarts are done).

    Returns
    -------
    AskTell
        A ``CMAES`` or a ``DifferentialEvolution``.
    """
    if spec.name == "cmaes":
        return CMAES(dim, seed, spec, x0, budget)
    return DifferentialEvolution(dim, seed, spec, x0)

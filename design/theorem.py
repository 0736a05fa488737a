"""Theorem 1's constants (27)-(57) and the search for the alpha and rho that make them best.

``AlphaRhoSearch`` holds one model bound and the gain bounds of one or many candidates; it maps
grid coordinates (s, w) to alpha = alpha_hi 10^s and rho = rho_min (1 + 10^w) (alpha_hi the top of
the admissible interval (27), rho_min = k* / (2 k_p1) where nu2 changes sign), evaluates the
constants there for every candidate at once, and refines the best grid point: by Nelder-Mead for
one certificate (``design.certificate.best_constants``) or by a vectorised pattern search for a
whole population (``design.certificate.quality_population``). Both use the same grids and
coordinates, so a candidate is judged alike by either.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .bound_types import GainBounds, ModelBounds
from .enclosures import k_star

GRID_S = np.linspace(-10, -1e-3, 80)
"""alpha = alpha_hi 10^s."""
GRID_W = np.linspace(-4, 4, 33)
"""rho = rho_min (1 + 10^w)."""
PATTERN_MOVES = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)], float)
"""The moves of the pattern search, in units of its step."""


@dataclass(frozen=True)
class TheoremConstants:
    """The constants (27)-(57) at one choice of alpha and rho."""

    alpha: float
    rho: float
    beta2: float
    mu: float
    epsilon: float
    r: float
    c1: float
    c2: float
    c3: float
    c4: float
    c_lo: float
    c_hi: float
    eta1: float
    eta2: float
    nu1: float
    nu2: float
    gamma1: float
    gamma2: float
    gamma21: float
    omega: float
    V0: float
    alpha_max_27: float
    feasible: bool


def _constants(b: ModelBounds, k_p1, k_p2, k_d1, k_d2, potential0, e_norm, ed_norm, alpha, rho) -> dict:
    """Eqs. (27)-(57) as numpy expressions: every argument may be an array (they broadcast), so
    one call judges a whole population over a whole grid of (alpha, rho)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        eta2 = b.delta_C
        eta1 = b.delta_M * b.k_qd2 + (b.delta_C + b.k_fd2) * b.k_qd1 + b.delta_g + b.k_fs + b.k_ud
        kstar = k_star(b, k_d2)
        nu1 = k_d1 + b.k_fd1 - (alpha * b.m2 + eta2) - 0.5 * alpha * rho * kstar
        nu2 = k_p1 - kstar / (2 * rho)
        c1, c2 = 0.5 * (k_p1 - alpha * b.m2), 0.5 * (b.m1 - alpha * b.m2)
        c3, c4 = 0.5 * (alpha * b.m2 + k_p2), 0.5 * (alpha + 1) * b.m2
        c_lo, c_hi = np.minimum(c1, c2), np.maximum(c3, c4)
        V0 = potential0 + 0.5 * b.m2 * ed_norm**2 + alpha * b.m2 * e_norm * ed_norm
        omega = np.where(c1 > 0, np.sqrt(np.abs(V0 / c1)), np.inf)
        gamma1, gamma2, gamma21 = 0.75 * alpha * nu2, 0.75 * nu1, alpha * b.k_C
        feasible = (np.minimum(np.minimum(c1, c2), np.minimum(nu1, nu2)) > 0) & (gamma2 > gamma21 * omega)
        alpha_max_27 = np.minimum(np.minimum(k_p1 / b.m2, b.m1 / b.m2),
                                  2 * (k_d1 + b.k_fd1 - b.delta_C) / (3 * omega * b.k_C + 2 * b.m2 + rho * kstar))
        beta2 = (gamma2 - gamma21 * omega) * (1 - 1e-9)
        mu = np.minimum(gamma1, beta2) / c_hi
        epsilon = eta1**2 / nu1 + alpha * eta1**2 / nu2
        r = np.sqrt(epsilon / (mu * c_lo))
        feasible = feasible & np.isfinite(mu) & np.isfinite(r) & (mu > 0)
        nan = np.full(np.shape(feasible), np.nan)
        return dict(alpha=alpha, rho=rho, beta2=np.where(feasible, beta2, nan), mu=np.where(feasible, mu, nan),
                    epsilon=np.where(feasible, epsilon, nan), r=np.where(feasible, r, np.inf), c1=c1, c2=c2, c3=c3,
                    c4=c4, c_lo=c_lo, c_hi=c_hi, eta1=eta1, eta2=eta2, nu1=nu1, nu2=nu2, gamma1=gamma1, gamma2=gamma2,
                    gamma21=gamma21, omega=omega, V0=V0, alpha_max_27=alpha_max_27, feasible=feasible)



def theorem_constants(b: ModelBounds, g: GainBounds, potential0: float, e0: np.ndarray, ed0: np.ndarray,
                      alpha: float, rho: float) -> TheoremConstants:
    """Eqs. (27)-(57) for a given alpha and rho (beta2 taken at the top of its interval).

    Parameters
    ----------
    b : ModelBounds
        The model bounds.
    g : GainBounds
        The gain bounds.
    potential0 : float
        A guaranteed upper bound of the potential at the initial error.
    e0, ed0 : numpy.ndarray
        The initial error q~(0), q~'(0).
    alpha, rho : float
        The choice.

    Returns
    -------
    TheoremConstants
        Every constant, and whether the choice is admissible.
    """
    c = _constants(b, g.k_p1, g.k_p2, g.k_d1, g.k_d2, potential0, float(np.linalg.norm(e0)),
                   float(np.linalg.norm(ed0)), alpha, rho)
    values = {k: (bool(v) if k == "feasible" else float(v)) for k, v in c.items()}
    return TheoremConstants(**values)


Score = Callable[[np.ndarray, np.ndarray, object], np.ndarray]
"""score(s, w, index) -> the objective at grid coordinates (s, w) of the candidates ``index`` (smaller is better)."""


@dataclass(frozen=True)
class AlphaRhoSearch:
    """The search over alpha and rho for candidates that share one model bound.

    Per candidate (arrays of equal length): its gain bounds k_p1, k_p2, k_d1, k_d2 and the
    bound of the potential at the initial error; ``e_norm``, ``ed_norm``: ||q~(0)||, ||q~'(0)||.
    """

    bounds: ModelBounds
    k_p1: np.ndarray
    k_p2: np.ndarray
    k_d1: np.ndarray
    k_d2: np.ndarray
    potential0: np.ndarray
    e_norm: float
    ed_norm: float

    @classmethod
    def of(cls, b: ModelBounds, gains: Sequence[GainBounds], potentials, e0, ed0) -> "AlphaRhoSearch":
        """The search for the candidates ``gains``.

        Parameters
        ----------
        b : ModelBounds
            The model bounds.
        gains : sequence of GainBounds
            Each candidate's gain bounds.
        potentials : array_like
            Each candidate's bound of the potential at the initial error.
        e0, ed0 : array_like
            The initial error q~(0), q~'(0).

        Returns
        -------
        AlphaRhoSearch
            The search.
        """
        k_p1, k_p2, k_d1, k_d2 = (np.array([getattr(g, k) for g in gains]) for k in ("k_p1", "k_p2", "k_d1", "k_d2"))
        return cls(b, k_p1, k_p2, k_d1, k_d2, np.atleast_1d(np.asarray(potentials, float)),
                   float(np.linalg.norm(e0)), float(np.linalg.norm(ed0)))

    @property
    def size(self) -> int:
        """The number of candidates."""
        return len(self.k_p1)

    def coordinates(self, s, w, index) -> tuple[np.ndarray, np.ndarray]:
        """(alpha, rho) at grid coordinates (s, w).

        Parameters
        ----------
        s, w : array_like
            Grid coordinates (broadcast against ``index``).
        index : int or numpy.ndarray
            The candidates.

        Returns
        -------
        tuple of numpy.ndarray
            alpha = alpha_hi 10^min(s, 0), rho = rho_min (1 + 10^w).
        """
        b, k_p1 = self.bounds, self.k_p1[index]
        with np.errstate(all="ignore"):
            alpha = np.minimum(k_p1 / b.m2, b.m1 / b.m2) * 10.0 ** np.minimum(s, -1e-12)
            rho = k_star(b, self.k_d2[index]) / (2 * k_p1) * (1 + 10.0 ** np.asarray(w))
        return alpha, rho

    def at(self, alpha, rho, index) -> dict[str, np.ndarray]:
        """Eqs. (27)-(57) at given alpha and rho.

        Parameters
        ----------
        alpha, rho : array_like
            The choices (broadcast against ``index``).
        index : int or numpy.ndarray
            The candidates.

        Returns
        -------
        dict of str to numpy.ndarray
            The fields of ``TheoremConstants``, as arrays.
        """
        return _constants(self.bounds, self.k_p1[index], self.k_p2[index], self.k_d1[index], self.k_d2[index],
                          self.potential0[index], self.e_norm, self.ed_norm, alpha, rho)

    def constants(self, s, w, index) -> dict[str, np.ndarray]:
        """Eqs. (27)-(57) at grid coordinates (s, w).

        Parameters
        ----------
        s, w : array_like
            Grid coordinates (broadcast against ``index``).
        index : int or numpy.ndarray
            The candidates.

        Returns
        -------
        dict of str to numpy.ndarray
            The fields of ``TheoremConstants``, as arrays.
        """
        return self.at(*self.coordinates(s, w, index), index)

    @staticmethod
    def grid() -> tuple[np.ndarray, np.ndarray]:
        """Every point of the grid GRID_S x GRID_W.

        Returns
        -------
        tuple of numpy.ndarray
            (s, w), flat.
        """
        S, W = np.meshgrid(GRID_S, GRID_W, indexing="ij")
        return S.ravel(), W.ravel()

    def polished(self, score: Score, index: int = 0) -> tuple[float, float] | None:
        """One candidate's best (s, w): the best grid point, then Nelder-Mead from it.

        Parameters
        ----------
        score : callable
            ``score(s, w, index)``, infinite where the choice is not admissible.
        index : int
            The candidate.

        Returns
        -------
        tuple of float, or None
            (s, w); None when no grid point has a finite score.
        """
        s, w = self.grid()
        values = score(s, w, index)
        best = int(np.argmin(values))
        if not np.isfinite(values[best]):
            return None
        start = np.array([s[best], w[best]])
        # work, never time: at most 2000 iterations of at most 4 evaluations each (reflect, expand
        # or contract, and a shrink of the 2 other vertices), so maxfev never stops it first
        result = minimize(lambda x: float(score(x[0], x[1], index)), start, method="Nelder-Mead",
                          options={"xatol": 1e-6, "fatol": 1e-10, "maxiter": 2000, "maxfev": 8_003})
        x = result.x if result.fun <= values[best] else start
        return float(x[0]), float(x[1])

    def patterned(self, score: Score, rounds: int) -> tuple[np.ndarray, np.ndarray]:
        """Every candidate's best (s, w) at once: the best grid point, then ``rounds`` rounds of a
        pattern search that halves a candidate's step whenever no move improves it.

        Parameters
        ----------
        score : callable
            ``score(s, w, index)`` for arrays ``s``, ``w``, ``index`` of one shape.
        rounds : int
            Rounds of the pattern search.

        Returns
        -------
        tuple of numpy.ndarray
            (s, w), one per candidate.
        """
        P = self.size
        s, w = self.grid()
        index = np.repeat(np.arange(P), s.size)
        values = score(np.tile(s, P), np.tile(w, P), index)
        best = values.reshape(P, -1).argmin(axis=1)
        s_best, w_best = s[best], w[best]
        step = np.tile([GRID_S[1] - GRID_S[0], GRID_W[1] - GRID_W[0]], (P, 1))  # each candidate's own step
        current = score(s_best, w_best, np.arange(P))
        rows = np.arange(P)
        for _ in range(rounds):
            trial_s = np.minimum(s_best[:, None] + PATTERN_MOVES[None, :, 0] * step[:, :1], -1e-12)
            trial_w = w_best[:, None] + PATTERN_MOVES[None, :, 1] * step[:, 1:]
            trial = score(trial_s, trial_w, np.repeat(rows[:, None], len(PATTERN_MOVES), axis=1))
            pick = trial.argmin(axis=1)
            better = trial[rows, pick] < current
            s_best = np.where(better, trial_s[rows, pick], s_best)
            w_best = np.where(better, trial_w[rows, pick], w_best)
            current = np.where(better, trial[rows, pick], current)
            step = np.where(better[:, None], step, 0.5 * step)
        return s_best, w_best


__all__ = ["AlphaRhoSearch", "GRID_S", "GRID_W", "PATTERN_MOVES", "Score", "TheoremConstants", "theorem_constants"]

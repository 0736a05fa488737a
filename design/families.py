"""Gain families: named, parametrised feedback laws u_fb = K_p(q~) q~ + K_d(q~, q~') q~'.

A family's gains are written once against a small ``ops`` namespace and evaluated either on
CasADi symbols (for the compiled simulator) or on numpy arrays (for the reference and the
certificate), so the two can never disagree. Users add a family with ``register_family``;
the simulator only sees the ``FeedbackLaw`` interface and needs no change.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Callable, Literal, Mapping, Sequence

import casadi as ca
import numpy as np

from ..sim.errors import ConfigError
from ..sim.schema import Finite, Pair, require, short_key

__all__ = [
    "GainVector", "CASADI_OPS", "NUMPY_OPS", "Domain", "POSITIVE_FLOOR", "in_domain", "domain_schema",
    "Parameter", "GainsFn", "GlobalBoundsFn", "GainFamily", "couplings", "linear_pd", "paper_nonlinear",
    "paper_coupled", "floored_nonlinear", "FAMILIES", "register_family", "get_family",
]

GainVector = list[Finite]
"""One parameter of a family in a file: a list of finite numbers (one per joint or pair)."""

CASADI_OPS = SimpleNamespace(abs=ca.fabs, tanh=ca.tanh, exp=ca.exp, sqrt=ca.sqrt, diag=ca.diag,
                             min=ca.fmin, max=ca.fmax)
NUMPY_OPS = SimpleNamespace(abs=np.abs, tanh=np.tanh, exp=np.exp, sqrt=np.sqrt, diag=np.diag,
                            min=np.minimum, max=np.maximum)


Domain = Literal["any", "non-negative", "positive"]
"""Where a parameter's values make sense: a gain is non-negative (zero is a weak but valid
controller), an offset or a width that divides is positive, a coupling may take either sign."""
POSITIVE_FLOOR = 1e-9
"""The smallest value of a positive parameter: an offset or width below a nanoradian is zero to
any sensor, and dividing a gain of up to 1e12 by it must not overflow."""
_DOMAIN_WORDS = {"any": "of any sign", "non-negative": ">= 0", "positive": f">= {POSITIVE_FLOOR:g}"}


def in_domain(domain: str, value: float) -> bool:
    """Whether ``value`` lies in a parameter's ``domain``.

    Parameters
    ----------
    domain : str
        ``"any"``, ``"non-negative"`` or ``"positive"`` (see ``Domain``).
    value : float
        One value of the parameter, in its unit.

    Returns
    -------
    bool
        True for any value when ``domain`` is ``"any"``; for ``"positive"`` when
        ``value >= POSITIVE_FLOOR``; otherwise when ``value >= 0``.
    """
    return domain == "any" or (value >= POSITIVE_FLOOR if domain == "positive" else value >= 0)


def domain_schema(domain: str) -> dict:
    """The JSON Schema keywords of a parameter's domain (for one number).

    Parameters
    ----------
    domain : str
        ``"any"``, ``"non-negative"`` or ``"positive"`` (see ``Domain``).

    Returns
    -------
    dict
        ``{"minimum": POSITIVE_FLOOR}``, ``{"minimum": 0}``, or ``{}`` for a domain of any sign.
    """
    return {"positive": {"minimum": POSITIVE_FLOOR}, "non-negative": {"minimum": 0}}.get(domain, {})


@dataclass(frozen=True)
class Parameter:
    """A parameter vector of a family: search bounds, scale, unit, and the domain where its values
    make sense (checked for search bounds and for the gains of a design file alike).

    Its length is the number of joints, or n(n-1)/2 for ``per="pair"`` (a coupling for every
    pair i < j, in the order (1,2), (1,3), ..., (2,3), ...).
    """

    key: str
    lower: float
    upper: float
    log_scale: bool = False
    unit: str = ""
    doc: str = ""
    per: str = "joint"  # "joint" or "pair"
    domain: Domain = "any"

    def __post_init__(self) -> None:
        require(f"bounds.{self.key}", Pair, [self.lower, self.upper])
        require(f"bounds.{self.key}.domain", Domain, self.domain)
        if self.lower > self.upper:
            raise ConfigError(f"bounds.{self.key}", "[lower, upper] with lower <= upper", [self.lower, self.upper])
        if not in_domain(self.domain, self.lower):
            raise ConfigError(f"bounds.{self.key}", f"[lower, upper] with lower {self.domain_words}",
                              [self.lower, self.upper])
        if self.log_scale and self.lower <= 0:
            raise ConfigError(f"bounds.{self.key}", "a positive lower bound (the parameter is searched on a log scale)",
                              [self.lower, self.upper])
        require(f"bounds.{self.key}.per", Literal["joint", "pair"], self.per)

    @property
    def domain_words(self) -> str:
        """The domain in words, naming the parameter: '>= 0 (kd_vel, velocity softening of k_dii, ...)'."""
        what = f" ({self.key}, {self.doc}, makes no sense otherwise)" if self.doc else ""
        return _DOMAIN_WORDS[self.domain] + what

    def length(self, n: int) -> int:
        return n if self.per == "joint" else n * (n - 1) // 2


GainsFn = Callable[[object, object, Mapping[str, object], SimpleNamespace], tuple[object, object]]
# Bounds of (16) and Property 5 valid for all errors: (kp_min, kp_max, kd_min, kd_max) per joint
GlobalBoundsFn = Callable[[Mapping[str, np.ndarray]], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class GainFamily:
    """A feedback law with named per-joint parameters; implements sim's FeedbackLaw.

    ``gains(e, ed, params, ops) -> (K_p, K_d)`` returns n x n matrices, with ``params[key]``
    a length-n vector of that parameter and ``ops`` the math of the backend in use.
    """

    name: str
    n_joints: int
    parameters: tuple[Parameter, ...]
    gains: GainsFn
    description: str = ""
    global_bounds: GlobalBoundsFn | None = None  # None: (16) holds only on a bounded region

    @property
    def n_params(self) -> int:
        return sum(p.length(self.n_joints) for p in self.parameters)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.parameters)

    def split(self, theta) -> dict[str, object]:
        """Parameter vector -> {key: slice} (works on numpy and CasADi vectors)."""
        out, start = {}, 0
        for p in self.parameters:
            size = p.length(self.n_joints)
            out[p.key] = theta[start:start + size]
            start += size
        return out

    def lower_bounds(self) -> np.ndarray:
        return np.concatenate([np.full(p.length(self.n_joints), p.lower) for p in self.parameters])

    def upper_bounds(self) -> np.ndarray:
        return np.concatenate([np.full(p.length(self.n_joints), p.upper) for p in self.parameters])

    def theta(self, values: Mapping[str, Sequence[float]]) -> np.ndarray:
        """{key: per-joint list} -> parameter vector, checking names and lengths."""
        unknown = sorted(set(values) - set(self.keys))
        if unknown:
            raise ConfigError(short_key(f"controller.gains.{unknown[0]}"), f"a parameter of {self.name}: one of "
                              f"{list(self.keys)}", unknown[0])
        parts = []
        for p in self.parameters:
            if p.key not in values:
                raise ConfigError(f"controller.gains.{p.key}", f"{p.length(self.n_joints)} numbers", None)
            vec = values[p.key]
            size = p.length(self.n_joints)
            what = "one per joint" if p.per == "joint" else "one per pair of joints"
            if not isinstance(vec, (list, tuple, np.ndarray)) or len(vec) != size:
                raise ConfigError(f"controller.gains.{p.key}", f"a list of {size} numbers ({what})", vec)
            require(f"controller.gains.{p.key}", GainVector, [*vec])
            if not all(in_domain(p.domain, v) for v in vec):
                raise ConfigError(f"controller.gains.{p.key}", f"numbers {p.domain_words}", [*vec])
            parts.append(np.asarray(vec, dtype=float))
        return np.concatenate(parts)

    def as_dict(self, theta) -> dict[str, list[float]]:
        return {k: [float(x) for x in v] for k, v in self.split(np.asarray(theta, float)).items()}

    def gain_matrices(self, e, ed, theta, ops=NUMPY_OPS):
        """(K_p, K_d) at errors (e, ed)."""
        return self.gains(e, ed, self.split(theta), ops)

    def feedback(self, e, ed, theta, ops=CASADI_OPS):
        """CasADi u_fb for the simulator (``ops``: the math namespace, CASADI_OPS or one that
        replaces some of its functions, e.g. |.| by symbols of the caller's)."""
        Kp, Kd = self.gains(e, ed, self.split(theta), ops)
        return Kp @ e + Kd @ ed

    def feedback_numpy(self, e, ed, theta) -> np.ndarray:
        Kp, Kd = self.gains(e, ed, self.split(np.asarray(theta, float)), NUMPY_OPS)
        return Kp @ e + Kd @ ed


def couplings(values, n: int, ops=NUMPY_OPS):
    """The symmetric matrix with zero diagonal whose upper triangle is ``values`` (pairs i < j).

    Parameters
    ----------
    values : sequence
        n(n-1)/2 couplings k_pij (N m/rad) in the order (1,2), (1,3), ..., (2,3), ...: numbers,
        or CasADi symbols when ``ops`` is ``CASADI_OPS``.
    n : int
        Number of joints.
    ops : SimpleNamespace
        ``NUMPY_OPS`` or ``CASADI_OPS``: which backend builds the matrix.

    Returns
    -------
    numpy.ndarray or casadi.SX
        The n x n coupling matrix (a float array when ``values`` is an array, an object array for
        other sequences, a CasADi ``SX`` with ``CASADI_OPS``).
    """
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    if ops is CASADI_OPS:
        K = ca.SX.zeros(n, n)
    else:
        K = np.zeros((n, n), dtype=object if not isinstance(values, np.ndarray) else float)
    for index, (i, j) in enumerate(pairs):
        K[i, j] = values[index]
        K[j, i] = values[index]
    return K


def _linear_pd(e, ed, p, ops):
    return ops.diag(p["kp"]), ops.diag(p["kd"])


def _linear_global(p):
    return p["kp"], p["kp"], p["kd"], p["kd"]


def _paper_kp(e, p, ops):
    return p["kp_num"] / (p["kp_off"] + ops.abs(e))


def _paper_kd(e, ed, p, ops):
    return p["kd_num"] / ((p["kd_off"] + ops.abs(e)) * (1 + p["kd_vel"] * ops.abs(ed)))


def _paper_nonlinear(e, ed, p, ops):
    return ops.diag(_paper_kp(e, p, ops)), ops.diag(_paper_kd(e, ed, p, ops))


def _paper_coupled(e, ed, p, ops):
    n = e.shape[0]
    return ops.diag(_paper_kp(e, p, ops)) + couplings(p["kp_cpl"], n, ops), ops.diag(_paper_kd(e, ed, p, ops))


def _floored(e, ed, p, ops):
    kp = p["kp_lo"] + p["kp_hi"] / (1 + ops.abs(e) / p["kp_w"])
    kd = p["kd_lo"] + p["kd_hi"] / ((1 + ops.abs(e) / p["kd_w"]) * (1 + p["kd_vel"] * ops.abs(ed)))
    return ops.diag(kp), ops.diag(kd)


def _floored_global(p):
    return p["kp_lo"], p["kp_lo"] + p["kp_hi"], p["kd_lo"], p["kd_lo"] + p["kd_hi"]


_PAPER_PARAMETERS = (
    Parameter("kp_num", 1.0, 2000.0, True, "N m", "numerator of k_pii", domain="non-negative"),
    Parameter("kp_off", 0.01, 5.0, True, "rad", "offset of k_pii", domain="positive"),
    Parameter("kd_num", 0.1, 500.0, True, "N m s", "numerator of k_dii", domain="non-negative"),
    Parameter("kd_off", 0.01, 5.0, True, "rad", "offset of k_dii", domain="positive"),
    Parameter("kd_vel", 0.0, 2.0, False, "s/rad", "velocity softening of k_dii", domain="non-negative"),
)


def linear_pd(n: int) -> GainFamily:
    """Constant diagonal K_p, K_d: the paper's linear PD+.

    Parameters
    ----------
    n : int
        Number of joints.

    Returns
    -------
    GainFamily
        Parameters ``kp`` (N m/rad) and ``kd`` (N m s/rad), one per joint; (16) holds for all errors.
    """
    return GainFamily("linear_pd", n, (
        Parameter("kp", 1.0, 2000.0, True, "N m/rad", "proportional gain k_pii", domain="non-negative"),
        Parameter("kd", 0.1, 500.0, True, "N m s/rad", "derivative gain k_dii", domain="non-negative"),
    ), _linear_pd, "K_p = diag(kp), K_d = diag(kd)", _linear_global)


def paper_nonlinear(n: int) -> GainFamily:
    """Section V: k_pii = kp_num/(kp_off + |q~_i|), k_dii = kd_num/((kd_off + |q~_i|)(1 + kd_vel |q~'_i|)).

    k_pii tends to 0 as |q~_i| grows: (16) holds on a bounded region only (regional scope).

    Parameters
    ----------
    n : int
        Number of joints.

    Returns
    -------
    GainFamily
        Parameters ``kp_num`` (N m), ``kp_off`` (rad), ``kd_num`` (N m s), ``kd_off`` (rad) and
        ``kd_vel`` (s/rad), one per joint.
    """
    return GainFamily("paper_nonlinear", n, _PAPER_PARAMETERS, _paper_nonlinear,
                      "k_pii = kp_num/(kp_off+|e_i|), k_dii = kd_num/((kd_off+|e_i|)(1+kd_vel|ed_i|))")


def paper_coupled(n: int) -> GainFamily:
    """The Section V gains plus constant symmetric couplings k_pij (structure (15)).

    With couplings K_p^m is no longer diagonal, so K_p^m > 0 is a real matrix condition.

    Parameters
    ----------
    n : int
        Number of joints.

    Returns
    -------
    GainFamily
        The ``paper_nonlinear`` parameters plus ``kp_cpl`` (N m/rad), one per pair i < j.
    """
    return GainFamily("paper_coupled", n, _PAPER_PARAMETERS + (
        Parameter("kp_cpl", -200.0, 200.0, False, "N m/rad", "coupling k_pij, i < j", per="pair"),
    ), _paper_coupled, "paper_nonlinear diagonal plus constant symmetric off-diagonal k_pij")


def floored_nonlinear(n: int) -> GainFamily:
    """High gain near zero error that decays to a positive floor: bounds (16) hold for all errors.

    k_pii = kp_lo + kp_hi / (1 + |q~_i|/kp_w) lies in [kp_lo, kp_lo + kp_hi] on all of R, and
    k_dii = kd_lo + kd_hi / ((1 + |q~_i|/kd_w)(1 + kd_vel |q~'_i|)) in [kd_lo, kd_lo + kd_hi],
    so its certificate can be global.

    Parameters
    ----------
    n : int
        Number of joints.

    Returns
    -------
    GainFamily
        Parameters ``kp_lo``, ``kp_hi`` (N m/rad), ``kp_w`` (rad), ``kd_lo``, ``kd_hi`` (N m s/rad),
        ``kd_w`` (rad) and ``kd_vel`` (s/rad), one per joint, with global bounds.
    """
    return GainFamily("floored_nonlinear", n, (
        Parameter("kp_lo", 1.0, 1000.0, True, "N m/rad", "floor of k_pii (large errors)", domain="non-negative"),
        Parameter("kp_hi", 0.0, 2000.0, False, "N m/rad", "extra k_pii at zero error", domain="non-negative"),
        Parameter("kp_w", 0.01, 5.0, True, "rad", "error at which the extra gain halves", domain="positive"),
        Parameter("kd_lo", 0.1, 500.0, True, "N m s/rad", "floor of k_dii", domain="non-negative"),
        Parameter("kd_hi", 0.0, 500.0, False, "N m s/rad", "extra k_dii at zero error", domain="non-negative"),
        Parameter("kd_w", 0.01, 5.0, True, "rad", "error at which the extra damping halves", domain="positive"),
        Parameter("kd_vel", 0.0, 2.0, False, "s/rad", "velocity softening of the extra damping",
                  domain="non-negative"),
    ), _floored, "k_pii = kp_lo + kp_hi/(1+|e_i|/kp_w), k_dii = kd_lo + kd_hi/((1+|e_i|/kd_w)(1+kd_vel|ed_i|))",
        _floored_global)


FAMILIES: dict[str, Callable[[int], GainFamily]] = {
    "linear_pd": linear_pd, "paper_nonlinear": paper_nonlinear,
    "paper_coupled": paper_coupled, "floored_nonlinear": floored_nonlinear,
}


def register_family(name: str, factory: Callable[[int], GainFamily]) -> None:
    """Make a user family available by name (to design files and campaigns).

    Parameters
    ----------
    name : str
        The name design files and campaigns give as ``controller.family``; an existing name is
        replaced.
    factory : callable
        ``factory(n_joints) -> GainFamily``.
    """
    FAMILIES[name] = factory


def get_family(name: str, n_joints: int, key: str = "controller.family") -> GainFamily:
    """The family registered under ``name``, built for ``n_joints`` joints.

    Parameters
    ----------
    name : str
        A name in ``FAMILIES``.
    n_joints : int
        Number of joints of the robot.
    key : str
        Where the name came from, for the error message.

    Returns
    -------
    GainFamily
        ``FAMILIES[name](n_joints)``.

    Raises
    ------
    ConfigError
        If no family is registered under ``name``.
    """
    try:
        factory = FAMILIES[name]
    except KeyError:
        raise ConfigError(key, f"one of {sorted(FAMILIES)}", name) from None
    return factory(n_joints)

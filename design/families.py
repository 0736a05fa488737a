"""Gain families: named, parametrised feedback laws u_fb = K_p(q~) q~ + K_d(q~, q~') q~'.

A family's gains are written once against a small ``ops`` namespace and evaluated either on
CasADi symbols (for the compiled simulator) or on numpy arrays (for the reference and the
certificate), so the two can never disagree. Users add a family with ``register_family``;
the simulator only sees the ``FeedbackLaw`` interface and needs no change.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from sim.errors import ConfigError

CASADI_OPS = SimpleNamespace(abs=ca.fabs, tanh=ca.tanh, exp=ca.exp, sqrt=ca.sqrt, diag=ca.diag,
                             min=ca.fmin, max=ca.fmax)
NUMPY_OPS = SimpleNamespace(abs=np.abs, tanh=np.tanh, exp=np.exp, sqrt=np.sqrt, diag=np.diag,
                            min=np.minimum, max=np.maximum)


@dataclass(frozen=True)
class Parameter:
    """A per-joint parameter vector of a family: search bounds, scale, unit."""

    key: str
    lower: float
    upper: float
    log_scale: bool = False
    unit: str = ""
    doc: str = ""


GainsFn = Callable[[object, object, Mapping[str, object], SimpleNamespace], tuple[object, object]]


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

    @property
    def n_params(self) -> int:
        return self.n_joints * len(self.parameters)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.parameters)

    def split(self, theta) -> dict[str, object]:
        """Parameter vector -> {key: per-joint slice} (works on numpy and CasADi vectors)."""
        n = self.n_joints
        return {p.key: theta[i * n:(i + 1) * n] for i, p in enumerate(self.parameters)}

    def theta(self, values: Mapping[str, Sequence[float]]) -> np.ndarray:
        """{key: per-joint list} -> parameter vector, checking names and lengths."""
        unknown = sorted(set(values) - set(self.keys))
        if unknown:
            raise ConfigError(f"controller.gains.{unknown[0]}", f"a parameter of {self.name}: one of {list(self.keys)}", unknown[0])
        parts = []
        for p in self.parameters:
            if p.key not in values:
                raise ConfigError(f"controller.gains.{p.key}", f"{self.n_joints} numbers", None)
            vec = values[p.key]
            if not isinstance(vec, (list, tuple, np.ndarray)) or len(vec) != self.n_joints:
                raise ConfigError(f"controller.gains.{p.key}", f"a list of {self.n_joints} numbers (one per joint)", vec)
            for v in vec:
                if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
                    raise ConfigError(f"controller.gains.{p.key}", "finite numbers", vec)
            parts.append(np.asarray(vec, dtype=float))
        return np.concatenate(parts)

    def as_dict(self, theta) -> dict[str, list[float]]:
        return {k: [float(x) for x in v] for k, v in self.split(np.asarray(theta, float)).items()}

    def gain_matrices(self, e, ed, theta, ops=NUMPY_OPS):
        """(K_p, K_d) at errors (e, ed)."""
        return self.gains(e, ed, self.split(theta), ops)

    def feedback(self, e, ed, theta):
        """CasADi u_fb for the simulator."""
        Kp, Kd = self.gains(e, ed, self.split(theta), CASADI_OPS)
        return Kp @ e + Kd @ ed

    def feedback_numpy(self, e, ed, theta) -> np.ndarray:
        Kp, Kd = self.gains(e, ed, self.split(np.asarray(theta, float)), NUMPY_OPS)
        return Kp @ e + Kd @ ed


def _linear_pd(e, ed, p, ops):
    return ops.diag(p["kp"]), ops.diag(p["kd"])


def _paper_nonlinear(e, ed, p, ops):
    kp = p["kp_num"] / (p["kp_off"] + ops.abs(e))
    kd = p["kd_num"] / ((p["kd_off"] + ops.abs(e)) * (1 + p["kd_vel"] * ops.abs(ed)))
    return ops.diag(kp), ops.diag(kd)


def linear_pd(n: int) -> GainFamily:
    """Constant diagonal K_p, K_d: the paper's linear PD+."""
    return GainFamily("linear_pd", n, (
        Parameter("kp", 1.0, 2000.0, True, "N m/rad", "proportional gain k_pii"),
        Parameter("kd", 0.1, 500.0, True, "N m s/rad", "derivative gain k_dii"),
    ), _linear_pd, "K_p = diag(kp), K_d = diag(kd)")


def paper_nonlinear(n: int) -> GainFamily:
    """Section V: k_pii = kp_num/(kp_off + |q~_i|), k_dii = kd_num/((kd_off + |q~_i|)(1 + kd_vel |q~'_i|))."""
    return GainFamily("paper_nonlinear", n, (
        Parameter("kp_num", 1.0, 2000.0, True, "N m", "numerator of k_pii"),
        Parameter("kp_off", 0.01, 5.0, True, "rad", "offset of k_pii"),
        Parameter("kd_num", 0.1, 500.0, True, "N m s", "numerator of k_dii"),
        Parameter("kd_off", 0.01, 5.0, True, "rad", "offset of k_dii"),
        Parameter("kd_vel", 0.0, 2.0, False, "s/rad", "velocity softening of k_dii"),
    ), _paper_nonlinear, "k_pii = kp_num/(kp_off+|e_i|), k_dii = kd_num/((kd_off+|e_i|)(1+kd_vel|ed_i|))")


FAMILIES: dict[str, Callable[[int], GainFamily]] = {"linear_pd": linear_pd, "paper_nonlinear": paper_nonlinear}


def register_family(name: str, factory: Callable[[int], GainFamily]) -> None:
    """Make a user family available by name (to design files and campaigns)."""
    FAMILIES[name] = factory


def get_family(name: str, n_joints: int) -> GainFamily:
    try:
        factory = FAMILIES[name]
    except KeyError:
        raise ConfigError("controller.family", f"one of {sorted(FAMILIES)}", name) from None
    return factory(n_joints)

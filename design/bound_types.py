"""The values the bounds are about: the uncertainty set, the operating region, the model and gain bounds.

Plain records, computed by ``design.model_bounds`` (``ModelBounds``) and ``design.gain_bounds``
(``GainBounds``), read by the certificates (``design.certificate``, ``design.ultimate``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Literal, get_args

import numpy as np
from pydantic import Field

from ..sim.errors import ConfigError
from ..sim.schema import NonNegative, Positive, require

BoundsMode = Literal["paper", "tight"]
MODES = get_args(BoundsMode)
HalfWidths = Annotated[list[Positive], Field(min_length=1)]
"""The operating region's positive half-widths, one per joint."""
CONSTANTS = ("m1", "m2", "k_C", "k_C_delta", "delta_M", "delta_C", "delta_g", "k_qd1", "k_qd2", "k_fd1", "k_fd2",
             "k_fs", "k_ud")


@dataclass(frozen=True)
class UncertaintySet:
    """The payload lies in [payload_min, payload_max]; the feedforward uses payload_nominal."""

    payload_min: float
    payload_max: float
    payload_nominal: float

    def __post_init__(self) -> None:
        for key in ("payload_min", "payload_max", "payload_nominal"):
            require(f"certificate.{key}", NonNegative, getattr(self, key))
        if self.payload_min > self.payload_max:
            raise ConfigError("certificate.payload_min", f"at most payload_max = {self.payload_max}", self.payload_min)

    @property
    def max_deviation(self) -> float:
        """max |m - m_n| over the set."""
        return max(abs(self.payload_max - self.payload_nominal), abs(self.payload_min - self.payload_nominal))


@dataclass(frozen=True)
class Region:
    """The operating region |q~_i| <= error_i rad, |q~'_i| <= velocity_error_i rad/s."""

    error: tuple[float, ...]
    velocity_error: tuple[float, ...]

    def __post_init__(self) -> None:
        for key in ("error", "velocity_error"):
            require(f"certificate.{key}_bound", HalfWidths, list(getattr(self, key)),
                    expected="positive half-widths, one per joint")

    @property
    def smallest_half_width(self) -> float:
        """The smallest half-width of the region, position or velocity."""
        return min(min(self.error), min(self.velocity_error))


@dataclass(frozen=True)
class ModelBounds:
    """Constants of Properties 2-3 and bounds (5)-(7), (10)-(12)."""

    mode: str
    m1: float
    m2: float
    k_C: float
    k_C_delta: float
    delta_M: float
    delta_C: float
    delta_g: float
    k_qd1: float
    k_qd2: float
    k_fd1: float
    k_fd2: float
    k_fs: float
    k_ud: float
    methods: dict = field(default_factory=dict)
    refinement: dict = field(default_factory=dict)  # name -> design.refine.RefinedBound (bound vs sampled)

    @property
    def finite(self) -> bool:
        """Every constant is a finite number (a certificate built on a non-finite one proves nothing)."""
        return all(math.isfinite(getattr(self, key)) for key in CONSTANTS)



@dataclass(frozen=True)
class GainBounds:
    """Bounds (16)-(18) and Properties 4-5 for one family and parameter vector."""

    scope: str  # "global" or "regional"
    kp_min: tuple[float, ...]  # k_pii^m
    kp_max: tuple[float, ...]  # k_pii^M
    kd_max: tuple[float, ...]  # largest k_dii (what an actuator's damping cap limits)
    Kp_m: np.ndarray
    Kp_M: np.ndarray
    couplings: np.ndarray  # constant off-diagonal part of K_p
    k_p1: float
    k_p2: float
    k_d1: float
    k_d2: float
    structure_ok: bool  # off-diagonal K_p constant and symmetric, K_d symmetric
    structure_note: str
    scope_note: str

    @property
    def has_couplings(self) -> bool:
        """Whether K_p has a non-zero constant off-diagonal part."""
        return bool(np.any(self.couplings != 0.0))



__all__ = ["BoundsMode", "CONSTANTS", "GainBounds", "HalfWidths", "MODES", "ModelBounds", "Region", "UncertaintySet"]

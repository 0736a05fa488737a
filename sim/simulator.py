"""The compiled closed-loop simulator: one run, a batch of runs, or a full time series."""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from .closed_loop import SERIES_FIELDS, ClosedLoop, MetricsLayout
from .sampled import SampledLoop
from .compile import DEFAULT_FLAGS, CompiledFunction, load_compiled


@dataclass(frozen=True)
class SimResult:
    """Metrics of one run. Errors in rad, torques in N m, integrals over the horizon.

    ``ise``, ``iae``, ``itae`` sum over joints (per joint in ``*_per_joint``). ``tail_max_error``
    is max |q~_i| over [tail_start, horizon], an estimate of the ultimate bound. A run whose
    error exceeded the scenario's divergence limit (or went non-finite) is ``diverged``; its
    error metrics are then +inf and its torque limits never held.
    """

    horizon: float
    dt: float
    payload: float
    payload_nominal: float
    tail_start: float
    ise: float
    iae: float
    itae: float
    ise_per_joint: tuple[float, ...]
    iae_per_joint: tuple[float, ...]
    itae_per_joint: tuple[float, ...]
    initial_torque: tuple[float, ...]
    peak_torque: tuple[float, ...]
    tail_max_error: tuple[float, ...]
    final_error: tuple[float, ...]
    max_error: float
    final_state: tuple[float, ...]
    torque_limits: tuple[float, ...] | None
    torque_limits_ok: bool
    diverged: bool

    def to_dict(self) -> dict:
        """JSON-friendly: non-finite numbers become None."""
        def clean(value):
            if isinstance(value, tuple):
                return [clean(v) for v in value]
            if isinstance(value, float) and not math.isfinite(value):
                return None
            return value
        return {k: clean(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class TimeSeries:
    """Sampled signals at the start of every step, plus the final sample (t = horizon)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    u: np.ndarray  # commanded torque
    u_applied: np.ndarray  # after saturation
    result: SimResult = field(repr=False)

    @property
    def error(self) -> np.ndarray:
        return self.q_d - self.q

    @property
    def velocity_error(self) -> np.ndarray:
        return self.v_d - self.v


def _threads() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


class Simulator:
    """Compiles a ClosedLoop once (or loads it from the cache) and runs it.

    ``payload`` and ``payload_nominal`` are inputs of the compiled code: changing them never
    recompiles. ``compiled`` says whether this instance ran the compiler.
    """

    def __init__(self, loop: ClosedLoop, flags: tuple[str, ...] = DEFAULT_FLAGS, require_compiler: bool = False,
                 threads: int | None = None):
        self.loop = loop
        self.flags = flags
        self.require_compiler = require_compiler
        self.threads = threads or _threads()
        self._out = MetricsLayout(loop.n)
        self._sampled = SampledLoop(loop) if loop.scenario.realistic else None
        self._noisy = self._sampled is not None and self._sampled.noisy
        builder = self._sampled or loop
        start = time.perf_counter()
        self._metrics: CompiledFunction = load_compiled(builder.metrics_function(), flags, require_compiler)
        self.start_seconds = time.perf_counter() - start
        self._maps: dict[int, ca.Function] = {}

    @property
    def compiled(self) -> bool:
        return self._metrics.compiled_now

    @property
    def compile_seconds(self) -> float:
        return self._metrics.compile_seconds

    @property
    def library(self):
        return self._metrics.library

    def _p(self, theta, payload, payload_nominal) -> np.ndarray:
        sc = self.loop.scenario
        return self.loop.parameters(theta, sc.payload if payload is None else payload,
                                    sc.payload_nominal if payload_nominal is None else payload_nominal)

    def _noise(self, seed: int | None) -> list:
        return [self.loop.scenario.noise_matrix(self.loop.n, seed)] if self._noisy else []

    def run(self, theta, payload: float | None = None, payload_nominal: float | None = None,
            noise_seed: int | None = None) -> SimResult:
        """One simulation; payloads default to the scenario's, the noise seed to its noise table's."""
        p = self._p(theta, payload, payload_nominal)
        raw = np.array(self._metrics.function(self.loop.initial_state(), p, *self._noise(noise_seed))).ravel()
        return self._result(raw, p)

    def run_batch(self, thetas, payloads=None, payload_nominals=None, noise_seeds=None) -> list[SimResult]:
        """Many (theta, payload[, noise seed]) runs in one call, spread over ``threads`` threads."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        count = thetas.shape[0]
        sc = self.loop.scenario
        payloads = np.broadcast_to(sc.payload if payloads is None else np.asarray(payloads, float), (count,))
        nominals = np.broadcast_to(sc.payload_nominal if payload_nominals is None else np.asarray(payload_nominals, float), (count,))
        P = np.column_stack([self.loop.parameters(thetas[i], payloads[i], nominals[i]) for i in range(count)])
        if count not in self._maps:
            self._maps[count] = self._metrics.function.map(count, "thread", min(self.threads, count))
        X0 = np.repeat(self.loop.initial_state()[:, None], count, axis=1)
        extra = []
        if self._noisy:
            seeds = np.broadcast_to(np.asarray(self.loop.scenario.noise.seed if noise_seeds is None else noise_seeds), (count,))
            extra = [np.hstack([self.loop.scenario.noise_matrix(self.loop.n, int(s)) for s in seeds])]
        raw = np.array(self._maps[count](X0, P, *extra))
        return [self._result(raw[:, i], P[:, i]) for i in range(count)]

    @cached_property
    def _series(self) -> CompiledFunction:
        return load_compiled((self._sampled or self.loop).series_function(), self.flags, self.require_compiler)

    def series(self, theta, payload: float | None = None, payload_nominal: float | None = None,
               noise_seed: int | None = None) -> TimeSeries:
        """The full time series of one run (for plots), with its metrics."""
        p = self._p(theta, payload, payload_nominal)
        x0 = self.loop.initial_state()
        noise = self._noise(noise_seed)
        X, Y = (np.array(a) for a in self._series.function(x0, p, *noise))
        n, steps = self.loop.n, self.loop.scenario.steps
        sizes = {"t": 1, "q": n, "v": n, "q_d": n, "v_d": n, "u": n, "u_applied": n}
        fields, row = {}, 0
        for name in SERIES_FIELDS:
            fields[name] = Y[row:row + sizes[name], :].T
            row += sizes[name]
        # append the final sample so the series covers [0, horizon]
        t_end = np.array([steps * self.loop.scenario.plant_dt])
        q_end, v_end = X[0:n, -1], X[n:2 * n, -1]
        qd_end, vd_end, _ = self.loop.trajectory.evaluate(t_end)
        fields["t"] = np.append(fields["t"].ravel(), t_end)
        fields["q"] = np.vstack([fields["q"], q_end])
        fields["v"] = np.vstack([fields["v"], v_end])
        fields["q_d"] = np.vstack([fields["q_d"], qd_end])
        fields["v_d"] = np.vstack([fields["v_d"], vd_end])
        fields["u"] = np.vstack([fields["u"], fields["u"][-1]])
        fields["u_applied"] = np.vstack([fields["u_applied"], fields["u_applied"][-1]])
        raw = np.array(self._metrics.function(x0, p, *noise)).ravel()
        return TimeSeries(**fields, result=self._result(raw, p))

    def _result(self, raw: np.ndarray, p: np.ndarray) -> SimResult:
        out, loop, sc = self._out, self.loop, self.loop.scenario
        lay = loop.layout
        max_error = float(raw[out.max_error()])
        diverged = (not np.all(np.isfinite(raw))) or max_error > sc.divergence_limit
        def vec(s):
            return tuple(float(v) for v in raw[s])
        def err(s):
            return tuple(math.inf for _ in raw[s]) if diverged else vec(s)
        peak = vec(out.peak())
        limits = sc.torque_limits
        slack = 1.0 + sc.torque_tolerance
        ok = (not diverged) and (limits is None or all(pk <= lim * slack for pk, lim in zip(peak, limits)))
        ise, iae, itae = err(out.ise()), err(out.iae()), err(out.itae())
        return SimResult(
            horizon=sc.steps * sc.plant_dt, dt=sc.plant_dt,
            payload=float(p[lay.payload()]), payload_nominal=float(p[lay.payload_nominal()]),
            tail_start=float(p[lay.tail_start()]),
            ise=sum(ise), iae=sum(iae), itae=sum(itae),
            ise_per_joint=ise, iae_per_joint=iae, itae_per_joint=itae,
            initial_torque=vec(out.u0()), peak_torque=peak, tail_max_error=err(out.tail()),
            final_error=err(out.e_final()), max_error=math.inf if diverged else max_error,
            final_state=vec(out.x_final()), torque_limits=None if limits is None else tuple(limits),
            torque_limits_ok=ok, diverged=diverged,
        )

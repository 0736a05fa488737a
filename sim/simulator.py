"""The compiled closed-loop simulator: one run, a batch of runs, or a time series."""
from __future__ import annotations

import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Callable

import casadi as ca
import numpy as np

from .closed_loop import METRICS, SERIES_FIELDS, ClosedLoop, metric_names
from .compile import DEFAULT_FLAGS, CompiledFunction, load_compiled
from .errors import ConfigError
from .sampled import NoiseStream, SampledLoop
from .scenario import limit_misses, position_misses


@dataclass(frozen=True)
class SimResult:
    """Metrics of one run. Errors in rad, torques in N m, integrals over the horizon.

    ``ise``, ``iae``, ``itae`` sum over joints (per joint in ``*_per_joint``). ``tail_max_error``
    is max |q~_i| over [tail_start, horizon], an estimate of the ultimate bound. A run whose
    error exceeded the scenario's divergence limit (or went non-finite) is ``diverged``; its
    error metrics are then +inf and its torque limits never held.

    ``metrics`` names what the simulator computed (see ``Simulator(..., metrics=...)``). A
    metric that was not computed is NaN (per joint too: a tuple of NaN), and so is its sum;
    ``torque_limits_ok`` is then None when it would need the peaks that were not computed.
    The final state, initial torque, final and max error are always computed.

    The limits beyond torque, measured at the steps (plant steps of the continuous loop,
    control periods of the sampled one) and at t = 0: ``peak_velocity`` max |q'_i| (rad/s),
    ``peak_torque_rate`` max |u_i(t_k) - u_i(t_(k-1))| / step of the applied torque (N m/s, see
    ``sim.closed_loop.advance_state``), ``position_min`` / ``position_max`` the range of q_i
    (rad) and ``first_excursion`` (joint counted from 0, time in s) the first step out of the
    scenario's position limits (None: none, or none stated). ``velocity_limits``,
    ``torque_rate_limit`` and ``position_limits`` are the scenario's requirements (None: none);
    ``velocity_limits_ok``, ``torque_rate_ok`` and ``position_limits_ok`` say whether the run
    held them (False for a diverged run), None when none is stated or the metric was not
    computed; the rules are ``sim.scenario.limit_misses`` and ``position_misses``.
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
    torque_limits_ok: bool | None
    diverged: bool
    metrics: tuple[str, ...] = METRICS
    peak_velocity: tuple[float, ...] = ()
    peak_torque_rate: tuple[float, ...] = ()
    position_min: tuple[float, ...] = ()
    position_max: tuple[float, ...] = ()
    first_excursion: tuple[int, float] | None = None
    velocity_limits: tuple[float, ...] | None = None
    torque_rate_limit: tuple[float, ...] | None = None
    position_limits: tuple[tuple[float, float], ...] | None = None
    velocity_limits_ok: bool | None = None
    torque_rate_ok: bool | None = None
    position_limits_ok: bool | None = None

    def to_dict(self) -> dict:
        """JSON-friendly: non-finite numbers become None."""
        def clean(value):
            if isinstance(value, tuple):
                return [clean(v) for v in value]
            if isinstance(value, float) and not math.isfinite(value):
                return None
            return value
        return {k: clean(v) for k, v in self.__dict__.items()}


TAIL_TOLERANCE = 0.25
"""rad: the tail error (max |q~_i| over [tail_start, horizon], every joint) up to which a run
that did not diverge counts as converged (``converged``); the command line's default."""


def converged(result: SimResult, tolerance: float = TAIL_TOLERANCE) -> bool:
    """Whether a run converged: it did not diverge and its tail error is at most ``tolerance``.

    Parameters
    ----------
    result : SimResult
        One run's metrics.
    tolerance : float
        The largest tail error (rad, the maximum over joints of ``result.tail_max_error``)
        that counts as converged; default ``TAIL_TOLERANCE``.

    Returns
    -------
    bool
        False for a diverged run and for a tail error that is above ``tolerance`` or unknown
        (NaN: the tail was not computed).
    """
    return bool(not result.diverged and max(result.tail_max_error) <= tolerance)


@dataclass(frozen=True)
class TimeSeries:
    """Sampled signals at the start of every step (or every ``every``-th, see
    ``Simulator.series``), plus the final sample (t = horizon)."""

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


def direct_call(fn: ca.Function) -> Callable[..., np.ndarray | tuple[np.ndarray, ...]]:
    """``fn`` for dense inputs, through CasADi's zero-copy buffer interface: its output (1-D)
    when it has one, else all of them (column-major arrays of their shapes).

    CasADi's ordinary Python call converts every numpy input to a DM first: about 40 us a run
    for the parameters alone and several milliseconds for the reference table, more than the
    gap to a hand-written C loop. Buffers are reused from a pool (list.pop and append are
    atomic), so concurrent calls from several threads never share one.

    Parameters
    ----------
    fn : casadi.Function
        A compiled or symbolic function.

    Returns
    -------
    callable
        ``call(*inputs)`` on numpy arrays, returning numpy arrays.
    """
    if not all(fn.sparsity_out(i).is_dense() for i in range(fn.n_out())):
        # a buffer holds an output's nonzeros only: a structural zero (a joint whose reference is
        # the constant 0, say) would shift every later entry, so such outputs are densified
        inputs = [ca.MX.sym(f"i{i}", fn.sparsity_in(i)) for i in range(fn.n_in())]
        fn = ca.Function(f"{fn.name()}_dense", inputs, [ca.densify(out) for out in fn.call(inputs)])
    sizes = [fn.numel_in(i) for i in range(fn.n_in())]
    shapes = [(fn.numel_out(0),)] if fn.n_out() == 1 else [fn.sparsity_out(i).shape for i in range(fn.n_out())]
    pool: list = []

    def call(*inputs: np.ndarray) -> np.ndarray | tuple[np.ndarray, ...]:
        arrays = [np.asfortranarray(a, dtype=float) for a in inputs]  # CasADi is column-major
        if [a.size for a in arrays] != sizes:
            raise ValueError(f"inputs of sizes {[a.size for a in arrays]}, expected {sizes}")
        try:
            buffer, evaluate = pool.pop()
        except IndexError:
            buffer, evaluate = fn.buffer()
        outs = [np.empty(shape, order="F") for shape in shapes]
        for i, a in enumerate(arrays):
            buffer.set_arg(i, memoryview(a.reshape(-1, order="F")))
        for i, out in enumerate(outs):
            buffer.set_res(i, memoryview(out.reshape(-1, order="F")))
        evaluate()
        pool.append((buffer, evaluate))
        return outs[0] if len(outs) == 1 else tuple(outs)

    return call


def _threads() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


TABLE_BUDGET = 64 * 2**20
"""Bytes of chunk inputs (reference tables) a Simulator keeps: 600 s of the paper's two-link
loop at 1 ms. Beyond, a chunk's table is computed each time it is needed, by compiled code
(0.7 ms for 10^4 steps of the paper's trajectory, half the chunk's simulation; a batch shares
it)."""


class ChunkInputs:
    """The shared inputs of each chunk of a long run: the tail's and the earliest chunks' kept
    while they fit in ``budget`` bytes, the others computed on demand. Safe across threads
    (two threads may compute the same table once each; one copy is kept)."""

    def __init__(self, builder, budget: int, reference_at: Callable | None = None):
        self._builder = builder
        self._budget = budget
        self._reference_at = reference_at
        self._kept: dict[int, list[np.ndarray]] = {}
        self._used = 0
        self._lock = threading.Lock()

    def get(self, c: int) -> list[np.ndarray]:
        with self._lock:
            if c in self._kept:
                return self._kept[c]
        inputs = self._builder.chunk_inputs(c, self._reference_at)
        size = sum(a.nbytes for a in inputs)
        with self._lock:
            tail = c == self._builder.chunks  # one chunk at most, and every run needs it
            if c not in self._kept and (tail or self._used + size <= self._budget):
                self._kept[c] = inputs
                self._used += size
        return inputs

    @property
    def kept_bytes(self) -> int:
        return self._used


class Simulator:
    """Compiles a ClosedLoop once (or loads it from the cache) and runs it.

    ``payload`` and ``payload_nominal`` are inputs of the compiled code: changing them never
    recompiles. ``compiled`` says whether this instance ran the compiler. ``metrics`` (None:
    the loop's own, by default all) selects what is compiled, e.g. ``("ise", "peak")`` for an
    ISE objective under torque limits; see ``SimResult`` for what the others then read.

    A horizon of one chunk (``ClosedLoop.chunk_steps``) is one compiled call; a longer one is
    a loop over chunks (see closed_loop.py), in memory that does not grow with the horizon:
    the compiled chunk, the tail, and the chunk tables kept up to ``table_budget`` bytes. A
    run that diverged stops at the next chunk boundary: its state is frozen and its error
    metrics are +inf anyway; its peak torque is then the one up to that boundary.
    """

    def __init__(self, loop: ClosedLoop, flags: tuple[str, ...] = DEFAULT_FLAGS, require_compiler: bool = False,
                 threads: int | None = None, metrics: str | tuple[str, ...] | None = None,
                 table_budget: int = TABLE_BUDGET):
        if metrics is not None and metric_names(metrics) != loop.metrics:
            loop = replace(loop, metrics=metric_names(metrics))
        self.loop = loop
        self.flags = flags
        self.require_compiler = require_compiler
        self.threads = threads or _threads()
        self._sampled = SampledLoop(loop) if loop.scenario.realistic else None
        self._noisy = self._sampled is not None and self._sampled.noisy
        self._builder = self._sampled or loop
        self._out = self._builder.metrics_layout
        self.chunks = self._builder.chunks
        start = time.perf_counter()
        self._chunk: CompiledFunction | None = None
        self._reference: CompiledFunction | None = None
        self._constants: list[np.ndarray] = []
        if self.chunks:
            reference_at = self._load_chunks()
        else:
            self._metrics = self._load(self._builder.metrics_function())
            self._constants = self._builder.constant_inputs()  # the same for every run (the reference table)
            reference_at = None
        self._call = direct_call(self._metrics.function)
        self.start_seconds = time.perf_counter() - start
        self._inputs = ChunkInputs(self._builder, table_budget, reference_at)
        self._maps: dict[int, ca.Function] = {}
        state = self._builder.layout.state
        self._y, self._max_error = self._builder.layout.y(), state.index("max_error")

    def _load(self, fn: ca.Function) -> CompiledFunction:
        return load_compiled(fn, self.flags, self.require_compiler)

    def _load_chunks(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """Compile a chunked loop: the chunk, the tail and, for the continuous loop, the
        reference at a chunk's times; return the latter's evaluator."""
        b = self._builder
        self._chunk = self._load(b.chunk_function())
        self._advance = direct_call(self._chunk.function)
        self._init = b.init_function()
        self._metrics = self._load(b.tail_function())
        if self._sampled is not None:
            return None
        self._reference = self._load(self.loop.reference_function())
        table = direct_call(self._reference.function)
        return lambda t: np.asfortranarray(np.vstack(table(t)))

    @property
    def _libraries(self) -> list[CompiledFunction]:
        return [c for c in (self._chunk, self._metrics, self._reference) if c is not None]

    @property
    def compiled(self) -> bool:
        return any(c.compiled_now for c in self._libraries)

    @property
    def compile_seconds(self) -> float:
        return sum(c.compile_seconds for c in self._libraries)

    @property
    def library(self):
        """The library that returns the metrics (the tail's for a chunked loop)."""
        return self._metrics.library

    def _p(self, theta, payload, payload_nominal) -> np.ndarray:
        sc = self.loop.scenario
        return self.loop.parameters(theta, sc.payload if payload is None else payload,
                                    sc.payload_nominal if payload_nominal is None else payload_nominal)

    def _noise(self, seed: int | None) -> list:
        return [self.loop.scenario.noise_matrix(self.loop.n, seed)] if self._noisy else []

    def _raw(self, p: np.ndarray, noise_seed: int | None) -> np.ndarray:
        """The metrics vector of one run."""
        if self.chunks:
            return self._run_chunks([p], [noise_seed])[0]
        return self._call(self.loop.initial_state(), p, *self._constants, *self._noise(noise_seed))

    def run(self, theta, payload: float | None = None, payload_nominal: float | None = None,
            noise_seed: int | None = None) -> SimResult:
        """One simulation; payloads default to the scenario's, the noise seed to its noise table's."""
        p = self._p(theta, payload, payload_nominal)
        return self._result(self._raw(p, noise_seed), p)

    def run_batch(self, thetas, payloads=None, payload_nominals=None, noise_seeds=None) -> list[SimResult]:
        """Many (theta, payload[, noise seed]) runs in one call, spread over ``threads`` threads."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        count = thetas.shape[0]
        sc = self.loop.scenario
        payloads = np.broadcast_to(sc.payload if payloads is None else np.asarray(payloads, float), (count,))
        nominals = np.broadcast_to(sc.payload_nominal if payload_nominals is None else np.asarray(payload_nominals, float), (count,))
        P = np.column_stack([self.loop.parameters(thetas[i], payloads[i], nominals[i]) for i in range(count)])
        seeds = [None] * count
        if self._noisy:
            given = np.asarray(sc.noise.seed if noise_seeds is None else noise_seeds)
            seeds = [int(s) for s in np.broadcast_to(given, (count,))]
        if self.chunks:
            raws = self._run_chunks([P[:, i] for i in range(count)], seeds)
            return [self._result(raw, P[:, i]) for i, raw in enumerate(raws)]
        if count not in self._maps:
            self._maps[count] = self._per_run.map(count, "thread", min(self.threads, count))
        X0 = np.repeat(self.loop.initial_state()[:, None], count, axis=1)
        extra = [np.hstack([sc.noise_matrix(self.loop.n, s) for s in seeds])] if self._noisy else []
        raw = np.array(self._maps[count](X0, P, *extra))
        return [self._result(raw[:, i], P[:, i]) for i in range(count)]

    def _running(self, z: np.ndarray) -> bool:
        """Whether a run still moves: within the divergence limit, motion and integrals finite."""
        return bool(z[self._max_error] <= self.loop.scenario.divergence_limit and np.isfinite(z[self._y]).all())

    def _run_chunks(self, ps: list[np.ndarray], seeds: list[int | None]) -> list[np.ndarray]:
        """The metrics vectors of runs with parameters ``ps``, chunk after chunk: every run
        takes chunk c (on ``threads`` threads; the compiled calls release the GIL) before any
        takes chunk c + 1, so one table serves them all. Diverged runs stop taking chunks; the
        tail (its noise zero) still gives their metrics."""
        x0 = self.loop.initial_state()
        states = [np.array(self._init(x0, p), dtype=float).ravel() for p in ps]
        streams = [NoiseStream(self.loop.scenario, self.loop.n, s) for s in seeds] if self._noisy else []
        live = list(range(len(ps)))
        workers = min(self.threads, len(ps))
        with ThreadPoolExecutor(workers) if workers > 1 else nullcontext() as pool:
            apply = pool.map if pool is not None else map
            for c in range(self.chunks):
                live = [i for i in live if self._running(states[i])]
                if not live:
                    break
                shared = self._inputs.get(c)
                noise = {i: [streams[i].take(self._sampled.chunk_periods)] for i in live} if streams else {}

                def advance(i: int, shared=shared, noise=noise) -> None:
                    states[i] = self._advance(states[i], *shared, *noise.get(i, []))
                list(apply(advance, live))
            shared = self._inputs.get(self.chunks)
            tail = self._sampled.tail_periods if streams else 0
            noise = [[streams[i].take(tail) if i in live else np.zeros((2 * self.loop.n, tail))] if streams else []
                     for i in range(len(ps))]
            return list(apply(lambda i: self._call(x0, states[i], *shared, *noise[i]), range(len(ps))))

    @cached_property
    def _per_run(self) -> ca.Function:
        """The compiled function of one run with the constant inputs held as constants: what
        run_batch maps. (Mapping them as broadcast inputs costs CasADi about a millisecond
        per run for a table of the reference; a constant is shared.)"""
        fn = self._metrics.function
        if not self._constants:
            return fn
        n_const = len(self._constants)
        inputs = [ca.MX.sym(f"i{i}", fn.sparsity_in(i)) for i in range(fn.n_in()) if not 2 <= i < 2 + n_const]
        args = inputs[:2] + [ca.DM(c) for c in self._constants] + inputs[2:]
        return ca.Function("per_run", inputs, fn.call(args))

    @cached_property
    def _series(self) -> Callable[..., tuple[np.ndarray, np.ndarray]]:
        fn = self._builder.series_function(self._builder.series_chunk)
        return direct_call(load_compiled(fn, self.flags, self.require_compiler).function)

    def series(self, theta, payload: float | None = None, payload_nominal: float | None = None,
               noise_seed: int | None = None, every: int = 1) -> TimeSeries:
        """The time series of one run (for plots), with its metrics: every ``every``-th step
        (control period, for a sampled loop) from t = 0, and the final sample at the horizon.
        Only this grows with the horizon (1 + 6n doubles a kept sample): a long run's plot can
        keep every 10th or 100th."""
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ConfigError("series.every", "a whole number of steps >= 1", every)
        p = self._p(theta, payload, payload_nominal)
        x0 = self.loop.initial_state()
        columns, last, x_end = self._series_columns(x0, p, noise_seed, int(every))
        n, sc = self.loop.n, self.loop.scenario
        Y = np.hstack(columns)
        sizes = {"t": 1, "q": n, "v": n, "q_d": n, "v_d": n, "u": n, "u_applied": n}
        fields, row = {}, 0
        for name in SERIES_FIELDS:
            fields[name] = Y[row:row + sizes[name], :].T
            row += sizes[name]
        # append the final sample so the series covers [0, horizon]
        t_end = np.array([sc.steps * sc.plant_dt])
        qd_end, vd_end, _ = self.loop.trajectory.evaluate(t_end)
        u_last = last[1 + 4 * n:1 + 5 * n]
        fields["t"] = np.append(fields["t"].ravel(), t_end)
        fields["q"] = np.vstack([fields["q"], x_end[0:n]])
        fields["v"] = np.vstack([fields["v"], x_end[n:2 * n]])
        fields["q_d"] = np.vstack([fields["q_d"], qd_end])
        fields["v_d"] = np.vstack([fields["v_d"], vd_end])
        fields["u"] = np.vstack([fields["u"], u_last])
        fields["u_applied"] = np.vstack([fields["u_applied"], last[1 + 5 * n:1 + 6 * n]])
        return TimeSeries(**fields, result=self._result(self._raw(p, noise_seed), p))

    def _series_columns(self, x0: np.ndarray, p: np.ndarray, noise_seed: int | None,
                        every: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        """(kept columns of what each step saw, the last step's column, the final state),
        chunk after chunk; the last chunk runs whole and what lies past the horizon is dropped."""
        b, fn = self._builder, self._series
        total, size, n = b.series_steps, b.series_chunk, self.loop.n
        z = np.array(b.init_function()(x0, p), dtype=float).ravel()
        stream = NoiseStream(self.loop.scenario, n, noise_seed) if self._noisy else None
        columns, done = [], 0
        while done < total:
            width = min(size, total - done)
            noise = []
            if stream is not None:
                noise = [np.hstack([stream.take(width), np.zeros((2 * n, size - width))])]
            z_next, Y = fn(z, *noise)
            columns.append(Y[:, (-done) % every:width:every].copy())  # not a view that keeps the chunk alive
            last = Y[:, width - 1]
            x_end = z_next[0:2 * n, 0] if width == size else Y[1:1 + 2 * n, width]
            z, done = z_next, done + width
        return columns, last, x_end

    def _result(self, raw: np.ndarray, p: np.ndarray) -> SimResult:
        out, sc, params = self._out, self.loop.scenario, self._builder.layout.params
        values = raw.tolist()
        max_error = values[out.index("max_error")]
        diverged = (not all(map(math.isfinite, values))) or max_error > sc.divergence_limit
        def vec(name: str) -> tuple[float, ...]:
            if name not in out:  # a metric that was not compiled
                return (math.nan,) * self.loop.n
            return tuple(values[out[name]])
        def err(name: str) -> tuple[float, ...]:
            return (math.inf,) * self.loop.n if diverged and name in out else vec(name)
        def total(name: str) -> float:  # math.nan itself when not computed, so equal results compare equal
            return sum(err(name)) if name in out else math.nan
        peak = vec("peak")
        ise, iae, itae = err("ise"), err("iae"), err("itae")
        return SimResult(
            horizon=sc.steps * sc.plant_dt, dt=sc.plant_dt,
            payload=float(p[params.index("payload")]), payload_nominal=float(p[params.index("payload_nominal")]),
            tail_start=float(p[params.index("tail_start")]),
            ise=total("ise"), iae=total("iae"), itae=total("itae"),
            ise_per_joint=ise, iae_per_joint=iae, itae_per_joint=itae,
            initial_torque=vec("u0"), peak_torque=peak, tail_max_error=err("tail"),
            final_error=err("e_final"), max_error=math.inf if diverged else max_error,
            final_state=vec("x"), torque_limits=None if sc.torque_limits is None else tuple(sc.torque_limits),
            torque_limits_ok=self._limits_ok(peak, diverged), diverged=diverged, metrics=self.loop.metrics,
            **self._motion_limits(vec, diverged),
        )

    def _motion_limits(self, vec: Callable[[str], tuple[float, ...]], diverged: bool) -> dict:
        """The SimResult fields of the limits beyond torque, from the metrics read by ``vec``."""
        sc, metrics = self.loop.scenario, self.loop.metrics
        excursion = None
        if "position" in metrics:
            joint, at = vec("excursion")[:2]
            excursion = (int(joint) - 1, float(at)) if joint >= 1 else None
        low, high = vec("q_min"), vec("q_max")

        def held(metric: str, limits, misses) -> bool | None:
            if limits is None or metric not in metrics:
                return None
            return False if diverged else not misses()
        velocity, rate = vec("velocity"), vec("torque_rate")
        return dict(
            peak_velocity=velocity, peak_torque_rate=rate, position_min=low, position_max=high,
            first_excursion=excursion, velocity_limits=sc.velocity_limits, torque_rate_limit=sc.torque_rate_limit,
            position_limits=sc.position_limits,
            velocity_limits_ok=held("velocity", sc.velocity_limits, lambda: limit_misses(velocity, sc.velocity_limits)),
            torque_rate_ok=held("torque_rate", sc.torque_rate_limit, lambda: limit_misses(rate, sc.torque_rate_limit)),
            position_limits_ok=held("position", sc.position_limits,
                                    lambda: position_misses(low, high, sc.position_limits)),
        )

    def _limits_ok(self, peak: tuple[float, ...], diverged: bool) -> bool | None:
        """Every peak within its limit (and the run did not diverge); None when peaks were not computed."""
        allowed = self.loop.scenario.allowed_torque()
        if diverged:
            return False
        if allowed is None:
            return True
        if "peak" not in self.loop.metrics:
            return None
        return all(pk <= most for pk, most in zip(peak, allowed))

__all__ = ["SimResult", "TAIL_TOLERANCE", "converged", "TimeSeries", "direct_call", "ChunkInputs", "Simulator"]

"""Where evaluations run: in this process, on local worker processes (loky), or on a
dask.distributed cluster. Workers receive the campaign text (a spec), never compiled objects,
and build or load the cached simulator themselves.

Every backend's ``map(fn, tasks)`` returns, per task, its result or the exception that stopped
it (never raises for one task), so the coordinator decides what a failure means. Local worker
processes end within about a second when their coordinator dies (a watchdog thread in each), so
a SIGKILLed campaign leaves nothing behind. A dask scheduler that cannot be reached is an
``EnvironmentFault`` within ``CONNECT_TIMEOUT`` seconds.

joblib's loky and dask.distributed are imported where a pool or a client is made, not at the
top: they take about a second each to import; a campaign needs at most one of them, and a run
in this process neither.
"""
from __future__ import annotations

import asyncio
import os
import platform
import re
import signal
import socket
import threading
import time
from concurrent.futures import CancelledError, ThreadPoolExecutor
from importlib.metadata import PackageNotFoundError, version
from typing import Callable, Sequence

from ..sim.errors import ConfigError, EnvironmentFault, shorten

__all__ = ["CONNECT_TIMEOUT", "NO_WORKERS_TIMEOUT", "IDLE_TIMEOUT", "WATCH_PERIOD", "ORPHANED", "InProcess", "Loky",
           "Dask", "check_backend", "make_backend"]

CONNECT_TIMEOUT = 10.0  # s to reach a dask scheduler and hear it answer as one
NO_WORKERS_TIMEOUT = 60.0  # s a dask scheduler may have no worker before the waiting tasks fail
IDLE_TIMEOUT = 60.0  # s an idle loky worker waits for work before it exits (loky respawns it on demand)
WATCH_PERIOD = 0.5  # s between two checks, in a local worker, that its coordinator is alive
ORPHANED = 70  # exit status of a worker that ended because its coordinator was gone
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                "VECLIB_MAXIMUM_THREADS", "NUMBA_NUM_THREADS", "NUMEXPR_NUM_THREADS")

_WATCHDOG: threading.Thread | None = None
_VERSIONS: dict[str, str] | None = None


class InProcess:
    """Every task in this process, one after the other."""

    name = "in-process"
    workers = 1

    def map(self, fn: Callable, tasks: Sequence[tuple]) -> list:
        return [_attempt(fn, task) for task in tasks]

    def close(self) -> None:
        pass


def _attempt(fn: Callable, task: tuple):
    """Run one task; an exception is returned (not raised) so the coordinator can retry it."""
    try:
        return fn(*task)
    except Exception as exc:  # noqa: BLE001 - reported per chunk
        return exc


def _init_worker(coordinator: int) -> None:
    """Each loky worker: leave Ctrl-C to the coordinator (it stops between generations; a
    KeyboardInterrupt inside a simulation would fail the chunk), and watch the coordinator."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _watch_coordinator(coordinator)


def _watch_coordinator(coordinator: int, period: float = WATCH_PERIOD) -> None:
    """Start, once per worker process, a daemon thread that ends the process (``os._exit``)
    when ``coordinator`` is gone, so a SIGKILLed coordinator leaves no worker holding its pipes.

    A direct child notices its reparenting (``os.getppid()`` changes: immune to pid reuse);
    otherwise the coordinator's pid is polled. Never started in the coordinator itself.
    """
    global _WATCHDOG
    if _WATCHDOG is not None or os.getpid() == coordinator:
        return
    alive = _is_parent if os.getppid() == coordinator else _exists
    _WATCHDOG = threading.Thread(target=_watch, args=(coordinator, alive, period),
                                 name="gainbench-coordinator-watchdog", daemon=True)
    _WATCHDOG.start()


def _watch(coordinator: int, alive: Callable[[int], bool], period: float) -> None:
    while alive(coordinator):
        time.sleep(period)
    os._exit(ORPHANED)


def _is_parent(pid: int) -> bool:
    return os.getppid() == pid


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


def _worker_env(workers: int) -> dict[str, str]:
    """Thread limits for the numerical libraries in each worker (cores / workers, unless set
    here already), as joblib gives its loky workers: W workers must not each start every core."""
    from joblib.externals.loky import cpu_count

    default = str(max(cpu_count() // workers, 1))
    env = {var: os.environ.get(var, default) for var in _THREAD_VARS}
    env.setdefault("ENABLE_IPC", os.environ.get("ENABLE_IPC", "1"))
    return env


class Loky:
    """loky (joblib's process pool): ``workers`` local worker processes, reused across calls.

    One dying worker breaks a loky pool: the tasks already finished keep their results, the
    others get the pool's exception, and the next call starts a fresh pool. ``close`` ends the
    workers at once (every result has been collected by then).
    """

    name = "loky"

    def __init__(self, workers: int, idle_timeout: float = IDLE_TIMEOUT):
        self.workers = workers
        self.idle_timeout = idle_timeout
        self._executor = None

    def map(self, fn: Callable, tasks: Sequence[tuple]) -> list:
        pending = [self._submit(fn, task) for task in tasks]
        out = [_outcome(item) for item in pending]
        if any(_broke_pool(item) for item in out):
            self._discard()
        return out

    def close(self) -> None:
        self._discard()

    def _pool(self):
        from joblib.externals.loky import ProcessPoolExecutor

        if self._executor is None:
            self._executor = ProcessPoolExecutor(max_workers=self.workers, timeout=self.idle_timeout,
                                                 initializer=_init_worker, initargs=(os.getpid(),),
                                                 env=_worker_env(self.workers))
        return self._executor

    def _submit(self, fn: Callable, task: tuple):
        """A future for ``task``; a pool found broken (a worker died since the last call) is
        replaced once; what still fails is returned as the exception."""
        for first in (True, False):
            try:
                return self._pool().submit(_attempt, fn, task)
            except Exception as exc:  # noqa: BLE001 - a broken or shut-down pool
                if not first or not _broke_pool(exc):
                    return exc
                self._discard()

    def _discard(self) -> None:
        executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=True, kill_workers=True)


def _broke_pool(item) -> bool:
    from joblib.externals.loky import BrokenProcessPool

    return isinstance(item, BrokenProcessPool)


def _outcome(item):
    """A future's result or exception (the task's own exceptions arrive as results)."""
    if isinstance(item, Exception):
        return item
    try:
        return item.result()
    except Exception as exc:  # noqa: BLE001 - the worker died, or the result did not pickle
        return exc


class Dask:
    """dask.distributed: a scheduler at ``address``, or a LocalCluster of ``workers`` processes.

    A task whose worker dies is re-run by dask on another worker (up to dask's
    ``distributed.scheduler.allowed-failures``); only then is its exception returned. With an
    address and no ``workers``, the cluster's thread count is used to size the chunks.
    """

    name = "dask"

    def __init__(self, workers: int | None, address: str | None = None,
                 connect_timeout: float = CONNECT_TIMEOUT, no_workers_timeout: float = NO_WORKERS_TIMEOUT):
        from dask.distributed import Client, LocalCluster

        self.address, self.no_workers_timeout = address, no_workers_timeout
        self._cluster = None
        if address:
            self.client = _connect(address, connect_timeout)
            try:
                _wait_for_workers(self.client, address, no_workers_timeout)
            except BaseException:
                self.close()
                raise
            self.workers = workers or max(1, sum(self.client.nthreads().values()))
            self._expected = _versions()
        else:
            self.workers = workers or 1
            self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None, silence_logs=40)
            self.client = Client(self._cluster)
            self._expected = None  # the same installation: nothing to compare

    def map(self, fn: Callable, tasks: Sequence[tuple]) -> list:
        pending = []
        for task in tasks:
            try:
                pending.append(self.client.submit(_on_worker, self._expected, fn, task, pure=False))
            except Exception as exc:  # noqa: BLE001 - the client lost its scheduler
                pending.append(exc)
        futures = [item for item in pending if not isinstance(item, Exception)]
        stalled = {id(f) for f in self._wait(futures)}
        out = []
        for item in pending:
            if id(item) in stalled:
                item.cancel()
                out.append(EnvironmentFault(f"the dask scheduler {self.address} has had no workers for "
                                            f"{self.no_workers_timeout:g} s: start some with "
                                            f"`dask worker {self.address}`"))
            else:
                out.append(self._lost(_outcome(item)))
        return out

    def _lost(self, result):
        """A task cancelled because the client lost its scheduler, said so in one line."""
        if isinstance(result, CancelledError) and self.address:
            return EnvironmentFault(f"lost the dask scheduler {self.address} (its tasks were cancelled): restart "
                                    "it and the workers, then continue with --resume")
        return result

    def _wait(self, futures: list) -> list:
        """Wait for ``futures``; those still waiting after the cluster had no worker for
        ``no_workers_timeout`` seconds are returned (a LocalCluster always has its workers)."""
        from dask.distributed import wait

        idle_since = None
        while True:
            try:
                wait(futures, timeout=min(5.0, self.no_workers_timeout))
                return []
            except TimeoutError:
                pass
            except CancelledError:  # the scheduler is lost: every future is cancelled and says so
                return []
            if self._cluster is not None:
                continue
            if _worker_count(self.client):
                idle_since = None
            elif idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since >= self.no_workers_timeout:
                return [f for f in futures if not f.done()]

    def close(self) -> None:
        try:
            self.client.close(timeout=5)
            if self._cluster is not None:
                self._cluster.close(timeout=5)
        except (OSError, TimeoutError):  # a scheduler already gone: the results are stored
            pass


def _on_worker(expected: dict[str, str] | None, fn: Callable, task: tuple):
    """The task on a dask worker, once its installation is known to match the coordinator's
    (another gainbench, NumPy or CasADi could give other numbers for the same campaign)."""
    if expected is not None and _versions() != expected:
        mine = _versions()
        diff = ", ".join(f"{k} {mine.get(k)} (coordinator {v})" for k, v in expected.items() if mine.get(k) != v)
        return EnvironmentFault(f"the dask worker on {socket.gethostname()} runs {diff}: install the same "
                                "versions on every machine")
    return _attempt(fn, task)


def _versions() -> dict[str, str]:
    """What decides the numbers a worker computes: gainbench, NumPy, CasADi, Python (major.minor)."""
    global _VERSIONS
    if _VERSIONS is None:
        def of(package: str) -> str:
            try:
                return version(package)
            except PackageNotFoundError:
                return "not installed"

        _VERSIONS = {"gainbench": of("gainbench"), "numpy": of("numpy"), "casadi": of("casadi"),
                     "python": ".".join(platform.python_version_tuple()[:2])}
    return dict(_VERSIONS)


def _check_address(address: str) -> None:
    """A ConfigError unless ``address`` reads as a dask address (tcp://HOST:PORT, tls://...)."""
    from distributed.comm import parse_address
    from distributed.comm.registry import get_backend

    try:
        scheme, location = parse_address(address)
        get_backend(scheme)
        if scheme in ("tcp", "tls"):
            from distributed.comm.addressing import parse_host_port

            parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise ConfigError("--scheduler", "a dask scheduler address such as tcp://HOST:8786",
                          f"{address} ({exc})") from None


def _connect(address: str, timeout: float):
    """A Client of the scheduler at ``address``, or an EnvironmentFault within ``timeout`` s.

    Client's own timeout covers the TCP connection only: a service that accepts it and stays
    silent (a dashboard port, a firewall's tarpit) would hang it, so the scheduler is first
    asked who it is under one deadline."""
    from dask.distributed import Client

    _check_address(address)
    start = time.monotonic()
    identity = _identity(address, timeout)
    if identity.get("type") != "Scheduler":
        raise ConfigError("--scheduler", "the address of a dask scheduler",
                          f"{address} (a dask {identity.get('type', 'server')} answers there)")
    left = max(1.0, timeout - (time.monotonic() - start))
    try:
        return Client(address, timeout=left)
    except Exception as exc:  # noqa: BLE001 - it went away between the two calls
        raise _unreachable(address, timeout, exc) from None


def _identity(address: str, timeout: float) -> dict:
    """The scheduler's answer to ``identity``, asked in a private event loop (in a thread, so a
    caller's running loop, e.g. Jupyter's, is not in the way), under one deadline."""
    from distributed.comm import connect
    from distributed.security import Security

    tls = Security().get_connection_args("client")  # tls:// credentials from the dask config, as Client reads them

    async def connected():
        # Short attempts until 0.8 of the time is used, keeping the most telling failure: under
        # load the last attempt may time out where the earlier ones were refused.
        loop = asyncio.get_running_loop()
        deadline, telling = loop.time() + 0.8 * timeout, None
        while True:
            try:
                return await connect(address, timeout=max(0.05, min(1.0, deadline - loop.time())), **tls)
            except OSError as exc:
                telling = exc if telling is None or not isinstance(_root(exc), TimeoutError) else telling
                if loop.time() >= deadline:
                    raise telling
                await asyncio.sleep(0.1)

    async def ask() -> dict:
        comm = await connected()
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded() -> dict:
        # connect() bounds the TCP connection only; this bounds its handshake and the answer too.
        return await asyncio.wait_for(ask(), timeout)

    with ThreadPoolExecutor(1, thread_name_prefix="gainbench-dask-probe") as pool:
        try:
            answer = pool.submit(asyncio.run, bounded()).result()
        except Exception as exc:  # noqa: BLE001 - refused, unresolvable, silent, not dask
            raise _unreachable(address, timeout, exc) from None
    return answer if isinstance(answer, dict) else {}


def _unreachable(address: str, timeout: float, exc: BaseException) -> EnvironmentFault:
    return EnvironmentFault(f"cannot reach the dask scheduler {address} within {timeout:g} s: {_reason(exc)}")


def _reason(exc: BaseException) -> str:
    """The innermost cause of a connection failure, in one short line."""
    exc = _root(exc)
    if isinstance(exc, TimeoutError):
        return "no answer (timed out)"
    text = re.sub(r"^in <[^>]*>: ", "", " ".join(str(exc).split()))
    return shorten(f"{type(exc).__name__}: {text}" if text else type(exc).__name__)


def _root(exc: BaseException) -> BaseException:
    """The innermost cause (a timeout's cancellation is not one)."""
    while exc.__cause__ is not None and not isinstance(exc.__cause__, asyncio.CancelledError):
        exc = exc.__cause__
    return exc


def _wait_for_workers(client, address: str, timeout: float) -> None:
    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError:
        raise EnvironmentFault(f"the dask scheduler {address} has no workers after {timeout:g} s: start some "
                               f"with `dask worker {address}`") from None


def _worker_count(client) -> int:
    """How many workers the scheduler has now; 0 when it cannot be asked."""
    try:
        return len(client.nthreads())
    except Exception:  # noqa: BLE001 - a lost scheduler has no workers to offer
        return 0


def _local_cpus() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def check_backend(kind: str, workers: int | None, scheduler: str | None) -> None:
    """Refuse backend arguments that ``make_backend`` could only misread.

    Parameters
    ----------
    kind : str
        "loky" or "dask".
    workers : int or None
        Worker processes: None for the default, else a positive whole number (0 would
        otherwise silently mean every core).
    scheduler : str or None
        A dask.distributed scheduler address: only with ``kind`` "dask" (loky would ignore it).

    Returns
    -------
    None
        Raises ``ConfigError`` (keys ``--workers``, ``--scheduler``, ``--backend``) otherwise.
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError("--workers", "a positive number of worker processes", workers)
    if scheduler and kind != "dask":
        raise ConfigError("--scheduler", "--backend dask (a scheduler address is a dask.distributed one)", scheduler)
    if kind not in ("loky", "dask"):
        raise ConfigError("--backend", "loky or dask", kind)


def make_backend(kind: str, workers: int | None, scheduler: str | None) -> InProcess | Loky | Dask:
    """The backend that runs a campaign's evaluations, once its arguments pass ``check_backend``.

    Parameters
    ----------
    kind : str
        "loky" (local worker processes) or "dask" (a dask.distributed cluster).
    workers : int or None
        Worker processes, at least 1; default: the local cores, or with a dask ``scheduler``
        the cluster's threads. One local loky worker means in this process.
    scheduler : str or None
        The address of a dask scheduler to connect to (dask only); None starts a local cluster.

    Returns
    -------
    InProcess, Loky or Dask
        An object with ``name``, ``workers``, ``map(fn, tasks)`` and ``close()``.
    """
    check_backend(kind, workers, scheduler)
    if kind == "dask":
        return Dask(workers, scheduler) if scheduler else Dask(workers or _local_cpus())
    workers = workers or _local_cpus()
    if workers <= 1:
        return InProcess()
    return Loky(workers)

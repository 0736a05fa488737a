"""The backends' contract (per task: the result or the exception), dying workers, workers that
outlive their coordinator, and dask schedulers that cannot be reached."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from gainbench.cli import main
from gainbench.optimize.parallel import IDLE_TIMEOUT, Dask, InProcess, Loky, check_backend, make_backend, _on_worker, _versions
from gainbench.sim.errors import ConfigError, EnvironmentFault

from support.campaign_files import ROOT, small_campaign_text

PYTHON = sys.executable


@pytest.fixture
def by_value():
    """Ship this module's task functions to loky workers by value (they cannot import tests)."""
    import cloudpickle

    module = sys.modules[__name__]
    cloudpickle.register_pickle_by_value(module)
    yield
    cloudpickle.unregister_pickle_by_value(module)


def _task(folder: str, name: str):
    """``name`` back with this worker's pid; "fail" raises; "die" kills its worker once the
    four other tasks of the call have finished (so which tasks finish is known)."""
    if name == "fail":
        raise ValueError("a task's own error")
    if name == "die":
        deadline = time.monotonic() + 60
        while len(list(Path(folder).glob("done-*"))) < 4 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.5)  # the last result reaches the coordinator before the pool breaks
        os._exit(3)
    Path(folder, f"done-{name}").write_text(str(os.getpid()))
    return name, os.getpid()


def test_in_process_returns_a_tasks_exception_instead_of_raising(tmp_path):
    out = InProcess().map(_task, [(str(tmp_path), "a"), (str(tmp_path), "fail")])
    assert out[0] == ("a", os.getpid())
    assert isinstance(out[1], ValueError) and "own error" in str(out[1])


def test_make_backend_kinds():
    assert isinstance(make_backend("loky", 1, None), InProcess)
    backend = make_backend("loky", 3, None)
    assert isinstance(backend, Loky) and backend.workers == 3
    backend.close()
    with pytest.raises(ConfigError, match="--backend: expected loky or dask"):
        make_backend("ray", 2, None)


def test_a_dying_loky_worker_fails_only_its_unfinished_tasks_and_the_pool_restarts(tmp_path, by_value):
    folder = str(tmp_path)
    backend = Loky(2)
    try:
        out = backend.map(_task, [(folder, "die"), (folder, "a"), (folder, "b"), (folder, "fail"),
                                  (folder, "c"), (folder, "d")])
        from joblib.externals.loky import BrokenProcessPool

        assert isinstance(out[0], BrokenProcessPool)  # the task that killed its worker
        assert [r[0] for r in out[1:3] + out[4:]] == ["a", "b", "c", "d"]  # finished before: kept
        assert isinstance(out[3], ValueError)  # a task's own error is returned, not raised
        first = {r[1] for r in out[1:3] + out[4:]}
        again = backend.map(_task, [(folder, "e"), (folder, "f")])
        assert [r[0] for r in again] == ["e", "f"]
        assert not {r[1] for r in again} & first  # a fresh pool, the broken one's workers gone
        assert not any(psutil.pid_exists(pid) and _alive(pid) for pid in first)
    finally:
        backend.close()


def test_a_loky_worker_killed_between_calls_does_not_fail_the_next_call(tmp_path, by_value):
    backend = Loky(2)
    try:
        pids = {r[1] for r in backend.map(_task, [(str(tmp_path), name) for name in "abcd"])}
        os.kill(min(pids), signal.SIGKILL)  # e.g. the kernel's OOM killer, while the pool is idle
        assert _gone({min(pids)}, 5.0)
        time.sleep(0.5)  # loky notices and marks the pool broken
        out = backend.map(_task, [(str(tmp_path), name) for name in "efgh"])
        assert [r[0] for r in out] == list("efgh")  # a fresh pool took them all
    finally:
        backend.close()


def _sigint_disposition() -> bool:
    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def test_loky_workers_leave_ctrl_c_to_the_coordinator(by_value):
    backend = Loky(2)
    try:
        assert backend.map(_sigint_disposition, [(), (), ()]) == [True, True, True]
    finally:
        backend.close()


def test_close_ends_the_loky_workers_at_once(tmp_path, by_value):
    """close() ends them itself: they are gone long before an idle worker would exit by itself."""
    backend = Loky(2)
    pids = {r[1] for r in backend.map(_task, [(str(tmp_path), name) for name in "abcd"])}
    backend.close()
    assert _gone(pids, GUARD)


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


GUARD = IDLE_TIMEOUT / 2
"""s: how long a test waits for workers to end; a hang guard, not a speed. An idle loky worker
exits by itself only after IDLE_TIMEOUT, so one gone within GUARD was ended by what the test
checks (close(), its watchdog); the wait returns as soon as they are gone."""


def _gone(pids, within: float) -> bool:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        if not any(_alive(pid) for pid in pids):
            return True
        time.sleep(0.1)
    return False


COORDINATOR = """
import os, sys, time
from gainbench.optimize.parallel import make_backend
if __name__ == "__main__":
    backend = make_backend(sys.argv[1], 2, None)
    backend.map(time.sleep, [(0.2,)] * 4)
    print("ready", flush=True)
    time.sleep(600)
"""


def _orphans_after_sigkill(kind: str, tmp_path: Path) -> tuple[set[int], bool]:
    """Start a coordinator with a ``kind`` pool of 2, SIGKILL it: its descendants and whether
    they all ended by themselves (within GUARD; those left are then killed)."""
    script = tmp_path / "coordinator.py"
    script.write_text(COORDINATOR)
    coordinator = subprocess.Popen([PYTHON, str(script), kind], stdout=subprocess.PIPE, text=True,
                                   env={**os.environ, "PYTHONPATH": str(ROOT / "tests")})
    try:
        assert coordinator.stdout.readline().strip() == "ready"
        children = {p.pid for p in psutil.Process(coordinator.pid).children(recursive=True)}
        coordinator.send_signal(signal.SIGKILL)
        coordinator.wait()
        return children, _gone(children, GUARD)
    finally:
        coordinator.kill()
        for pid in children if "children" in locals() else ():
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_loky_workers_exit_soon_after_their_coordinator_is_sigkilled(tmp_path):
    children, gone = _orphans_after_sigkill("loky", tmp_path)
    assert len(children) >= 2  # the two workers (and loky's resource trackers)
    assert gone  # their watchdogs ended them: nothing waits for them any more


@pytest.mark.slow
def test_local_cluster_workers_exit_soon_after_their_coordinator_is_sigkilled(tmp_path):
    children, gone = _orphans_after_sigkill("dask", tmp_path)
    assert len(children) >= 2
    assert gone


def test_an_unreachable_scheduler_is_an_environment_fault_within_the_timeout():
    import dask.distributed  # noqa: F401 - imported before the clock starts: the bound is on the wait, not the imports
    start = time.monotonic()
    with pytest.raises(EnvironmentFault) as caught:
        Dask(None, "tcp://127.0.0.1:1", connect_timeout=1.0)
    assert time.monotonic() - start < 1.0 + 10.0  # a hang took 57 s; the slack absorbs a loaded machine
    text = str(caught.value)
    assert text.startswith("cannot reach the dask scheduler tcp://127.0.0.1:1 within 1 s: ")
    # older dask (the lowest supported) reports a refused port as a timeout of its probe
    assert ("Connection refused" in text or "no answer" in text) and "\n" not in text


def test_a_silent_server_at_the_address_does_not_hang():
    """A port that accepts and never answers (a tarpit, a wrong service): dask's own connect
    timeout does not cover the handshake; the probe's deadline does."""
    import dask.distributed  # noqa: F401
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = "tcp://127.0.0.1:%d" % server.getsockname()[1]
        start = time.monotonic()
        with pytest.raises(EnvironmentFault, match="within 1 s: no answer"):
            Dask(None, address, connect_timeout=1.0)
        assert time.monotonic() - start < 1.0 + 10.0


@pytest.mark.parametrize("address", ["http://127.0.0.1:8786", "tcp://127.0.0.1:port", "tcp://"])
def test_a_malformed_scheduler_address_is_a_config_error(address):
    with pytest.raises(ConfigError, match="--scheduler: expected a dask scheduler address"):
        Dask(None, address, connect_timeout=1.0)


@pytest.mark.parametrize("kind", ["loky", "dask"])
@pytest.mark.parametrize("workers", [0, -1, -8, 1.5, True])
def test_make_backend_refuses_a_worker_count_that_is_not_positive(kind, workers):
    """0 would silently mean every core: refused, as ``gainbench run --workers 0`` says."""
    with pytest.raises(ConfigError) as caught:
        make_backend(kind, workers, None)
    assert str(caught.value).startswith(f"--workers: expected a positive number of worker processes, got {workers!r}")


def test_make_backend_refuses_a_scheduler_without_dask():
    """loky would ignore the address: refused before anything starts, naming the option."""
    with pytest.raises(ConfigError) as caught:
        make_backend("loky", 2, "tcp://127.0.0.1:8786")
    assert str(caught.value).startswith("--scheduler: expected --backend dask (a scheduler address is a "
                                        "dask.distributed one), got 'tcp://127.0.0.1:8786'")
    with pytest.raises(ConfigError, match="--backend: expected loky or dask"):
        make_backend("threads", 2, None)
    check_backend("loky", None, None)  # the defaults are fine
    check_backend("dask", 3, "tcp://127.0.0.1:8786")
    assert isinstance(make_backend("loky", 1, None), InProcess)


def test_the_cli_gives_the_backend_errors_of_the_library(tmp_path, capsys):
    path = tmp_path / "small.toml"
    path.write_text(small_campaign_text())
    for extra, words in ((["--workers", "0"], "--workers: expected a positive number of worker processes, got 0"),
                         (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler: expected --backend dask")):
        assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-report", *extra]) == 2
        assert capsys.readouterr().err.startswith(f"gainbench: error: {words}")
    assert not (tmp_path / "out").exists()


def test_a_worker_with_other_versions_refuses_the_task():
    expected = {**_versions(), "gainbench": "0.0.1"}
    out = _on_worker(expected, max, (1, 2))
    assert isinstance(out, EnvironmentFault)
    assert f"gainbench {_versions()['gainbench']} (coordinator 0.0.1)" in str(out)
    assert _on_worker(_versions(), max, (1, 2)) == 2 and _on_worker(None, max, (1, 2)) == 2


@pytest.mark.slow
def test_the_cli_names_an_unreachable_scheduler_and_exits_1(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(small_campaign_text())
    start = time.monotonic()
    done = subprocess.run([PYTHON, "-m", "gainbench", "run", str(path), "--backend", "dask", "--scheduler",
                           "tcp://127.0.0.1:1", "--out", str(tmp_path / "out"), "--quiet", "--no-report"],
                          capture_output=True, text=True, timeout=120)
    elapsed = time.monotonic() - start
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip() == ("gainbench: error: cannot reach the dask scheduler tcp://127.0.0.1:1 within "
                                   "10 s: ConnectionRefusedError: [Errno 111] Connection refused")
    assert elapsed < 10 + 15  # the stated timeout, and the imports of a loaded machine

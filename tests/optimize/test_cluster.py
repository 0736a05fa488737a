"""The dask path as it runs on a cluster: a `dask scheduler` and `dask worker` processes, the
campaign sent to them by `gainbench run --scheduler`, one worker SIGKILLed mid-campaign."""
from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gainbench.optimize.parallel import Dask
from gainbench.optimize.results import load_results
from gainbench.sim.errors import ConfigError, EnvironmentFault

from support.campaign_files import small_campaign_text

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent
KILLED = "w1"


def _start(args: list[str], log: Path) -> subprocess.Popen:
    """A process in its own group (so it and its children can be killed together)."""
    with open(log, "w") as out:
        return subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "DASK_DISTRIBUTED__ADMIN__LOW_LEVEL_LOG_LENGTH": "100000"})


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=30)


@pytest.fixture
def scheduler(tmp_path):
    """`dask scheduler` on a free port of 127.0.0.1; its address."""
    info = tmp_path / "scheduler.json"
    process = _start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                      "--scheduler-file", str(info)], tmp_path / "scheduler.log")
    try:
        deadline = time.monotonic() + 60
        while not (info.is_file() and info.stat().st_size) and time.monotonic() < deadline:
            assert process.poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        yield json.loads(info.read_text())["address"]
    finally:
        _stop(process)


def _worker(address: str, name: str, folder: Path) -> subprocess.Popen:
    return _start([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1", "--name", name,
                   "--no-dashboard", "--death-timeout", "60", "--local-directory", str(folder / name)],
                  folder / f"{name}.log")


def _evaluations(folder: Path) -> list[tuple]:
    """Every stored evaluation, keyed by run (family, seed, variant), generation and member."""
    with sqlite3.connect(f"file:{folder / 'campaign.sqlite'}?mode=ro", uri=True) as con:
        return sorted(con.execute("SELECT r.family, r.seed, r.variant, e.generation, e.member, e.params, e.fitness, "
                                  "e.status FROM evaluations e JOIN runs r USING (run_id)").fetchall())


def _stored(folder: Path) -> int:
    try:
        with sqlite3.connect(f"file:{folder / 'campaign.sqlite'}?mode=ro", uri=True, timeout=1) as con:
            return con.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
    except sqlite3.OperationalError:  # not created yet
        return 0


def _run(path: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "gainbench", "run", str(path), "--out", str(out), "--no-report",
                             "--quiet", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_a_scheduler_without_workers_is_an_environment_fault(scheduler):
    with pytest.raises(EnvironmentFault, match=rf"the dask scheduler {scheduler} has no workers after 1 s: "
                                               rf"start some with `dask worker {scheduler}`"):
        Dask(None, scheduler, no_workers_timeout=1.0)


def test_losing_every_worker_then_the_scheduler_fails_the_waiting_tasks_in_one_line_each(scheduler, tmp_path):
    import threading

    worker = _worker(scheduler, "only", tmp_path)
    try:
        backend = Dask(None, scheduler)  # waits for the worker to start
        assert backend.map(max, [(1, 2)]) == [2] and backend.workers == 1
        backend.no_workers_timeout = 2.0
        threading.Timer(0.5, _stop, (worker,)).start()
        out = backend.map(time.sleep, [(30,), (30,)])  # the tasks fail, not run to their end (None)
        assert [str(e) for e in out] == [f"the dask scheduler {scheduler} has had no workers for 2 s: start some "
                                         f"with `dask worker {scheduler}`"] * 2
        worker = _worker(scheduler, "again", tmp_path)
        backend.client.wait_for_workers(1, timeout=60)
        assert backend.map(max, [(3, 4)]) == [4]  # the cluster is usable again
        killer = threading.Timer(0.5, lambda: os.killpg(int(_scheduler_pid(backend)), signal.SIGKILL))
        killer.start()
        out = backend.map(time.sleep, [(30,)])
        assert [str(e) for e in out] == [f"lost the dask scheduler {scheduler} (its tasks were cancelled): restart "
                                         "it and the workers, then continue with --resume"]
        backend.close()
    finally:
        _stop(worker)


def _scheduler_pid(backend: Dask) -> int:
    pid = backend.client.run_on_scheduler(os.getpid)
    assert os.getpgid(pid) == pid  # the scheduler process this test started (its own group)
    return pid


def _kill_mid_task(client, worker: subprocess.Popen, name: str, campaign: subprocess.Popen, deadline: float) -> str:
    """SIGKILL worker ``name`` (its nanny too) while it holds a task: stop it with SIGSTOP once
    the scheduler shows it busy, let in-flight messages land, and kill it only if it still holds
    one (else let it go on and try again). Its address."""
    address = next(a for a, w in client.scheduler_info()["workers"].items() if w["name"] == name)
    pid = client.run(os.getpid, workers=[address])[address]
    assert os.getpgid(pid) == worker.pid  # the worker process is one of ours
    while time.monotonic() < deadline:
        assert campaign.poll() is None, "the campaign finished before a worker could be killed"
        if not client.processing().get(address):
            time.sleep(0.01)
            continue
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.5)
        if client.processing().get(address):
            os.killpg(worker.pid, signal.SIGKILL)
            worker.wait(timeout=30)
            return address
        os.kill(pid, signal.SIGCONT)
    raise AssertionError("worker never seen busy")


def _finishes(client, keys) -> list[str]:
    """The states the scheduler moved ``keys`` to, in order."""
    return [t[2] for t in client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.story(*keys)))]


def test_a_campaign_on_a_cluster_survives_a_dying_worker(scheduler, tmp_path):
    from dask.distributed import Client

    path = tmp_path / "small.toml"
    path.write_text(small_campaign_text(budget=240))
    workers = {name: _worker(scheduler, name, tmp_path) for name in (KILLED, "w2")}  # start while ...
    client = Client(scheduler, timeout=30, set_as_default=False)
    try:
        reference = _run(path, tmp_path / "in-process", "--workers", "1")  # ... this fills the compile cache
        assert reference.wait(timeout=120) == 0, reference.stderr.read()
        client.wait_for_workers(2, timeout=60)
        a_worker = next(iter(client.scheduler_info()["workers"]))
        with pytest.raises(ConfigError, match="the address of a dask scheduler"):
            Dask(None, a_worker)  # a worker's address is refused with a clear message

        out = tmp_path / "cluster"
        campaign = _run(path, out, "--backend", "dask", "--scheduler", scheduler)
        deadline = time.monotonic() + 90
        while _stored(out) == 0 and time.monotonic() < deadline:  # at least one generation stored
            assert campaign.poll() is None, campaign.stderr.read()
            time.sleep(0.05)
        killed = _kill_mid_task(client, workers[KILLED], KILLED, campaign, deadline)
        assert campaign.wait(timeout=120) == 0, campaign.stderr.read()

        removed = [msg for _, msg in client.get_events("all")
                   if msg.get("action") == "remove-worker" and msg.get("worker") == killed]
        assert len(removed) == 1 and not removed[0]["expected"]
        lost = removed[0]["processing-tasks"]
        assert lost  # the worker died holding tasks ...
        states = _finishes(client, lost)
        after = states[states.index("released"):]  # ... dask released them when the worker went ...
        assert "memory" in after and "erred" not in states  # ... and ran them again on w2, without error
        assert [w["name"] for w in client.scheduler_info()["workers"].values()] == ["w2"]
    finally:
        client.close()
        for process in workers.values():
            _stop(process)

    expected, got = _evaluations(tmp_path / "in-process"), _evaluations(out)
    assert len(got) == 4 * 240 and got == expected  # params and fitness of every run/generation/member
    assert all(row[-1] != "error" for row in got)
    bests = {family: best.record.theta for family, best in load_results(out).best.items()}
    assert bests and bests == {family: best.record.theta
                               for family, best in load_results(tmp_path / "in-process").best.items()}

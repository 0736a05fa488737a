"""Bounded memory and time: long runs in chunks, the same numbers as one compiled loop, and
absurd step counts refused before anything is built."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gainbench.design.files import load_design
from gainbench.sim import sampled
from gainbench.sim.closed_loop import repeat
from gainbench.sim.errors import ConfigError
from gainbench.sim.sampled import NoiseStream
from gainbench.sim.scenario import MAX_STEPS, Noise, Sampling, Scenario
from gainbench.sim.simulator import Simulator

ROOT = Path(__file__).resolve().parents[2]
WHOLE = 10**6  # chunk_steps that make every test horizon one compiled loop, the reference

CHILD = textwrap.dedent("""
    import json, time
    from dataclasses import replace
    import numpy as np
    from gainbench.design.files import load_design
    from gainbench.sim.simulator import Simulator
    d = load_design({design!r})
    start = time.perf_counter()
    sim = Simulator(d.closed_loop(replace(d.scenario, horizon=1000.0, tail_start=None)))
    run = sim.run(d.theta)
    batch = sim.run_batch(np.tile(d.theta, (2, 1)), payloads=[d.scenario.payload, 0.0])
    series = sim.series(d.theta, every=1000)
    with open("/proc/self/status") as status:
        hwm = next(int(line.split()[1]) for line in status if line.startswith("VmHWM")) / 1024
    print(json.dumps({{"hwm_mb": hwm, "seconds": time.perf_counter() - start, "steps": sim.loop.scenario.steps,
                      "chunks": sim.chunks, "ise": run.ise, "diverged": run.diverged, "batch_same": batch[0] == run,
                      "batch_ise": batch[1].ise, "samples": len(series.t), "t_end": float(series.t[-1])}}))
""")


def test_a_1000_s_run_stays_under_300_mb():
    """10^6 steps of the paper's linear design: one run, a batch of two and a decimated series
    in a fresh process, whose peak resident memory stays under 300 MB (it was 1.1 GB)."""
    code = CHILD.format(design=str(ROOT / "examples" / "paper_linear.toml"))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=os.environ)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["steps"] == 10**6 and out["chunks"] == 100
    assert out["hwm_mb"] < 300, out
    assert math.isfinite(out["ise"]) and not out["diverged"] and out["batch_same"]
    assert math.isfinite(out["batch_ise"]) and out["batch_ise"] != out["ise"]
    assert out["samples"] == 1001 and out["t_end"] == pytest.approx(1000.0)


# ----- the chunked loop gives the numbers of the one-call loop ------------------------------

@pytest.fixture(scope="module")
def continuous(paper_nonlinear):
    """117 steps in chunks of 20 (4 blocks of 5): 5 chunks, then 3 blocks and 2 single steps."""
    scenario = replace(paper_nonlinear.scenario, horizon=0.117, tail_start=0.05)
    loop = replace(paper_nonlinear.closed_loop(scenario), chunk_steps=20)
    return Simulator(loop), Simulator(replace(loop, chunk_steps=WHOLE))


def _thetas(design, count: int = 3) -> np.ndarray:
    thetas = np.tile(design.theta, (count, 1))
    thetas[:, 0] *= np.linspace(0.9, 1.1, count)
    return thetas


def test_chunks_and_one_loop_agree_bit_for_bit(paper_nonlinear, continuous):
    chunked, whole = continuous
    assert chunked.chunks == 5 and whole.chunks == 0 and chunked.loop.scenario.steps == 117
    assert chunked.run(paper_nonlinear.theta) == whole.run(paper_nonlinear.theta)
    thetas, payloads = _thetas(paper_nonlinear), [0.0, 0.5, 1.0]
    batch = chunked.run_batch(thetas, payloads)
    assert batch == whole.run_batch(thetas, payloads)
    assert batch == [chunked.run(t, payload=m) for t, m in zip(thetas, payloads)]
    assert len({r.ise for r in batch}) == 3


def test_a_tail_of_whole_chunks_and_a_run_of_one_chunk(paper_nonlinear):
    """A horizon that is a whole number of chunks (an empty tail), and one of exactly one chunk."""
    for horizon, chunks in ((0.06, 3), (0.02, 0)):
        scenario = replace(paper_nonlinear.scenario, horizon=horizon, tail_start=0.01)
        loop = replace(paper_nonlinear.closed_loop(scenario), chunk_steps=20)
        sim = Simulator(loop)
        assert sim.chunks == chunks
        assert sim.run(paper_nonlinear.theta) == Simulator(replace(loop, chunk_steps=WHOLE)).run(paper_nonlinear.theta)


def test_tables_beyond_the_budget_are_computed_on_demand(paper_nonlinear, continuous):
    chunked, _ = continuous
    lean = Simulator(chunked.loop, table_budget=0)
    thetas = _thetas(paper_nonlinear, 2)
    assert lean.run_batch(thetas) == chunked.run_batch(thetas)
    tail_bytes = sum(a.nbytes for a in chunked.loop.chunk_inputs(chunked.chunks))
    assert lean._inputs.kept_bytes == tail_bytes  # the tail only
    assert chunked._inputs.kept_bytes > 5 * tail_bytes  # the default budget keeps every chunk here


def test_the_series_in_chunks_and_decimated(paper_nonlinear, continuous):
    chunked, whole = continuous
    full = chunked.series(paper_nonlinear.theta)
    reference = whole.series(paper_nonlinear.theta)
    fields = ("t", "q", "v", "q_d", "v_d", "u", "u_applied")
    assert all(np.array_equal(getattr(full, f), getattr(reference, f)) for f in fields)
    assert full.result == reference.result and len(full.t) == 118
    sparse = chunked.series(paper_nonlinear.theta, every=7)
    for f in fields:
        kept = getattr(full, f)[:-1][::7]
        assert np.array_equal(getattr(sparse, f), np.concatenate([kept, getattr(full, f)[-1:]]))
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match="series.every"):
            chunked.series(paper_nonlinear.theta, every=bad)


def test_diverged_runs_stop_at_the_next_chunk(paper_linear):
    """The linear design with positive feedback passes the divergence limit at 0.248 s: its run
    stops at the chunk boundary of 0.25 s, next to a healthy run that goes on."""
    scenario = replace(paper_linear.scenario, horizon=0.5, tail_start=None)
    loop = replace(paper_linear.closed_loop(scenario), chunk_steps=50)
    sim = Simulator(loop)
    bad = [-400.0, -400.0, 5.0, 5.0]
    diverged, healthy = sim.run_batch([bad, paper_linear.theta])
    assert diverged.diverged and math.isinf(diverged.ise) and not diverged.torque_limits_ok
    assert healthy == sim.run(paper_linear.theta) == Simulator(replace(loop, chunk_steps=WHOLE)).run(paper_linear.theta)
    steps = sim._raw(sim._p(bad, None, None), None)[sim._out.index("steps")]
    assert steps == 250 < loop.scenario.steps


# ----- the sampled loop --------------------------------------------------------------------

@pytest.fixture(scope="module")
def noisy_loop(paper_nonlinear):
    """65 periods of 4 plant steps, with noise and a finite-difference velocity, in chunks of 10."""
    scenario = replace(paper_nonlinear.scenario, horizon=0.26, tail_start=0.1,
                       sampling=Sampling(250, delay=True, velocity="finite_difference"),
                       noise=Noise((2e-4, 1e-4), (1e-3, 0.0), seed=5))
    return replace(paper_nonlinear.closed_loop(scenario), chunk_steps=40)


def test_the_sampled_loop_in_chunks_agrees_bit_for_bit(paper_nonlinear, noisy_loop):
    chunked, whole = Simulator(noisy_loop), Simulator(replace(noisy_loop, chunk_steps=WHOLE))
    assert chunked.chunks == 6 and whole.chunks == 0 and noisy_loop.scenario.periods == 65
    assert chunked.run(paper_nonlinear.theta) == whole.run(paper_nonlinear.theta)
    thetas, seeds = _thetas(paper_nonlinear), [5, 6, 7]
    batch = chunked.run_batch(thetas, noise_seeds=seeds)
    assert batch == whole.run_batch(thetas, noise_seeds=seeds)
    assert batch[1] == chunked.run(thetas[1], noise_seed=6) != chunked.run(thetas[1], noise_seed=7)
    full, reference = chunked.series(paper_nonlinear.theta), whole.series(paper_nonlinear.theta)
    assert np.array_equal(full.q, reference.q) and np.array_equal(full.u, reference.u) and len(full.t) == 66


def test_folded_substeps_round_as_inlined_ones(paper_nonlinear, noisy_loop, monkeypatch):
    """Beyond INLINE_SUBSTEPS the plant steps of a period are a fold, built so that every
    expression rounds as in the inlined period."""
    inlined = Simulator(replace(noisy_loop, chunk_steps=WHOLE)).run(paper_nonlinear.theta)
    monkeypatch.setattr(sampled, "INLINE_SUBSTEPS", 2)  # the scenario has 4
    assert Simulator(noisy_loop).run(paper_nonlinear.theta) == inlined


def test_the_noise_stream_is_the_noise_matrix(noisy_loop, monkeypatch):
    monkeypatch.setattr(sampled, "SKIP_PIECE", 7)  # seek the rows in several pieces
    scenario = replace(noisy_loop.scenario, horizon=4.0)
    stream = NoiseStream(scenario, 2, seed=11)
    columns = np.hstack([stream.take(width) for width in (1, 0, 300, 699)])
    assert np.array_equal(columns, scenario.noise_matrix(2, seed=11))


def test_repeat_is_fold():
    z, u = ca.SX.sym("z", 3), ca.SX.sym("u", 2)
    f = ca.Function("f", [z, u], [ca.sin(z) * 0.999 + u[0] - 0.3 * u[1], ca.vertcat(z[0] * u[1], z[2])])
    rng = np.random.default_rng(0)
    for count in (1, 9, 10, 11, 1234):
        z0, U = rng.standard_normal(3), rng.standard_normal((2, count))
        ours, casadi = repeat(f, count)(z0, U), f.fold(count)(z0, U)
        assert all(np.array_equal(np.array(a), np.array(b)) for a, b in zip(ours, casadi))


# ----- absurd step counts ------------------------------------------------------------------

ABSURD = {
    "horizon 1e308": ({"horizon": 1e308}, "scenario.horizon", "a number <= 1e+12"),
    "dt 1e-300": ({"dt": 1e-300}, "scenario.horizon", "at most 1e+08 plant steps"),
    "horizon 2**63": ({"horizon": 2**63}, "scenario.horizon", "a number <= 1e+12"),
    "horizon 1e9": ({"horizon": 1e9}, "scenario.horizon", "a horizon of at most 100000 s"),
    "horizon just past the limit": ({"horizon": 100000.001}, "scenario.horizon", "at most 1e+08 plant steps"),
    "rate 1e-6": ({"sampling": Sampling(1e-6)}, "scenario.sampling.rate", "at most 100000 plant steps"),
    "subnormal rate": ({"sampling": Sampling(5e-324)}, "scenario.sampling.rate", "at least 0.01 Hz"),
    "period shorter than dt": ({"sampling": Sampling(1e6)}, "scenario.sampling.rate", "at most 1000 Hz"),
    "too many steps of fast sampling": ({"horizon": 2.0, "dt": 1e-8, "sampling": Sampling(1000.0)},
                                        "scenario.horizon", "at most 1e+08 plant steps"),
}


@pytest.mark.parametrize("case", ABSURD)
def test_absurd_step_counts_are_refused(case):
    changes, key, needle = ABSURD[case]
    with pytest.raises(ConfigError) as info:
        Scenario(**changes)
    assert info.value.key == key and needle in str(info.value)


def test_the_limits_themselves_are_accepted():
    assert Scenario(horizon=1e5).steps == MAX_STEPS
    assert Scenario(horizon=1.0, sampling=Sampling(0.01)).substeps == 10**5


def test_an_absurd_horizon_in_a_file_names_the_file_and_key(tmp_path):
    text = (ROOT / "examples" / "paper_linear.toml").read_text().replace("horizon = 10.0", "horizon = 1e9")
    path = tmp_path / "absurd.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_design(path)
    assert str(info.value).startswith(f"{path}: scenario.horizon: expected at most 1e+08 plant steps")

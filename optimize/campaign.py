"""Running a campaign: every (family, seed) pair through its optimiser, stored, resumable.

The loop of one run is ask -> evaluate (certify first, simulate the admissible, in parallel)
-> store the generation -> tell. Resuming replays the optimiser from its seed and feeds it the
stored generations (checking it asks for exactly the same points), so nothing stored is
evaluated again and the result is the one an uninterrupted run gives.
"""
from __future__ import annotations

import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from design.certificate import certify
from sim.errors import GainbenchError

from .evaluate import Evaluation, Evaluator, evaluate_chunk
from .optimizers import make_optimizer
from .parallel import InProcess, make_backend
from .spec import Campaign, FamilySearch
from .store import StoredEvaluation, Store, StoreError


class ReplayMismatch(GainbenchError, RuntimeError):
    """The optimiser did not ask for the stored points: the store does not belong to this run."""


@dataclass(frozen=True)
class RunSummary:
    family: str
    seed: int
    status: str
    evaluations: int
    generations: int
    best: StoredEvaluation | None
    message: str
    wall_s: float


@dataclass(frozen=True)
class BestDesign:
    family: str
    seed: int
    record: Evaluation
    design_file: Path
    certificate: dict


@dataclass(frozen=True)
class CampaignResult:
    name: str
    folder: Path
    runs: tuple[RunSummary, ...]
    best: dict
    baselines: dict
    status_counts: dict
    config_hash: str


def versions() -> dict:
    import casadi
    import cma
    import cvxpy
    import scipy

    import gainbench
    return {"gainbench": gainbench.__version__, "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "casadi": casadi.__version__, "cma": cma.__version__,
            "cvxpy": cvxpy.__version__, "platform": platform.platform()}


def run_seed(seed: int, family_index: int) -> int:
    """The optimiser seed of one run: a child of the campaign seed, distinct per family."""
    return int(np.random.SeedSequence([seed, family_index]).generate_state(1)[0] % (2**31 - 1))


def _error_records(thetas: np.ndarray, message: str) -> list[Evaluation]:
    return [Evaluation(tuple(float(v) for v in t), math.inf, 1.0, False, "error", {"error": message}, {}, 0.0)
            for t in thetas]


class _Population:
    """Evaluates a population on a backend, in chunks, retrying a failed chunk once."""

    def __init__(self, campaign: Campaign, backend, evaluate_fn: Callable):
        self.campaign, self.backend, self.evaluate_fn = campaign, backend, evaluate_fn
        self.threads = None if isinstance(backend, InProcess) else 1
        self.retries = 0

    def __call__(self, family: str, thetas: np.ndarray) -> list[Evaluation]:
        chunks = [c for c in np.array_split(np.arange(len(thetas)), self.backend.workers) if len(c)]
        tasks = [(self.campaign.text, str(self.campaign.file), family, thetas[c], self.threads) for c in chunks]
        results = self.backend.map(self.evaluate_fn, tasks)
        records: list[Evaluation] = []
        for task, chunk, result in zip(tasks, chunks, results):
            if isinstance(result, Exception):
                self.retries += 1
                result = self.backend.map(self.evaluate_fn, [task])[0]
            if isinstance(result, Exception):
                result = _error_records(thetas[chunk], f"{type(result).__name__}: {result}")
            records.extend(result)
        return records


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="eval", leave=False, disable=not enabled, file=sys.stderr)


def _run_one(store: Store, campaign: Campaign, search: FamilySearch, index: int, seed: int,
             population: _Population, progress: bool) -> None:
    run_id = store.run_id(search.name, seed)
    row = store.run(run_id)
    if row["status"] in ("done", "no_certified_design", "converged"):
        return
    stored = store.generations(run_id)
    optimizer = make_optimizer(campaign.optimizer, search.dim, run_seed(seed, index))
    evaluations, generation, certified_seen = 0, 0, False
    started = time.perf_counter()
    status, message = "done", "budget used"
    patience = max(5 * campaign.optimizer.popsize, campaign.budget // 10)
    bar = _progress(campaign.budget, f"{search.name} seed {seed}", progress)
    try:
        while evaluations < campaign.budget:
            if optimizer.stop():
                status, message = "converged", "the optimiser stopped (converged after its restarts)"
                break
            U = optimizer.ask()
            if len(U) == 0:
                status, message = "converged", "the optimiser stopped"
                break
            if evaluations and evaluations + len(U) > campaign.budget:
                break  # whole generations only
            if generation in stored:
                done = stored[generation]
                if len(done) != len(U) or not np.allclose(np.array([d.unit for d in done]), U, rtol=0, atol=1e-12):
                    raise ReplayMismatch(f"run {search.name} seed {seed}: generation {generation} differs from the store")
                records = [d.record for d in done]
            else:
                records = population(search.name, search.decode(U))
                store.write_generation(run_id, generation, U, records)
            optimizer.tell(U, np.array([r.fitness for r in records]))
            evaluations += len(U)
            generation += 1
            bar.update(len(U))
            certified_seen = certified_seen or any(r.status not in ("uncertified", "error") for r in records)
            if not certified_seen and evaluations >= patience:
                best = min(records, key=lambda r: r.violation)
                failed = [k for k, v in best.constraints.items() if isinstance(v, float) and v <= 0]
                status = "no_certified_design"
                message = (f"no candidate could be certified in {evaluations} evaluations (smallest violation "
                           f"{best.violation:.3g}, failing {failed}): the bounds seem to exclude every certified design")
                break
    finally:
        bar.close()
        optimizer.close()
    store.finish_run(run_id, status, message, time.perf_counter() - started)


def run_campaign(campaign: Campaign, out: str | Path | None = None, workers: int | None = None,
                 backend: str = "loky", scheduler: str | None = None, resume: bool = False,
                 progress: bool = True, evaluate_fn: Callable = evaluate_chunk) -> CampaignResult:
    """Run (or resume) every (family, seed) pair, then certify and export the best designs."""
    folder = Path(out) if out is not None else campaign.output
    store = Store.open_for(folder, campaign.text, campaign.config_hash, versions(), campaign.seeds, resume)
    pool = None
    try:
        pool = make_backend(backend, workers, scheduler)
        store.set_meta("backend", f"{pool.name} x{pool.workers}")
        population = _Population(campaign, pool, evaluate_fn)
        pairs = [(i, search, seed) for i, search in enumerate(campaign.families) for seed in campaign.seeds]
        for index, search, seed in pairs:
            _run_one(store, campaign, search, index, seed, population, progress)
        _baselines(store, campaign)
        _export(store, campaign, folder)
    finally:
        if pool is not None:
            pool.close()
        store.close()
    return load_results(folder)


def _baselines(store: Store, campaign: Campaign) -> None:
    for search in campaign.families:
        if search.baseline is not None:
            record = Evaluator(campaign.study, search, campaign.objective).evaluate([search.baseline.theta])[0]
            store.set_baseline(search.name, search.baseline.name, record)


def _export(store: Store, campaign: Campaign, folder: Path) -> None:
    from .export import write_design

    study = campaign.study
    for search in campaign.families:
        best = store.best(family=search.name)
        if best is None:
            continue
        theta = np.array(best.record.theta)
        cert = certify(study.robot, study.trajectory, study.scenario, search.family, theta,
                       study.certificate.uncertainty, study.certificate.region, study.certificate.mode)
        store.set_certificate(search.name, best.eval_id, cert.to_dict())
        write_design(folder / f"best_{search.name}.toml", campaign, search, theta, best, cert.certified)


def load_results(folder: str | Path) -> CampaignResult:
    """Read a campaign's results from its output folder (no command line needed)."""
    from .store import open_existing

    folder = Path(folder)
    with open_existing(folder) as store:
        runs = []
        for row in store.runs():
            best = store.best(run_id=row["run_id"])
            runs.append(RunSummary(row["family"], row["seed"], row["status"], row["evaluations"], row["generations"],
                                   best, row["message"] or "", row["wall_s"] or 0.0))
        certificates = store.certificates()
        best = {}
        for family in dict.fromkeys(r.family for r in runs):
            b = store.best(family=family)
            if b is not None:
                seed = next(r.seed for r in runs if r.best is not None and r.best.eval_id == b.eval_id)
                best[family] = BestDesign(family, seed, b.record, folder / f"best_{family}.toml",
                                          certificates.get(family, {}))
        baselines = {k: v[1] for k, v in store.baselines().items()}
        return CampaignResult(store.meta("config_text").split("\n", 1)[0], folder, tuple(runs), best, baselines,
                              store.status_counts(), store.meta("config_hash"))


def summary_table(result: CampaignResult, torque_tolerance: float = 0.0) -> str:
    """A plain-text table of every run and the best design of each family."""
    lines = [f"{'family':<18} {'seed':>5} {'status':<20} {'evals':>6} {'best ISE':>10} {'objective':>10} "
             f"{'tail':>8} {'peak torque':>18} {'wall s':>7}"]
    for r in result.runs:
        rec = r.best.record if r.best else None
        peak = ", ".join(f"{p:.1f}" for p in rec.metrics.get("peak_torque", [])) if rec else "-"
        lines.append(f"{r.family:<18} {r.seed:>5} {r.status:<20} {r.evaluations:>6} "
                     f"{rec.metrics.get('ise', math.nan) if rec else math.nan:>10.5g} "
                     f"{rec.objective if rec else math.nan:>10.5g} {rec.metrics.get('tail', math.nan) if rec else math.nan:>8.4g} "
                     f"{peak:>18} {r.wall_s:>7.1f}")
    lines.append("")
    for family, b in result.best.items():
        cert = b.certificate
        base = result.baselines.get(family)
        versus = ""
        if base is not None and base.feasible:
            versus = f"; paper's gains {base.objective:.5g} ({(b.record.objective / base.objective - 1) * 100:+.1f} %)"
        lines.append(f"best {family}: objective {b.record.objective:.5g} (seed {b.seed}){versus}; certified "
                     f"{cert.get('certified')} ({cert.get('scope')}, region invariant {cert.get('region_invariant')}); "
                     f"{b.design_file}")
    for r in result.runs:
        if r.status == "no_certified_design":
            lines.append(f"{r.family} seed {r.seed}: {r.message}")
    counts = ", ".join(f"{k} {v}" for k, v in sorted(result.status_counts.items()))
    lines.append(f"evaluations by status: {counts}")
    return "\n".join(lines)

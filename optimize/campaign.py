"""Running a campaign: every (family, seed) pair through its optimiser, stored, resumable.

The loop of one run is ask -> evaluate (certify first, simulate the admissible, in parallel)
-> store the generation -> tell. Resuming replays the optimiser from its seed and feeds it the
stored generations (checking it asks for exactly the same points), so nothing stored is
evaluated again and the result is the one an uninterrupted run gives.
"""
from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Callable

import casadi
import cma
import cvxpy
import numpy as np
import scipy

from ..design.certificate import Certificate, Requirement, certify, meets
from ..sim.compile import use_cache_dir
from ..sim.errors import EnvironmentFault, GainbenchError
from ..sim.version import GAINBENCH_VERSION

from .evaluate import Evaluation, Evaluator, evaluate_chunk
from .export import write_design
from .certificates import mode_certificates
from .interrupt import Interrupts, deferred_interrupts
from .lock import FolderLock
from .optimizers import make_optimizer
from .parallel import InProcess, check_backend, make_backend
from .progress import Lines, Progress, Silent
from .results import CampaignResult, capped, family_sizes, load_results
from .spec import Campaign, FamilySearch
from .store import FINISHED, Store, open_existing

__all__ = ["ReplayMismatch", "versions", "run_seed", "is_finished", "run_campaign"]


class ReplayMismatch(GainbenchError, RuntimeError):
    """The optimiser did not ask for the stored points: the store does not belong to this run."""


def versions() -> dict:
    """The versions a campaign's numbers depend on, stored with it.

    Returns
    -------
    dict
        Package name (gainbench, python, numpy, scipy, casadi, cma, cvxpy, platform) to version.
    """
    return {"gainbench": GAINBENCH_VERSION, "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "casadi": casadi.__version__, "cma": cma.__version__,
            "cvxpy": cvxpy.__version__, "platform": platform.platform()}


def run_seed(seed: int, family_index: int) -> int:
    """The optimiser seed of one run: a child of the campaign seed, distinct per family.

    Parameters
    ----------
    seed : int
        One of the campaign's seeds.
    family_index : int
        The family's position in the campaign's list of searches.

    Returns
    -------
    int
        A seed in [0, 2^31 - 1), drawn from ``numpy.random.SeedSequence([seed, family_index])``.
    """
    return int(np.random.SeedSequence([seed, family_index]).generate_state(1)[0] % (2**31 - 1))


def _environment_fault(cause: BaseException) -> EnvironmentFault:
    """The fault that stops a campaign when a chunk failed twice, naming its cause. The
    exception a worker raised is the machine's (the simulator could not be built or loaded, the
    worker died, a disk or permission error): a design that fails is a result, never an exception."""
    if isinstance(cause, EnvironmentFault):
        text = str(cause)
    else:
        text = f"an evaluation failed twice ({type(cause).__name__}: {cause})"
    if "--resume" not in text:
        text += "; fix it and continue with --resume"
    return EnvironmentFault(text)


class _Population:
    """Evaluates populations on a backend, in chunks, retrying a failed chunk once.

    Several runs' populations go out in one call, so with W workers W runs advance together,
    each worker judging a whole population: the per-call cost is paid once per population
    rather than once per candidate.
    """

    def __init__(self, campaign: Campaign, backend, evaluate_fn: Callable, requirements: dict[str, Requirement]):
        self.campaign, self.backend, self.evaluate_fn = campaign, backend, evaluate_fn
        self.requirements = requirements
        self.threads = None if isinstance(backend, InProcess) else 1

    def __call__(self, work: list[tuple[str, np.ndarray, str]]) -> list[list[Evaluation] | BaseException]:
        """Each work item's evaluations, or the exception that stopped one of its chunks twice."""
        pieces = max(1, self.backend.workers // max(1, len(work)))
        tasks, owners = [], []
        for index, (family, thetas, scale) in enumerate(work):
            for chunk in np.array_split(np.arange(len(thetas)), pieces):
                if len(chunk):
                    task = (self.campaign.text, str(self.campaign.file), family, thetas[chunk], self.threads)
                    requirement = self.requirements.get(family, Requirement())
                    if requirement.active:
                        task += (scale, requirement)
                    elif scale != 1.0:
                        task += (scale,)
                    tasks.append(task)
                    owners.append((index, chunk))
        results = self.backend.map(self.evaluate_fn, tasks)
        out: list = [[] for _ in work]
        for task, (index, chunk), result in zip(tasks, owners, results):
            if isinstance(out[index], BaseException):
                continue
            if isinstance(result, Exception):
                result = self.backend.map(self.evaluate_fn, [task])[0]
            if isinstance(result, Exception):
                out[index] = result
            else:
                out[index].extend(result)
        return out


class _Run:
    """One (family, seed) run as a state machine: ask, absorb, until its budget is used."""

    def __init__(self, store: Store, campaign: Campaign, search: FamilySearch, index: int, seed: int,
                 variant: str = "", budget: int | None = None, x0: np.ndarray | None = None,
                 torque_scale: float = 1.0):
        self.store, self.campaign, self.search, self.seed = store, campaign, search, seed
        self.variant, self.torque_scale = variant, torque_scale
        self.budget = campaign.budget if budget is None else budget
        self.run_id = store.run_id(search.name, seed, variant, torque_scale)
        self.finished = store.run(self.run_id)["status"] in FINISHED
        self.stored = store.generations(self.run_id) if not self.finished else {}
        self.optimizer = None if self.finished else make_optimizer(campaign.optimizer, search.dim,
                                                                   run_seed(seed, index), x0, self.budget)
        self.evaluations, self.generation, self.certified_seen = 0, 0, False
        self.best_objective = math.inf  # the best feasible objective told so far
        self.status, self.message = "done", "budget used"
        self.patience = max(5 * campaign.optimizer.popsize, self.budget // 10)
        self.started = time.perf_counter()
        self.pending: np.ndarray | None = None

    def ask(self, bar: Progress) -> np.ndarray | None:
        """The next population to evaluate (stored generations are replayed here), or None when done."""
        while not self.finished:
            if self.evaluations >= self.budget:
                return self._finish()
            if self.optimizer.stop():
                return self._finish("converged", "the optimiser stopped (converged after its restarts)")
            U = self.optimizer.ask()
            if len(U) == 0:
                return self._finish("converged", "the optimiser stopped")
            if self.evaluations and self.evaluations + len(U) > self.budget:
                return self._finish()  # whole generations only
            if self.generation not in self.stored:
                self.pending = U
                return U
            done = self.stored[self.generation]
            if len(done) != len(U) or not np.allclose(np.array([d.unit for d in done]), U, rtol=0, atol=1e-12):
                raise ReplayMismatch(f"run {self.search.name} seed {self.seed}: generation {self.generation} "
                                     "differs from the store")
            self._tell(U, [d.record for d in done], bar)
        return None

    def absorb(self, records: list[Evaluation], bar: Progress) -> None:
        U, self.pending = self.pending, None
        self.store.write_generation(self.run_id, self.generation, U, records)
        self._tell(U, records, bar)

    def _tell(self, U: np.ndarray, records: list[Evaluation], bar: Progress) -> None:
        self.optimizer.tell(U, np.array([r.fitness for r in records]))
        self.best_objective = min([self.best_objective] + [r.objective for r in records if r.feasible])
        self.evaluations += len(U)
        self.generation += 1
        bar.advance(len(U))
        self.certified_seen = self.certified_seen or any(r.status != "uncertified" for r in records)
        if not self.certified_seen and self.evaluations >= self.patience:
            best = min(records, key=lambda r: r.violation)
            failed = [k for k, v in best.constraints.items() if isinstance(v, float) and v < 0]
            self._finish("no_certified_design",
                         f"no candidate could be certified in {self.evaluations} evaluations (smallest violation "
                         f"{best.violation:.3g}, failing {failed}): the bounds seem to exclude every certified design")

    def _finish(self, status: str | None = None, message: str | None = None) -> None:
        if status:
            self.status, self.message = status, message
        if not self.finished:
            self.finished = True
            self.optimizer.close()
            self.store.finish_run(self.run_id, self.status, self.message, time.perf_counter() - self.started)
        return None

    def close(self) -> None:
        if self.optimizer is not None:
            self.optimizer.close()

    def describe(self) -> str:
        """One line on how the run ended."""
        row, best = self.store.run(self.run_id), self.store.best(run_id=self.run_id)
        what = f"run {self.search.name} seed {self.seed}" + (f" ({self.variant})" if self.variant else "")
        score = f", best objective {best.record.objective:.5g}" if best is not None else ", no feasible design"
        return f"{what}: {row['status']}, {row['evaluations']} evaluations{score}"


def _pareto_pairs(store: Store, campaign: Campaign) -> list:
    """The epsilon-constraint runs, each started from its family's best design of the main runs
    (read from the store after those runs finished, so the start is the same however they ran)."""
    pairs = []
    for i, search in enumerate(campaign.families):
        best = store.best(family=search.name)
        x0 = search.encode(np.array(best.record.theta))[0] if best is not None else None
        pairs += [(i, search, campaign.pareto.seed, campaign.pareto.variant(scale), campaign.pareto.budget, x0, scale)
                  for scale in campaign.pareto.scales]
    return pairs


def _run_all(store: Store, campaign: Campaign, population: _Population, lanes: int, progress: Progress,
             pairs: list, interrupts: Interrupts) -> None:
    """Advance up to ``lanes`` runs together until every run is finished (or Ctrl-C, between
    two generations)."""
    waiting, active, best = list(pairs), [], {}
    try:
        while waiting or active:
            interrupts.check()
            while waiting and len(active) < lanes:
                index, search, seed, variant, budget, x0, scale = waiting.pop(0)
                active.append(_Run(store, campaign, search, index, seed, variant, budget, x0, scale))
            asked = []
            for run in active:
                U = run.ask(progress)
                if U is not None:
                    asked.append((run, U))
            if asked:
                results = population([(run.search.name, run.search.decode(U), run.torque_scale) for run, U in asked])
                for (run, _), records in zip(asked, results):
                    if not isinstance(records, BaseException):
                        run.absorb(records, progress)  # the generations that did come back are kept
                failed = [records for records in results if isinstance(records, BaseException)]
                if failed:
                    raise _environment_fault(failed[0])
            for run in active:
                best[run.search.name] = min(best.get(run.search.name, math.inf), run.best_objective)
            progress.status("best so far " + ", ".join(f"{name} {value:.5g}" if math.isfinite(value) else
                                                       f"{name} none feasible" for name, value in best.items()))
            for run in [r for r in active if r.finished]:
                active.remove(run)
                progress.event(run.describe())
    finally:
        for run in active:
            run.close()


def _with_budget(campaign: Campaign, budget: int | None) -> Campaign:
    """The campaign with every run's budget capped at ``budget`` (a quick try), or unchanged."""
    return campaign if budget is None else capped(campaign, budget)


def is_finished(folder: str | Path) -> bool:
    """Whether an output folder holds a campaign that ran to its end (search, checks, exports).

    Parameters
    ----------
    folder : str or Path
        A campaign's output folder.

    Returns
    -------
    bool
        True when its store records the campaign's end; False without a store.
    """
    path = Path(folder) / Store.FILE
    if not path.is_file():
        return False
    with open_existing(Path(folder)) as store:
        return store.meta("finished_at") is not None


def run_campaign(campaign: Campaign, out: str | Path | None = None, workers: int | None = None,
                 backend: str = "loky", scheduler: str | None = None, resume: bool = False,
                 progress: bool | Progress = False, evaluate_fn: Callable = evaluate_chunk,
                 budget: int | None = None) -> CampaignResult:
    """Run (or resume) every (family, seed) pair, then certify and export the best designs.

    Parameters
    ----------
    campaign : Campaign
        The campaign (``load_campaign``). Its ``cache_dir``, if any, becomes the compile cache
        unless ``$GAINBENCH_CACHE_DIR`` (or ``--cache-dir``) names one (``sim.compile.cache_dir``).
    out : str, Path or None
        The output folder; default the campaign's ``output``.
    workers : int or None
        Worker processes (at least 1; default all local cores; 1 means in this process).
    backend : str
        "loky" or "dask" (``parallel.make_backend``).
    scheduler : str or None
        A dask scheduler address (``backend="dask"`` only).
    resume : bool
        Continue the campaign stored in ``out``. A campaign stored there that ran to its end
        with the same configuration hash is not touched: nothing is evaluated or written, and
        its stored result comes back with ``nothing_to_do`` set.
    progress : bool or Progress
        A ``Progress`` to report to, True for plain lines on stderr, False for none.
    evaluate_fn : callable
        The worker entry point that judges a chunk of candidates (``evaluate.evaluate_chunk``).
    budget : int or None
        Caps every run's evaluations (a quick try; recorded in the store).

    Returns
    -------
    CampaignResult
        The campaign as stored in ``out`` (``results.load_results``).
    """
    check_backend(backend, workers, scheduler)
    if campaign.cache_dir is not None:
        use_cache_dir(configured=campaign.cache_dir)
    sink: Progress = progress if not isinstance(progress, bool) else (Lines() if progress else Silent())
    folder = Path(out) if out is not None else campaign.output
    if resume and is_finished(folder):
        stored = load_results(folder)
        if stored.config_hash == campaign.config_hash:
            sink.close()
            return replace(stored, nothing_to_do=True)
    with deferred_interrupts() as interrupts:
        return _run_locked(campaign, folder, workers, backend, scheduler, resume, sink, evaluate_fn, budget,
                           interrupts)


def _run_locked(campaign: Campaign, folder: Path, workers: int | None, backend: str, scheduler: str | None,
                resume: bool, sink: Progress, evaluate_fn: Callable, budget: int | None,
                interrupts: Interrupts) -> CampaignResult:
    """``run_campaign`` holding the output folder's lock, with Ctrl-C held until a safe point."""
    lock = FolderLock(folder).acquire()  # one coordinator per folder, for the whole campaign
    pool = store = None
    try:
        sink.phase("start-up", None)
        try:
            pool = make_backend(backend, workers, scheduler)  # before the store: an unreachable cluster leaves nothing
            store = Store.open_for(folder, campaign.text, campaign.config_hash, versions(), campaign.seeds, resume,
                                   sizes=family_sizes(campaign))
        except BaseException:
            lock.discard()
            raise
        campaign = _with_budget(campaign, budget if budget is not None else _stored_budget(store))
        store.set_meta("backend", f"{pool.name} x{pool.workers}")
        if store.meta("started_at") is None:
            store.set_meta("started_at", repr(time.time()))
            store.set_meta("campaign_file", str(campaign.file))
        if budget is not None:
            store.set_meta("budget_cap", str(budget))
        requirements = _requirements(store, campaign)
        population = _Population(campaign, pool, evaluate_fn, requirements)
        main = [(i, search, seed, "", campaign.budget, _start(search, k), 1.0)
                for i, search in enumerate(campaign.families) for k, seed in enumerate(campaign.seeds)]
        sink.phase("search", sum(p[4] for p in main))
        _run_all(store, campaign, population, pool.workers, sink, main, interrupts)
        if campaign.pareto is not None:
            pairs = _pareto_pairs(store, campaign)
            sink.phase("Pareto sweep", sum(p[4] for p in pairs))
            _run_all(store, campaign, population, pool.workers, sink, pairs, interrupts)
        interrupts.check()
        sink.phase("baselines", sum(f.baseline is not None for f in campaign.families), unit="designs")
        _baselines(store, campaign, sink)
        interrupts.check()
        sink.phase("final certificates", len(campaign.families), unit="designs")
        _export(store, campaign, folder, sink, requirements)
        if campaign.checks:
            interrupts.check()
            sink.phase("re-checks", len(campaign.checks) * len(campaign.families), unit="checks")
            _run_checks(store, campaign, sink)
        store.set_meta("finished_at", repr(time.time()))
    except KeyboardInterrupt:
        sink.interrupted()
        raise
    finally:
        sink.close()
        if pool is not None:
            pool.close()
        if store is not None:
            store.close()
        lock.release()
    return load_results(folder)


def _stored_budget(store: Store) -> int | None:
    cap = store.meta("budget_cap")
    return int(cap) if cap else None


def _start(search: FamilySearch, position: int) -> np.ndarray | None:
    """Where the run of a family's ``position``-th seed starts: every run at the baseline when
    the family must be no weaker than it (the one design known to qualify); else the first
    seed's run at the baseline, when there is one (a design known to be certifiable, so one run
    at least starts where candidates pass the screening), and the others at the optimiser's
    default (the centre of the box), to explore."""
    if search.baseline is not None and (search.at_least_baseline or position == 0):
        return search.encode(np.asarray(search.baseline.theta, float))[0]
    return None


ROUNDING = 1e-9
"""The relative slack on the baseline's rate and radius: the search starts at the baseline, and
decoding its unit-cube point perturbs the gains at 1e-15, which must not make the baseline miss
its own requirement."""


def _as_strong_as_baseline(campaign: Campaign, search: FamilySearch) -> Requirement:
    """Every claim of the baseline's own certificate: its verdict, its rate and radius as the
    screening computes them (the same grid and pattern search every candidate is judged by), so
    the baseline meets its own requirement and a candidate passes only by being at least as
    good, and its SDP ultimate bound (per joint, its invariant set holding the initial error if
    the baseline's does), which the campaign checks on its finalists."""
    from ..design.certificate import quality_population
    from ..design.enclosures import potentials_population
    from ..design.gain_bounds import gain_bounds_population

    study, theta = campaign.study, np.asarray(search.baseline.theta, float)[None, :]
    # the screening judges candidates by Theorem 1 alone (an SDP-proved baseline would ask every
    # regional candidate for a proof the screening cannot give): the verdict without the SDP
    paper = certify(study.design(search.family, theta[0]), study.certificate, ultimate=False)
    if paper.verdict == "failed":
        return Requirement()
    judge = Evaluator(study, search, campaign.objective, requirement=Requirement())
    e0, ed0 = judge.initial_error
    gains = gain_bounds_population(search.family, theta, study.certificate.region)
    quality = quality_population(judge.bounds, gains, potentials_population(search.family, theta, e0), e0, ed0,
                                 Requirement(), study.certificate.region)
    full = certify(study.design(search.family, theta[0]), study.certificate)
    sdp, carried = full.ultimate, full.transient is not None and full.transient.proved
    proved = sdp is not None and sdp.feasible and sdp.position_bound is not None
    return Requirement(paper.verdict, float(quality["mu"][0]) * (1 - ROUNDING), float(quality["r"][0]) * (1 + ROUNDING),
                       max_position_bound=tuple(float(b) for b in sdp.position_bound) if proved else None,
                       position_from_start=bool(sdp.contains_initial_error or carried) if proved else True)


def _requirements(store: Store, campaign: Campaign) -> dict[str, Requirement]:
    """Each family's certificate requirement, resolved once and stored: the explicit
    [family.require] values, and with ``at_least = "baseline"`` every claim of the baseline's own
    certificate on top (``_as_strong_as_baseline``)."""
    stored = store.meta("requirements")
    if stored is not None:
        return {name: Requirement(**{k: (math.inf if v is None and k == "max_r" else v) for k, v in values.items()})
                for name, values in json.loads(stored).items()}
    out = {}
    for search in campaign.families:
        requirement = search.requirement
        if search.at_least_baseline and search.baseline is not None:
            requirement = requirement.stronger(_as_strong_as_baseline(campaign, search))
        out[search.name] = requirement
    store.set_meta("requirements", json.dumps({name: {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                                      for k, v in asdict(r).items()} for name, r in out.items()}))
    return out


def _baselines(store: Store, campaign: Campaign, progress: Progress) -> None:
    for search in campaign.families:
        if search.baseline is not None:
            judge = Evaluator(campaign.study, search, campaign.objective, requirement=Requirement(), baseline=True)
            record = judge.evaluate([search.baseline.theta])[0]
            store.set_baseline(search.name, search.baseline.name, record)
            theta = np.asarray(search.baseline.theta, float)
            store.set_design_certificates(search.name, "baseline", theta, mode_certificates(
                campaign.study.design(search.family, theta), campaign.study.certificate))
            progress.advance(1)
            progress.event(f"{search.name}: the baseline {search.baseline.name} scores {record.objective:.5g}"
                           f" ({record.status}{'' if record.feasible else ', infeasible'})")


def _run_checks(store: Store, campaign: Campaign, progress: Progress) -> None:
    """Re-evaluate the best designs and the baselines on every [[check]] / [sweep] scenario."""
    if not campaign.checks:
        return
    for search in campaign.families:
        designs = []
        best = store.exported(search.name)
        if best is not None:
            designs.append(("best", best.record.theta))
        if search.baseline is not None:
            designs.append(("baseline", tuple(search.baseline.theta)))
        for position, check in enumerate(campaign.checks):
            if not designs:
                break
            study = replace(campaign.study, scenario=check.scenario)
            records = [Evaluator(study, search, campaign.objective, requirement=Requirement(),
                                 baseline=label == "baseline").evaluate([theta])[0] for label, theta in designs]
            for (label, _), record in zip(designs, records):
                store.set_check(search.name, label, check.name, position, record)
            progress.advance(1)


def _export(store: Store, campaign: Campaign, folder: Path, progress: Progress,
            requirements: dict[str, Requirement]) -> None:
    """Certify each family's finalists, export the best design that meets its requirement (the
    baseline when no searched design beats it), and store its certificates."""
    study = campaign.study
    for search in campaign.families:
        requirement = requirements.get(search.name, Requirement())
        baseline = _qualified_baseline(store, campaign, search, requirement)
        finalists = _finalists(store, search.name, requirement, baseline and baseline[0].objective)
        found = _first_meeting(study, search, requirement, finalists) if finalists else None
        beaten = found is not None and found[2] and (baseline is None or found[0].record.objective < baseline[0].objective)
        if not beaten and baseline is not None:
            _keep_baseline(store, campaign, folder, search, requirement, progress, found, *baseline)
            continue
        if found is None:
            progress.event(f"{search.name}: no feasible design in {store.count(search.name)} evaluations")
            continue
        best, cert, ok, misses, tried = found
        theta = np.array(best.record.theta)
        record = {**cert.to_dict(), "requirement": requirement.describe(), "meets_requirement": ok,
                  "requirement_misses": misses, "damping_margin": _damping(cert), "eval_id": best.eval_id,
                  "finalists_tried": tried}
        store.set_certificate(search.name, best.eval_id, record)
        # the report's certificates of the design, in every bounds mode: the final one serves
        # for the spec's own mode when no rate was asked of it (then it is certify(design, spec))
        store.set_design_certificates(search.name, "best", theta, mode_certificates(
            study.design(search.family, theta), study.certificate, primary=cert if requirement.min_mu == 0 else None))
        write_design(folder / f"best_{search.name}.toml", campaign, search, theta, best, cert.certified)
        progress.advance(1)
        progress.event(f"{search.name}: best design {cert.verdict} ({cert.scope}), mu {cert.mu:.3g}, r {cert.r:.3g}"
                       + (f" (finalist {tried} of those certified)" if tried > 1 and ok else "")
                       + ("" if ok else f"; misses its requirement: {'; '.join(misses)}"))


FINALISTS = 20
"""How many of a family's feasible designs are certified, best first, to find the best one that
meets a requirement the screening cannot check (the SDP ultimate bound's max_position_bound)."""

LEADERS = 4
"""Of the finalists, how many are the very best designs; the others are spread over the range of
objectives up to the baseline's (``_finalists``)."""


def _finalists(store: Store, family: str, requirement: Requirement, ceiling: float | None) -> list:
    """The designs certified at the end, best first: the best one alone when the screening
    checked the whole requirement; else ``FINALISTS`` distinct designs, the ``LEADERS`` best and
    the rest at objectives spread evenly from the best to ``ceiling`` (the objective of a
    baseline that meets the requirement: no design worse than it is tried), or to the worst
    feasible one (the best designs of a search are near copies of one another, and a bound the
    screening did not see, such as the SDP's, is more often met further from the optimum, toward
    a baseline that meets it)."""
    if requirement.max_position_bound is None:
        return store.ranked(family, 1)
    pool, seen = [], set()
    for candidate in store.ranked(family, store.count(family, feasible=True)):
        key = tuple(round(x, 9) for x in candidate.record.theta)
        if key not in seen:
            seen.add(key)
            pool.append(candidate)
    if ceiling is not None:
        pool = [c for c in pool if c.record.objective < ceiling] or pool[:1]
    if len(pool) <= FINALISTS:
        return pool
    objectives = np.array([c.record.objective for c in pool])
    top = objectives[-1] if ceiling is None else ceiling
    chosen = set(range(LEADERS))
    for target in np.linspace(objectives[LEADERS], top, FINALISTS - LEADERS + 1)[:-1]:
        index = int(np.searchsorted(objectives, target))
        while index in chosen and index + 1 < len(pool):
            index += 1
        chosen.add(min(index, len(pool) - 1))
    return [pool[i] for i in sorted(chosen)]


def _qualified_baseline(store: Store, campaign: Campaign, search: FamilySearch,
                        requirement: Requirement) -> tuple[Evaluation, Certificate] | None:
    """The family's baseline (its evaluation and final certificate) when it is feasible (within
    the scenario's torque tolerance) and meets the requirement itself; else None."""
    baseline = store.baseline(search.name)
    if search.baseline is None or baseline is None or not baseline.feasible:
        return None
    theta = np.asarray(search.baseline.theta, float)
    cert = certify(campaign.study.design(search.family, theta), campaign.study.certificate, requirement)
    return (baseline, cert) if meets(cert, requirement)[0] else None


def _keep_baseline(store: Store, campaign: Campaign, folder: Path, search: FamilySearch, requirement: Requirement,
                   progress: Progress, found: tuple | None, baseline: Evaluation, cert: Certificate) -> None:
    """No searched design beats a qualified baseline under the requirement (none is feasible,
    none meets the requirement, or the first that does scores worse): the family's exported design
    is the baseline, so a quick try still hands over a usable design and a search never exports a
    design worse than the one it started from."""
    theta = np.asarray(search.baseline.theta, float)
    evaluations = store.count(search.name)
    if found is None:
        why = f"no searched design was feasible in {evaluations} evaluations"
    elif not found[2]:
        why = (f"none of the {found[4]} searched designs certified (of {store.count(search.name, feasible=True)} "
               f"feasible) meets the requirement (the best misses: {'; '.join(found[3])})")
    else:
        why = (f"the best searched design that meets the requirement scores {found[0].record.objective:.5g}, "
               f"no better than the baseline's {baseline.objective:.5g}")
    store.set_certificate(search.name, None, {
        **cert.to_dict(), "requirement": requirement.describe(), "meets_requirement": True, "requirement_misses": [],
        "damping_margin": _damping(cert), "eval_id": None, "finalists_tried": found[4] if found else 0,
        "kept_baseline": why,
        # what the baseline was preferred to: the searched design the summary and report set beside it
        **({"searched_eval_id": found[0].eval_id, "searched_certificate": found[1].to_dict(),
            "searched_certificates": dict(mode_certificates(
                campaign.study.design(search.family, np.array(found[0].record.theta)), campaign.study.certificate,
                primary=found[1] if requirement.min_mu == 0 else None))} if found else {})})
    store.set_design_certificates(search.name, "best", theta, mode_certificates(
        campaign.study.design(search.family, theta), campaign.study.certificate,
        primary=cert if requirement.min_mu == 0 else None))
    write_design(folder / f"best_{search.name}.toml", campaign, search, theta, None, cert.certified,
                 note=f"the baseline {search.baseline.name}, kept: {why}")
    progress.advance(1)
    progress.event(f"{search.name}: {why}; the baseline {search.baseline.name} (objective {baseline.objective:.5g}, "
                   f"{cert.verdict}) is kept as the best design")


def _first_meeting(study, search: FamilySearch, requirement: Requirement, finalists: list):
    """The first finalist whose final certificate meets ``requirement`` (else the best one,
    with what it misses): (evaluation, certificate, ok, misses, how many were certified)."""
    first = None
    for tried, candidate in enumerate(finalists, 1):
        cert = certify(study.design(search.family, np.array(candidate.record.theta)), study.certificate, requirement)
        ok, misses = meets(cert, requirement)
        if ok:
            return candidate, cert, ok, misses, tried
        first = first or (candidate, cert, ok, misses)
    return (*first, len(finalists))


def _damping(cert: Certificate) -> float | None:
    """(k_d1 - delta_C) / delta_C: how far the design sits from Theorem 1's damping boundary."""
    delta = cert.bounds.delta_C
    return (cert.gains.k_d1 - delta) / delta if delta > 0 and math.isfinite(delta) else None

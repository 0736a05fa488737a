"""Everything a report needs from a campaign's output folder, read without running the search."""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from design.families import GainFamily
from optimize.evaluate import Evaluation
from optimize.campaign import pareto_fronts
from optimize.spec import Campaign, parse_campaign
from optimize.store import StoredEvaluation, open_existing
from sim.errors import ConfigError

FINISHED = ("done", "converged", "no_certified_design")


@dataclass(frozen=True)
class RunHistory:
    seed: int
    status: str
    evaluations: int
    message: str
    wall_s: float
    counts: np.ndarray  # evaluations so far, one entry per generation
    best_so_far: np.ndarray  # best feasible objective so far (inf before the first)


@dataclass(frozen=True)
class FamilyOutcome:
    name: str
    family: GainFamily
    best: StoredEvaluation | None
    best_seed: int | None
    baseline: Evaluation | None
    baseline_name: str | None
    certificate: dict
    runs: tuple[RunHistory, ...]


@dataclass(frozen=True)
class RunData:
    folder: Path
    campaign: Campaign
    meta: dict
    families: tuple[FamilyOutcome, ...]
    status_counts: dict
    complete: bool
    notes: tuple[str, ...] = field(default=())
    checks: tuple = ()  # (family, design, check name, Evaluation), in the file's order
    pareto: dict = field(default_factory=dict)  # family -> [(torque-limit factor, best Evaluation or None)]

    def outcome(self, name: str) -> FamilyOutcome:
        return next(f for f in self.families if f.name == name)


def load_run(folder: str | Path) -> RunData:
    """Read a campaign folder; a folder that is not a campaign is a ConfigError naming it."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError("RUN_DIR", "a campaign output folder", str(folder))
    with open_existing(folder) as store:
        text = store.meta("config_text")
        if text is None:
            raise ConfigError("RUN_DIR", "a campaign store with its config (this one was never initialised)", str(folder))
        file = Path(store.meta("campaign_file") or folder / "campaign.toml")
        campaign = parse_campaign(tomllib.loads(text), text, file, load_baselines=False)
        meta = {key: store.meta(key) for key in ("config_hash", "created", "backend", "seeds", "campaign_file")}
        meta["versions"] = json.loads(store.meta("versions") or "{}")
        rows = {(r["family"], r["seed"]): r for r in store.runs()}
        baselines = store.baselines()
        certificates = store.certificates()
        families, notes = [], []
        expected = [(f.name, s) for f in campaign.families for s in campaign.seeds]
        missing = [pair for pair in expected if pair not in rows or rows[pair]["status"] not in FINISHED]
        for search in campaign.families:
            runs = []
            for seed in campaign.seeds:
                row = rows.get((search.name, seed))
                if row is None:
                    continue
                counts, best, running = [], [], math.inf
                for generation, items in sorted(store.generations(row["run_id"]).items()):
                    for item in items:
                        if item.record.feasible:
                            running = min(running, item.record.objective)
                    counts.append((counts[-1] if counts else 0) + len(items))
                    best.append(running)
                runs.append(RunHistory(seed, row["status"], row["evaluations"], row["message"] or "", row["wall_s"] or 0.0,
                                       np.array(counts), np.array(best)))
            best = store.best(family=search.name)
            best_seed = None
            if best is not None:
                best_seed = next(s for (f, s), r in rows.items() if f == search.name and r["run_id"] == best.run_id)
            base = baselines.get(search.name)
            families.append(FamilyOutcome(search.name, search.family, best, best_seed, base[1] if base else None,
                                          base[0] if base else None, certificates.get(search.name, {}), tuple(runs)))
            if best is None:
                notes.append(f"{search.name}: no feasible design was found")
        if missing:
            notes.insert(0, "INCOMPLETE campaign: " + ", ".join(f"{f} seed {s}" for f, s in missing)
                         + " not finished; this report shows what is stored so far")
        pareto = pareto_fronts(store, {f.name: f.best.record for f in families if f.best is not None})
        return RunData(folder, campaign, meta, tuple(families), store.status_counts(), not missing, tuple(notes),
                       tuple(store.checks()), pareto)

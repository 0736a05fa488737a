"""How close the paper campaign's search comes to the best designs known, old search and new.

Each family is required to be certified at least as strongly as the paper's own design of that
family by Theorem 1 alone: its verdict, its rate mu and its radius r as
``certify(design, spec, ultimate=False)`` gives them for examples/paper_linear.toml and
examples/paper_nonlinear.toml (computed here, never typed in), written into the campaign as an
explicit [family.require] table. The paper campaign's main search (its optimiser, budget and
seeds; re-checks, sweep and Pareto runs left out) then runs twice at the same budget: with
``[optimizer] refine = "none"`` (plain CMA-ES with IPOP restarts, the previous behaviour) and
with the default (the budget's last part spent on a local refinement of the run's best). Run
from the repository root:

    python benchmarks/search_quality.py [--markdown] [--json] [--workers 1] [--search old|new]
                                        [--file-requirement]

``--file-requirement`` keeps the campaign's own ``at_least = "baseline"`` instead (its runs then
start at the paper's design rather than at the centre of the parameter box).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEST_KNOWN = {"linear_pd": 0.895, "paper_nonlinear": 0.549}  # best ISE known under the paper's certificate
SEARCHES = {"old": "none", "new": "local"}  # benchmark label -> [optimizer] refine


def _drop(header: str, text: str) -> str:
    """``text`` without the table ``header`` (its header line up to the next table)."""
    return re.sub(rf"\n{re.escape(header)}[^\n]*\n(?:(?!\n\[).)*", "\n", text, flags=re.S)


def paper_requirements(campaign_file: Path) -> dict[str, dict]:
    """Each family's paper design's Theorem 1 certificate: verdict, mu and r.

    Parameters
    ----------
    campaign_file : Path
        A campaign whose families name the paper's design files as their baselines.

    Returns
    -------
    dict
        Family name -> {"verdict", "mu", "r"} of ``certify(design, spec, ultimate=False)``.
    """
    from gainbench.design.certificate import certify
    from gainbench.optimize.spec import load_campaign

    campaign = load_campaign(campaign_file)
    out = {}
    for search in campaign.families:
        design = campaign.study.design(search.family, list(search.baseline.theta))
        cert = certify(design, campaign.study.certificate, ultimate=False)
        out[search.name] = {"verdict": cert.verdict, "mu": float(cert.mu), "r": float(cert.r)}
    return out


def campaign_text(requirements: dict[str, dict] | None, refine: str, seeds: list[int] | None = None) -> str:
    """The paper campaign's main search with explicit requirements and ``[optimizer] refine``.

    Parameters
    ----------
    requirements : dict or None
        Family name -> {"verdict", "mu", "r"}; None keeps the file's own [family.require].
    refine : str
        The [optimizer] refine value.
    seeds : list of int or None
        Only these of the campaign's seeds (a run's seed does not depend on the others).

    Returns
    -------
    str
        The campaign file's text, baselines by absolute path.
    """
    text = (ROOT / "examples" / "paper_campaign.toml").read_text()
    for header in ("[[check]]", "[sweep]", "[pareto]"):
        text = _drop(header, text)
    text = text.replace('baseline = "paper_', f'baseline = "{ROOT / "examples"}/paper_')
    text = text.replace('name = "cmaes"\n', f'name = "cmaes"\nrefine = "{refine}"\n', 1)
    if seeds is not None:
        text = text.replace("seeds = [1, 2, 3]", f"seeds = {list(seeds)}", 1)
    if requirements is not None:
        for family, req in requirements.items():
            block = (f'[family.require]\nverdict = "{req["verdict"]}"\nmin_rate = {req["mu"]!r}\n'
                     f'max_radius = {req["r"]!r}\n')
            start = text.index(f'name = "{family}"')
            at = text.index('[family.require]\nat_least = "baseline"\n', start)
            text = text[:at] + block + text[at + len('[family.require]\nat_least = "baseline"\n'):]
    return text


def measure(text: str, workers: int, budget: int | None = None) -> dict:
    """Run the campaign ``text`` and report per family and seed what the search reached.

    Parameters
    ----------
    text : str
        A campaign file's text (``campaign_text``).
    workers : int
        Worker processes.
    budget : int or None
        A cap on every run's evaluations (None: the campaign's own).

    Returns
    -------
    dict
        Family name -> {"seeds": {seed: {"ise", "evaluations", "status", "counts", "best_found_at",
        "population_changes"}}, "best"}: "counts" is how many evaluations ended in each status,
        "best_found_at" the evaluation that found the run's best, "population_changes" how often
        the generation size changed (a restart or the refinement).
    """
    from gainbench.optimize.campaign import run_campaign
    from gainbench.optimize.spec import load_campaign
    from gainbench.optimize.store import open_existing

    with tempfile.TemporaryDirectory(prefix="gainbench-search-") as tmp:
        file = Path(tmp) / "paper_campaign.toml"
        file.write_text(text)
        result = run_campaign(load_campaign(file), out=Path(tmp) / "out", workers=workers, budget=budget)
        store = open_existing(result.folder)
        out: dict = {}
        try:
            ids = {(row["family"], row["seed"]): row["run_id"] for row in store.runs()}
            for family in result.families:
                seeds = {}
                for run in family.runs:
                    generations = store.generations(ids[family.name, run.seed])
                    counts: dict[str, int] = {}
                    found_at, best, done = None, None, 0
                    for stored in (s for g in sorted(generations) for s in generations[g]):
                        done += 1
                        record = stored.record
                        counts[record.status] = counts.get(record.status, 0) + 1
                        if record.feasible and (best is None or record.objective < best):
                            best, found_at = record.objective, done
                    sizes = [len(generations[g]) for g in sorted(generations)]
                    seeds[run.seed] = {
                        "ise": run.best.record.metrics["ise"] if run.best is not None else None,
                        "evaluations": run.evaluations, "status": run.status, "counts": counts,
                        "best_found_at": found_at,
                        "population_changes": sum(1 for a, b in zip(sizes, sizes[1:]) if b != a)}
                found = [s["ise"] for s in seeds.values() if s["ise"] is not None]
                out[family.name] = {"seeds": seeds, "best": min(found) if found else None}
        finally:
            store.close()
        return out


def _gap(best: float | None, known: float) -> str:
    return "-" if best is None else f"{(best / known - 1) * 100:+.2f} %"


def markdown(results: dict[str, dict]) -> str:
    """The README's table: one row per family and search.

    Parameters
    ----------
    results : dict
        Search label ("old", "new") -> ``measure``'s result.

    Returns
    -------
    str
        A markdown table.
    """
    lines = ["| family | search | best ISE per seed | best ISE | best known | gap | evaluations used |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    families = next(iter(results.values())).keys()
    for family in families:
        for label, result in results.items():
            row = result[family]
            per_seed = ", ".join("-" if s["ise"] is None else f"{s['ise']:.5f}" for s in row["seeds"].values())
            used = ", ".join(str(s["evaluations"]) for s in row["seeds"].values())
            best = "-" if row["best"] is None else f"{row['best']:.5f}"
            name = {"old": "CMA-ES, IPOP restarts", "new": "CMA-ES, IPOP restarts + local refinement"}.get(label, label)
            lines.append(f"| {family} | {name} | {per_seed} | {best} | {BEST_KNOWN[family]} | "
                         f"{_gap(row['best'], BEST_KNOWN[family])} | {used} |")
    missing = sorted({s["status"] for result in results.values() for row in result.values()
                      for s in row["seeds"].values() if s["ise"] is None})
    if missing:
        lines += ["", f'"-": the run found no certified design (it ended {", ".join(missing)}); the gap is '
                      "the best ISE over the seeds against the best known."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run both searches and print the table (or JSON).

    Parameters
    ----------
    argv : list of str or None
        Command-line arguments.

    Returns
    -------
    int
        The exit status.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", action="store_true", help="print the README's table only")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--search", choices=sorted(SEARCHES), action="append",
                        help="run only this search (repeatable; default both)")
    parser.add_argument("--file-requirement", action="store_true",
                        help='keep the file\'s own at_least = "baseline" instead of the paper\'s certificate')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="gainbench-search-") as tmp:
        file = Path(tmp) / "paper_campaign.toml"
        file.write_text(campaign_text(None, "none"))
        requirements = None if args.file_requirement else paper_requirements(file)
    results = {label: measure(campaign_text(requirements, SEARCHES[label]), args.workers)
               for label in (args.search or list(SEARCHES))}
    if args.json:
        print(json.dumps({"requirements": requirements, "results": results}, indent=2, default=str))
        return 0
    if not args.markdown and requirements is not None:
        for family, req in requirements.items():
            print(f"{family}: required {req['verdict']}, mu >= {req['mu']:.4g}, r <= {req['r']:.4g} "
                  "(the paper design's Theorem 1 certificate)")
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())

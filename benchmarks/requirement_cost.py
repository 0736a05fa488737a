"""What a certificate requirement costs in tracking error: the paper campaign's search with each
family required to be no weaker than the paper's own design of that family on any claim of its
certificate (verdict, rate mu, radius r, the SDP ultimate bound), against the same search with no
requirement. When no searched design beats the paper's under the requirement, the campaign keeps
the paper's design, and the table says so.

Both runs are the campaign's main search only (its re-checks and Pareto sweep are left out),
with the same seeds, budget and optimiser. Run from the repository root:

    python benchmarks/requirement_cost.py [--markdown] [--workers 1]
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _search_only(text: str, with_requirement: bool) -> str:
    """The campaign text without [[check]], [sweep] and [pareto]; optionally without [family.require]."""
    def drop(header: str, text: str) -> str:
        return re.sub(rf"\n{re.escape(header)}[^\n]*\n(?:(?!\n\[).)*", "\n", text, flags=re.S)

    for header in ("[[check]]", "[sweep]", "[pareto]"):
        text = drop(header, text)
    if not with_requirement:
        text = drop("[family.require]", text)
    return text


def measure(with_requirement: bool, workers: int) -> dict:
    from gainbench.optimize.campaign import run_campaign
    from gainbench.optimize.spec import load_campaign

    text = _search_only((ROOT / "examples" / "paper_campaign.toml").read_text(), with_requirement)
    with tempfile.TemporaryDirectory(prefix="gainbench-cost-") as tmp:
        file = Path(tmp) / "paper_campaign.toml"
        file.write_text(text.replace('baseline = "paper_', f'baseline = "{ROOT / "examples"}/paper_'))
        result = run_campaign(load_campaign(file), out=Path(tmp) / "out", workers=workers)
        return {f.name: {"ise": f.best.record.metrics["ise"], "tail": f.best.record.metrics["tail"],
                         "verdict": f.best.certificate.get("verdict"), "mu": f.best.certificate.get("mu"),
                         "r": f.best.certificate.get("r"), "kept": bool(f.best.kept_baseline),
                         "searched_ise": f.best.stored.record.metrics["ise"] if f.best.stored else None,
                         "baseline_ise": f.baseline.metrics.get("ise") if f.baseline else None}
                for f in result.families if f.best is not None}


def markdown(free: dict, required: dict) -> str:
    from gainbench.optimize.tradeoffs import say_change

    lines = ["| family | the paper's gains: ISE | best ISE, no requirement (verdict, mu, r) | "
             "best ISE, no weaker than the paper's certificate (verdict, mu, r) | cost of the guarantee |",
             "| --- | --- | --- | --- | --- |"]
    for family in free:
        a, b = free[family], required.get(family)

        def cell(x):
            searched = (f"best searched {x['searched_ise']:.4f} misses the requirement or scores worse"
                        if x["searched_ise"] is not None else "none feasible")
            kept = f"the paper's gains kept: no searched design beat them ({searched}) " if x["kept"] else ""
            return f"{kept}{x['ise']:.4f} ({x['verdict']}, {x['mu']:.2g}, {x['r']:.3g})"
        cost = f"ISE {say_change(b['ise'], a['ise'])}" if b else "no design met it"
        lines.append(f"| {family} | {a['baseline_ise']:.4f} | {cell(a)} | {cell(b) if b else '-'} | {cost} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", action="store_true", help="print the README's table only")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    free, required = measure(False, args.workers), measure(True, args.workers)
    if args.json:
        print(json.dumps({"no_requirement": free, "at_least_the_paper": required}, indent=2))
    else:
        print(markdown(free, required))
    return 0


if __name__ == "__main__":
    sys.exit(main())

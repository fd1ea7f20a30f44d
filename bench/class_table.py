"""The certified region of the class "dwell >= tau, empty-graph share <= s" for the paper's
three examples: this tool's class certificate versus the paper's Lemma 3, for the
continuous design and the executed fixed-step one, over a grid of tau and s. Prints the
markdown table of docs/design.md.

    PYTHONPATH=$PWD python3 bench/class_table.py [--taus 1,2,5,10] [--shares 0,0.1,0.2,0.3,0.5]

Cell: C = certified to converge (every member: rate bound < 0), D = a member diverges
(found, exact), ? = neither; then the paper's verdict (L = Lemma 3 holds, - = it does
not); the numbers are the rate bound and, in brackets, the worst member found (1/s). The
edges of the candidate metrics' bounds depend on tau only, so they are computed once per tau
and reused for every s; the SDP's metric (shared.lmi_metric, when cvxpy is installed) is
solved per cell, aimed at the worst member found, as `cornet certify` does.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coordinator.analysis.certify import DIVERGE_TOL, families, paper_class, scenario_class  # noqa: E402
from shared import lmi_metric  # noqa: E402
from shared.class_certificate import candidate_metrics, interval_edges, lmi_bound, worst_case_lower  # noqa: E402
from shared.cycle_ratio import max_cycle_ratio_constrained  # noqa: E402
from shared.design import design_fleet  # noqa: E402
from shared.scenario import load_scenario  # noqa: E402


def cells(fd, which: str, taus, shares) -> dict:
    out = {}
    for tau in taus:
        cls0 = scenario_class(fd, dwell_min=tau)
        fams = families(fd, which, cls0.graphs)
        edges = []          # per block: per metric (W, T, E)
        for f in fams:
            maps = [f.maps[g] for g in cls0.graphs]
            per = []
            for Ps in candidate_metrics(maps, cls0.kmin, [not e for e in cls0.empty]).values():
                try:
                    per.append(interval_edges(maps, Ps, cls0))
                except Exception as exc:          # a metric that cannot be factored: the others bound
                    print(f"  (metric skipped: {exc})", file=sys.stderr)
            edges.append(per)
        for s in shares:
            cls = scenario_class(fd, dwell_min=tau, empty_share=s)
            lower = worst_case_lower(fams, cls, max_len=2)["rate"]
            bounds = []
            for f, per in zip(fams, edges):
                b = min(b for b in (max_cycle_ratio_constrained(W, T, E, s)[0] for W, T, E in per) if b is not None)
                maps = [f.maps[g] for g in cls.graphs]
                if lmi_metric.available() and maps[0].shape[0] <= lmi_metric.MAX_STATES:
                    lb = lmi_bound(maps, cls, lower, b)[0]
                    b = b if lb is None else min(b, lb)
                bounds.append(b)
            bound = max(bounds)
            verdict = "D" if lower is not None and lower > DIVERGE_TOL else ("C" if bound < 0 else "?")
            paper = "L" if paper_class(fd, cls)["holds"] else "-"
            out[(tau, s)] = (verdict, paper, bound, lower)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--taus", default="1,2,5,10")
    ap.add_argument("--shares", default="0,0.1,0.2,0.3,0.5")
    ap.add_argument("--examples", default="1,2,3")
    ap.add_argument("--systems", default="continuous,executed")
    args = ap.parse_args()
    taus = [float(x) for x in args.taus.split(",")]
    shares = [float(x) for x in args.shares.split(",")]
    for n in [int(x) for x in args.examples.split(",")]:
        fd = design_fleet(load_scenario(ROOT / f"scenarios/paper-example-{n}.toml"))
        sc = fd.scenario
        systems = (("continuous", "continuous design"), (sc.discretization, f"executed ({sc.discretization}, dt = {sc.dt:g} s)"))
        for which, label in [w for w, key in zip(systems, ("continuous", "executed")) if key in args.systems.split(",")]:
            t0 = time.perf_counter()
            c = cells(fd, which, taus, shares)
            wall = time.perf_counter() - t0
            print(f"\n**Example {n}, {label}** ({fd.design}, eps = {sc.eps:g}; {wall:.1f} s for {len(c)} classes)\n")
            print("| dwell >= tau \\ empty share <= s | " + " | ".join(f"{s:g}" for s in shares) + " |")
            print("|---|" + "---|" * len(shares))
            for tau in taus:
                row = []
                for s in shares:
                    v, p, b, lo = c[(tau, s)]
                    row.append(f"{v}/{p} {b:+.2f} ({lo:+.2f})")
                print(f"| {tau:g} s | " + " | ".join(row) + " |")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Measures the tables of docs/design.md: the sampled-data ("exact") design against the
continuous design emulated at a fixed step ("emulate"), on the three shipped examples.

    python bench/sampled_vs_emulated.py            (about a minute)

Table 1: max |e_i| at the samples over [180, 200] s and the monodromy's rho, for
dt = 10 ms and 1 ms and delay 0 and 1. Table 2: the error growth rate while the graph is
empty and the largest empty-graph share of a period that still converges (certificate,
spot-checked by simulating the exact design at that share).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.analysis.certify import critical_empty_share, discrete_certificate, empty_graph_growth, with_empty_share  # noqa: E402
from coordinator.analysis.reference import simulate_fused  # noqa: E402
from shared.design import design_fleet  # noqa: E402
from shared.scenario import Switching, load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def tail_error(fd) -> float:
    with np.errstate(all="ignore"):
        run = simulate_fused(fd)
    sel = run["t"] >= 180.0
    if not sel.any():                  # the run stopped at a non-finite state before 180 s
        return float("inf")
    v = max(np.abs(e[sel]).max() for e in run["e"].values())
    return float(v) if np.isfinite(v) else float("inf")


def fmt(v):
    return "diverges" if not np.isfinite(v) or v > 1e6 else f"{v:.1e}"


def main():
    print("| example | dt | delay | exact: max abs e, 180-200 s | exact: rho | emulate: max abs e | emulate: rho |")
    print("|---|---|---|---|---|---|---|")
    for n in (1, 2, 3):
        base = load_scenario(ROOT / f"scenarios/paper-example-{n}.toml")
        for dt in (0.01, 0.001):
            for delay in (0, 1):
                row = [f"{n}", f"{dt * 1000:g} ms", f"{delay}"]
                for disc in ("exact", "emulate"):
                    fd = design_fleet(base.with_overrides(dt=dt, delay=delay, discretization=disc))
                    c = discrete_certificate(fd)
                    row += [fmt(tail_error(fd)), f"{c.rho:.3g}" if c.rho < 1e6 else f"{c.rho:.1e}"]
                print("| " + " | ".join(row) + " |")
    print()
    goals = {1: 0.90, 2: 0.90, 3: 0.79}
    print("| example | growth while empty: continuous | exact | largest empty share: continuous | exact | emulate (10 ms) | spot check: exact design simulated at the goal share |")
    print("|---|---|---|---|---|---|---|")
    for n in (1, 2, 3):
        fd = design_fleet(load_scenario(ROOT / f"scenarios/paper-example-{n}.toml"))
        gc, ge = empty_graph_growth(fd, "continuous"), empty_graph_growth(fd, "exact")
        sc_, se, sm = (critical_empty_share(fd, w) for w in ("continuous", "exact", "emulate"))
        # spot check: simulate the exact design with the empty graph at the goal share
        seq = with_empty_share(fd, goals[n])
        dt = fd.scenario.dt
        seq = [(g, max(dt, round(d / dt) * dt)) for g, d in seq]
        sc2 = fd.scenario.with_overrides(switching=Switching(sequence=tuple(seq)), duration=400.0)
        fd2 = design_fleet(sc2)
        run = simulate_fused(fd2)
        mags = np.max(np.stack([np.max(np.abs(e), axis=1) for e in run["e"].values()]), axis=0)
        early, late = mags[run["t"] < 20].max(), mags[run["t"] >= 380].max()
        pct = lambda v: ">= 99.9 %" if v >= 0.999 else f"{100 * v:.1f} %"
        print(f"| {n} | {gc:+.3f} /s | {ge:+.1e} /s | {pct(sc_)} | {pct(se)} | {pct(sm)} | "
              f"{100 * goals[n]:.0f} % empty: max abs e {early:.1e} in 0-20 s, {late:.1e} in 380-400 s |")


if __name__ == "__main__":
    main()

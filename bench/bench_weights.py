"""The executed design against edge weights: the figures of docs/design.md, "Edge weights".

    python bench/bench_weights.py          (about a minute)

For each example and delay, the monodromy's rho over one 20 s period of the executed (exact)
design with the paper's weights, with every weight x100 and x0.01, with the issue's case
(one connected graph x50, another x0.05), and the worst over random weights log-uniform in
[0.01, 100] drawn edge by edge (mixed within every graph). theta is left to the design
(the file's theta is above the bound of graphs with small weights). Beside each, in
brackets, the same gains applied to the raw weighted innovation (innovation = "raw", what
the exact design executed before the normalisation).
"""
from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.design import design_fleet, executed_certificate  # noqa: E402
from shared.scenario import GraphSpec, load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TRIALS = 60


def reweighted(sc, weight):
    """The scenario with a_ij -> a_ij * weight(graph index, adjacency shape), theta chosen."""
    graphs = {k: GraphSpec(k, g.adjacency * weight(j, g.adjacency.shape)) for j, (k, g) in enumerate(sc.graphs.items())}
    return dataclasses.replace(sc, graphs=graphs, theta=None)


def rho(sc) -> float:
    return design_fleet(sc).certificate.rho


def rho_raw(sc) -> float:
    fd = design_fleet(sc)
    raw = {i: dataclasses.replace(b, innovation="raw") for i, b in fd.agents.items()}
    return executed_certificate(fd.scenario, raw).rho


def both(sc) -> str:
    return f"{rho(sc):.3g} [{rho_raw(sc):.2g}]"


def main():
    rng = np.random.default_rng(0)
    print(f"{'example':>7} {'delay':>5} {'paper weights':>20} {'x100':>20} {'x0.01':>20} {'x50 / x0.05':>20} "
          f"{'worst of ' + str(TRIALS) + ' mixed':>18}")
    for n in (1, 2, 3):
        for delay in (0, 1):
            sc = load_scenario(ROOT / f"scenarios/paper-example-{n}.toml").with_overrides(delay=delay)
            base = both(sc)
            up = both(reweighted(sc, lambda j, s: 100.0))
            down = both(reweighted(sc, lambda j, s: 0.01))
            issue = both(reweighted(sc, lambda j, s: {0: 50.0, 1: 0.05}.get(j, 1.0)))
            worst = max(rho(reweighted(sc, lambda j, s: 10 ** rng.uniform(-2, 2, s))) for _ in range(TRIALS))
            print(f"{n:>7} {delay:>5} {base:>20} {up:>20} {down:>20} {issue:>20} {worst:18.3g}")


if __name__ == "__main__":
    main()

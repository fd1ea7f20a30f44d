"""Whether co-hosted agents' products can be batched without losing bit-exactness (not a test):

    python bench/batched_matmul.py [--agents 25] [--sizes 4,6,10,16,30] [--repeat 2000]

Issue 22 asks for hosts that step their agents as one computation, and for the per-agent
reference (`cornet simulate --agent-path`) to stay equal to the runtime bit for bit. This
measures, for G agents of one shape (random n x n matrices and n-vectors, seeded), whether
one stacked `np.matmul` over the G agents, (G, n, n) @ (G, n, 1), gives exactly the G
per-agent products `A[g] @ x[g]` that agent/step.py computes, and what each costs, side by
side in one run. (`np.einsum` is shown too: it sums in another order and is not equal.)
Equal here means the runtime could batch AgentStep's products with the reference unchanged;
the runtime's own tests (lockstep = simulate, bit for bit) would still have to show it on
every numpy the project supports.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--agents", type=int, default=25)
    ap.add_argument("--sizes", default="4,6,10,16,30")
    ap.add_argument("--repeat", type=int, default=2000)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    G = a.agents
    print(f"numpy {np.__version__}; {G} agents; load {os.getloadavg()[0]:.1f}")
    print("| n | stacked == per-agent | einsum == per-agent | per-agent (us, G products) | stacked (us) | ratio |")
    print("|---|---|---|---|---|---|")
    for n in (int(s) for s in a.sizes.split(",")):
        A = rng.standard_normal((G, n, n))
        x = rng.standard_normal((G, n))
        ref = np.empty((G, n))
        for g in range(G):
            np.matmul(A[g], x[g], out=ref[g])
        out = np.empty((G, n))
        np.matmul(A, x[..., None], out=out[..., None])
        ein = np.einsum("gij,gj->gi", A, x)
        views = [(A[g], x[g], ref[g]) for g in range(G)]
        t0 = time.perf_counter()
        for _ in range(a.repeat):
            for Ag, xg, og in views:
                np.matmul(Ag, xg, out=og)
        t1 = time.perf_counter()
        x3, o3 = x[..., None], out[..., None]
        for _ in range(a.repeat):
            np.matmul(A, x3, out=o3)
        t2 = time.perf_counter()
        per, st = (t1 - t0) / a.repeat * 1e6, (t2 - t1) / a.repeat * 1e6
        print(f"| {n} | {np.array_equal(out, ref)} | {np.array_equal(ein, ref)} | {per:.1f} | {st:.1f} | {per / st:.1f}x |")
    # the bundle's products are not all square (Gamma: nz x m, Gs: nz x p1, Ku: m x nz, ...)
    differ = total = 0
    for r in range(1, 40):
        for c in range(1, 40, 3):
            A = rng.standard_normal((G, r, c))
            x = rng.standard_normal((G, c))
            ref = np.stack([A[g] @ x[g] for g in range(G)])
            out = np.empty((G, r))
            np.matmul(A, x[..., None], out=out[..., None])
            total += 1
            differ += not np.array_equal(out, ref)
    print(f"rectangular r x c (r 1..39, c 1..39 step 3): stacked differs from per-agent in {differ} of {total} shapes")


if __name__ == "__main__":
    main()

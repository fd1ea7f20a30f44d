"""Simulator speed, measured side by side in one run (not a timed test).

    python bench/bench_simulator.py        (about a minute)

100 s of Example 1 at dt = 1 ms (100,000 steps):
  a. the per-agent path (agent.step.AgentStep for every agent, what the processes run)
  b. the fused path (one matrix per graph for the whole network)
  c. the continuous reference: expm per switching interval, sampled every 1 ms
  d. scipy solve_ivp (Radau, rtol 1e-10, atol 1e-12) on the same continuous closed loop;
     the printed difference to (c) is the accuracy at which the two are compared.
Ratios (d)/(c) and (d)/(b) are what the issue's goal (>= 100x faster than Radau) refers to.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.reference import continuous_ode, continuous_reference, simulate_fused  # noqa: E402
from coordinator.simulate import simulate  # noqa: E402
from shared.design import design_fleet  # noqa: E402
from shared.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main():
    sc = load_scenario(ROOT / "scenarios/paper-example-1.toml").with_overrides(dt=0.001, duration=100.0)
    fd = design_fleet(sc)
    T, h = 100.0, 0.001
    a, ta = timed(lambda: simulate(fd, keep_states=False))
    b, tb = timed(lambda: simulate_fused(fd))
    c, tc = timed(lambda: continuous_reference(fd, T, h))
    rtol = 1e-10
    d, td = timed(lambda: continuous_ode(fd, T, c["t"], method="Radau", rtol=rtol, atol=1e-12))
    err_d = max(np.abs(d["e"][i] - c["e"][i]).max() for i in c["e"])
    ab = max(np.abs(a.e[i] - b["e"][i]).max() for i in a.ids)
    print(f"Example 1, 100 s, dt = 1 ms ({a.steps:,} steps), {len(a.ids)} agents")
    print(f"  a. per-agent path (AgentStep)  {ta:8.2f} s  {a.steps / ta:10,.0f} steps/s")
    print(f"  b. fused whole-network path    {tb:8.2f} s  {a.steps / tb:10,.0f} steps/s   |a - b| = {ab:.1e}")
    print(f"  c. continuous reference (expm) {tc:8.2f} s  (exact up to rounding)")
    print(f"  d. solve_ivp Radau rtol={rtol:g}  {td:8.2f} s  max |e_Radau - e_expm| = {err_d:.1e}")
    print(f"  ratios: Radau / expm reference = {td / tc:.0f}x, Radau / fused = {td / tb:.0f}x, "
          f"Radau / per-agent = {td / ta:.1f}x, per-agent / fused = {ta / tb:.0f}x")
    print("  limits: (a) is Python overhead of ~10 small numpy calls per agent per step; (b) and (c) one "
          "matrix-vector product per step; (d) implicit steps on a stiff loop (observer gains ~1e4).")


if __name__ == "__main__":
    main()

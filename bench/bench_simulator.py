"""Simulator speed, measured side by side in one run (not a timed test).

    python bench/bench_simulator.py        (a minute or two)

Example 1, 100 s at dt = 1 ms (100,000 steps). Whole processes, as a user runs them:
  A. `cornet simulate ... --json`               the fused path (the default)
  B. `cornet simulate ... --json --agent-path`  every agent's own AgentStep (what a lockstep run executes)
  C. a process that designs the same scenario and integrates the paper's continuous closed loop
     with scipy solve_ivp (Radau, rtol 1e-10, atol 1e-12), sampled every 1 ms
each timed by wall clock and by its CPU time (user + sys, from the kernel's accounting of the
child: less sensitive to the other work on a shared machine). Inside this process, the
integration alone (design excluded):
  a. the fused path (coordinator.analysis.simulate.simulate_network)
  c. the continuous reference: expm per switching interval (accuracy yardstick for d)
  d. solve_ivp Radau on the continuous loop, as in C
  a' the fused path with every recorded quantity derived (what `cornet simulate` returns)
The issue's goals: C / A >= 10 (whole process) and d / a >= 100 (integration alone).

Every process here runs BLAS single-threaded, as `cornet` does by default (coordinator/cli.py):
the ratios compare the methods, not thread settings.
"""
from __future__ import annotations

import json
import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")          # as `cornet` runs (before numpy is imported)

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coordinator.analysis.reference import continuous_ode, continuous_reference, fused_states  # noqa: E402
from coordinator.analysis.simulate import simulate_network  # noqa: E402
from shared.design import design_fleet  # noqa: E402
from shared.scenario import load_scenario  # noqa: E402

SCENARIO = ROOT / "scenarios/paper-example-1.toml"
T, H, RTOL, ATOL = 100.0, 0.001, 1e-10, 1e-12


def radau_process() -> None:
    """Body of process C: load, design, integrate with Radau, print max |e| in the last 10 s."""
    fd = design_fleet(load_scenario(SCENARIO).with_overrides(dt=H, duration=T))
    t = np.arange(int(round(T / H)) + 1) * H
    d = continuous_ode(fd, T, t, method="Radau", rtol=RTOL, atol=ATOL)
    print(json.dumps({"max_abs_e_last_10s": float(max(np.abs(e[t >= T - 10]).max() for e in d["e"].values()))}))


def whole_process(args: list[str]) -> tuple[float, float, str]:
    """(wall s, CPU s of the child, stdout) of one process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    before = os.times()
    t = time.perf_counter()
    p = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t
    after = os.times()
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return wall, cpu, p.stdout


def timed(fn):
    """(result, wall s, CPU s of this process)."""
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def main():
    sim = ["-m", "coordinator.cli", "simulate", str(SCENARIO), "--dt", str(H), "--duration", str(T), "--json"]
    wA, cA, outA = whole_process(sim)
    wB, cB, outB = whole_process(sim + ["--agent-path"])
    wC, cC, outC = whole_process([__file__, "--radau-process"])
    docA, docB, docC = json.loads(outA), json.loads(outB), json.loads(outC)
    tailA = max(m["max_abs_e_tail"] for m in docA["agents"].values())
    tailB = max(m["max_abs_e_tail"] for m in docB["agents"].values())

    fd = design_fleet(load_scenario(SCENARIO).with_overrides(dt=H, duration=T))
    _, ta, ca = timed(lambda: fused_states(fd))
    a, ta2, ca2 = timed(lambda: simulate_network(fd))
    c, tc, cc = timed(lambda: continuous_reference(fd, T, H))
    d, td, cd = timed(lambda: continuous_ode(fd, T, c["t"], method="Radau", rtol=RTOL, atol=ATOL))
    err_d = max(np.abs(d["e"][i] - c["e"][i]).max() for i in c["e"])

    print(f"Example 1, {T:g} s at dt = {H * 1e3:g} ms ({a.steps:,} steps), {len(a.ids)} agents; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("whole processes                               wall       CPU   max|e| last 10 s")
    print(f"  A. cornet simulate (fused, default)     {wA:7.2f} s {cA:7.2f} s   {tailA:.1e} (exact design, at the samples)")
    print(f"  B. cornet simulate --agent-path         {wB:7.2f} s {cB:7.2f} s   {tailB:.1e}")
    print(f"  C. design + solve_ivp Radau rtol={RTOL:g} {wC:7.2f} s {cC:7.2f} s   "
          f"{docC['max_abs_e_last_10s']:.1e} (continuous design)")
    print(f"  ratios C / A: {wC / wA:.1f}x wall, {cC / cA:.1f}x CPU (goal >= 10x); "
          f"B / A: {wB / wA:.1f}x wall, {cB / cA:.1f}x CPU")
    print("integration alone (this process)     wall       CPU")
    print(f"  a. fused path (states)         {ta:8.3f} s {ca:8.3f} s  {a.steps / ca:12,.0f} steps/s of CPU")
    print(f"  a' fused path, all quantities  {ta2:8.3f} s {ca2:8.3f} s")
    print(f"  c. continuous reference (expm) {tc:8.3f} s {cc:8.3f} s  (exact up to rounding)")
    print(f"  d. solve_ivp Radau             {td:8.3f} s {cd:8.3f} s  max |e_Radau - e_expm| = {err_d:.1e}")
    print(f"  ratios d / a: {td / ta:.0f}x wall, {cd / ca:.0f}x CPU (goal >= 100x); d / a': {td / ta2:.0f}x wall, "
          f"{cd / ca2:.0f}x CPU; d / c: {cd / cc:.0f}x CPU")
    print("  A's wall time is mostly start-up: imports (numpy, scipy.linalg), the design and its certificate,")
    print("  the inter-sample ripple; B adds ~10 small numpy calls per agent per step; d takes implicit steps")
    print("  on a stiff loop (the paper's high-gain observer, gains ~1e4).")


if __name__ == "__main__":
    if sys.argv[1:] == ["--radau-process"]:
        radau_process()
    else:
        main()

"""Plants outside the agent, timed (docs/plants.md):

    python bench/bench_plant_process.py [--scenario FILE] [--lockstep-s 20] [--realtime-s 20] [--rounds 2]

1. lockstep steps/s of `cornet run` with plant processes (`--plants process`) versus in-agent
   plants, the two measured alternately in the same session (`rounds` times each), so the
   ratio is side by side on the same machine load;
2. realtime at the scenario's rate (Example 1: dt = 0.01 s, 100 Hz) with plant processes:
   the sensor-to-actuator latency p50 / p99 / max per plant (arrival of cmd(k) at the plant
   minus the sampling of meas[k], on the plant's clock), and the agents' counters.

Each figure comes from the run's own JSON document (`cornet run --json`).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", *args, "--json"], cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        raise SystemExit(f"cornet run {' '.join(args)} failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return json.loads(r.stdout)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="scenarios/paper-example-1.toml")
    p.add_argument("--lockstep-s", type=float, default=20.0, help="scenario seconds of each lockstep run")
    p.add_argument("--realtime-s", type=float, default=20.0, help="scenario (= wall) seconds of the realtime run")
    p.add_argument("--rounds", type=int, default=2)
    a = p.parse_args()
    rates = {"in-agent": [], "process": []}
    for _ in range(a.rounds):
        for kind in ("in-agent", "process"):
            extra = ["--plants", "process"] if kind == "process" else []
            doc = run(a.scenario, "--duration", str(a.lockstep_s), *extra)
            rates[kind].append(doc["steps_per_s"])
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"lockstep, {a.scenario}, {a.lockstep_s:g} s per run, {a.rounds} rounds alternating:")
    for k, v in rates.items():
        print(f"  {k:>9} plants: {', '.join(f'{x:.0f}' for x in v)} steps/s (median {med[k]:.0f})")
    print(f"  plant processes / in-agent: {med['process'] / med['in-agent']:.2f}")
    doc = run(a.scenario, "--duration", str(a.realtime_s), "--run-mode", "realtime", "--plants", "process")
    print(f"realtime, {a.scenario}, {a.realtime_s:g} s at dt = {doc['dt']:g} s ({1 / doc['dt']:.0f} Hz), plant processes:")
    for i, pl in sorted(doc["plants"].items()):
        lat = pl["latency"]
        print(f"  plant {i}: sensor-to-actuator p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms, "
              f"max {lat['max_ms']:.2f} ms over {lat['samples']} steps; late commands {pl['late']}, "
              f"overruns {pl['overruns']}")
    for i, ag in sorted(doc["agents"].items()):
        print(f"  agent {i}: steps {ag['steps']}, overruns {ag['overruns']}, measurements older than k "
              f"{ag.get('plant_older', 0)}, lost {ag['plant_lost']}, tail |e| {ag['max_abs_e_tail']:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

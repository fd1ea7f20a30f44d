"""Recorder throughput, and what recording adds to an in-process lockstep run.

    /tmp/venv/bin/python bench/bench_recorder.py [--steps 20000] [--agents 3]

1. Throughput: a synthetic fleet's telemetry (random values, every step of every agent and
   of the leader) fed to `FleetRecorder` writing an .rrd file, timed from the first sample
   to the end of `close()` (file complete). A "scalar sample" is one float that ends up in
   the recording: per agent sample y_d, yhat, u, e, |estimate error| and its components;
   per leader sample y_d0. Goal: at least 100,000 per second.
2. In-process overhead: the reference simulator (one process, no messages) on Example 1,
   alone and followed by feeding the recorder step by step; best of 3 each. An upper bound:
   the loop costs only ~50 us a step, so the recorder's ~20 us a step weighs far more here
   than in a real run.
3. Fleet overhead (the issue's figure, goal at most 10 %): `cornet run` of Example 1 in
   lockstep over Zenoh on loopback, with and without `--rrd`, alternated `--repeats` times;
   the run's own `wall_s` (stepping) and `wall_total_s` (including startup and closing the
   file), medians. Skip with --no-fleet.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from coordinator.record.record_sim import feed_simulation  # noqa: E402
from coordinator.record.harness import _feed_synthetic, synthetic_fleet  # noqa: E402
from coordinator.record.recorder import FleetRecorder  # noqa: E402
from coordinator.analysis.simulate import simulate  # noqa: E402


def scalars_per_step(fleet) -> int:
    n = fleet.leader.C0.shape[0]
    for b in fleet.agents.values():
        n += 2 * b.p2 + b.m + b.Ds.shape[0] + 1 + b.W.shape[0]
    return n


def throughput(steps: int, n_agents: int, batch_steps: int) -> tuple[float, float, int]:
    fleet = synthetic_fleet(n_agents)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.rrd")
        rec = FleetRecorder(fleet, "bench", rrd=path, batch_steps=batch_steps)
        # _feed_synthetic draws random numbers as well; time the drawing alone and subtract it
        t0 = time.perf_counter()
        _feed_synthetic(rec, fleet, steps, rate=0.0)
        rec.close()
        t_total = time.perf_counter() - t0
        size = os.path.getsize(path)

    class _Null:
        def add_leader_sample(self, k, x0): pass
        def add_agent_sample(self, *a): pass
        def event(self, *a): pass
    t0 = time.perf_counter()
    _feed_synthetic(_Null(), fleet, steps, rate=0.0)
    t_gen = time.perf_counter() - t0
    n = steps * scalars_per_step(fleet)
    return n / (t_total - t_gen), t_total - t_gen, size


def overhead(steps: int, batch_steps: int, repeats: int = 3) -> tuple[float, float] | None:
    try:
        from shared.design import design_fleet
        from shared.scenario import load_scenario
    except ImportError:
        return None
    root = os.path.join(os.path.dirname(__file__), "..")
    fleet = design_fleet(load_scenario(os.path.join(root, "scenarios", "paper-example-1.toml")))
    bare, rec_t = [], []
    with tempfile.TemporaryDirectory() as d:
        for r in range(repeats):
            t0 = time.perf_counter()
            res = simulate(fleet, steps=steps)
            bare.append(time.perf_counter() - t0)
            rec = FleetRecorder(fleet, f"bench-{r}", rrd=os.path.join(d, f"x{r}.rrd"), batch_steps=batch_steps)
            t0 = time.perf_counter()
            res = simulate(fleet, steps=steps)
            feed_simulation(fleet, res, rec)        # closes rec
            rec_t.append(time.perf_counter() - t0)
    return min(bare), min(rec_t)


def fleet_overhead(duration: float, repeats: int) -> dict | None:
    root = os.path.join(os.path.dirname(__file__), "..")
    scen = os.path.join(root, "scenarios", "paper-example-1.toml")
    out: dict[str, list[tuple[float, float]]] = {"bare": [], "rrd": []}
    with tempfile.TemporaryDirectory() as d:
        for r in range(repeats):
            for mode in ("bare", "rrd"):
                cmd = [sys.executable, "-m", "coordinator.cli", "run", scen, "--duration", str(duration), "--json"]
                if mode == "rrd":
                    cmd += ["--rrd", os.path.join(d, f"run{r}.rrd")]
                res = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=900)
                if res.returncode != 0:
                    print(f"cornet run failed ({res.returncode}): {res.stderr[-400:]}", file=sys.stderr)
                    return None
                doc = json.loads(res.stdout)
                out[mode].append((doc["wall_s"], doc["wall_total_s"]))
    med = {m: (statistics.median(v[0] for v in out[m]), statistics.median(v[1] for v in out[m])) for m in out}
    med["steps"] = int(round(duration / 0.01))
    return med


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--batch-steps", type=int, default=500)
    p.add_argument("--no-fleet", action="store_true", help="skip the `cornet run` measurement")
    p.add_argument("--fleet-duration", type=float, default=100.0, help="seconds of Example 1 per `cornet run`")
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    rate, t, size = throughput(a.steps, a.agents, a.batch_steps)
    fleet = synthetic_fleet(a.agents)
    print(f"recorder throughput: {a.steps} steps x {a.agents} agents, {scalars_per_step(fleet)} scalars/step, "
          f"batch {a.batch_steps}: {t:.3f} s -> {rate:,.0f} scalar samples/s "
          f"({a.steps * (a.agents + 1) / t:,.0f} telemetry samples/s), file {size / 1e6:.1f} MB  "
          f"[goal >= 100,000: {'ok' if rate >= 1e5 else 'MISSED'}]")
    ov = overhead(a.steps, a.batch_steps)
    if ov is None:
        print("lockstep overhead: skipped (shared.design not available yet)")
    else:
        bare, with_rec = ov
        pct = 100 * (with_rec - bare) / bare
        print(f"lockstep overhead (Example 1, {a.steps} steps, in-process loop, best of 3): "
              f"{bare:.3f} s bare, {with_rec:.3f} s recording -> +{pct:.1f} %  "
              f"(recorder ~{1e6 * (with_rec - bare) / a.steps:.0f} us/step)")
    if not a.no_fleet:
        fo = fleet_overhead(a.fleet_duration, a.repeats)
        if fo is None:
            print("fleet overhead: cornet run failed")
        else:
            (b1, b2), (r1, r2) = fo["bare"], fo["rrd"]
            p1, p2 = 100 * (r1 - b1) / b1, 100 * (r2 - b2) / b2
            print(f"fleet overhead (cornet run, Example 1 lockstep, {fo['steps']} steps, median of {a.repeats}): "
                  f"stepping {b1:.2f} s bare, {r1:.2f} s with --rrd -> {p1:+.1f} %; "
                  f"total {b2:.2f} s / {r2:.2f} s -> {p2:+.1f} %  [goal <= 10 %: {'ok' if p1 <= 10 else 'MISSED'}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())

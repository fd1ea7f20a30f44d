"""`cornet sweep` on a LocalCluster of 2 workers against the same jobs one after another in one
process (`cornet sweep --serial`), side by side: 200 Example 1 simulations (noise_std 1e-4,
1e-3, 1e-2 x 40 seeds, and mismatch 1 %, 5 % x 40 seeds), each `cornet sweep` a process of
its own, timed from its start to its exit (imports, the cluster's start, the table, the
summary and the figures included), each in a fresh output directory (nothing is resumed).

    python bench/bench_sweep.py                  # duration 40 s per job (4000 steps), once
    python bench/bench_sweep.py --duration 100 --repeat 2

Prints both wall times, the CPU time of each sweep with its workers (getrusage of the reaped
children) and the ratio of the wall times (goal: <= 0.6), and checks that the two tables are
the same (every column but wall_s of every job equal, exactly; NaN equal to NaN).

Measured on 24-25 December 2026 on this 2-core machine, shared with a CI rehearsal (a lockstep
fault suite: coordinator and agent processes) and another engineer's work; load averages from
os.getloadavg / uptime. On the branch before its rebase onto main 29dd9a9:

    --duration 40, 00:41-00:44 UTC, load 2.3 at the start, 5.0 at the end:
      serial 84.1 s, LocalCluster of 2 workers 70.0 s: 0.83x
    --duration 100 --repeat 2, 00:46-01:01 UTC, load 1.8 at the start, 3.3-3.7 between, 6.4 at the end:
      serial 213.9 s, 2 workers 190.5 s: 0.89x;  serial 209.7 s, 2 workers 245.9 s: 1.17x
    --duration 40, 01:05-01:08 UTC, load 5.2 at the start, 3.6 after serial, 6.3 after Dask:
      serial 100.0 s wall, 95.5 s CPU;  2 workers 91.4 s wall, 94.7 s CPU: 0.91x

and rebased on main 29dd9a9 (the executed design; the same jobs otherwise):

    --duration 40, 01:13-01:17 UTC, load 5.1 at the start, 4.2 after serial, 3.2 after Dask:
      serial 117.6 s wall, 101.5 s CPU;  2 workers 83.9 s wall, 120.7 s CPU: 0.71x
    --duration 40, 01:17-01:20 UTC, load 3.2 at the start, 3.5 after serial, 3.3 after Dask:
      serial 108.2 s wall, 105.1 s CPU;  2 workers 82.8 s wall, 130.2 s CPU: 0.76x

Tables identical in every round but the first, which printed False when this script still
compared with pyarrow's Table.equals, for which NaN != NaN (no convergence time within 40 s:
NaN in both tables); with NaN equal to NaN every later round's tables are identical.

The goal (<= 0.6x) was not met here. The Dask run used 1.0-1.6 cores on average (CPU time over
wall time) where the serial one used 0.86-0.97: the rest of the 2 cores went to the other load
(load 3-6). Its CPU time was the serial run's (-1 %) in one round and 19-24 % more in the
last two (the workers' own start and imports, the scheduler, and jobs running slower when both
cores are busy: not separated here). On an idle machine the wall time would be about the CPU
time over 2 plus the cluster's start against the serial CPU time, 0.50-0.62x by these
figures: inferred, and then measured on a quiet machine (nothing else running), main 4dd4fce:

    --duration 40, 01:44-01:47 UTC 25 Dec 2026, load 0.4 at the start, 0.9 after serial, 1.7 after Dask:
      serial 107.7 s wall, 107.6 s CPU;  2 workers 54.9 s wall, 105.0 s CPU: 0.51x (goal <= 0.6x met);
      tables identical
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EX1 = ROOT / "scenarios" / "paper-example-1.toml"

STUDY = """[study]
name = "bench-sweep"
scenario = "{scenario}"
job = "simulate"
metrics = ["final_abs_e", "tail_abs_e", "convergence_time", "peak_abs_u", "decay_rate"]

[set]
"time.duration" = {duration}

[[grid]]
"plant.noise_std" = [1e-4, 1e-3, 1e-2]
"plant.seed" = {{ range = [1, 40] }}

[[grid]]
"plant.mismatch" = [0.01, 0.05]
"plant.seed" = {{ range = [1, 40] }}
"""


def _cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)     # every reaped descendant: the workers too
    return ru.ru_utime + ru.ru_stime


def run(study: Path, out: Path, *mode: str) -> float:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0, c0 = time.perf_counter(), _cpu()
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "sweep", str(study), "--out", str(out), "--quiet",
                        "--no-figures", *mode], env=env, cwd=ROOT, capture_output=True, text=True, timeout=3600)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    if r.returncode != 0:
        sys.exit(f"cornet sweep {' '.join(mode)} failed ({r.returncode}):\n{r.stderr}")
    print(f"  {' '.join(mode):<12} {wall:7.1f} s wall, {cpu:7.1f} s CPU (this sweep and its workers), "
          f"load {os.getloadavg()[0]:.1f} after   ({r.stdout.splitlines()[0]})", flush=True)
    return wall


def same_tables(a: Path, b: Path) -> bool:
    """Every column but wall_s equal, cell by cell and exactly; NaN (a metric a job does not
    have: no convergence time within the run) equals NaN (pyarrow's Table.equals says not)."""
    import math

    import pyarrow.parquet as pq
    ta, tb = pq.read_table(a / "results.parquet"), pq.read_table(b / "results.parquet")
    if ta.schema != tb.schema or ta.num_rows != tb.num_rows:
        return False
    same = lambda x, y: x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
    return all(all(same(x, y) for x, y in zip(ta[c].to_pylist(), tb[c].to_pylist()))
               for c in ta.column_names if c != "wall_s")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=40.0, help="seconds simulated per job (default 40)")
    p.add_argument("--repeat", type=int, default=1, help="measure this many times, alternating (default 1)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        study = Path(tmp) / "study.toml"
        study.write_text(STUDY.format(scenario=EX1, duration=args.duration))
        ratios = []
        for k in range(args.repeat):
            print(f"round {k + 1}: 200 jobs of Example 1, {args.duration:g} s each", flush=True)
            serial = run(study, Path(tmp) / f"serial-{k}", "--serial")
            dask = run(study, Path(tmp) / f"dask-{k}", "--workers", str(args.workers))
            same = same_tables(Path(tmp) / f"serial-{k}", Path(tmp) / f"dask-{k}")
            ratios.append(dask / serial)
            print(f"  LocalCluster of {args.workers} workers / one process: {dask:.1f} s / {serial:.1f} s = "
                  f"{dask / serial:.2f}x (goal <= 0.6x); tables identical: {same}", flush=True)
            if not same:
                return 1
    if len(ratios) > 1:
        print(f"ratios: {', '.join(f'{r:.2f}' for r in ratios)}; best {min(ratios):.2f}x")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())

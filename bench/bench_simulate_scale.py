"""`cornet simulate` against the fleet size (not a test):

    python bench/bench_simulate_scale.py [--sizes 3,10,30,100,300,1000] [--duration 10]

For each N, a generated fleet (tests/scenario_util.py generated_fleet: Example 1's three
plant types in turn, a chain and a star from the leader switched every 2 s) run for
--duration s at dt = 10 ms by `cornet simulate --json`, the default (fused) path and
`--agent-path` side by side in one run: the whole process's wall time and peak RSS
(os.wait4), and the simulation's own time (`wall_time_s` of the JSON document, design
excluded), with the ratio per-agent / fused. Prints the machine's load (os.getloadavg)
before each size. Every child is bounded by --timeout s.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from scenario_util import generated_fleet  # noqa: E402
from shared.toml_out import dumps  # noqa: E402


def run(path: Path, extra: list[str], timeout: float) -> dict:
    out = tempfile.TemporaryFile("w+")
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "simulate", str(path), "--json", *extra], cwd=ROOT,
                         stdout=out, stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = t0 + timeout
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.perf_counter() > deadline:
            p.kill()
            pid, status, ru = os.wait4(p.pid, 0)
            return {"wall": float("nan"), "rss_mb": float("nan"), "sim": float("nan"), "status": "timeout"}
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    out.seek(0)
    try:
        doc = json.loads(out.read())
    except ValueError:
        doc = {}
    return {"wall": wall, "rss_mb": ru.ru_maxrss / 1024, "sim": doc.get("wall_time_s", float("nan")),
            "path": doc.get("path"), "status": os.waitstatus_to_exitcode(status)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="3,10,30,100,300,1000")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--timeout", type=float, default=900.0)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s]
    print(f"cornet simulate, generated fleets, {args.duration:g} s at dt = 10 ms "
          f"({int(round(args.duration / 0.01))} steps)")
    print(f"{'N':>5} {'load':>5} | {'fused: whole s':>14} {'sim s':>7} {'RSS MB':>7} | {'agent: whole s':>14} "
          f"{'sim s':>7} {'RSS MB':>7} | {'whole x':>7} {'sim x':>7}")
    with tempfile.TemporaryDirectory() as d:
        for n in sizes:
            doc = generated_fleet(n)
            doc["time"]["duration"] = args.duration
            path = Path(d) / f"gen-{n}.toml"
            path.write_text(dumps(doc))
            load = os.getloadavg()[0]
            f = run(path, [], args.timeout)
            a = run(path, ["--agent-path"], args.timeout)
            bad = [r["status"] for r in (f, a) if r["status"] != 0]
            print(f"{n:5d} {load:5.1f} | {f['wall']:14.2f} {f['sim']:7.3f} {f['rss_mb']:7.0f} | {a['wall']:14.2f} "
                  f"{a['sim']:7.3f} {a['rss_mb']:7.0f} | {a['wall'] / f['wall']:7.2f} {a['sim'] / f['sim']:7.1f}"
                  + (f"  status {bad}" if bad else "") + (f"  path {f['path']}" if f["path"] != "fused" else ""),
                  flush=True)
    print(f"load at the end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

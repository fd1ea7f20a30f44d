"""Memory growth of a long realtime run (not a test):

    python bench/bench_memory.py [--scenario FILE] [--duration 1800] [--every 30] [--bisect WHAT]

Starts ``cornet run SCENARIO --run-mode realtime --duration D --json`` (nothing written to
runs/), samples the resident set size (VmRSS of /proc/PID/status) of every child process
(coordinator, leader, agents) every `--every` seconds, and prints per process: RSS at the
first sample after warm-up, at the end, and the least-squares slope in KB/s over the
samples after warm-up (the first 10 % of the run: imports, Zenoh start-up, first batches),
with its standard error, so that a slope within noise is shown as such.

--bisect WHAT (comma list) runs the fleet with one part of cornet swapped in every process
(bench/memory_bisect/sitecustomize.py: plain_telemetry, plain_history), to find which part
grows; run it beside a run without it and compare the slopes.

Bounded: the run is stopped (SIGINT, then SIGKILL of its process group) at D + 120 s at
the latest, and on Ctrl-C. Only the processes this script started are signalled.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def role(pid: int) -> str:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "?"
    argv = [a.decode(errors="replace") for a in argv if a]
    if "coordinator.cli" in argv:
        cmd = argv[argv.index("coordinator.cli") + 1]
        if cmd == "agent" and "--id" in argv:
            return f"agent-{argv[argv.index('--id') + 1]}"
        return cmd
    return Path(argv[0]).name if argv else "?"


def slope(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y(t) and its standard error."""
    if len(t) < 3:
        return float("nan"), float("nan")
    A = np.stack([t - t.mean(), np.ones_like(t)], axis=1)
    coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ coef
    s2 = float(resid @ resid) / (len(t) - 2)
    se = (s2 / float(((t - t.mean()) ** 2).sum())) ** 0.5
    return float(coef[0]), se


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper-example-1.toml"))
    ap.add_argument("--duration", type=float, default=1800.0)
    ap.add_argument("--every", type=float, default=30.0)
    ap.add_argument("--json-out", metavar="FILE", help="also write the samples as JSON")
    ap.add_argument("--bisect", default="", help="parts swapped (bench/memory_bisect/sitecustomize.py)")
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    if args.bisect:
        env.update(PYTHONPATH=f"{ROOT / 'bench' / 'memory_bisect'}{os.pathsep}{ROOT}", CORNET_BISECT=args.bisect)
    cmd = [sys.executable, "-m", "coordinator.cli", "run", args.scenario, "--run-mode", "realtime",
           "--duration", str(args.duration), "--json"]
    t_start = time.monotonic()
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         start_new_session=True)
    samples: dict[str, list[tuple[float, int]]] = {}
    deadline = t_start + args.duration + 120.0
    try:
        while p.poll() is None and time.monotonic() < deadline:
            t = time.monotonic() - t_start
            for c in children(p.pid):
                kb = rss_kb(c)
                if kb is not None:
                    samples.setdefault(role(c), []).append((t, kb))
            print(f"t = {t:7.0f} s  " + "  ".join(f"{r} {v[-1][1] / 1024:.1f}MB" for r, v in sorted(samples.items())),
                  flush=True)
            time.sleep(args.every)
    except KeyboardInterrupt:
        pass
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    out, err = p.communicate()
    try:
        res = json.loads(out)
        overruns = {a: r["overruns"] for a, r in res["agents"].items()}
        print(f"run finished: status {p.returncode}, overruns per agent {overruns}, "
              f"wall {res.get('wall_total_s', float('nan')):.0f} s")
    except (ValueError, KeyError):
        print(f"run status {p.returncode}; stderr tail:\n{err.decode(errors='replace')[-1500:]}")
    warm = 0.1 * args.duration
    print(f"\n{'process':<13} {'RSS after warm-up':>18} {'RSS at end':>11} {'slope KB/s':>11} {'+-':>7} "
          f"{'KB/h at slope':>13}")
    for r, v in sorted(samples.items()):
        a = np.array(v, float)
        a = a[a[:, 0] >= warm] if (a[:, 0] >= warm).sum() >= 3 else a
        s, se = slope(a[:, 0], a[:, 1])
        print(f"{r:<13} {a[0, 1] / 1024:15.1f} MB {a[-1, 1] / 1024:8.1f} MB {s:11.3f} {se:7.3f} {s * 3600:13.0f}")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(samples))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Memory growth of a long realtime run (not a test):

    python bench/bench_memory.py [--scenario FILE] [--duration 1800] [--every 30] [--warmup 600]
                                 [--summary FILE] [--bisect WHAT]

Starts ``cornet run SCENARIO --run-mode realtime --duration D --json`` (nothing written to
runs/), samples the resident set size (VmRSS of /proc/PID/status) of every child process
(coordinator, leader, agents) every `--every` seconds, and prints per process: RSS at the
first sample after warm-up, at the end, and the least-squares slope in KB/s over the
samples after warm-up (`--warmup` s, default 600 or a tenth of a shorter run: imports,
Zenoh start-up, first batches, the bounded sets of edge token keys filling), with its
standard error, so that a slope within noise is shown as such, and in MB/day.

It joins the fleet with a Zenoh session of its own (`cornet run -e`, a listener on a free
loopback port) and counts the edge token keys (@cornet_lv/<fleet>/edge/...) it sees: the
unique keys and the PUTs, at every sample (bounded by R per edge, shared/edge_slots.py).
--summary FILE writes all of it as JSON at the end (with the load average at the start and
the end).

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
import zenoh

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
    ap.add_argument("--warmup", type=float, default=None, help="s excluded from the slopes (default 600, "
                    "or a tenth of a run shorter than 1,200 s)")
    ap.add_argument("--summary", metavar="FILE", help="write the slopes (KB/s, MB/day) and token counts as JSON")
    ap.add_argument("--bisect", default="", help="parts swapped (bench/memory_bisect/sitecustomize.py)")
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    if args.bisect:
        env.update(PYTHONPATH=f"{ROOT / 'bench' / 'memory_bisect'}{os.pathsep}{ROOT}", CORNET_BISECT=args.bisect)
    sys.path.insert(0, str(ROOT))
    from coordinator.launch.supervisor import free_ports
    fleet = f"mem{os.getpid()}"
    watch = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps([watch]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    tok_keys: set[str] = set()
    tok = {"puts": 0}

    def on_token(smp):
        if smp.kind == zenoh.SampleKind.PUT:
            tok_keys.add(str(smp.key_expr))
            tok["puts"] += 1

    lv_sub = session.liveliness().declare_subscriber(f"@cornet_lv/{fleet}/edge/**", on_token, history=True)
    token_samples: list[tuple[float, int, int]] = []
    load_start = os.getloadavg()
    cmd = [sys.executable, "-m", "coordinator.cli", "run", args.scenario, "--run-mode", "realtime",
           "--duration", str(args.duration), "--json", "--fleet", fleet, "-e", watch]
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
            token_samples.append((t, len(tok_keys), tok["puts"]))
            print(f"t = {t:7.0f} s  " + "  ".join(f"{r} {v[-1][1] / 1024:.1f}MB" for r, v in sorted(samples.items()))
                  + f"  edge token keys {len(tok_keys)} (PUTs {tok['puts']})", flush=True)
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
    lv_sub.undeclare()
    session.close()
    warm = args.warmup if args.warmup is not None else (600.0 if args.duration >= 1200 else 0.1 * args.duration)
    print(f"\n{'process':<13} {'RSS after warm-up':>18} {'RSS at end':>11} {'slope KB/s':>11} {'+-':>7} "
          f"{'KB/h at slope':>13} {'MB/day':>8}")
    procs = {}
    for r, v in sorted(samples.items()):
        a = np.array(v, float)
        a = a[a[:, 0] >= warm] if (a[:, 0] >= warm).sum() >= 3 else a
        s, se = slope(a[:, 0], a[:, 1])
        print(f"{r:<13} {a[0, 1] / 1024:15.1f} MB {a[-1, 1] / 1024:8.1f} MB {s:11.3f} {se:7.3f} {s * 3600:13.0f} "
              f"{s * 86400 / 1024:8.1f}")
        procs[r] = {"rss_after_warmup_mb": a[0, 1] / 1024, "rss_end_mb": a[-1, 1] / 1024, "slope_kb_s": s,
                    "slope_se_kb_s": se, "mb_per_day": s * 86400 / 1024, "samples_after_warmup": len(a)}
    ts = [x for x in token_samples if x[0] >= warm]
    print(f"edge token keys seen: {len(tok_keys)} unique, {tok['puts']} PUTs"
          + (f" ({ts[0][1]} unique after warm-up, at {ts[0][0]:.0f} s)" if ts else ""))
    if args.summary:
        Path(args.summary).write_text(json.dumps({
            "command": sys.argv, "scenario": args.scenario, "duration_s": args.duration, "warmup_s": warm,
            "run_status": p.returncode, "load_start": load_start, "load_end": os.getloadavg(),
            "processes": procs, "token_keys_unique": len(tok_keys), "token_puts": tok["puts"],
            "token_samples": token_samples}, indent=1))
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(samples))
    return 0


if __name__ == "__main__":
    sys.exit(main())

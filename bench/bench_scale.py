"""Fleet scale figures (not a test): python bench/bench_scale.py [--sizes 10,50,100,200] [--realtime]
[--realtime-shape hosts|routed|mesh] (`--sizes "" --realtime`: the realtime run alone)

For N generated agents (Example 1's plant types; chain / star switched every 2 s, as the
20-agent bench) and three shapes of the same fleet, side by side in one run:

    mesh      one process per agent (`cornet agent`), a full mesh of links
    hosts     hosts of 25 agents (`cornet host`), a full mesh of the hosts
    routed    hosts of 25 behind min(4, hosts) routers (`--topology routed --hosts 4`)

it measures lockstep steps/s (the coordinator's, first grant to the end), launch to the
first step (`cornet run` start to the coordinator's first grant) and the peak total RSS of
every process of the fleet (sampled from /proc every 0.2 s). With --realtime it also runs
100 agents in hosts of 25 behind 4 routers at 100 Hz for 60 s and counts overruns; with
--cost N, N agents in one host against `simulate` of the same fleet (the math alone).
Writes bench/scale.png (the growth curves) and prints a markdown table for docs/runtime.md.

With --goals (issue 22's rows only, nothing else run): 100 agents in hosts of 25 (--duration
s) and 1,000 agents in 4 hosts of 250 (--goals-duration s, 2 by default: one run is bounded
by the launch plan's budget), each beside `cornet simulate --agent-path` of the same fleet
and duration (the math alone, one process): launch to first step, lockstep steps/s, total
RSS, simulate steps/s and the ratio, with the load average before each run.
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

HOST = 25
SHAPES = {
    "mesh": lambda n: [],
    "hosts": lambda n: ["--agents-per-process", str(HOST)],
    "routed": lambda n: ["--agents-per-process", str(HOST), "--topology", "routed",
                         "--hosts", str(min(4, -(-n // HOST)))],
}


def _tree(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for t in os.listdir(f"/proc/{p}/task"):
                todo += [int(c) for c in Path(f"/proc/{p}/task/{t}/children").read_text().split()]
        except OSError:
            continue
    return out


def _rss(pids) -> int:
    total = 0
    for p in pids:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) * 1024
        except OSError:
            continue
    return total


def run(scenario: Path, extra: list[str], timeout: float) -> dict:
    """One `cornet run --json`: its result document plus the peak RSS of the whole tree."""
    # output to files, not pipes: a 200-agent result document is larger than a pipe's buffer
    out_f, err_f = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
    p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", str(scenario), "--json", *extra],
                         cwd=ROOT, stdout=out_f, stderr=err_f, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    peak, t_end = 0, time.monotonic() + timeout
    while p.poll() is None:
        peak = max(peak, _rss(_tree(p.pid)))
        if time.monotonic() > t_end:
            p.terminate()
            p.wait(timeout=30)
            return {"error": f"no result within {timeout:.0f} s"}
        time.sleep(0.2)
    out_f.seek(0)
    err_f.seek(0)
    out, err = out_f.read(), err_f.read()
    if p.returncode != 0 or not out.strip():
        return {"error": (err.strip().splitlines() or ["?"])[-1][:120]}
    doc = json.loads(out)
    doc["rss_peak"] = peak
    return doc


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,50,100,200")
    ap.add_argument("--duration", type=float, default=10.0, help="scenario seconds per run (100 steps/s)")
    ap.add_argument("--mesh-max", type=int, default=200, help="largest N run with one process per agent")
    ap.add_argument("--timeout", type=float, default=400.0, help="seconds per run before it counts as failed")
    ap.add_argument("--realtime", action="store_true", help="also 100 agents realtime at 100 Hz for 60 s")
    ap.add_argument("--realtime-shape", choices=list(SHAPES), default="hosts",
                    help="the realtime run's layout (default: hosts of 25, issue 22's goal)")
    ap.add_argument("--json", metavar="FILE", help="write every figure to FILE")
    ap.add_argument("--cost", type=int, default=0, metavar="N", help="also N agents in ONE host vs `simulate` "
                    "of the same fleet in this process (the math alone): steps/s side by side")
    ap.add_argument("--replot", metavar="FILE", help="only redraw bench/scale.png from a --json FILE")
    ap.add_argument("--goals", action="store_true", help="only issue 22's rows: 100 agents in hosts of 25 and "
                    "1,000 in 4 hosts, each beside `cornet simulate --agent-path` of the same fleet")
    ap.add_argument("--goals-duration", type=float, default=2.0, help="scenario seconds of the 1,000-agent run")
    args = ap.parse_args()
    if args.replot:
        plot(json.loads(Path(args.replot).read_text())["rows"], ROOT / "bench" / "scale.png")
        return 0
    if args.goals:
        return goals(args)
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]       # --sizes "": no lockstep rows
    tmp = Path(tempfile.mkdtemp(prefix="cornet-scale-"))
    rows = []
    print(f"load average before: {os.getloadavg()}", flush=True)
    for n in sizes:
        scen = tmp / f"fleet-{n}.toml"
        scen.write_text(dumps(generated_fleet(n)))
        for shape, extra in SHAPES.items():
            if shape == "mesh" and n > args.mesh_max:
                rows.append({"n": n, "shape": shape, "error": f"not run (--mesh-max {args.mesh_max})"})
                continue
            doc = run(scen, ["--duration", str(args.duration), *extra(n)], args.timeout)
            row = {"n": n, "shape": shape, "procs": (n if shape == "mesh" else -(-n // HOST))}
            if "error" in doc:
                row["error"] = doc["error"]
            else:
                row.update(steps_per_s=doc["steps_per_s"], launch_s=doc.get("launch_to_first_step_s"),
                           rss_mb=doc["rss_peak"] / 2**20, stale=doc["stale"], died=doc["died"])
            rows.append(row)
            print(json.dumps(row), flush=True)
    cost = None
    if args.cost:       # co-hosted per-step cost vs the math alone, side by side
        n = args.cost
        scen = tmp / f"fleet-{n}.toml"
        scen.write_text(dumps(generated_fleet(n)))
        from coordinator.analysis.simulate import simulate
        from shared.design import design_fleet
        from shared.scenario import load_scenario
        fd = design_fleet(load_scenario(scen).with_overrides(duration=args.duration))
        t = time.perf_counter()
        simulate(fd, keep_states=False)
        sim_rate = fd.scenario.duration / fd.scenario.dt / (time.perf_counter() - t)
        doc = run(scen, ["--duration", str(args.duration), "--agents-per-process", str(n)], args.timeout)
        cost = {"n": n, "simulate_steps_per_s": sim_rate, "host_steps_per_s": doc.get("steps_per_s"),
                "ratio": (doc["steps_per_s"] / sim_rate) if doc.get("steps_per_s") else None}
        print(json.dumps({"cost": cost}), flush=True)
    rt = None
    if args.realtime:
        scen = tmp / "fleet-100.toml"
        scen.write_text(dumps(generated_fleet(100)))
        load = os.getloadavg()[0]
        doc = run(scen, ["--run-mode", "realtime", "--duration", "60", *SHAPES[args.realtime_shape](100)], 300)
        if "error" not in doc:
            over = sum(a["overruns"] for a in doc["agents"].values()) + doc["leader"].get("overruns", 0)
            worst = max(doc["agents"].items(), key=lambda kv: kv[1]["overruns"])
            rt = {"shape": args.realtime_shape, "overruns": over, "steps": 101 * doc["steps"],
                  "rate": over / (101 * doc["steps"]), "worst_agent": int(worst[0]),
                  "worst_overruns": worst[1]["overruns"], "late": doc.get("late"), "stale": doc["stale"],
                  "rss_mb": doc["rss_peak"] / 2**20, "load_before": load, "load_after": os.getloadavg()[0],
                  "max_final_abs_e": max((a.get("final_abs_e") or 0.0) for a in doc["agents"].values())}
        else:
            rt = doc
        print(json.dumps({"realtime_100": rt}), flush=True)
    print(f"load average after: {os.getloadavg()}")
    print("\n| N | shape | processes | lockstep steps/s | launch to first step (s) | total RSS (MB) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['n']} | {r['shape']} | {r.get('procs', '')} | {r['error']} | | |")
        else:
            print(f"| {r['n']} | {r['shape']} | {r['procs']} | {r['steps_per_s']:.0f} | {r['launch_s']:.1f} | "
                  f"{r['rss_mb']:.0f} |")
    ok = {(r["n"], r["shape"]): r for r in rows if "error" not in r}
    hs = sorted(n for (n, s) in ok if s == "hosts")
    if len(hs) >= 2:
        a, b = hs[-2], hs[-1]
        print(f"\nmarginal RSS per co-hosted agent (hosts, N {a} -> {b}): "
              f"{(ok[(b, 'hosts')]['rss_mb'] - ok[(a, 'hosts')]['rss_mb']) / (b - a):.2f} MB")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "realtime_100": rt, "cost": cost}, indent=1))
    if rows:            # --sizes "" (a realtime run only) leaves the plot of the last lockstep rows
        plot(rows, ROOT / "bench" / "scale.png")
    return 0


def simulate_rate(scenario: Path, duration: float, timeout: float) -> dict:
    """`cornet simulate --agent-path --json` of the scenario: its steps/s (the simulation's
    own time, `wall_time_s`: design excluded)."""
    out_f = tempfile.TemporaryFile("w+")
    p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "simulate", str(scenario), "--agent-path", "--json",
                          "--duration", str(duration)], cwd=ROOT, stdout=out_f, stderr=subprocess.DEVNULL,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        return {"error": f"simulate: no result within {timeout:.0f} s"}
    out_f.seek(0)
    try:
        doc = json.loads(out_f.read())
    except ValueError:
        return {"error": f"simulate exited {p.returncode} without a document"}
    return {"steps_per_s": doc["steps"] / doc["wall_time_s"], "wall_s": doc["wall_time_s"]}


def goals(args) -> int:
    """Issue 22's two fleet rows, each run beside simulate --agent-path of the same fleet."""
    tmp = Path(tempfile.mkdtemp(prefix="cornet-goals-"))
    rows = []
    for n, per, dur in ((100, 25, args.duration), (1000, 250, args.goals_duration)):
        scen = tmp / f"fleet-{n}.toml"
        scen.write_text(dumps(generated_fleet(n)))
        load = os.getloadavg()
        doc = run(scen, ["--duration", str(dur), "--agents-per-process", str(per)], args.timeout)
        load_sim = os.getloadavg()
        sim = simulate_rate(scen, dur, args.timeout)
        row = {"n": n, "hosts": -(-n // per), "per_host": per, "steps": int(round(dur / 0.01)),
               "load_run": load[0], "load_sim": load_sim[0]}
        if "error" in doc:
            row["error"] = doc["error"]
        else:
            row.update(steps_per_s=doc["steps_per_s"], launch_s=doc.get("launch_to_first_step_s"),
                       rss_mb=doc["rss_peak"] / 2**20, stale=doc["stale"], died=doc["died"])
        row["simulate"] = sim
        rows.append(row)
        print(json.dumps(row), flush=True)
    print("\n| agents | hosts | steps | load (1 min) | launch to first step (s) | lockstep steps/s | total RSS (MB) "
          "| simulate --agent-path steps/s | lockstep / simulate |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        sim = r["simulate"].get("steps_per_s")
        simt = f"{sim:.0f}" if sim else r["simulate"].get("error", "")
        if "error" in r:
            print(f"| {r['n']} | {r['hosts']} x {r['per_host']} | {r['steps']} | {r['load_run']:.1f} | "
                  f"{r['error']} | | | {simt} | |")
            continue
        ratio = f"{r['steps_per_s'] / sim:.2f}" if sim else ""
        print(f"| {r['n']} | {r['hosts']} x {r['per_host']} | {r['steps']} | {r['load_run']:.1f} / {r['load_sim']:.1f} | "
              f"{r['launch_s']:.1f} | {r['steps_per_s']:.0f} | {r['rss_mb']:.0f} | {simt} | {ratio} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"goals": rows}, indent=1))
    return 0


def plot(rows, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(16, 3.8))
    for shape, mark in (("mesh", "o-"), ("hosts", "s-"), ("routed", "^-")):
        pts = [r for r in rows if r["shape"] == shape and "error" not in r]
        if not pts:
            continue
        n = [r["n"] for r in pts]
        ax[0].plot(n, [r["steps_per_s"] for r in pts], mark, label=shape)
        ax[1].plot(n, [r["launch_s"] for r in pts], mark, label=shape)
        ax[2].plot(n, [r["rss_mb"] for r in pts], mark, label=shape)
    for a, title in zip(ax, ("lockstep steps/s", "launch to first step (s)", "total RSS (MB)")):
        a.set_xlabel("agents N")
        a.set_title(title)
        a.grid(True, alpha=0.3)
        a.set_xscale("log")
        a.set_yscale("log")
    ax[0].legend()
    # what limits each shape (docs/runtime.md, "Scale"), and the points that did not complete
    failed = [f"{r['shape']} N={r['n']}: {r['error'][:40].strip()}" for r in rows if "error" in r]
    notes = ["limits: CPU of 2 shared cores (every shape);", "mesh: n^2 links, 1 process + session per agent;",
             "routed: one more relay hop per remote value"] + (["not completed:"] + failed if failed else [])
    ax[2].text(1.03, 0.98, "\n".join(notes), transform=ax[2].transAxes, va="top", fontsize=7)
    fig.suptitle("cornet fleets on one 2-core machine: one process per agent (mesh) vs hosts of 25")
    fig.tight_layout(rect=(0, 0, 0.86, 1))
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())

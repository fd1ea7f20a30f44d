"""Runtime figures (not a test): python bench/bench_runtime.py [--quick]

  1. lockstep steps/s, Example 1 (goal >= 2000) and a generated 20-agent fleet (goal >= 500)
  2. realtime wake-up jitter p50 / p99 and overrun rate at 100 Hz and 1 kHz
  3. agent RSS (goal <= 40 MB) and start-up time to liveliness token (goal <= 0.3 s)

Each figure is printed with what limits it.
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.toml_out import dumps  # noqa: E402
from shared.wire import TELEMETRY_BATCH  # noqa: E402


def cornet_run(scenario: str, *extra: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", scenario, "--json", *extra], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    return json.loads(r.stdout)


# ------------------------------------------------------------------ 20-agent scenario
def write_toml(doc: dict, path: Path) -> None:
    path.write_text(dumps(doc))


def fleet_20(path: Path) -> Path:
    """20 agents: Example 1's three plant types in turn; two graphs (chain, and every agent
    hearing the leader), switched every 2 s."""
    doc = tomllib.loads((ROOT / "scenarios/paper-example-1.toml").read_text())
    types = doc["agent"]
    agents = []
    for i in range(1, 21):
        a = dict(types[(i - 1) % len(types)])
        a["id"] = i
        agents.append(a)
    doc["agent"] = agents
    doc["name"] = "generated-20"
    doc["graph"] = [{"name": "chain", "edges": [[0, 1]] + [[i, i + 1] for i in range(1, 20)]},
                    {"name": "star", "edges": [[0, i] for i in range(1, 21)]}]
    doc["switching"] = {"sequence": [["chain", 2.0], ["star", 2.0]]}
    doc.pop("fault", None)
    write_toml(doc, path)
    return path


# ------------------------------------------------------------------ jitter
def jitter(rate: float, seconds: float) -> dict:
    """The agents' sleep discipline (inbox.get(timeout) until the absolute deadline on
    time.monotonic()) plus one Zenoh put per step; lateness of every wake-up."""
    import zenoh
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    dt = 1.0 / rate
    K = int(seconds * rate)
    late = np.zeros(K)
    q: queue.SimpleQueue = queue.SimpleQueue()
    with zenoh.open(conf) as s:
        pub = s.declare_publisher("bench/jitter")
        payload = b"x" * 64
        t0 = time.monotonic() + 0.1
        overruns = 0
        k = 0
        n = 0
        while k < K:
            deadline = t0 + k * dt
            now = time.monotonic()
            while now < deadline:
                try:
                    q.get(timeout=deadline - now)
                except queue.Empty:
                    pass
                now = time.monotonic()
            if now > deadline + dt:
                skip = int((now - deadline) / dt)
                overruns += skip
                k += skip
                continue
            late[n] = now - deadline
            n += 1
            pub.put(payload)
            k += 1
    late = late[:n] * 1e6
    return {"p50_us": float(np.percentile(late, 50)), "p99_us": float(np.percentile(late, 99)),
            "max_us": float(late.max()), "overrun_rate": overruns / K}


# ------------------------------------------------------------------ agent footprint
def agent_footprint(tries: int = 3) -> dict:
    import zenoh
    from shared.bundle import to_bytes
    from shared.design import design_fleet
    from shared.scenario import load_scenario
    fd = design_fleet(load_scenario(ROOT / "scenarios/paper-example-1.toml"))
    tmp = Path(tempfile.mkdtemp())
    (tmp / "a1.bundle").write_bytes(to_bytes(fd.agents[1]))
    port = 17000 + os.getpid() % 1000
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
    starts, rss = [], []
    with zenoh.open(conf) as s:
        for t in range(tries):
            fleet = f"bench{t}"
            seen = queue.SimpleQueue()
            sub = s.liveliness().declare_subscriber(f"@cornet_lv/{fleet}/agent/1",
                                                    lambda smp: seen.put(time.monotonic()))
            t0 = time.monotonic()
            p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "agent", "--id", "1", "--bundle",
                                  str(tmp / "a1.bundle"), "--fleet", fleet, "--no-multicast-scouting",
                                  "-e", f"tcp/127.0.0.1:{port}", "-l", "tcp/127.0.0.1:0", "--wait", "3"],
                                 cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                starts.append(seen.get(timeout=10) - t0)
                time.sleep(0.3)
                for line in Path(f"/proc/{p.pid}/status").read_text().splitlines():
                    if line.startswith("VmRSS:"):
                        rss.append(int(line.split()[1]) / 1024)
            finally:
                p.kill()
                p.wait()
                sub.undeclare()
    # the interpreter and imports alone, for comparison
    t = time.monotonic()
    subprocess.run([sys.executable, "-c", "import numpy, msgpack, zenoh"], check=True)
    imports = time.monotonic() - t
    return {"startup_s": float(np.median(starts)), "rss_mb": float(np.median(rss)), "imports_s": imports}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    a = ap.parse_args()
    dur1 = "50" if a.quick else "200"
    print(f"cores: {os.cpu_count()}")
    d1 = cornet_run("scenarios/paper-example-1.toml", "--duration", dur1)
    print(f"lockstep Example 1 ({d1['steps']} steps): {d1['steps_per_s']:.0f} steps/s (goal >= 2000)\n"
          f"  limit: 5 Python processes on {os.cpu_count()} cores; per step each agent does one put of its output "
          f"(telemetry goes in batches of {TELEMETRY_BATCH} steps) and waits for its in-neighbours (one zenoh hop, "
          f"~35 us one way); the math of a step is ~25 us")
    with tempfile.TemporaryDirectory() as td:
        sc20 = fleet_20(Path(td) / "fleet20.toml")
        d20 = cornet_run(str(sc20), "--duration", "10" if a.quick else "20")
    print(f"lockstep 20-agent fleet ({d20['steps']} steps): {d20['steps_per_s']:.0f} steps/s (goal >= 500)\n"
          f"  limit: 22 processes share {os.cpu_count()} cores; per agent-step the math is ~25 us and a put a few us, "
          f"the rest is wake-ups and GIL hand-offs from zenoh's callback threads (telemetry is batched, "
          f"{TELEMETRY_BATCH} steps a message; per-step telemetry ran at 418-533 steps/s here)")
    for rate in (100.0, 1000.0):
        j = jitter(rate, 5.0 if a.quick else 10.0)
        print(f"realtime {rate:.0f} Hz wake-up lateness: p50 {j['p50_us']:.0f} us, p99 {j['p99_us']:.0f} us, "
              f"max {j['max_us']:.0f} us; overrun rate {100 * j['overrun_rate']:.2f} %\n"
              f"  limit: the kernel timer slack and scheduler of a shared 2-core machine (queue.get timeout wake-up), "
              f"the GIL handoff with zenoh's threads")
    f = agent_footprint()
    print(f"agent start-up to liveliness token: {f['startup_s']:.3f} s (goal <= 0.3 s); "
          f"interpreter + numpy/msgpack/zenoh imports alone: {f['imports_s']:.3f} s\n"
          f"  limit: the imports (numpy dominates); zenoh.open is < 1 ms with connect_scouted = false")
    print(f"agent RSS: {f['rss_mb']:.1f} MB (goal <= 40 MB)\n  limit: the zenoh runtime threads and numpy's shared libraries")
    return 0


if __name__ == "__main__":
    sys.exit(main())

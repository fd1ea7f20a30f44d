"""Which part of a cornet node grows native memory (not a test): bisection of issue 22.

    python bench/memory_parts.py [--duration 900] [--every 15] [--variants plain,adv_cache,...]

Each variant is one process doing one part of what every cornet node does at the rates of a
realtime Example 1 agent (100 Hz: an OUT sample and a progress message per step, a
telemetry batch of 16 rows, ~4 KB, every 16 steps), in one Zenoh peer session with
timestamping on (agent/zenoh_io.py), against one listener process doing what the
coordinator does (a subscriber on every key, an advanced subscriber with history and late
publisher detection on the telemetry keys: coordinator/runtime/coordinator.py; --listener plain: a
plain subscriber there instead). RSS of every process
is sampled; the slope after the first 20 % is printed per variant side by side.

Variants (the telemetry publisher is what differs; every variant also puts OUT and progress
on plain publishers and holds a liveliness token):
    plain        telemetry on a plain publisher
    adv_cache    agent/node.py telemetry_publisher: advanced, cache of 1024 batches, publisher detection
    adv_cache16  the same with a cache of 16 batches (full after 2.6 s: what grows after that is not the cache)
    adv_nocache  advanced publisher, no cache, publisher detection
    adv_cache_nodetect   advanced, cache of 1024 batches, no publisher detection
Bounded: every child is stopped at the end (and on Ctrl-C); only its own children are signalled.
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VARIANTS = ("plain", "adv_cache", "adv_cache16", "adv_nocache", "adv_cache_nodetect")


def _conf(listen: str | None, connect: list[str]):
    import zenoh
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("timestamping/enabled", "true")
    if listen:
        c.insert_json5("listen/endpoints", f'["{listen}"]')
    if connect:
        c.insert_json5("connect/endpoints", str(list(connect)).replace("'", '"'))
    return c


def listener(endpoint: str, duration: float, kind: str = "advanced") -> None:
    import queue
    import zenoh
    import zenoh.ext as zext
    q = queue.SimpleQueue()
    with zenoh.open(_conf(endpoint, [])) as s:
        subs = [s.declare_subscriber("bench/*/out", lambda smp: q.put(smp.payload.to_bytes())),
                s.declare_subscriber("bench/*/progress", lambda smp: q.put(smp.payload.to_bytes())),
                zext.declare_advanced_subscriber(s, "bench/*/telemetry", lambda smp: q.put(smp.payload.to_bytes()),
                                                 history=zext.HistoryConfig(detect_late_publishers=True))
                if kind == "advanced" else
                s.declare_subscriber("bench/*/telemetry", lambda smp: q.put(smp.payload.to_bytes())),
                s.liveliness().declare_subscriber("bench/*/alive", lambda smp: q.put(b""), history=True)]
        t_end = time.monotonic() + duration
        n = 0
        while time.monotonic() < t_end:
            try:
                q.get(timeout=0.1)
                n += 1
            except queue.Empty:
                pass
        del subs


def node(variant: str, endpoint: str, duration: float, name: str) -> None:
    import msgpack
    import zenoh
    import zenoh.ext as zext
    with zenoh.open(_conf(None, [endpoint])) as s:
        out = s.declare_publisher(f"bench/{name}/out", express=True)
        prog = s.declare_publisher(f"bench/{name}/progress")
        key = f"bench/{name}/telemetry"
        if variant == "plain":
            tel = s.declare_publisher(key)
        elif variant == "adv_cache":
            tel = zext.declare_advanced_publisher(s, key, cache=zext.CacheConfig(max_samples=1024), publisher_detection=True)
        elif variant == "adv_cache16":
            tel = zext.declare_advanced_publisher(s, key, cache=zext.CacheConfig(max_samples=16), publisher_detection=True)
        elif variant == "adv_nocache":
            tel = zext.declare_advanced_publisher(s, key, publisher_detection=True)
        else:
            tel = zext.declare_advanced_publisher(s, key, cache=zext.CacheConfig(max_samples=1024))
        tok = s.liveliness().declare_token(f"bench/{name}/alive")
        row = np.arange(30, dtype=float)
        batch = np.zeros((16, 30))
        t0, k = time.monotonic(), 0
        while True:
            now = time.monotonic()
            if now - t0 > duration:
                break
            deadline = t0 + k * 0.01
            if deadline > now:
                time.sleep(deadline - now)
            out.put(msgpack.packb([k, row[:4].tobytes()]))
            prog.put(msgpack.packb([k, {"steps": k}]))
            batch[k % 16] = row + k
            if k % 16 == 15:
                tel.put(msgpack.packb([k, batch.tobytes()]))
            k += 1
        del tok


from bench_memory import rss_kb  # noqa: E402  (one reader of /proc/PID/status)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=900.0)
    ap.add_argument("--every", type=float, default=15.0)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--listener", choices=("advanced", "plain"), default="advanced",
                    help="the listener's telemetry subscriber: advanced with history and late publisher "
                         "detection (as the coordinator), or plain")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    ap.add_argument("--name", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "listener":
        listener(args.endpoint, args.duration, args.listener)
        return 0
    if args.role:
        node(args.role, args.endpoint, args.duration, args.name)
        return 0
    variants = [v for v in args.variants.split(",") if v]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        print(f"memory_parts: unknown variant(s) {bad}; known: {list(VARIANTS)}", file=sys.stderr)
        return 2
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    me = [sys.executable, __file__, "--duration", str(args.duration + 5), "--endpoint", ep]
    procs = {"listener": subprocess.Popen(me + ["--role", "listener", "--listener", args.listener])}
    time.sleep(1.0)
    for v in variants:
        procs[v] = subprocess.Popen(me + ["--role", v, "--name", v])
    samples: dict[str, list] = {n: [] for n in procs}
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < args.duration:
            t = time.monotonic() - t0
            for n, p in procs.items():
                kb = rss_kb(p.pid)
                if kb is not None:
                    samples[n].append((t, kb))
            time.sleep(args.every)
    except KeyboardInterrupt:
        pass
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
        for p in procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    from bench_memory import slope
    print(f"load: {os.getloadavg()}")
    print(f"{'process':<20} {'RSS at 20 %':>12} {'RSS at end':>11} {'slope KB/s':>11} {'+-':>7}")
    for n, v in samples.items():
        a = np.array(v, float)
        if len(a) < 4:
            print(f"{n:<20} too few samples")
            continue
        a = a[a[:, 0] >= 0.2 * a[-1, 0]]
        s, se = slope(a[:, 0], a[:, 1])
        print(f"{n:<20} {a[0, 1] / 1024:9.1f} MB {a[-1, 1] / 1024:8.1f} MB {s:11.3f} {se:7.3f}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "bench"))
    sys.exit(main())

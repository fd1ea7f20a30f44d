"""Zenoh alone (not a test): does a wildcard subscriber's per-sample receive cost grow with
the number of distinct keys published to it?

    python bench/zenoh_wildcard_route.py [--keys 250,1000] [--samples 20000]

One subscriber process (a wildcard subscriber `w/*/progress`, its callback only counts)
and one publisher process with K publishers on `w/<i>/progress`, each also declaring one
more resource per key (a liveliness token, as a cornet agent does), putting round-robin.
Prints the subscriber process's CPU seconds (time.process_time) per 1,000 samples for
each K, and the same with the publishers on declared key expressions (declare_keyexpr).
The question behind it: docs/runtime.md, "1,000 agents in 4 hosts" (perf of the
coordinator: Resource::get_matches from compute_data_route on every received sample).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys

SUB = r'''
import sys, time, zenoh
c = zenoh.Config()
c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:PORT"]')
c.insert_json5("scouting/multicast/enabled", "false")
n = [0]
with zenoh.open(c) as s:
    sub = s.declare_subscriber("w/*/progress", lambda smp: n.__setitem__(0, n[0] + 1))
    print("ready", flush=True)
    total = int(sys.argv[1])
    t_end = time.monotonic() + 120
    while n[0] == 0 and time.monotonic() < t_end:
        time.sleep(0.001)
    c0 = time.process_time()        # the whole process's CPU from the first sample on
    while n[0] < total and time.monotonic() < t_end:
        time.sleep(0.05)
    print("got", n[0], time.process_time() - c0, flush=True)
'''

PUB = r'''
import sys, time, zenoh
K, total, declared = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "1"
c = zenoh.Config()
c.insert_json5("connect/endpoints", '["tcp/127.0.0.1:PORT"]')
c.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(c) as s:
    keys = [f"w/{i}/progress" for i in range(K)]
    pubs = [s.declare_publisher(s.declare_keyexpr(k) if declared else k) for k in keys]
    toks = [s.liveliness().declare_token(f"lv/{i}") for i in range(K)]
    time.sleep(2.0)
    print("start", flush=True)
    for j in range(total):
        pubs[j % K].put(b"x" * 200)
        if j % 200 == 199:
            time.sleep(0.002)      # stay under the subscriber's rate (no drop, no block)
    time.sleep(1.0)
'''


def one(K: int, total: int, declared: bool, port: int) -> float:
    sub = subprocess.Popen([sys.executable, "-c", SUB.replace("PORT", str(port)), str(total)], stdout=subprocess.PIPE, text=True)
    pub = None
    try:
        assert sub.stdout.readline().strip() == "ready"
        pub = subprocess.Popen([sys.executable, "-c", PUB.replace("PORT", str(port)), str(K), str(total),
                                "1" if declared else "0"], stdout=subprocess.PIPE, text=True)
        assert pub.stdout.readline().strip() == "start"
        pub.wait(timeout=300)
        out = sub.communicate(timeout=130)[0]
    finally:
        for p in (pub, sub):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    _, got, used = out.split()
    return float(used) / max(int(got), 1) * 1000


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keys", default="250,1000")
    ap.add_argument("--samples", type=int, default=20000)
    a = ap.parse_args()
    import socket
    with socket.socket() as so:            # a free port for the subscriber to listen on
        so.bind(("127.0.0.1", 0))
        a.port = so.getsockname()[1]
    print(f"load before: {os.getloadavg()[0]:.1f}")
    for declared in (False, True):
        for K in (int(k) for k in a.keys.split(",")):
            t = one(K, a.samples, declared, a.port)
            print(f"keys {K:5d}  {'declared keyexpr' if declared else 'key string     '}  subscriber CPU "
                  f"{t:.3f} s per 1,000 samples", flush=True)
    print(f"load after: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

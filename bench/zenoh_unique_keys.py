"""Minimal reproducer, without cornet, of the native memory growth of issue 22 (not a test):

    python bench/zenoh_unique_keys.py [--tokens 10000]

Two Zenoh peer sessions in two processes on loopback (timestamping on, as cornet's). One
declares and at once undeclares a liveliness token, --tokens times; the other only holds its
session (or also a liveliness subscriber on the tokens' keys with history, as every cornet node
has on `@cornet_lv/<fleet>/**`). Printed: the RSS each process keeps per token, for a new key
every time (`e/edge/0/<i % 4>/<i>`: what cornet's edge tokens do, one key per switch step,
shared/keys.py edge_token) against the same four keys over and over. Every process started is
stopped at the end.
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time


def rss_kb(pid="self") -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def conf(port: int, listen: bool):
    import zenoh
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("timestamping/enabled", "true")
    c.insert_json5("listen/endpoints" if listen else "connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    return c


def peer(port: int, with_sub: bool, seconds: float) -> None:
    import zenoh
    s = zenoh.open(conf(port, listen=True))
    sub = s.liveliness().declare_subscriber("e/**", lambda smp: None, history=True) if with_sub else None
    time.sleep(seconds)
    del sub
    s.close()


def one(unique: bool, with_sub: bool, n: int) -> tuple[float, float]:
    import zenoh
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    p = subprocess.Popen([sys.executable, __file__, "--peer", str(port), "--sub", str(int(with_sub))])
    try:
        time.sleep(1.5)
        s = zenoh.open(conf(port, listen=False))
        time.sleep(1.0)
        r0, q0 = rss_kb(), rss_kb(p.pid)
        for i in range(n):
            key = f"e/edge/0/{i % 4}/{i}" if unique else f"e/edge/0/{i % 4}/7"
            s.liveliness().declare_token(key).undeclare()
        time.sleep(1.0)
        r1, q1 = rss_kb(), rss_kb(p.pid)
        s.close()
    finally:
        p.kill()
        p.wait()
    return (r1 - r0) * 1024 / n, (q1 - q0) * 1024 / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tokens", type=int, default=10000)
    ap.add_argument("--peer", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--sub", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.peer:
        peer(args.peer, bool(args.sub), 600.0)
        return 0
    import zenoh
    print(f"zenoh {getattr(zenoh, '__version__', '?')}, {args.tokens} tokens declared and undeclared, "
          f"load {os.getloadavg()[0]:.1f}")
    print(f"{'keys':<10} {'other peer':<22} {'declarer B/token':>17} {'other peer B/token':>19}")
    for unique in (True, False):
        for with_sub in (True, False):
            d, o = one(unique, with_sub, args.tokens)
            print(f"{'new each' if unique else 'same 4':<10} {'liveliness subscriber' if with_sub else 'session only':<22} "
                  f"{d:17.0f} {o:19.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

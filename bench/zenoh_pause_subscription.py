"""Reproducer attempt, without cornet, of the lockstep leader-pause bug (docs/faults.md), not a test:

    python bench/zenoh_pause_subscription.py [--runs 20]

Two Zenoh peers on loopback, lease 500 ms, timestamping on, connect retry as cornet's
(agent/zenoh_io.py): P listens, publishes a counter at 100 Hz and holds a liveliness token;
S dials P, subscribes, and watches P's token. Each run: P is SIGSTOPped; once S has seen
P's token go (lease), S undeclares its subscriber and declares it again (what agent 1 does
when the edge from the leader leaves and re-enters its assignment during the outage); P is
SIGCONTed 1 s after the stop. The run is bad when S receives nothing from P within 3 s of
P's token coming back. Prints bad runs / runs and the load. Every process started is stopped.

It never reproduced the bug, rightly: the cause was in cornet (a rejoin at step J did not
confirm again the switch planned at J, so the woken leader published before agent 1's
subscription reached it; fixed, docs/faults.md). Kept as the check that plain Zenoh peers
re-establish a subscription declared during a peer's pause.
"""
from __future__ import annotations

import argparse
import os
import queue
import signal
import socket
import subprocess
import sys
import time


def conf(port: int, listen: bool):
    import zenoh
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("timestamping/enabled", "true")
    c.insert_json5("transport/link/tx/lease", "500")
    c.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}")
    c.insert_json5("listen/endpoints" if listen else "connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    return c


def publish_forever(session, key: str, token: str) -> None:
    """Hold a liveliness token on `token` and put a counter on `key` at 100 Hz, until killed
    (also bench/zenoh_pause_token.py's leader)."""
    pub = session.declare_publisher(key)
    tok = session.liveliness().declare_token(token)  # noqa: F841 (held while the loop runs)
    k = 0
    while True:
        pub.put(str(k))
        k += 1
        time.sleep(0.01)


def publisher(port: int) -> None:
    import zenoh
    publish_forever(zenoh.open(conf(port, listen=True)), "rp/out", "rp/alive/p")


def one(port: int) -> bool:
    import zenoh
    p = subprocess.Popen([sys.executable, __file__, "--publisher", str(port)])
    s = None
    try:
        time.sleep(1.0)
        s = zenoh.open(conf(port, listen=False))
        q: queue.SimpleQueue = queue.SimpleQueue()
        lv: queue.SimpleQueue = queue.SimpleQueue()
        sub = s.declare_subscriber("rp/out", lambda smp: q.put(1))
        lsub = s.liveliness().declare_subscriber("rp/alive/*", lambda smp: lv.put(smp.kind == zenoh.SampleKind.PUT),
                                                 history=True)
        t_end = time.monotonic() + 5
        while time.monotonic() < t_end and q.qsize() < 20:
            time.sleep(0.01)
        os.kill(p.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        while True:                              # the token goes (lease)
            try:
                if lv.get(timeout=3.0) is False:
                    break
            except queue.Empty:
                break
        sub.undeclare()
        sub = s.declare_subscriber("rp/out", lambda smp: q.put(1))
        time.sleep(max(0.0, t_stop + 1.0 - time.monotonic()))
        os.kill(p.pid, signal.SIGCONT)
        while True:                              # the token back
            try:
                if lv.get(timeout=5.0) is True:
                    break
            except queue.Empty:
                break
        while not q.empty():
            q.get_nowait()
        t_end = time.monotonic() + 3.0
        got = 0
        while time.monotonic() < t_end and got < 10:
            try:
                q.get(timeout=0.1)
                got += 1
            except queue.Empty:
                pass
        del lsub
        return got == 0
    finally:
        if s is not None:
            s.close()
        try:
            os.kill(p.pid, signal.SIGCONT)
        except ProcessLookupError:
            pass
        p.kill()
        p.wait()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--publisher", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publisher:
        publisher(args.publisher)
        return 0
    bad = 0
    for r in range(args.runs):
        with socket.socket() as so:
            so.bind(("127.0.0.1", 0))
            port = so.getsockname()[1]
        b = one(port)
        bad += b
        print(f"run {r + 1}: {'BAD: nothing from P after it came back' if b else 'ok'} (load {os.getloadavg()[0]:.1f})",
              flush=True)
    print(f"{bad} bad of {args.runs} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())

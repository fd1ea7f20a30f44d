"""Reproducer attempt, without cornet, of a liveliness token lost after a peer's pause
(docs/faults.md, "The suite under load"), not a test:

    python bench/zenoh_pause_token.py [--trials 60] [--pause 1.0] [--lease 500]

Three Zenoh peers on loopback, configured as cornet's nodes are (agent/zenoh_io.py: multicast
off, gossip on, timestamping on, connect retry 100 ms .. 1 s, lease --lease ms): C listens
(the coordinator), L listens and dials C (the leader), A listens and dials C and L (an agent).
L holds a liveliness token and publishes a counter at 100 Hz; C and A each watch L's token
(history) and subscribe to the counter. Each trial SIGSTOPs L for --pause s (longer than the
lease: both see its token go) and SIGCONTs it; the trial is bad for a watcher that, 3 s
after the SIGCONT, does not hold L's token (its last liveliness sample not a PUT) or has not
received L's counter since. L and the watchers live through all trials, as in a run. Prints
each bad trial and the totals, with the load; every process started is stopped.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time

KEY, TOKEN = "pt/out", "pt/alive/leader"


def conf(listen: int, connect: list[int], lease: int):
    import zenoh
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("timestamping/enabled", "true")
    c.insert_json5("open/return_conditions/connect_scouted", "false")
    c.insert_json5("transport/link/tx/lease", str(lease))
    c.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}")
    c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{listen}"]))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{p}" for p in connect]))
    return c


def leader(listen: int, c_port: int, lease: int) -> None:
    import zenoh
    from zenoh_pause_subscription import publish_forever     # bench/ is this script's path
    publish_forever(zenoh.open(conf(listen, [c_port], lease)), KEY, TOKEN)


class Watcher:
    def __init__(self, name: str, session):
        import zenoh
        self.name = name
        self.last_rx = 0.0
        self.token = None            # last liveliness sample: True PUT, False DELETE
        self.changes: list[tuple[float, bool]] = []

        def on_out(_smp):
            self.last_rx = time.monotonic()

        def on_token(smp):
            put = smp.kind == zenoh.SampleKind.PUT
            self.token = put
            self.changes.append((time.monotonic(), put))
        self.sub = session.declare_subscriber(KEY, on_out)
        self.lsub = session.liveliness().declare_subscriber(TOKEN, on_token, history=True)


def free_port() -> int:
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        return so.getsockname()[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--pause", type=float, default=1.0)
    ap.add_argument("--lease", type=int, default=500)
    ap.add_argument("--leader", nargs=2, type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.leader:
        leader(args.leader[0], args.leader[1], args.lease)
        return 0
    import zenoh
    pc, pl, pa = free_port(), free_port(), free_port()
    sc = zenoh.open(conf(pc, [], args.lease))
    p = subprocess.Popen([sys.executable, __file__, "--lease", str(args.lease), "--leader", str(pl), str(pc)])
    sa = None
    bad = {"C": 0, "A": 0}
    try:
        time.sleep(1.0)
        sa = zenoh.open(conf(pa, [pc, pl], args.lease))
        watchers = [Watcher("C", sc), Watcher("A", sa)]
        deadline = time.monotonic() + 10
        while any(w.token is not True or time.monotonic() - w.last_rx > 0.1 for w in watchers):
            if time.monotonic() > deadline:
                print("the peers did not connect in 10 s")
                return 1
            time.sleep(0.05)
        for t in range(1, args.trials + 1):
            os.kill(p.pid, signal.SIGSTOP)
            time.sleep(args.pause)
            t_cont = time.monotonic()
            os.kill(p.pid, signal.SIGCONT)
            time.sleep(3.0)
            for w in watchers:
                lost = [c for c in w.changes if c[0] > t_cont - args.pause - 0.1]
                saw_loss = any(not put for _, put in lost)
                ok = w.token is True and w.last_rx > t_cont
                if not ok:
                    bad[w.name] += 1
                    print(f"trial {t}: BAD at {w.name}: token {'held' if w.token else 'not held'}, "
                          f"last sample {time.monotonic() - w.last_rx:.1f} s ago, changes since the pause "
                          f"{[(round(c[0] - t_cont, 3), c[1]) for c in lost]} (load {os.getloadavg()[0]:.1f})",
                          flush=True)
                elif not saw_loss:
                    print(f"trial {t}: {w.name} never saw the token go (pause shorter than its lease?)", flush=True)
            if t % 10 == 0:
                print(f"{t} trials: bad at C {bad['C']}, at A {bad['A']} (load {os.getloadavg()[0]:.1f})", flush=True)
    finally:
        try:
            os.kill(p.pid, signal.SIGCONT)
        except ProcessLookupError:
            pass
        p.kill()
        p.wait()
        if sa is not None:
            sa.close()
        sc.close()
    print(f"{args.trials} trials: bad at C {bad['C']}, at A {bad['A']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

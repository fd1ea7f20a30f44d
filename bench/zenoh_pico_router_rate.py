"""Does the router path deliver at 1 kHz? A zenoh-python peer publishes at RATE through a
zenoh-python router (what `cornet router` is) to a zenoh-pico client (the cached build of
coordinator/embedded/c_build.py, the C agent's), which also publishes at 1 kHz back to a
second Python peer: the samples each side got, per second (docs/embedded.md, the 1 kHz row).

--burst N first puts N samples at once on each key, and --client-stall MS holds the
zenoh-pico client's read task MS ms on its first sample: the router's queue to the client
congests and drops (congestion control DROP). zenoh-pico 1.9.0 negotiates no QoS on unicast,
and on a link without QoS the router then drops every later DROP sample for good (its
pipeline sets Data's congested bit and clears Control's: docs/embedded.md, "Topology: why a
router"). cornet's build patches zenoh-pico to negotiate QoS; --without-qos builds it without
those patches, --compare runs both back to back (the router's view of the link, is_qos, is
printed). --client python-noqos shows the same stall with a zenoh-python client whose QoS is
off (slow for its first 3,000 samples), --client python a QoS client recovering, --heartbeat
adds a 10/s congestion-BLOCK sample, --router-cfg KEY:JSON5 sets the router's config.

    python bench/zenoh_pico_router_rate.py [--rate 1000] [--seconds 5] [--size 48] [--publishers 3]
        [--burst 20000] [--client-stall 1000] [--client zenoh-pico|python|python-noqos] [--heartbeat]
        [--without-qos | --compare] [--router-cfg KEY:JSON5 ...]

Prints `uptime` beside the figures: the machine is shared.
"""
from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SUB_C = ROOT / "bench" / "zenoh_pico_sub.c"      # the zenoh-pico client (also tests/test_zenoh_pico_qos.py)


def steady(a, peer, pubs, mark) -> int:
    """The burst, then every key at a.rate for a.seconds (and the heartbeat); mark() once a second."""
    import zenoh
    hb = peer.declare_publisher("bench/hb", congestion_control=zenoh.CongestionControl.BLOCK)
    for _ in range(a.burst):
        for pub in pubs:
            pub.put(b"x" * a.size)
    t0, k = time.monotonic(), 0
    while time.monotonic() - t0 < a.seconds:
        for pub in pubs:
            pub.put(b"x" * a.size)
        k += 1
        if a.heartbeat and k % max(1, int(a.rate / 10)) == 0:
            hb.put(b"hb")
        if k % int(a.rate) == 0:
            mark()
        d = t0 + k / a.rate - time.monotonic()
        if d > 0:
            time.sleep(d)
    return k


def python_client(a, conf) -> int:
    """The same with a zenoh-python client (QoS on, or off like a zenoh-pico link), slow for its
    first 3,000 samples (2 ms each) so that the router's queue to it congests."""
    import zenoh
    cc = conf("client", "connect")
    if a.client == "python-noqos":
        cc.insert_json5("transport/unicast/qos/enabled", "false")
    n, marks = [0], []

    def cb(_s):
        n[0] += 1
        if n[0] < 3000:
            time.sleep(0.002)
    with zenoh.open(conf("router", "listen")), zenoh.open(conf("peer", "connect")) as peer, zenoh.open(cc) as cl:
        sub = cl.declare_subscriber("bench/**", cb)
        time.sleep(1.5)
        pubs = [peer.declare_publisher(f"bench/out/{i}", congestion_control=zenoh.CongestionControl.DROP)
                for i in range(a.publishers)]
        k = steady(a, peer, pubs, lambda: marks.append(n[0]))
        time.sleep(1.0)
        del sub
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(f"{a.client} client, samples received by each second: {marks}; {n[0]:,} of {(k + a.burst) * a.publishers:,} "
          f"({a.publishers} key(s), a burst of {a.burst} each, then {a.rate:g}/s{', heartbeat' if a.heartbeat else ''}); "
          f"load: {load}")
    return 0


def main() -> int:
    import zenoh
    p = argparse.ArgumentParser()
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--size", type=int, default=48)
    p.add_argument("--publishers", type=int, default=1, help="keys published at --rate each (bench/out/<i>)")
    p.add_argument("--burst", type=int, default=0, help="samples put at once on each key before the steady rate")
    p.add_argument("--client", choices=("zenoh-pico", "python", "python-noqos"), default="zenoh-pico")
    p.add_argument("--heartbeat", action="store_true", help="also a congestion-BLOCK sample 10 times a second")
    p.add_argument("--router-cfg", action="append", default=[], metavar="KEY:JSON5",
                   help="a setting of the router's config (repeatable), e.g. "
                        "transport/link/tx/queue/congestion_control/drop/wait_before_drop:50000")
    p.add_argument("--client-stall", type=int, default=0, metavar="MS",
                   help="the zenoh-pico client's first sample holds its read task MS ms (a congestion for sure)")
    p.add_argument("--without-qos", action="store_true",
                   help="zenoh-pico built without cornet's QoS patches (what 1.9.0 negotiates: no QoS)")
    p.add_argument("--compare", action="store_true",
                   help="the zenoh-pico client without, then with the QoS patches, back to back")
    a = p.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    def conf(mode: str, key: str) -> zenoh.Config:
        c = zenoh.Config()
        c.insert_json5("mode", f'"{mode}"')
        c.insert_json5(f"{key}/endpoints", f'["tcp/127.0.0.1:{port}"]')
        c.insert_json5("scouting/multicast/enabled", "false")
        if mode == "router":
            for kv in a.router_cfg:
                k, _, v = kv.partition(":")
                c.insert_json5(k, v)
        return c
    if a.client != "zenoh-pico":
        return python_client(a, conf)
    for without_qos in ((True, False) if a.compare else (a.without_qos,)):
        pico_client(a, conf, f"tcp/127.0.0.1:{port}", without_qos)
    return 0


def pico_client(a, conf, endpoint: str, without_qos: bool) -> None:
    """The zenoh-pico client (built with or without the QoS patches) behind the router."""
    import zenoh
    from coordinator.embedded import c_build
    patches = tuple(p for p in c_build.ZENOH_PICO_PATCHES if not (without_qos and p[3].startswith("QoS")))
    zp = c_build.zenoh_pico(patches=patches)
    work = Path(tempfile.mkdtemp(prefix="zp-rate-"))
    subprocess.run(["cc", "-O2", "-DZENOH_LINUX", f"-I{zp}/include", str(SUB_C), str(zp / "lib" / "libzenohpico.a"),
                    "-lpthread", "-Wl,--gc-sections", "-o", str(work / "sub")], check=True)
    got, qos = [0], []
    with zenoh.open(conf("router", "listen")) as router, zenoh.open(conf("peer", "connect")) as peer, \
            zenoh.open(conf("peer", "connect")) as peer2:
        s2 = peer2.declare_subscriber("cbench/**", lambda _s: got.__setitem__(0, got[0] + 1))
        run_ms = int(1000 * (a.seconds + 3))
        sub = subprocess.Popen([str(work / "sub"), endpoint, str(run_ms), str(a.size),
                                str(a.client_stall)],
                               stdout=subprocess.PIPE, text=True)
        try:
            time.sleep(1.5)               # the client's subscription reaches the peer
            qos = [t.is_qos for t in router.info.transports() if str(t.whatami).lower().endswith("client")]
            pubs = [peer.declare_publisher(f"bench/out/{i}", congestion_control=zenoh.CongestionControl.DROP)
                    for i in range(a.publishers)]
            k = steady(a, peer, pubs, lambda: None)
            out, _ = sub.communicate(timeout=a.seconds + 30)
        finally:
            if sub.poll() is None:
                sub.kill()
                sub.wait()
        del s2
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    per_s = [int(x) for x in out.split()[:-1]]
    what = "without" if without_qos else "with"
    print(f"zenoh-pico client {what} cornet's QoS patches (the router's link to it: QoS {qos}), "
          f"samples received by each second:", per_s)
    print(f"Python peer -> router -> zenoh-pico client: {int(out.split()[-1]):,} of {(k + a.burst) * a.publishers:,} "
          f"samples ({a.publishers} key(s), a burst of {a.burst} each, then {a.rate:g}/s); "
          f"zenoh-pico -> router -> Python peer: {got[0]:,} of ~{run_ms:,} at 1 kHz (the client publishes "
          f"{a.seconds + 3:g} s, from before the peer's first sample to after its last); load: {load}")

if __name__ == "__main__":
    sys.exit(main())
